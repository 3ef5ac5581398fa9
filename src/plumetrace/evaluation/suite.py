"""Evaluation suites: a fixed list of episodes, stored as data and identical for every policy.

An episode is a test-split map id (a dataset id, not a core-local index), the agents' start
cells and a noise seed. The seed fixes the episode's sensor noise level k and every noise draw
of the episode (see ``evaluation.noise``), so a policy sees the same episode however the runner
batches it. The step cap, swarm size and sensor model are part of the suite, and so are its
fault draws (docs/faults.md): every policy then meets the same failures at the same steps; the
radio dropouts are keyed by the episode's noise seed, as its readings are.

File format (version 1): one JSON document

    {"format": "plumetrace-suite", "version": 1, "dataset": {"checksum", "label", "n_maps", ...},
     "n_agents", "max_steps", "sensor", "split", "seed", "grid_shape",
     "episodes": {"map_ids": [...], "starts": [[[x, y, z], ...], ...], "noise_seeds": [...]},
     "faults": {"profile", "config": {FaultConfig fields}, "fail_steps": [[...], ...]},
     "checksum": sha256 of the rest}

``faults`` is present only when some fault is on, so a suite of profile "none" is the same file
(and fingerprint) as before faults existed, and older files load as profile "none". Likewise
``"plume": {"model": "puff", "config": {PuffConfig fields}}`` is present only for a moving-plume
suite (envs/moving.py); each episode's puffs then come from its noise seed, so every policy meets
the same puffs and wind.
``"task": "declare"`` (the hidden count, docs/hidden-count.md) is written in the same way, only
for that task; files without it are the paper's task.

JSON keeps the file byte-identical for the same inputs (an .npz zip carries timestamps) and
readable; 10,000 episodes take about 0.5 MB. A damaged or edited file fails its checksum.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from plumetrace.envs.declare import TASKS
from plumetrace.envs.faults import FaultConfig, draw_failure_steps, resolve_profile
from plumetrace.envs.sensors import SENSOR_MODELS
from plumetrace.errors import PlumetraceError, check, check_sizes
from plumetrace.files import read_json, write_text
from plumetrace.physics.puffs import PuffConfig
from plumetrace.scenarios.dataset import MapDataset
from plumetrace.seeding import Streams

FORMAT_NAME = "plumetrace-suite"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Suite:
    """A fixed list of evaluation episodes and the protocol they are run under."""

    dataset_checksum: str
    """Checksum of the map dataset the map ids refer to (MapDataset.checksum())."""
    dataset_label: str
    """Where the dataset came from: a file path, or "default" for the cached paper dataset."""
    map_ids: np.ndarray
    """Dataset map id of every episode, (n,) int64, all from ``split``."""
    starts: np.ndarray
    """Start cells, (n, N, 3) int64."""
    noise_seeds: np.ndarray
    """Per-episode noise seed, (n,) int64 in [0, 2**63)."""
    max_steps: int
    """Evaluation step cap; an episode not finished by then is a failure counted at the cap."""
    n_agents: int
    """Drones N."""
    sensor: str
    """Named sensor model (SensorConfig.named)."""
    split: str
    """Dataset split the maps were drawn from."""
    seed: int
    """Root seed the suite was made with."""
    grid_shape: tuple[int, int, int]
    """Grid of the dataset (checked on use)."""
    faults: FaultConfig = FaultConfig()
    """The fault options every episode runs under (all off by default)."""
    fault_profile: str = "none"
    """Name of the profile the faults came from (a named profile or a TOML file's stem)."""
    fail_steps: np.ndarray | None = None
    """Failure step of every drone, (n, N) int64, 0 = never; None when faults are off."""
    puffs: PuffConfig | None = None
    """The moving plume every episode runs on (envs/moving.py); None: the maps' steady plume."""
    task: str = "paper"
    """"paper" (told count) or "declare" (hidden count: the swarm declares the end)."""

    @property
    def n_episodes(self) -> int:
        return int(self.map_ids.shape[0])

    def select(self, keep: slice | np.ndarray) -> Suite:
        """The suite of the episodes ``keep`` (a slice or an index array), in order: a suite
        file's first episodes are ``suite.select(slice(0, n))``."""
        return replace(
            self,
            map_ids=self.map_ids[keep],
            starts=self.starts[keep],
            noise_seeds=self.noise_seeds[keep],
            fail_steps=None if self.fail_steps is None else self.fail_steps[keep],
        )

    def fingerprint(self) -> str:
        """Short content hash naming this suite in results: the episodes, the protocol and the
        dataset's checksum (not where the dataset file lives)."""
        body = self._body()
        body["dataset"] = {"checksum": self.dataset_checksum}
        return _checksum(body)[:12]

    def _body(self) -> dict:
        body = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "dataset": {"checksum": self.dataset_checksum, "label": self.dataset_label},
            "n_agents": int(self.n_agents),
            "max_steps": int(self.max_steps),
            "sensor": self.sensor,
            "split": self.split,
            "seed": int(self.seed),
            "grid_shape": [int(n) for n in self.grid_shape],
            "episodes": {
                "map_ids": self.map_ids.tolist(),
                "starts": self.starts.tolist(),
                "noise_seeds": self.noise_seeds.tolist(),
            },
        }
        if self.task != "paper":
            body["task"] = self.task
        if self.faults.enabled:
            body["faults"] = {
                "profile": self.fault_profile,
                "config": self.faults.to_dict(),
                "fail_steps": self.fail_steps.tolist(),
            }
        if self.puffs is not None:
            body["plume"] = {"model": "puff", "config": asdict(self.puffs)}
        return body

    def check_dataset(self, dataset: MapDataset) -> None:
        """Refuse a dataset other than the one the suite was made from."""
        check(
            dataset.checksum() == self.dataset_checksum,
            f"suite was made for dataset {self.dataset_label!r} (checksum {self.dataset_checksum[:12]}), "
            f"not for the given dataset (checksum {dataset.checksum()[:12]}); pass the suite's --dataset",
        )
        allowed = set(dataset.split_ids(self.split).tolist()) if self.split in ("train", "test", "all") else set()
        stray = sorted(set(self.map_ids.tolist()) - allowed)
        check(
            not stray,
            f"suite says its maps are from the {self.split!r} split, but map ids {stray[:5]} are not "
            f"in that split of the dataset",
        )
        check(
            tuple(self.grid_shape) == tuple(dataset.grid.shape),
            f"suite grid {tuple(self.grid_shape)} differs from the dataset grid {tuple(dataset.grid.shape)}",
        )
        check(
            bool(np.all((self.starts >= 0) & (self.starts < np.asarray(dataset.grid.shape)))),
            "suite start cells lie off the dataset's grid",
        )
        if dataset.blocked is not None:
            flat = self.starts @ np.array([dataset.grid.shape[1] * dataset.grid.shape[2], dataset.grid.shape[2], 1])
            check(
                not bool(dataset.blocked.reshape(dataset.n_maps, -1)[self.map_ids[:, None], flat].any()),
                "suite start cells lie in the dataset's blocked (no-fly) cells",
            )


def make_suite(
    dataset: MapDataset,
    n_episodes: int = 10000,
    n_agents: int = 2,
    max_steps: int = 1000,
    seed: int = 0,
    split: str = "test",
    sensor: str = "paper",
    dataset_label: str = "default",
    faults="none",
    puffs: PuffConfig | None = None,
    task: str = "paper",
) -> Suite:
    """Draw a suite: maps of ``split`` in equal shares (shuffled), uniform start cells (off the
    no-fly cells), noise seeds, then the failure steps of ``faults`` (a profile name, a TOML
    file or a FaultConfig). ``puffs``: the moving plume the episodes run on (None: steady).

    Everything comes from the "eval" stream of ``seed``: the same inputs give the same suite, and
    the episodes (maps, starts, noise seeds) do not depend on the faults.
    """
    profile, fault_config = resolve_profile(faults)
    check(task in TASKS, f"task {task!r} is not one of {', '.join(TASKS)}")
    for name, value, low in (("episodes", n_episodes, 1), ("agents", n_agents, 1), ("max_steps", max_steps, 1)):
        check(isinstance(value, (int, np.integer)) and value >= low, f"{name} {value!r} must be an integer >= {low}")
    check(sensor in SENSOR_MODELS, f"sensor {sensor!r} is not one of {', '.join(SENSOR_MODELS)}")
    check(n_agents <= dataset.grid.n_cells, f"agents {n_agents} exceed the grid's {dataset.grid.n_cells} cells")
    check(
        fault_config.failures <= n_agents,
        f"fault profile {profile!r} fails {fault_config.failures} drones; the suite has only {n_agents}",
    )
    check(puffs is None or isinstance(puffs, PuffConfig), f"puffs {puffs!r} must be a PuffConfig or None")
    check_suite_size(n_episodes, n_agents, dataset.grid.n_cells)
    ids = dataset.split_ids(split)
    check(len(ids) > 0, f"split {split!r} of the dataset has no maps")
    rng = Streams(seed).generator("eval")
    map_ids = rng.permutation(np.resize(ids, n_episodes)).astype(np.int64)
    starts = draw_starts(dataset, map_ids, n_agents, rng)
    noise_seeds = rng.integers(0, 2**63 - 1, size=n_episodes, dtype=np.int64)
    fail_steps = draw_failure_steps(fault_config, n_episodes, n_agents, rng) if fault_config.enabled else None
    return Suite(
        dataset_checksum=dataset.checksum(),
        dataset_label=str(dataset_label),
        map_ids=map_ids,
        starts=starts,
        noise_seeds=noise_seeds,
        max_steps=int(max_steps),
        n_agents=int(n_agents),
        sensor=sensor,
        split=split,
        seed=int(seed),
        grid_shape=tuple(int(n) for n in dataset.grid.shape),
        faults=fault_config,
        fault_profile=profile if fault_config.enabled else "none",
        fail_steps=fail_steps,
        puffs=puffs,
        task=task,
    )


def check_suite_size(n_episodes: int, n_agents: int, n_cells: int, name: str = "episodes") -> None:
    """Refuse a suite too large for memory before drawing it (``name`` is the setting that gives
    ``n_episodes``, e.g. reproduce's --test-episodes): its starts and the JSON text while writing
    (about 48 bytes per coordinate), and an evaluation batch of up to 2,000 of its episodes."""
    check_sizes(
        {"agents": n_agents, name: n_episodes},
        lambda **v: (
            float(v[name.replace(".", "__")]) * (v["agents"] * 3 * 48 + 64)
            + float(min(v[name.replace(".", "__")], 2000)) * (v["agents"] * 3 * 8 * 24 + n_cells)
        ),
    )


def draw_starts(dataset: MapDataset, map_ids: np.ndarray, n_agents: int, rng: np.random.Generator) -> np.ndarray:
    """Start cells (E, N, 3) int64, uniform over the grid, or over each map's free cells when the
    dataset has no-fly cells."""
    if dataset.blocked is None:
        flat = rng.integers(dataset.grid.n_cells, size=(len(map_ids), n_agents))
    else:
        free = ~dataset.blocked.reshape(dataset.n_maps, -1)
        order = np.argsort(~free, axis=1, kind="stable")  # each map's free cells first
        pick = rng.integers(free.sum(axis=1)[map_ids][:, None], size=(len(map_ids), n_agents))
        flat = order[map_ids[:, None], pick]
    return np.stack(np.unravel_index(flat, dataset.grid.shape), axis=-1).astype(np.int64)


def save_suite(suite: Suite, path: str | Path) -> Path:
    """Write the suite as JSON, atomically (same suite -> same bytes)."""
    path = Path(path)
    body = suite._body()
    text = json.dumps({**body, "checksum": _checksum(body)}, separators=(",", ":"))

    write_text(path, text + "\n")
    return path


def load_suite(path: str | Path) -> Suite:
    """Read a suite file, refusing other formats, other versions and damaged files; a file edited
    by hand (checksum recomputed) is read strictly too: every value of the type and range the
    format has (no float truncated to an integer), or a one-line error naming the key."""
    path = Path(path)
    data = read_json(path, "suite file")
    check(isinstance(data, dict) and data.get("format") == FORMAT_NAME, f"file {str(path)!r} is not a plumetrace suite")
    check(
        data.get("version") == FORMAT_VERSION,
        f"suite file {str(path)!r} has format version {data.get('version')!r}; "
        f"this plumetrace reads version {FORMAT_VERSION}",
    )
    stored = data.pop("checksum", None)
    check(stored == _checksum(data), f"suite file {str(path)!r} is damaged (checksum mismatch)")
    try:
        return _suite_of(data, path)
    except PlumetraceError as exc:
        raise PlumetraceError(f"suite file {str(path)!r}: {exc}") from None


_MAX_INT = 2**63 - 1


def _int(data: dict, key: str, low: int) -> int:
    value = data.get(key)
    check(
        type(value) is int and low <= value <= _MAX_INT,
        f"{key}={value!r} must be an integer in {low}..2**63-1",
    )
    return value


def _text(data: dict, key: str) -> str:
    value = data.get(key)
    check(isinstance(value, str), f"{key}={value!r} must be a string")
    return value


def _ints(value, key: str, shape: tuple, low: int = 0) -> np.ndarray:
    """``value`` as an int64 array of ``shape`` (-1: any length) with entries >= ``low``; floats,
    booleans, nested lists of other depths and integers beyond int64 are refused."""
    try:
        arr = np.array(value) if isinstance(value, list) else None
    except (ValueError, TypeError, OverflowError):  # ragged lists
        arr = None
    if arr is not None and arr.size == 0:  # [] parses as float
        arr = arr.astype(np.int64)
    ok = (
        arr is not None
        and arr.dtype.kind == "i"
        and arr.ndim == len(shape)
        and all(n in (-1, m) for n, m in zip(shape, arr.shape))
    )
    ok = ok and (arr.size == 0 or int(arr.min()) >= low)
    dims = " x ".join("n" if n == -1 else str(n) for n in shape)
    if arr is None or arr.ndim != len(shape):
        got = "a value that is not a list" if not isinstance(value, list) else "lists nested to another depth"
    else:
        got = {"f": "floats", "b": "booleans", "u": "integers beyond 2**63-1", "O": "integers beyond 2**63-1"}.get(
            arr.dtype.kind, f"{arr.dtype.kind}-kind values" if arr.dtype.kind != "i" else f"shape {arr.shape}"
        )
        if arr.dtype.kind == "i" and arr.size and int(arr.min()) < low:
            got = f"{int(arr.min())}"
    check(ok, f"{key} must be integers in {low}..2**63-1 in lists of shape ({dims}); got {got}")
    return arr.astype(np.int64)


def _suite_of(data: dict, path: Path) -> Suite:
    """The Suite of a suite file's table (checksum already checked)."""
    dataset, episodes = data.get("dataset"), data.get("episodes")
    check(isinstance(dataset, dict), f"dataset={dataset!r} must be a table with checksum and label")
    check(isinstance(episodes, dict), "episodes must be a table with map_ids, starts and noise_seeds")
    n_agents = _int(data, "n_agents", 1)
    grid = data.get("grid_shape")
    check(
        isinstance(grid, list) and len(grid) == 3 and all(type(n) is int and n >= 1 for n in grid),
        f"grid_shape={grid!r} must be three integers >= 1",
    )
    map_ids = _ints(episodes.get("map_ids"), "episodes.map_ids", (-1,))
    n = len(map_ids)
    check(n >= 1, "it holds no episodes")
    suite = Suite(
        dataset_checksum=_text(dataset, "checksum"),
        dataset_label=_text(dataset, "label"),
        map_ids=map_ids,
        starts=_ints(episodes.get("starts"), "episodes.starts", (n, n_agents, 3)),
        noise_seeds=_ints(episodes.get("noise_seeds"), "episodes.noise_seeds", (n,)),
        max_steps=_int(data, "max_steps", 1),
        n_agents=n_agents,
        sensor=_text(data, "sensor"),
        split=_text(data, "split"),
        seed=_int(data, "seed", 0),
        grid_shape=tuple(grid),
        **_faults(data.get("faults"), n, n_agents, path),
        puffs=_plume(data.get("plume")),
        task=data.get("task", "paper"),
    )
    check(suite.task in TASKS, f"task={suite.task!r} is not one of {', '.join(TASKS)}")
    check(suite.sensor in SENSOR_MODELS, f"sensor={suite.sensor!r} is not one of {', '.join(SENSOR_MODELS)}")
    return suite


def _faults(raw, n_episodes: int, n_agents: int, path: Path) -> dict:
    """The Suite fields of a file's "faults" entry (none in files made without faults)."""
    if raw is None:
        return {}
    check(
        isinstance(raw, dict) and isinstance(raw.get("config"), dict),
        f"faults={raw!r} must be a table with profile, config and fail_steps",
    )
    config = FaultConfig.from_dict(raw["config"], where="faults.config")
    check(config.enabled, "it has a faults entry with every fault off")
    return {
        "faults": config,
        "fault_profile": _text(raw, "profile"),
        "fail_steps": _ints(raw.get("fail_steps"), "faults.fail_steps", (n_episodes, n_agents)),
    }


def _plume(raw) -> PuffConfig | None:
    """The moving plume of a file's "plume" entry (none in steady-plume files)."""
    if raw is None:
        return None
    check(
        isinstance(raw, dict) and raw.get("model") == "puff" and isinstance(raw.get("config"), dict),
        f"plume={raw!r} must be a table with model 'puff' and its config",
    )
    names = {f.name for f in fields(PuffConfig)}
    stray = sorted(set(raw["config"]) - names)
    check(not stray, f"plume.config has unknown keys {stray}; allowed: {', '.join(sorted(names))}")
    return PuffConfig(**raw["config"])


def _checksum(body: dict) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
