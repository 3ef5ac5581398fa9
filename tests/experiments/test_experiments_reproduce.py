"""plumetrace reproduce: a tiny Table 2 through Ray Tune, resume, Table 3's plan and layout, and
one-line CLI errors."""

import json
import shutil

import pytest

from plumetrace.cli import main
from plumetrace.experiments.reproduce import TABLE2_ALGOS, TRIAL_FILE, Settings, plan
from plumetrace.experiments.tables import ROWS, table_markdown

SEEDS = 2


def _args(out, maps, *extra):
    return [
        "reproduce",
        "table2",
        "--preset",
        "tiny",
        "--seeds",
        str(SEEDS),
        "--test-episodes",
        "50",
        "--set",
        f"train.dataset={maps}",
        "--searchers",
        "",
        "--out",
        str(out),
        *extra,
    ]


@pytest.fixture(scope="module")
def tiny_table2(tmp_path_factory, tiny_maps):
    """One tiny Table 2 (tiny preset, 2 seeds, 50 test episodes) through a local Ray."""
    import signal

    out = tmp_path_factory.mktemp("reproduce") / "table2"
    handlers = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)]
    assert main(_args(out, tiny_maps)) == 0
    # Ray and Tune install signal handlers of their own; the process gets its own back
    assert [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)] == handlers
    return out


def test_a_tiny_table2_runs_through_ray_and_has_the_papers_shape(tiny_table2):
    doc = json.loads((tiny_table2 / "results.json").read_text())
    assert doc["format"] == "plumetrace-reproduce" and doc["settings"]["table"] == "table2"
    trials = doc["trials"]
    assert sorted((r["algo"], r["seed"]) for r in trials) == sorted((a, s) for a in TABLE2_ALGOS for s in range(SEEDS))
    for r in trials:
        assert r["agents"] == 2 and r["preset"] == "tiny" and r["how"] == "trained"
        assert r["updates"] > 0 and r["env_steps"] > 0 and r["wall_s"] > 0
        assert r["eval/episodes"] == 50 and 0.0 <= r["eval/success_rate"] <= 1.0
        assert {"eval/steps_mean", "eval/reward_mean", "eval/success_ci_low", "eval/oracle_ratio"} <= set(r)
        folder = tiny_table2 / "trials" / r["name"]  # an ordinary run folder, as plumetrace train writes
        assert {"config.toml", "metrics.csv", "best.pt", "summary.json", TRIAL_FILE} <= {
            p.name for p in folder.iterdir()
        }
    assert len({r["suite"] for r in trials}) == 1  # every trial played the same suite
    lines = (tiny_table2 / "table.md").read_text().splitlines()
    rows = [ln for ln in lines if ln.startswith("| ")]
    assert rows[0] == "| Metric | ADDRQN | ADRQN | DDRQN | DRQN | DQN |"
    assert len(rows) == 1 + len(ROWS) + 1  # header, the metrics, seeds (best)
    assert all(row.count(" | ") == 5 for row in rows)
    success = next(r for r in rows if r.startswith("| Success Rate"))
    assert "· best " in success and "· paper 95.97%" in success and "· paper 98.66%" in success
    assert "95 % Student t interval" in lines[-1] and "Teacher" not in lines[-1]
    assert (tiny_table2 / "learning_curves.png").stat().st_size > 1000


def test_resume_keeps_the_finished_trials_and_reruns_none(tiny_table2, tiny_maps, tmp_path):
    out = tmp_path / "table2"
    shutil.copytree(tiny_table2, out)
    shutil.rmtree(out / "ray")
    gone = "ddrqn-n2-s1"
    (out / "trials" / gone / TRIAL_FILE).unlink()  # as if killed after training, while evaluating
    files = [p for p in (out / "trials").rglob("*") if p.is_file()]
    before = {p: p.stat().st_mtime_ns for p in files}
    assert main(_args(out, tiny_maps, "--resume")) == 0
    changed = {p.relative_to(out / "trials").parts[0] for p in files if p.stat().st_mtime_ns != before[p]}
    assert changed == set()  # nothing of the finished trials (nor the trained run) was touched
    redone = json.loads((out / "trials" / gone / TRIAL_FILE).read_text())
    assert redone["how"].startswith("evaluated only")
    assert len(json.loads((out / "results.json").read_text())["trials"]) == len(TABLE2_ALGOS) * SEEDS
    # everything finished: a second resume runs nothing at all (no Ray either)
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "trials").rglob("*") if p.is_file()}
    assert main(_args(out, tiny_maps, "--resume")) == 0
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes


def test_a_sweep_folder_is_not_overwritten_without_resume(tiny_table2, tiny_maps, capsys):
    assert main(_args(tiny_table2, tiny_maps)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--resume" in err


def test_resume_refuses_a_finished_trial_made_with_other_settings(tiny_table2, tiny_maps, tmp_path, capsys):
    out = tmp_path / "table2"
    shutil.copytree(tiny_table2 / "trials", out / "trials")
    args = _args(out, tiny_maps, "--resume")
    args[args.index("--test-episodes") + 1] = "60"
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "test_episodes 50 -> 60" in err


def test_table3_plans_addrqn_at_each_swarm_size_and_lays_them_out():
    s = Settings(table="table3", preset="tiny", seeds=2, agents=(1, 2, 3, 4, 5), test_episodes=50)
    trials = plan(s)
    assert [(t.algo, t.agents, t.seed) for t in trials] == [("addrqn", n, k) for n in range(1, 6) for k in range(2)]
    records = [
        {
            "name": t.name,
            "algo": t.algo,
            "seed": t.seed,
            "agents": t.agents,
            "suite": f"s{t.agents}",
            "eval/success_rate": 0.5 + 0.1 * t.seed,
            "eval/steps_mean": 10.0,
            "wall_s": 1.0,
        }
        for t in trials
    ]
    text = table_markdown(s.to_dict(), records)
    header = next(ln for ln in text.splitlines() if ln.startswith("| Metric"))
    assert header == "| Metric | N = 1 | N = 2 | N = 3 | N = 4 | N = 5 |"
    success = next(ln for ln in text.splitlines() if ln.startswith("| Success Rate"))
    for paper in ("90.08%", "95.97%", "99.34%", "97.44%", "98.66%"):
        assert f"· paper {paper}" in success


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--seeds", "0"], "--seeds 0"),
        (["--agents", "1,2"], "table2 takes one swarm size"),
        (["--agents", "7"], "--agents '7'"),
        (["--agents", "two"], "--agents 'two'"),
        (["--budget-s", "-5"], "--budget-s -5.0"),
        (["--budget-updates", "0"], "--budget-updates 0"),
        (["--test-episodes", "0"], "--test-episodes 0"),
        (["--set", "learner.nope=1"], "learner.nope"),
        (["--preset", "huge"], "invalid choice: 'huge'"),
        (["--address", "127.0.0.1:1"], "no Ray cluster answers"),
    ],
)
def test_cli_errors_are_one_line_with_exit_2(tmp_path, tiny_maps, capsys, extra, message):
    with pytest.raises(SystemExit) if extra[0] == "--preset" else _no_raise() as caught:
        code = main(_args(tmp_path / "out", tiny_maps, *extra))
    code = caught.value.code if extra[0] == "--preset" else code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err
    assert not (tmp_path / "out").exists()


def test_cli_errors_for_a_missing_dataset_and_an_out_that_is_a_file(tmp_path, capsys):
    assert main(_args(tmp_path / "out", tmp_path / "missing.npz")) == 2
    assert "missing.npz" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(_args(tmp_path / "file", tmp_path / "missing.npz")) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "is a file" in err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_a_trial_killed_while_training_continues_from_its_checkpoint(tmp_path, tiny_maps):
    from plumetrace.experiments.reproduce import run_config_of, run_trial
    from plumetrace.training import train

    s = Settings(table="table2", preset="tiny", seeds=1, test_episodes=20, overrides=(f"train.dataset={tiny_maps}",))
    trial = next(t for t in plan(s) if t.algo == "addrqn")
    folder = tmp_path / "trials" / trial.name
    train(run_config_of(trial), folder, progress=False, stop_after_updates=5)  # a run stopped part-way
    spec = {
        "trial": {
            "name": trial.name,
            "algo": trial.algo,
            "seed": trial.seed,
            "agents": trial.agents,
            "settings": trial.settings,
        },
        "folder": str(folder),
    }
    record = run_trial(spec)  # the Ray trial's body, without Ray
    assert record["how"] == "continued from its checkpoint" and record["updates"] > 5
    assert record["stopped"] == "episodes" and record["eval/episodes"] == 20
    assert json.loads((folder / TRIAL_FILE).read_text())["name"] == trial.name


def test_an_update_budget_becomes_the_trials_max_updates_and_lifts_the_wall_limit():
    from plumetrace.experiments.reproduce import run_config_of

    trial = plan(Settings(table="table2", preset="fast", seeds=1, budget_updates=2000))[0]
    config = run_config_of(trial)
    assert config.train.max_updates == 2000 and config.train.time_limit_s == 0.0
    both = run_config_of(plan(Settings(table="table2", preset="fast", seeds=1, budget_s=60.0, budget_updates=2000))[0])
    assert both.train.max_updates == 2000 and both.train.time_limit_s == 60.0
    text = table_markdown(Settings(seeds=1, budget_updates=2000).to_dict(), [])
    assert "2,000 updates per trial" in text


def _trial_spec(trial, folder) -> dict:
    fields = {"name": trial.name, "algo": trial.algo, "seed": trial.seed, "agents": trial.agents}
    return {"trial": {**fields, "settings": trial.settings}, "folder": str(folder)}


def test_a_crafted_trial_checkpoint_is_refused_and_runs_nothing(tmp_path, tiny_maps):
    from tests.training.test_training_checkpoints import _crafted

    from plumetrace.errors import PlumetraceError
    from plumetrace.experiments.reproduce import run_config_of, run_trial
    from plumetrace.training import train

    s = Settings(table="table2", preset="tiny", seeds=1, test_episodes=20, overrides=(f"train.dataset={tiny_maps}",))
    trial = next(t for t in plan(s) if t.algo == "addrqn")
    folder = tmp_path / "sweep" / "trials" / trial.name  # a received sweep folder, continued with --resume
    train(run_config_of(trial), folder, progress=False, stop_after_updates=5)
    marker = tmp_path / "pwned"
    _crafted(folder / "checkpoint.pt", marker)
    with pytest.raises(PlumetraceError, match="not plain data") as caught:
        run_trial(_trial_spec(trial, folder))  # the Ray trial's body, without Ray
    assert "\n" not in str(caught.value) and not marker.exists()
    assert not (folder / TRIAL_FILE).exists()


class _Result:
    """What the sweep reads of one Tune result."""

    def __init__(self, error, config=None, path=""):
        self.error, self.config, self.path = error, config, path


def test_a_failed_trial_is_one_line_naming_it_and_its_full_error_is_saved(tmp_path):
    from plumetrace.errors import PlumetraceError
    from plumetrace.experiments.reproduce import ERROR_FILE, _failures

    trials = plan(Settings(table="table2", preset="tiny", seeds=2))
    folders = {t.name: tmp_path / "trials" / t.name for t in trials}
    oom = RuntimeError(
        "Task was killed due to the node running low on memory.\n"
        "Memory on the node (IP: 10.0.0.1, ID: abc) where the task was running was 7.5GB / 7.7GB (0.97),\n"
        "which exceeds the memory usage threshold of 0.95. Ray killed this worker because it was the most\n"
        "recently scheduled task; to see more information about memory usage on this node, use `ray logs`."
    )
    wrapped = RuntimeError("ray::_trainable() (pid=42)\nTraceback (most recent call last):\n  ...")
    wrapped.cause = PlumetraceError("cannot write 'checkpoint.pt': No space left on device")
    grid = [
        _Result(None, {"trial": "dqn-n2-s0"}),
        _Result(oom, None, "/x/ray/sweep-1/_trainable_32b80_00001_1_trial=ddrqn-n2-s1_2026-12-25_08-35-54"),
        _Result(wrapped, {"trial": "addrqn-n2-s0"}),
    ]
    lines = _failures(grid, trials, folders)
    assert len(lines) == 2 and all("\n" not in line for line in lines)
    assert lines[0].startswith("trial ddrqn-n2-s1 (ddrqn, N=2, seed 1) failed: RuntimeError: Task was killed")
    assert lines[1].startswith("trial addrqn-n2-s0 (addrqn, N=2, seed 0) failed: cannot write 'checkpoint.pt'")
    saved = folders["ddrqn-n2-s1"] / ERROR_FILE
    assert str(saved) in lines[0] and "memory usage threshold of 0.95" in saved.read_text()
    assert not (folders["dqn-n2-s0"] / ERROR_FILE).exists()


def test_a_full_disk_during_the_sweep_is_one_line(tmp_path, tiny_maps, monkeypatch, capsys):
    import errno
    import shutil as shell

    import ray

    import plumetrace.experiments.ray_runtime as runtime
    import plumetrace.experiments.reproduce as rep

    monkeypatch.setattr(ray, "is_initialized", lambda: True)  # no Ray is started: the sweep itself fails
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 2})
    usage = shell.disk_usage(tmp_path)

    def tune_fails(specs, out):
        raise OSError(errno.ENOSPC, "Error writing bytes to file. Detail: [errno 28] No space left on device")

    monkeypatch.setattr(rep, "_fit", tune_fails)
    assert main(_args(tmp_path / "out", tiny_maps)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "No space left on device" in err and "Traceback" not in err, err

    def ray_lost(specs, out):  # how Ray fails when its own files fill the disk
        raise EOFError("Ran out of input")

    monkeypatch.setattr(rep, "_fit", ray_lost)
    monkeypatch.setattr(runtime.shutil, "disk_usage", lambda path: usage._replace(free=4096))
    assert main(_args(tmp_path / "out2", tiny_maps)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "EOFError" in err and "No space left on device" in err, err


class _Server:
    """A local TCP server that is not Ray: it answers garbage, stays silent, or hangs up."""

    def __init__(self, reply: bytes | None):
        import socket
        import threading

        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.reply, self.open = reply, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            if self.reply is None:
                conn.close()
                continue
            conn.sendall(self.reply)
            self.open.append(conn)  # kept open and silent after the reply

    def close(self):
        for conn in self.open:
            conn.close()
        self.sock.close()


@pytest.mark.parametrize(
    "reply, said",
    [
        (b"HTTP/1.0 200 OK\r\n\r\nnot ray\n", "not as Ray's gRPC server does"),
        (b"", "no answer within"),
        (None, "closed the connection"),
    ],
    ids=["garbage", "silent", "hangs up"],
)
def test_an_address_that_answers_but_is_not_ray_is_one_line(tmp_path, tiny_maps, capsys, reply, said):
    server = _Server(reply)
    try:
        assert main(_args(tmp_path / "out", tiny_maps, "--address", f"127.0.0.1:{server.port}")) == 2
    finally:
        server.close()
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and said in err and f"127.0.0.1:{server.port}" in err, err
    assert not (tmp_path / "out").exists()


def test_an_address_that_answers_as_grpc_passes_the_probe():
    from plumetrace.experiments.ray_runtime import check_reachable

    server = _Server(b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")  # an HTTP/2 SETTINGS frame, as Ray's GCS sends
    try:
        check_reachable(f"127.0.0.1:{server.port}")
    finally:
        server.close()


@pytest.mark.parametrize("probe", [True, False], ids=["refused by the probe", "ray.init's time limit"])
def test_an_address_that_speaks_grpc_but_is_not_ray_is_one_line(tmp_path, tiny_maps, monkeypatch, capsys, probe):
    grpc = pytest.importorskip("grpc")
    from concurrent.futures import ThreadPoolExecutor

    import plumetrace.experiments.ray_runtime as runtime

    if not probe:  # as if the probe could not tell: ray.init, which would wait minutes, is cut short
        monkeypatch.setattr(runtime, "_check_gcs", lambda *args: None)
        monkeypatch.setattr(runtime, "JOIN_S", 3.0)
    server = grpc.server(ThreadPoolExecutor(1))  # a gRPC server with no Ray service
    port = server.add_insecure_port("0.0.0.0:0")  # Ray may dial the node's own address for 127.0.0.1
    server.start()
    try:
        assert main(_args(tmp_path / "out", tiny_maps, "--address", f"127.0.0.1:{port}")) == 2
    finally:
        server.stop(None)
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err), err
    if probe:
        assert err == [err[-1]] and "is not a Ray cluster (its gRPC server answers UNIMPLEMENTED" in err[-1], err
    else:  # (Ray's own C++ warnings go to the terminal, not to capsys)
        assert err[-1].startswith("plumetrace: error: could not start or join the Ray cluster"), err
        assert "no Ray cluster joined within 3 s" in err[-1], err
