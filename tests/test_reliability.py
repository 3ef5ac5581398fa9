"""Bad input outside the trainer: each such input gets a one-line error (exit 2) before anything
is allocated or written."""

import json

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.errors import PlumetraceError, check_memory
from plumetrace.evaluation.suite import _checksum, load_suite, make_suite, save_suite
from plumetrace.physics.plume import Source, concentration
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save


def run(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


def one_line(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("rel")
    return root, save(generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2)), root / "maps.npz")


@pytest.mark.parametrize(
    "argv, words",
    [
        (["maps", "generate", "--grid", "100000", "100000", "100000", "--quiet"], ["100000x100000x100000", "memory"]),
        (["suite", "make", "--episodes", "1000000000000"], ["episodes=1000000000000", "memory", "at most"]),
        (["suite", "make", "--agents", "100000"], ["agents 100000", "cells"]),
        (["demo", "--train-minutes", "-1"], ["--train-minutes -1.0"]),
        (["demo", "--train-minutes", "0"], ["--train-minutes 0.0"]),
    ],
)
def test_sizes_and_arguments_are_checked_first(tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    if argv[0] == "suite":
        argv = argv + ["--out", "s.json"]
    if argv[0] == "demo":
        argv = argv + ["--out", "demo"]
    assert run(argv) == 2
    one_line(capsys, *words)
    assert list(tmp_path.iterdir()) == [], "nothing written"


def test_check_memory_names_the_input():
    check_memory(1e6, "a small thing")
    with pytest.raises(PlumetraceError, match="a huge thing would need about 1e\\+03 PB"):
        check_memory(1e18, "a huge thing")


def test_maps_generate_with_a_config_does_not_overwrite_the_paper_maps(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run(["maps", "generate", "--config", "maps_small", "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["maps_small.npz"]
    assert run(["maps", "generate", "--n-maps", "2", "--grid", "4", "4", "4", "--quiet"]) == 0
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["custom.npz", "maps_small.npz"]


def forge(path, edit):
    body = json.loads(path.read_text())
    body.pop("checksum")
    edit(body)
    path.write_text(json.dumps({**body, "checksum": _checksum(body)}))


def test_forged_suites_are_refused(data, tmp_path, capsys):
    root, maps = data
    from plumetrace.scenarios import load

    dataset = load(maps)
    suite = tmp_path / "suite.json"
    save_suite(make_suite(dataset, n_episodes=6, max_steps=20, dataset_label=str(maps)), suite)
    train_map = int(dataset.split_ids("train")[0])
    forge(suite, lambda b: b["episodes"]["map_ids"].__setitem__(0, train_map))
    assert run(["evaluate", "--policy", "random", "--suite", str(suite), "--quiet"]) == 2
    one_line(capsys, "'test' split", f"[{train_map}]")
    save_suite(make_suite(dataset, n_episodes=6, max_steps=20, dataset_label=str(maps)), suite)
    forge(suite, lambda b: b["episodes"].update(map_ids=[], starts=[], noise_seeds=[]))
    with pytest.raises(PlumetraceError, match="holds no episodes"):
        load_suite(suite)


def test_compare_refuses_malformed_metrics(data, tmp_path, capsys):
    root, maps = data
    suite = tmp_path / "suite.json"
    assert (
        run(["suite", "make", "--dataset", str(maps), "--episodes", "4", "--max-steps", "10", "--out", str(suite)]) == 0
    )
    assert run(["evaluate", "--policy", "oracle", "--suite", str(suite), "--out", str(tmp_path), "--quiet"]) == 0
    result = tmp_path / "oracle.json"
    record = json.loads(result.read_text())
    for metrics, word in (({"eval/success_rate": "high"}, "'eval/success_rate' = 'high'"), ([1, 2], "list")):
        result.write_text(json.dumps({**record, "metrics": metrics}))
        capsys.readouterr()
        assert run(["compare", str(result)]) == 2
        one_line(capsys, "damaged", word)


def test_concentration_refuses_non_finite_points():
    source = Source(x=0.0, y=0.0, height=1.0, emission_rate=1.0, wind_speed=3.0, stability="C")
    assert concentration(source, 5.0, 0.0, 1.0) > 0
    for bad in ({"x": float("nan")}, {"y": np.array([0.0, np.inf])}, {"z": "1"}):
        point = {"x": 5.0, "y": 0.0, "z": 1.0, **bad}
        with pytest.raises(PlumetraceError, match=f"concentration {next(iter(bad))}="):
            concentration(source, **point)
    with pytest.raises(PlumetraceError, match="broadcast"):
        concentration(source, np.zeros(3), np.zeros(2), 0.0)


def test_killed_writes_leave_no_orphans_for_long(tmp_path):
    import os
    import subprocess
    import time

    from plumetrace.files import remove_orphans, write_text

    target = tmp_path / "model.pt"
    dead = subprocess.Popen(["true"])
    dead.wait()
    orphan = tmp_path / f".model.pt.{dead.pid}.abc123.tmp"  # a write killed in a process that is gone
    orphan.write_bytes(b"x" * 100)
    live = tmp_path / f".model.pt.{os.getpid()}.def456.tmp"  # a write under way in a live process
    live.write_bytes(b"y")
    old = tmp_path / ".model.pt.zz9k_q1x.tmp"  # the older naming, two hours old
    old.write_bytes(b"z")
    os.utime(old, (time.time() - 7200, time.time() - 7200))
    write_text(target, "new")
    assert target.read_text() == "new"
    assert not orphan.exists() and not old.exists() and live.exists()
    assert remove_orphans(target) == []


def test_a_result_set_is_written_as_a_whole(tmp_path, monkeypatch):
    from plumetrace import files
    from plumetrace.reports.tables import result_record, write_result

    old = result_record("p", {"eval/success_rate": 0.5}, {"suite": "old"})
    write_result(tmp_path, old)
    (tmp_path / "p_episodes.csv").write_text("episodes of the old suite\n")
    before = {p.name: p.read_text() for p in tmp_path.iterdir()}
    real = files.Path.write_text

    def failing(self, text, *a, **k):  # the third file of the new set cannot be written
        if self.name.startswith(".p.md"):
            raise OSError(28, "No space left on device")
        return real(self, text, *a, **k)

    monkeypatch.setattr(files.Path, "write_text", failing)
    new = result_record("p", {"eval/success_rate": 0.7}, {"suite": "new"})
    with pytest.raises(PlumetraceError, match="No space left"):
        write_result(tmp_path, new)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == before, "the old set is untouched"
    monkeypatch.setattr(files.Path, "write_text", real)
    write_result(tmp_path, new)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv", "p.json", "p.md"], "no stale episodes file"
    assert json.loads((tmp_path / "p.json").read_text())["suite"] == "new"


def test_train_arguments_are_checked_before_any_work(tmp_path, monkeypatch, capsys):
    import os

    import plumetrace.cli.train as train_command

    monkeypatch.setattr(train_command, "start", lambda args: pytest.fail("the trainer must not start"))
    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    assert run(["train", "--out", "afile"]) == 2
    one_line(capsys, "'afile' is a file")
    assert run(["train", "--resume", "--out", "runs/x", "--agents", "3", "--algo", "dqn", "--seed=5"]) == 2
    one_line(capsys, "--algo, --agents, --seed cannot change it")
    (tmp_path / "ro").mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p).endswith("ro") else real(p, mode))
    assert run(["train", "--out", "ro/run"]) == 2
    one_line(capsys, "'ro' is not writable")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "ro"]


def test_sigterm_is_handled_as_sigint(monkeypatch, capsys):
    import os
    import signal
    import threading
    import time

    from plumetrace.cli import compare as compare_command

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals are handled in the main thread only")

    def stopped_by_a_scheduler(args):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        pytest.fail("SIGTERM did not stop the command")

    monkeypatch.setattr(compare_command, "run", stopped_by_a_scheduler)
    before = signal.getsignal(signal.SIGTERM)
    assert run(["compare", "x.json"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGTERM) == before, "the handler is restored"


def test_a_closed_output_pipe_ends_the_cli_quietly(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(sys.executable).with_name("plumetrace")  # the console script beside this interpreter
    proc = subprocess.Popen(
        [str(script), "suite", "make", "--episodes", "5", "--out", str(tmp_path / "s.json")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the command writes (`... | head -0`)
    _, err = proc.communicate(timeout=120)
    assert b"Traceback" not in err and proc.returncode in (0, 141)


def test_simulate_writes_its_outputs_as_one_set(data, tmp_path, monkeypatch, capsys):
    import plumetrace.reports.trajectory as trajectory

    root, maps = data
    out = tmp_path / "sim"
    argv = ["simulate", "--dataset", str(maps), "--map", "2", "--max-steps", "30", "--out", str(out)]
    assert run([*argv, "--policy", "random"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(before) == ["episode.json", "trajectory.gif", "trajectory.png"]
    drawn = []
    real = trajectory.trajectory_animation

    def stopped(*args, **kwargs):  # the figure and the record are written; the GIF is cut short
        drawn.append(1)
        raise KeyboardInterrupt

    monkeypatch.setattr(trajectory, "trajectory_animation", stopped)
    assert run([*argv, "--policy", "greedy"]) == 130 and drawn
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before, "the earlier set, no temporary file"

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(trajectory, "trajectory_animation", full)
    capsys.readouterr()
    assert run([*argv, "--policy", "greedy"]) == 2
    one_line(capsys, "No space left on device")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    monkeypatch.setattr(trajectory, "trajectory_animation", real)
    assert run([*argv, "--policy", "greedy"]) == 0
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(after) == sorted(before) and all(after[name] != before[name] for name in after), "a whole new set"


class _FullDisk:
    """A file whose writes fail with ENOSPC once ``room`` bytes are written (a disk filling up)."""

    def __init__(self, path, mode, room):
        import builtins

        self.file, self.room = builtins.open(path, mode), room

    def write(self, data):
        import errno
        import os

        if len(data) > self.room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.file.write(data)

    def flush(self):
        self.file.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.file.close()


@pytest.mark.parametrize("resume", [False, True], ids=["train", "train --resume"])
def test_a_full_disk_stops_training_in_one_line_and_keeps_the_checkpoints(tmp_path, monkeypatch, capsys, resume):
    import plumetrace.learning.checkpoint as checkpoint

    maps = save(
        generate(GeneratorConfig(grid=GridConfig(4, 4, 1), n_sources=1, n_maps=2, n_train=1)), tmp_path / "m.npz"
    )
    out = tmp_path / "run"
    argv = ["train", "--preset", "tiny", "--set", f"train.dataset={maps}", "--out", str(out), "--quiet"]
    before = {}
    if resume:
        assert run(argv) == 0
        before = {p.name: p.read_bytes() for p in out.glob("*.pt")}
        assert sorted(before) == ["best.pt", "checkpoint.pt", "final.pt"]
        argv = ["train", "--resume", "--set", "train.episodes=200", "--out", str(out), "--quiet"]
    monkeypatch.setattr(checkpoint, "open", lambda path, mode: _FullDisk(path, mode, room=1000), raising=False)
    capsys.readouterr()
    assert run(argv) == 2
    one_line(capsys, "cannot write", ".pt'", "No space left on device")  # a model file or the checkpoint
    assert {p.name: p.read_bytes() for p in out.glob("*.pt")} == before, "the earlier checkpoints are intact"
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and p.name != ".lock"], "no temporary file"


def test_a_torch_save_failure_without_an_os_error_is_one_line(tmp_path, monkeypatch):
    import plumetrace.learning.checkpoint as checkpoint

    def opaque(obj, f):  # what torch.save says when given a path on a full disk
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")

    monkeypatch.setattr(checkpoint.torch, "save", opaque)
    (tmp_path / "model.pt").write_bytes(b"the earlier model")
    with pytest.raises(PlumetraceError) as caught:
        checkpoint.save_data({"x": 1}, tmp_path / "model.pt")
    assert "\n" not in str(caught.value) and "model.pt" in str(caught.value)
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"] and (
        tmp_path / "model.pt"
    ).read_bytes() == b"the earlier model"
