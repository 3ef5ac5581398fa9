"""benchmarks/train_cpu_budget.py: an A/B arm trained until its process has used a CPU budget;
benchmarks/evidence_speed.py at a tiny size."""

import json
import os
import time

import pytest

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="reads /proc (Linux)")


def test_cpu_seconds_reads_a_process_cpu_time(benchmark_script):
    budget = benchmark_script("train_cpu_budget")
    before, own = budget.cpu_seconds(os.getpid()), time.process_time()
    while time.process_time() - own < 0.3:  # busy
        pass
    spent = budget.cpu_seconds(os.getpid()) - before
    assert 0.2 <= spent <= 0.3 + 0.1 + (time.process_time() - own - 0.3)


def test_the_run_is_stopped_at_its_cpu_budget_with_its_checkpoint(tmp_path, capsys, benchmark_script):
    budget = benchmark_script("train_cpu_budget")
    out = tmp_path / "run"
    sets = ["--set", "train.episodes=100000000", "--set", "train.checkpoint_every=10", "--quiet"]
    args = ["--cpu-s", "6", "--poll-s", "0.2", "--", "--preset", "tiny", "--agents", "2", *sets, "--out", str(out)]
    rc = budget.main(args)
    assert rc == 0
    assert "(stopped at the budget)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped"] == "interrupted" and summary["episodes"] < 100000000
    assert (out / "checkpoint.pt").is_file()


def test_evidence_speed_prints_its_three_rows(capsys, benchmark_script):
    assert benchmark_script("evidence_speed").main(["--seconds", "0.01", "--envs", "8", "--top", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split("  ")[0] for line in lines[2:5]] == ["core", "evidence", "core + evidence"]
    assert all(float(line.split()[-1].replace(",", "")) > 0 for line in lines[2:5])
