"""Suites on the moving plume: the file carries the plume, every policy meets the same puffs in any
batch layout, the figures' replay of the puffs is the episode's own, and the CLI's --plume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.envs.moving import episode_puff_rngs, moving_plume, puff_track
from plumetrace.evaluation.runner import make_suite_policy, run_suite, suite_core
from plumetrace.evaluation.suite import load_suite, make_suite, save_suite
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save


@pytest.fixture(scope="module")
def maps():
    return generate(GeneratorConfig(grid=GridConfig(10, 10, 6), n_maps=6, n_train=2, seed=3))


def test_a_suite_file_keeps_its_plume(maps, tmp_path):
    steady = make_suite(maps, n_episodes=12, max_steps=80, seed=1)
    moving = make_suite(maps, n_episodes=12, max_steps=80, seed=1, puffs=moving_plume(maps, meander=20.0))
    assert steady.fingerprint() != moving.fingerprint()
    assert "plume" not in json.loads(save_suite(steady, tmp_path / "s.json").read_text())  # steady files as before
    back = load_suite(save_suite(moving, tmp_path / "m.json"))
    assert back.puffs == moving.puffs and back.fingerprint() == moving.fingerprint()
    np.testing.assert_array_equal(back.noise_seeds, moving.noise_seeds)


def test_every_batch_layout_meets_the_same_puffs(maps):
    suite = make_suite(maps, n_episodes=24, max_steps=120, seed=2, puffs=moving_plume(maps, meander=15.0))
    runs = []
    for batch in (24, 5):
        policy = make_suite_policy("greedy", suite, maps)
        runs.append(run_suite(policy, suite, maps, batch_size=batch, progress=False))
    a, b = runs
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_array_equal(a.reward, b.reward)


def test_the_replayed_puffs_are_the_episodes_own(maps):
    suite = make_suite(maps, n_episodes=3, max_steps=50, seed=4, puffs=moving_plume(maps))
    core = suite_core(suite, maps)
    rng = np.random.default_rng(0)
    state = core.reset(
        3, rng, map_index=suite.map_ids, starts=suite.starts, puff_rngs=episode_puff_rngs(suite.noise_seeds)
    )
    track = puff_track(maps, int(suite.map_ids[1]), suite.puffs, int(suite.noise_seeds[1]), 10)
    for t in range(11):
        live = state.puffs.alive[1]
        np.testing.assert_array_equal(track[t][:, 0], state.puffs.x[1][live])
        np.testing.assert_array_equal(track[t][:, 1], state.puffs.y[1][live])
        core.step(state, rng.integers(6, size=(3, 2)), rng)


def test_simulate_and_suite_make_take_the_plume(maps, tmp_path, capsys):
    data = save(maps, tmp_path / "maps.npz")
    out = tmp_path / "sim"
    args = ["simulate", "--policy", "cast_surge", "--dataset", str(data), "--map", "2", "--max-steps", "40"]
    assert main([*args, "--plume", "puff", "--meander", "20", "--out", str(out)]) == 0
    record = json.loads((out / "episode.json").read_text())
    assert record["plume"] == {"model": "puff", "meander": 20.0}
    assert (out / "trajectory.gif").stat().st_size > 0
    suite = tmp_path / "suite.json"
    assert (
        main(["suite", "make", "--dataset", str(data), "--episodes", "4", "--plume", "puff", "--out", str(suite)]) == 0
    )
    assert "plume puff (meander 10 deg)" in capsys.readouterr().out
    assert load_suite(suite).puffs.meander == 10.0
    assert main(["suite", "make", "--dataset", str(data), "--meander", "5", "--out", str(tmp_path / "x.json")]) == 2
    assert capsys.readouterr().err.strip() == "plumetrace: error: --meander needs --plume puff"
    assert not (tmp_path / "x.json").exists()


def test_results_on_the_moving_plume_name_it_in_the_protocol_line(maps, tmp_path, capsys):
    data = save(maps, tmp_path / "maps.npz")
    suites = {}
    for plume in ("steady", "puff"):
        suites[plume] = tmp_path / f"{plume}.json"
        args = ["suite", "make", "--dataset", str(data), "--episodes", "4", "--max-steps", "30"]
        assert main([*args, "--plume", plume, "--out", str(suites[plume])]) == 0
        out = tmp_path / plume
        assert (
            main(["evaluate", "--policy", "greedy", "--suite", str(suites[plume]), "--out", str(out), "--quiet"]) == 0
        )
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "steady" / "greedy.json"), str(tmp_path / "puff" / "greedy.json")]) == 0
    text = capsys.readouterr().out
    assert text.count("plume puff, meander 10 deg") == 1
    assert "WARNING: results come from different suites" in text


def test_the_moving_plume_benchmark_runs_once(tmp_path):
    """benchmarks/moving_plume.py at a tiny size: one result per policy and plume, the oracle
    finds every source on each plume, and the results name their plume."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "moving_plume.py"
    args = ["--episodes", "6", "--bayes-episodes", "2", "--meanders", "10", "--policies", "oracle,random"]
    args += ["--checkpoints", "", "--out", str(tmp_path)]
    proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for plume in ("steady", "puff-m10"):
        for name in ("oracle", "random", "bayes"):
            assert (tmp_path / plume / f"{name}.json").is_file()
        oracle = json.loads((tmp_path / plume / "oracle.json").read_text())
        assert oracle["metrics"]["eval/success_rate"] == 1.0
    assert json.loads((tmp_path / "puff-m10" / "bayes.json").read_text())["plume"] == "puff, meander 10 deg"
    table = (tmp_path / "table.md").read_text()
    assert "| policy | steady | puff-m10 |" in table and "| bayes |" in table
