"""Tables 2 and 3 of the paper as Ray Tune sweeps: plan, trial, sweep, results.

    settings = Settings(table="table2", preset="fast", seeds=5, agents=(2,), budget_s=600.0,
                        test_episodes=10000)
    records, failures = reproduce(settings, "out/table2")

- Table 2: the five learners (dqn, drqn, ddrqn, adrqn, addrqn) x K seeds at one swarm size N.
- Table 3: ADDRQN at N = 1..5 (or the sizes given) x K seeds.

A trial is an ordinary run folder, ``DIR/trials/NAME`` (``NAME`` = ``ALGO-nN-sSEED``), trained by
``training.train`` exactly as ``plumetrace train`` does, then its ``best.pt`` is played on
the default test suite for N (seed 0, cap 1000, ``test_episodes`` episodes; the run's own dataset).
The trial writes its record to ``DIR/trials/NAME/trial.json`` last: a trial with that file is
finished, whatever Ray's own experiment state says, so ``--resume`` keeps it and reruns none of
them. A trial killed while training continues from its checkpoint (``training.resume``), one
killed while evaluating is only evaluated again.

Trials run as Ray Tune trials of one CPU each: by default on a local Ray started for the sweep with
``os.cpu_count()`` CPUs (one trial per core), or on the cluster at ``address``.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from plumetrace.errors import PlumetraceError, check
from plumetrace.experiments.ray_runtime import (
    disk_note,
    end_local_ray,
    error_line,
    full_text,
    restore_signals,
    signal_handlers,
    sigterm_stops_at_once,
    start_ray,
)

TABLES = ("table2", "table3")
TABLE2_ALGOS = ("dqn", "drqn", "ddrqn", "adrqn", "addrqn")
TABLE3_AGENTS = (1, 2, 3, 4, 5)
TRIAL_FILE = "trial.json"
RESULTS_FORMAT = "plumetrace-reproduce"
RESULTS_VERSION = 1
EVAL_MAX_STEPS = 1000
EVAL_SEED = 0


@dataclass(frozen=True)
class Settings:
    """What a sweep is: the table, the learner settings and the evaluation protocol."""

    table: str = "table2"
    """"table2" (five learners at one N) or "table3" (ADDRQN at several N)."""
    preset: str = "fast"
    """Learner preset (presets/learners.toml)."""
    seeds: int = 5
    """Seeds 0..K-1 per cell."""
    agents: tuple[int, ...] = (2,)
    """Swarm sizes: one for table2, the columns of table3."""
    budget_s: float | None = None
    """Training wall time per trial (train.time_limit_s); None keeps the preset's."""
    budget_updates: int | None = None
    """Gradient updates per trial (train.max_updates), a budget independent of the machine's load;
    without budget_s the preset's wall-time limit is then lifted."""
    test_episodes: int = 10000
    """Episodes of the test suite each trial's best model plays."""
    overrides: tuple[str, ...] = ()
    """Extra ``key=value`` settings for every trial (as ``plumetrace train --set``)."""

    def algos(self) -> tuple[str, ...]:
        return TABLE2_ALGOS if self.table == "table2" else ("addrqn",)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["agents"], d["overrides"] = list(self.agents), list(self.overrides)
        return d


@dataclass(frozen=True)
class Trial:
    """One cell's seed: a run folder name and what it trains."""

    name: str
    algo: str
    seed: int
    agents: int
    settings: dict = field(default_factory=dict, compare=False)
    """The trial's part of the sweep settings (what a finished trial.json must match)."""

    def run_overrides(self) -> list[str]:
        """The ``--set`` overrides of its run: the sweep's, then the budget."""
        st = self.settings
        budget = [] if st["budget_s"] is None else [f"train.time_limit_s={float(st['budget_s'])}"]
        if st.get("budget_updates") is not None:
            budget.append(f"train.max_updates={int(st['budget_updates'])}")
            if st["budget_s"] is None:
                budget.append("train.time_limit_s=0.0")
        return [*st["overrides"], *budget]


def check_settings(s: Settings) -> None:
    """One-line errors for settings no sweep can run."""
    from plumetrace.training.config import preset_names

    check(s.table in TABLES, f"table {s.table!r} is not one of {', '.join(TABLES)}")
    check(s.preset in preset_names(), f"--preset {s.preset!r} is not one of {', '.join(preset_names())}")
    check(isinstance(s.seeds, int) and 1 <= s.seeds <= 100, f"--seeds {s.seeds!r} must be an integer 1..100")
    check(
        len(s.agents) >= 1 and all(isinstance(n, int) and 1 <= n <= 5 for n in s.agents),
        f"--agents {','.join(map(str, s.agents))!r} must be swarm sizes 1..5",
    )
    check(len(set(s.agents)) == len(s.agents), f"--agents {','.join(map(str, s.agents))!r} repeats a size")
    check(s.table == "table3" or len(s.agents) == 1, "table2 takes one swarm size: --agents N (table3 takes a list)")
    check(s.budget_s is None or s.budget_s > 0, f"--budget-s {s.budget_s!r} must be > 0 seconds")
    check(
        s.budget_updates is None or (isinstance(s.budget_updates, int) and s.budget_updates >= 1),
        f"--budget-updates {s.budget_updates!r} must be an integer >= 1",
    )
    check(
        isinstance(s.test_episodes, int) and s.test_episodes >= 1,
        f"--test-episodes {s.test_episodes!r} must be an integer >= 1",
    )


def plan(s: Settings) -> list[Trial]:
    """Every trial of the sweep, in table order (column, then seed)."""
    common = {
        "preset": s.preset,
        "budget_s": s.budget_s,
        "budget_updates": s.budget_updates,
        "test_episodes": s.test_episodes,
        "overrides": list(s.overrides),
    }
    return [
        Trial(f"{algo}-n{n}-s{seed}", algo, seed, n, {"algo": algo, "seed": seed, "agents": n, **common})
        for algo in s.algos()
        for n in s.agents
        for seed in range(s.seeds)
    ]


def run_config_of(trial: Trial):
    """The RunConfig of a trial (as ``plumetrace train --algo A --preset P --agents N --seed S``)."""
    from plumetrace.training.config import run_config

    return run_config(
        trial.algo, trial.settings["preset"], n_agents=trial.agents, seed=trial.seed, overrides=trial.run_overrides()
    )


def eval_dataset(config):
    """The dataset a run trained on (its test split is the evaluation's)."""
    from plumetrace.scenarios.dataset import default_dataset, load

    return default_dataset() if config.train.dataset == "default" else load(config.train.dataset)


def test_suite(dataset, n_agents: int, n_episodes: int, label: str = "default", max_steps: int = EVAL_MAX_STEPS):
    """The default test suite for N agents (``plumetrace suite make`` with these sizes)."""
    from plumetrace.evaluation.suite import make_suite

    return make_suite(
        dataset, n_episodes=n_episodes, n_agents=n_agents, max_steps=max_steps, seed=EVAL_SEED, dataset_label=label
    )


# ----------------------------------------------------------------------------- one trial


def run_trial(spec: dict) -> dict:
    """Train (or continue) one run folder, evaluate its best.pt, write trial.json; returns the
    record. ``spec``: {"trial": Trial fields, "folder": absolute path}. Runs in a Ray worker."""
    import numpy as np

    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.runner import run_suite
    from plumetrace.files import write_text
    from plumetrace.learning.pretrained import load_suite_policy
    from plumetrace.reports.tables import machine
    from plumetrace.training.loop import PAUSES, load_run_config, resume, train

    trial = Trial(**spec["trial"])
    folder = Path(spec["folder"])
    config = run_config_of(trial)
    summary_path = folder / "summary.json"
    summary = _read(summary_path)
    same = _same_config(folder, config, load_run_config)
    start = time.perf_counter()
    trained_before = same and summary is not None and summary.get("stopped") not in PAUSES
    if trained_before:
        how = "evaluated only (training had finished)"
    elif same and (folder / "checkpoint.pt").is_file():
        how = "continued from its checkpoint"
        result = resume(folder, progress=False, overrides=trial.run_overrides())
    else:
        how = "trained"
        result = train(config, folder, progress=False)
    if not trained_before and result.stopped == "interrupted":
        raise KeyboardInterrupt(f"trial {trial.name} interrupted")
    summary = _read(summary_path) or {}
    dataset = eval_dataset(config)
    suite = test_suite(dataset, trial.agents, trial.settings["test_episodes"], config.train.dataset)
    policy = load_suite_policy(folder / "best.pt", suite, dataset, np.random.default_rng(0))
    results = run_suite(policy, suite, dataset, progress=False, name=trial.name)
    record = {
        "name": trial.name,
        "algo": trial.algo,
        "seed": trial.seed,
        "agents": trial.agents,
        "preset": trial.settings["preset"],
        "updates": summary.get("updates"),
        "env_steps": summary.get("env_steps"),
        "episodes": summary.get("episodes"),
        "wall_s": summary.get("wall_s"),
        "stopped": summary.get("stopped"),
        "val/best_success_rate": (summary.get("best") or {}).get("success_rate"),
        "val/best_steps_mean": (summary.get("best") or {}).get("steps_mean"),
        "suite": suite.fingerprint(),
        "dataset": config.train.dataset,
        "machine": machine(),
        "how": how,
        "trial_wall_s": time.perf_counter() - start,
        "settings": trial.settings,
        **summarize(results),
    }
    write_text(folder / TRIAL_FILE, json.dumps(record, indent=2) + "\n")
    (folder / ERROR_FILE).unlink(missing_ok=True)  # an earlier failure's text, now stale
    return record


def _same_config(folder: Path, config, load_run_config) -> bool:
    """Whether the run folder was set up with exactly this config (then it may be continued)."""
    if not (folder / "config.toml").is_file():
        return False
    try:
        return load_run_config(folder).to_dict() == config.to_dict()
    except PlumetraceError:
        return False


def _read(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


# ----------------------------------------------------------------------------- the sweep


def finished(trial: Trial, folder: Path) -> dict | None:
    """The trial's record when its folder holds a finished trial made with its settings; a
    finished trial made with other settings is a one-line error (never silently mixed)."""
    record = _read(folder / TRIAL_FILE)
    if record is None:
        return None
    check(
        record.get("settings") == trial.settings,
        f"trial {trial.name} in {str(folder)!r} was made with other settings "
        f"({_diff(record.get('settings'), trial.settings)}); "
        "use the same settings to resume, or another --out",
    )
    return record


def _diff(old, new) -> str:
    if not isinstance(old, dict):
        return "unreadable settings"
    return ", ".join(f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in new if old.get(k) != new.get(k)) or "?"


def reproduce(
    s: Settings, out: str | Path, address: str | None = None, resume: bool = False, log=print
) -> tuple[list[dict], list[str]]:
    """Run the sweep into ``out`` (see the module docstring); returns (records in table order,
    one line per failed trial). Nothing runs for trials that are already finished."""
    check_settings(s)
    out = Path(out).resolve()
    trials = plan(s)
    configs = [run_config_of(trial) for trial in trials]  # every config is checked (one-line errors) before Ray starts
    dataset = eval_dataset(configs[-1])
    from plumetrace.evaluation.suite import check_suite_size
    from plumetrace.learning.qlearner import learner_features
    from plumetrace.training.config import check_run_size

    for config in configs:  # each trial's memory, as train checks it, before any trial starts
        features = learner_features(config.learner, config.train.observe_found_count)
        check_run_size(config, features.size(config.train.n_agents), dataset.grid.n_cells)
    for n in s.agents:  # the test suites are made after training: their size is checked now
        check_suite_size(s.test_episodes, n, dataset.grid.n_cells, name="--test-episodes")
    folders = {t.name: out / "trials" / t.name for t in trials}
    done = {t.name: r for t in trials if (r := finished(t, folders[t.name])) is not None}
    if not resume:
        check(
            not done and not any(f.exists() for f in folders.values()),
            f"{str(out)!r} already holds trials of a sweep; --resume keeps the finished ones, or use another --out",
        )
    todo = [t for t in trials if t.name not in done]
    log(f"reproduce {s.table}: {len(trials)} trials, {len(done)} finished, {len(todo)} to run")
    failures: list[str] = []
    if todo:
        failures = _run_on_ray(todo, folders, out, address, log)
    records = [r for t in trials if (r := _read(folders[t.name] / TRIAL_FILE)) is not None]
    return records, failures


def _run_on_ray(todo: list[Trial], folders: dict, out: Path, address: str | None, log) -> list[str]:
    """Run the trials ``todo`` as Ray Tune trials; returns one line per failed trial."""
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    # Ray's C++ crash handler also takes SIGTERM while ray.init runs (a stop then crashed with a stack dump)
    os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
    import ray

    started, temp = False, None
    saved = signal_handlers()  # ray.init and Tune install their own and leave them behind
    t0 = time.perf_counter()
    if not ray.is_initialized():
        temp = start_ray(address, saved)
        started = True
    log(
        f"ray: {ray.cluster_resources().get('CPU', 0):.0f} CPUs ({'cluster ' + address if address else 'local'}), "
        f"ready in {time.perf_counter() - t0:.1f} s"
    )
    try:
        sigterm_stops_at_once()
        grid = _fit(_trial_specs(todo, folders), out)
    except (OSError, EOFError, ConnectionError, ray.exceptions.RayError) as exc:  # Ray itself failed (a full disk)
        raise PlumetraceError(f"reproduce: Ray stopped the sweep: {error_line(exc)}{disk_note(out, temp)}") from None
    finally:
        if started:
            ray.shutdown()
        if temp is not None:  # the local Ray's sockets and logs
            end_local_ray(temp)
        restore_signals(saved)
    failures = _failures(grid, todo, folders)
    now = sum((folders[t.name] / TRIAL_FILE).is_file() for t in todo)
    log(
        f"ray: sweep ended after {time.perf_counter() - t0:.1f} s: {now} of {len(todo)} trials finished, "
        f"{len(failures)} failed"
    )
    return failures


def _trial_specs(todo: list[Trial], folders: dict) -> dict:
    """What each Tune trial needs to run, by trial name (plain data, sent to the workers)."""
    return {
        t.name: {
            "trial": {"name": t.name, "algo": t.algo, "seed": t.seed, "agents": t.agents, "settings": t.settings},
            "folder": str(folders[t.name]),
        }
        for t in todo
    }


def _fit(specs: dict, out: Path):
    """One Tune grid over the trial names, one CPU per trial; returns Tune's result grid."""
    from ray import tune

    tuner = tune.Tuner(
        tune.with_resources(tune.with_parameters(_trainable, specs=specs), {"cpu": 1}),
        param_space={"trial": tune.grid_search(list(specs))},
        tune_config=tune.TuneConfig(num_samples=1, reuse_actors=True),
        run_config=tune.RunConfig(
            name=f"sweep-{int(time.time())}",
            storage_path=str(out / "ray"),
            verbose=0,
            failure_config=tune.FailureConfig(max_failures=0),
        ),
    )
    return tuner.fit()


ERROR_FILE = "error.txt"
"""A failed trial's full error (Ray's whole message and traceback), in its run folder."""


def _failures(grid, todo: list[Trial], folders: dict) -> list[str]:
    """One line per trial of ``grid`` that raised: its name, cell and seed, the error's first line
    and where its full text was saved (DIR/trials/NAME/error.txt)."""
    from plumetrace.files import write_text

    by_name = {t.name: t for t in todo}
    failures = []
    for result in grid:
        if result.error is None:
            continue
        trial = by_name.get(_result_trial(result, by_name))
        if trial is None:
            failures.append(f"a trial failed: {error_line(result.error)}")
            continue
        saved = folders[trial.name] / ERROR_FILE
        try:
            write_text(saved, f"trial {trial.name}\n\n{full_text(result.error)}\n")
            where = f"; full error in {str(saved)!r}"
        except PlumetraceError:  # a full disk, say: the line itself still names the trial
            where = ""
        failures.append(
            f"trial {trial.name} ({trial.algo}, N={trial.agents}, seed {trial.seed}) failed: "
            f"{error_line(result.error)}{where}"
        )
    return failures


def _result_trial(result, names) -> str | None:
    """The trial name of a Tune result: its config, else its folder (Tune names it ...trial=NAME_...)."""
    name = (result.config or {}).get("trial")
    if name in names:
        return name
    folder = Path(str(getattr(result, "path", "") or "")).name
    return next((n for n in names if f"trial={n}_" in folder or folder.endswith(f"trial={n}")), None)


def _trainable(config: dict, specs: dict) -> dict:
    record = run_trial(specs[config["trial"]])
    return {k: v for k, v in record.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def results_document(s: Settings, records: list[dict]) -> dict:
    """DIR/results.json: the settings and one record per finished trial."""
    return {"format": RESULTS_FORMAT, "version": RESULTS_VERSION, "settings": s.to_dict(), "trials": records}
