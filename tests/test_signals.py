"""SIGTERM stops every long command, also when it was started in the background by a script (which
leaves SIGINT ignored): exit 130 with one line, no traceback (a worker's included), no temporary
file, no process left, and the outputs of an earlier run exactly as they were.

Each command runs as its own process, in a session of its own (so that every process it forks can
be found by its group). The timeouts below only detect a hang; they time nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from plumetrace.scenarios import GeneratorConfig, generate, save

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

SCRIPT = Path(sys.executable).with_name("plumetrace")  # the console script beside this interpreter
HANG_S = 120.0
"""A command not stopped this long after SIGTERM hangs (it should take well under a second)."""


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Four maps of the paper's grid, a suite long enough to be stopped in the middle (2000
    episodes) and a short one whose result stands for an earlier run."""
    root = tmp_path_factory.mktemp("signals")
    maps = save(generate(GeneratorConfig(n_maps=4, n_train=2)), root / "maps.npz")
    for name, episodes in (("long", 2000), ("short", 10)):
        cmd = ["suite", "make", "--dataset", maps, "--episodes", episodes, "--out", root / f"{name}.json"]
        subprocess.run([str(SCRIPT), *map(str, cmd)], check=True, capture_output=True)
    return root, maps


class Command:
    """A plumetrace command started as a script starts one in the background (`cmd &`): SIGINT
    ignored when ``ignore_sigint``, in its own session; stderr (and stdout, with ``stdout``) is
    collected as it comes."""

    def __init__(self, argv, cwd, ignore_sigint: bool = True, stdout: bool = False):
        def child():
            if ignore_sigint:
                signal.signal(signal.SIGINT, signal.SIG_IGN)

        self.proc = subprocess.Popen(
            [str(SCRIPT), *map(str, argv)],
            cwd=cwd,
            stdout=subprocess.PIPE if stdout else subprocess.DEVNULL,
            stderr=subprocess.STDOUT if stdout else subprocess.PIPE,  # with stdout: both, in order
            preexec_fn=child,
            start_new_session=True,
        )
        self.err = b""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        stream = self.proc.stderr or self.proc.stdout
        for chunk in iter(lambda: stream.read1(4096), b""):
            self.err += chunk

    def wait_for(self, ready) -> None:
        """Until ``ready()`` holds (the command is at work), or fail if it ended first."""
        deadline = time.monotonic() + HANG_S
        while not ready():
            assert self.proc.poll() is None, f"ended before it was stopped: {self.err.decode()[-2000:]}"
            assert time.monotonic() < deadline, "never got to work"
            time.sleep(0.05)

    def handles_sigterm(self) -> bool:
        """Whether the CLI has installed its SIGTERM handler (it does so just before the work)."""
        status = Path(f"/proc/{self.proc.pid}/status").read_text()
        caught = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("SigCgt:")), 16)
        return bool(caught >> (signal.SIGTERM - 1) & 1)

    def said(self, text: str):
        return lambda: text.encode() in self.err

    def stop(self) -> tuple[int, str]:
        """SIGTERM; the exit code and stderr once the command and every process it forked are gone."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=HANG_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            pytest.fail("the command hung after SIGTERM")
        self._reader.join(timeout=HANG_S)
        deadline = time.monotonic() + HANG_S
        while (left := _live_in_group(self.proc.pid)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not left, f"processes left behind: {left}"
        return code, self.err.decode()


def _live_in_group(pgid: int) -> list[int]:
    """The processes (not zombies) of process group ``pgid``."""
    live = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            live.append(int(stat.parent.name))
    return live


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (hidden ones included: a temporary file would show) and its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_stopped(code: int, err: str) -> None:
    assert code == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines()[-1] == "plumetrace: interrupted", err


def test_evaluate_with_two_workers_stops_every_time_and_keeps_the_earlier_result(data, tmp_path):
    root, _ = data
    out = tmp_path / "eval"
    common = ["evaluate", "--policy", "greedy", "--name", "greedy", "--out", out, "--workers", "2"]
    subprocess.run([str(SCRIPT), *map(str, common), "--suite", root / "short.json"], check=True, capture_output=True)
    before = snapshot(out)
    assert sorted(before) == ["greedy.csv", "greedy.json", "greedy.md", "greedy_episodes.csv"]
    for attempt in range(6):  # at several moments: forking the workers, running batches; SIGINT ignored or not
        cmd = Command(
            [*common, "--suite", root / "long.json", "--force", "--batch-size", "20"],
            tmp_path,
            ignore_sigint=attempt % 2 == 0,
        )
        cmd.wait_for(cmd.said("evaluate greedy"))  # the bar is up: the workers are being forked
        time.sleep(0.3 * (attempt // 2))
        assert_stopped(*cmd.stop())
        assert snapshot(out) == before, f"attempt {attempt}: the earlier result changed"


@pytest.mark.parametrize(
    "what",
    ["suite make", "evaluate --policy bayes", "simulate", "train"],
)
def test_sigterm_stops_a_background_command(data, tmp_path, what):
    root, maps = data
    out = tmp_path / "out"
    if what == "suite make":
        earlier = ["suite", "make", "--dataset", maps, "--episodes", 5, "--out", out / "suite.json"]
        argv = [*earlier[:-4], "--episodes", 2000000, "--out", out / "suite.json"]
        subprocess.run([str(SCRIPT), *map(str, earlier)], check=True, capture_output=True)
    elif what == "evaluate --policy bayes":  # the earlier result (a quick one of the same name)
        earlier = ["evaluate", "--policy", "greedy", "--name", "bayes", "--suite", root / "short.json", "--out", out]
        argv = ["evaluate", "--policy", "bayes", "--suite", root / "long.json", "--out", out, "--force", "--quiet"]
        subprocess.run([str(SCRIPT), *map(str, earlier)], check=True, capture_output=True)
    elif what == "simulate":
        earlier = ["simulate", "--policy", "random", "--dataset", maps, "--map", 2, "--max-steps", 20, "--out", out]
        argv = ["simulate", "--policy", "bayes", "--dataset", maps, "--map", 2, "--out", out]
        subprocess.run([str(SCRIPT), *map(str, earlier)], check=True, capture_output=True)
    else:
        argv = ["train", "--preset", "fast", "--set", f"train.dataset={maps}", "--out", out / "run"]
    before = snapshot(out) if out.exists() else {}
    cmd = Command(argv, tmp_path)
    cmd.wait_for(cmd.said("train addrqn") if what == "train" else cmd.handles_sigterm)
    time.sleep(1.0)  # into the work
    code, err = cmd.stop()
    if what == "train":  # the trainer stops at its next step and says so on stdout
        assert code == 130 and "Traceback" not in err, err
    else:
        assert_stopped(code, err)
    if what == "train":  # an interrupted run keeps a checkpoint to resume from, and nothing half-written
        files = snapshot(out / "run")
        assert "checkpoint.pt" in files and not [name for name in files if name.startswith(".") and name != ".lock"]
    else:
        assert snapshot(out) == before, "the earlier outputs changed"


@pytest.mark.parametrize("moment", ["while Ray starts", "during the sweep"])
def test_sigterm_stops_a_background_reproduce_and_leaves_no_ray_behind(data, tmp_path, monkeypatch, moment):
    pytest.importorskip("ray")
    _, maps = data
    import shutil
    import tempfile

    # the local Ray's folder goes here (a short path: Ray's socket paths must fit 107 bytes), and
    # its processes carry TMPDIR=own_tmp in their environment
    own_tmp = Path(tempfile.mkdtemp(prefix="pt-sig-", dir="/tmp"))
    monkeypatch.setenv("TMPDIR", str(own_tmp))
    out = tmp_path / "sweep"
    argv = ["reproduce", "table3", "--agents", "1", "--seeds", "2", "--preset", "tiny", "--test-episodes", "5"]
    argv += ["--set", f"train.dataset={maps}", "--set", "train.episodes=100000", "--searchers", "", "--out", out]
    cmd = Command(argv, tmp_path, stdout=True)
    cmd.wait_for(cmd.said("to run") if moment == "while Ray starts" else cmd.said("ready in"))
    time.sleep(3.0 if moment == "while Ray starts" else 1.0)  # into ray.init (about 10 s here), or the trials
    try:
        code, said = cmd.stop()
    finally:
        leftover = sorted(p.name for p in own_tmp.glob("plumetrace-ray-*"))  # (torch may leave its cache)
        shutil.rmtree(own_tmp, ignore_errors=True)
    assert code == 130 and "Traceback" not in said and "interrupted" in said, said
    deadline = time.monotonic() + HANG_S
    while (left := _with_env(f"TMPDIR={own_tmp}")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"Ray processes left behind: {left}"
    assert leftover == [], "the local Ray's folder is removed"


def _with_env(entry: str) -> list[int]:
    """The live processes (not zombies) whose environment holds ``entry``."""
    found = []
    for environ in Path("/proc").glob("[0-9]*/environ"):
        try:
            state = (environ.parent / "stat").read_text().rsplit(")", 1)[1].split()[0]
            if state != "Z" and entry.encode() in environ.read_bytes().split(b"\0"):
                found.append(int(environ.parent.name))
        except OSError:
            continue
    return found
