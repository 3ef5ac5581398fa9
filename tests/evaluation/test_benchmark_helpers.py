"""benchmarks/common.py and benchmarks/compare_curves.py, with the metrics reader and the
comparison figure they share (reports.curves)."""

import time

import numpy as np

from plumetrace.reports.curves import read_metrics, success_curves

HEADER = "episodes,env_steps,updates,wall_s,train/episode_return,val/success_rate,val/steps_mean\n"


def _run(folder, rows):
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text(HEADER + "".join(",".join(map(str, row)) + "\n" for row in rows))
    return folder


def test_timed_counts_its_calls_in_chunks_after_the_warmup(benchmark_script):
    common = benchmark_script("common")
    calls = []
    n, wall, cpu = common.timed(lambda: calls.append(1), seconds=0.01, warmup=5, chunk=7)
    assert len(calls) == n + 5 and n % 7 == 0 and wall >= 0.01


def test_timed_leaves_out_the_warmup_and_counts_cpu_not_sleep(benchmark_script):
    common = benchmark_script("common")
    start = time.perf_counter()
    n, wall, cpu = common.timed(lambda: time.sleep(0.01), seconds=0.02, warmup=3)
    outer = time.perf_counter() - start
    assert n >= 2 and wall >= 0.02
    assert wall <= outer - 0.03  # the three warm-up sleeps are not timed
    assert cpu < wall / 2  # sleeping costs the process no CPU time


def test_rates_are_the_timed_calls_times_the_work_per_call(benchmark_script):
    common = benchmark_script("common")
    calls = []
    start = time.perf_counter()
    per_wall, _ = common.rates(lambda: calls.append(1), seconds=0.01, per_call=3, warmup=2)
    outer = time.perf_counter() - start
    timed_calls = len(calls) - 2
    assert 3 * timed_calls / outer <= per_wall <= 3 * timed_calls / 0.01


def test_metrics_columns_read_empty_cells_as_nan(tmp_path):
    run = _run(tmp_path / "a", [(1, 100, 10, 1.0, -5.0, "", ""), (2, 200, 20, 2.0, "", 0.5, 40.0)])
    columns = read_metrics(run / "metrics.csv")
    assert columns["updates"].tolist() == [10.0, 20.0]
    assert np.isnan(columns["val/success_rate"][0]) and columns["val/success_rate"][1] == 0.5


def test_compare_curves_reports_the_best_validation_within_the_fewest_updates(tmp_path, capsys, benchmark_script):
    a = _run(
        tmp_path / "a",
        [(1, 100, 10, 60.0, "", 0.05, 90.0), (2, 200, 20, 120.0, "", 0.40, 50.0), (3, 300, 30, 180.0, "", 0.90, 30.0)],
    )
    b = _run(tmp_path / "b", [(1, 100, 10, 30.0, -1.0, "", ""), (2, 200, 20, 60.0, "", 0.20, 70.0)])
    figure = tmp_path / "curves.png"
    assert benchmark_script("compare_curves").main([str(a), str(b), "--plot", str(figure)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == "best validation success within 20 updates"
    assert lines[-2:] == ["| a | 30 | 40.0 % | 50.0 | 20, 120 |", "| b | 20 | 20.0 % | 70.0 | 20, 60 |"]
    assert figure.stat().st_size > 0


def test_success_curves_draw_the_mean_of_several_runs(tmp_path):
    runs = [
        {
            "env_steps": np.array([0.0, 10, 20]),
            "wall_s": np.array([0.0, 60, 120]),
            "val/success_rate": np.array([0.0, np.nan, 1.0]),
        }
        for _ in range(2)
    ]
    path = success_curves({"two seeds": runs, "none": []}, tmp_path / "f" / "curves.png", title="t")
    assert path.stat().st_size > 0 and sorted(p.name for p in (tmp_path / "f").iterdir()) == ["curves.png"]
