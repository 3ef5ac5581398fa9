"""Faults in evaluation: suites carry their fault draws, every searcher runs under every
profile, the fault KPIs, and profile "none" leaves every result as it was."""

import dataclasses
import json

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.envs.faults import PROFILES, FaultConfig, collision_pairs
from plumetrace.errors import PlumetraceError
from plumetrace.evaluation.metrics import summarize
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import load_suite, make_suite, save_suite
from plumetrace.policies.oracle import oracle_steps, wall_distances
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save

SEARCHERS = ("random", "lawnmower", "greedy", "cast_surge", "spiral_surge", "oracle")
RESULT_KEYS = ("success", "steps", "reward", "found", "visited_share", "collisions", "moves", "alive")


@pytest.fixture(scope="module")
def dataset():
    return generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))


def test_suite_file_round_trips_its_faults(dataset, tmp_path):
    suite = make_suite(dataset, n_episodes=40, n_agents=3, seed=1, faults="harsh")
    assert suite.fault_profile == "harsh" and suite.faults == PROFILES["harsh"]
    assert suite.fail_steps.shape == (40, 3) and ((suite.fail_steps > 0).sum(axis=1) == 1).all()
    assert 1 <= suite.fail_steps[suite.fail_steps > 0].min() and suite.fail_steps.max() <= 50
    back = load_suite(save_suite(suite, tmp_path / "s.json"))
    assert back.faults == suite.faults and back.fault_profile == "harsh"
    assert np.array_equal(back.fail_steps, suite.fail_steps) and back.fingerprint() == suite.fingerprint()
    plain = make_suite(dataset, n_episodes=40, n_agents=3, seed=1)
    for name in ("map_ids", "starts", "noise_seeds"):
        assert np.array_equal(getattr(plain, name), getattr(suite, name)), "faults do not change the episodes"
    assert plain.fingerprint() != suite.fingerprint()


def test_profile_none_writes_the_file_it_wrote_before_faults(dataset, tmp_path):
    path = save_suite(make_suite(dataset, n_episodes=50, seed=3, faults="none"), tmp_path / "none.json")
    assert "faults" not in json.loads(path.read_text())
    assert path.read_bytes() == save_suite(make_suite(dataset, n_episodes=50, seed=3), tmp_path / "x.json").read_bytes()
    # a suite file without a faults entry (as every file before faults) loads as profile none and
    # keeps the fingerprint of a suite made without faults (no constant here: the dataset checksum
    # hashes float fields, whose last bits follow the NumPy build)
    assert load_suite(path).fingerprint() == make_suite(dataset, n_episodes=50, seed=3).fingerprint()
    assert load_suite(path).fault_profile == "none" and load_suite(path).fail_steps is None


def test_a_toml_profile_and_bad_profiles(dataset, tmp_path):
    profile = tmp_path / "windy_radio.toml"
    profile.write_text("dropout_probability = 0.5\nfailures = 1\nfailure_step_low = 5\nfailure_step_high = 5\n")
    suite = make_suite(dataset, n_episodes=10, faults=str(profile))
    assert suite.fault_profile == "windy_radio" and suite.faults.dropout_probability == 0.5
    assert set(suite.fail_steps.ravel().tolist()) == {0, 5}
    profile.write_text("dropouts = 0.5\n")
    with pytest.raises(PlumetraceError, match="unknown key 'dropouts'"):
        make_suite(dataset, n_episodes=10, faults=str(profile))
    with pytest.raises(PlumetraceError, match="'stormy' is not one of none, failures, blackouts, battery, harsh"):
        make_suite(dataset, n_episodes=10, faults="stormy")
    with pytest.raises(PlumetraceError, match="fails 2 drones; the suite has only 1"):
        make_suite(dataset, n_episodes=10, n_agents=1, faults=FaultConfig(failures=2))
    with pytest.raises(PlumetraceError, match="dropout_probability=1.5"):
        FaultConfig(dropout_probability=1.5)


def test_cli_suite_make_faults_and_its_errors(dataset, tmp_path, capsys):
    data = save(dataset, tmp_path / "maps.npz")
    out = tmp_path / "suite.json"
    assert (
        main(
            [
                "suite",
                "make",
                "--dataset",
                str(data),
                "--episodes",
                "12",
                "--max-steps",
                "120",
                "--faults",
                "failures",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "faults failures" in capsys.readouterr().out
    assert main(["evaluate", "--policy", "greedy", "--suite", str(out), "--out", str(tmp_path / "res"), "--quiet"]) == 0
    record = json.loads((tmp_path / "res" / "greedy.json").read_text())
    assert record["faults"] == "failures" and record["metrics"]["eval/alive_mean"] <= 1.0
    assert main(["compare", str(tmp_path / "res" / "greedy.json")]) == 0
    shown = capsys.readouterr().out
    assert "Collisions (pairs, mean)" in shown and "Moves (energy, mean)" in shown and "faults failures" in shown
    assert main(["suite", "make", "--dataset", str(data), "--faults", "stormy", "--out", str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'stormy'" in err and "harsh" in err
    assert not (tmp_path / "b.json").exists()


@pytest.mark.parametrize("name", ["greedy", "cast_surge", "lawnmower", "oracle"])
def test_inert_faults_give_the_fault_free_results(dataset, name):
    """The fault path with faults that never trigger (a battery nobody empties) plays exactly the
    episodes of the fault-free path: the two paths share every rule."""
    suite = make_suite(dataset, n_episodes=30, max_steps=150, seed=2)
    inert = dataclasses.replace(
        suite,
        faults=FaultConfig(battery_moves=10**6),
        fault_profile="inert",
        fail_steps=np.zeros((30, 2), dtype=np.int64),
    )
    plain = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False)
    faulty = run_suite(make_suite_policy(name, inert, dataset), inert, dataset, progress=False)
    for key in RESULT_KEYS:
        assert np.array_equal(getattr(plain, key), getattr(faulty, key)), key


@pytest.mark.parametrize("profile", [p for p in PROFILES if p != "none"])
@pytest.mark.parametrize("name", SEARCHERS)
def test_every_searcher_runs_under_every_profile(dataset, name, profile):
    suite = make_suite(dataset, n_episodes=16, max_steps=300, seed=4, faults=profile)
    results = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False, record_paths=True)
    metrics = summarize(results)
    assert metrics["eval/alive_mean"] <= 2 and metrics["eval/moves_mean"] > 0
    for i, path in enumerate(results.paths):
        failing = suite.fail_steps[i]
        for agent in np.flatnonzero(failing):
            s = failing[agent]
            if s <= results.steps[i]:  # a failed drone stays in the cell it was in before step s
                assert (path[s - 1 :, agent] == path[s - 1, agent]).all(), (i, agent)
        moves = (np.diff(path, axis=0) != 0).any(axis=-1).sum(axis=0)  # per drone
        assert results.moves[i] == moves.sum()
        if suite.faults.battery_moves:
            assert moves.max() <= suite.faults.battery_moves
    flat = [p @ np.array([64, 8, 1]) for p in results.paths]
    if suite.faults.failures == 0 and suite.faults.battery_moves == 0:  # every drone flies: all pairs count
        assert results.collisions.tolist() == [int(collision_pairs(f[1:]).sum()) for f in flat]


def test_survivors_replan_and_finish(dataset):
    """One drone of two fails early: the oracle's survivor re-plans over the unfound sources and
    finds them all; the lawnmower's survivor sweeps the whole grid and finds them too."""
    early_failure = FaultConfig(failures=1, failure_step_low=1, failure_step_high=6)
    suite = make_suite(dataset, n_episodes=24, max_steps=2000, seed=5, faults=early_failure)
    for name in ("oracle", "lawnmower"):
        results = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False)
        assert results.success.all(), name
    oracle = run_suite(make_suite_policy("oracle", suite, dataset), suite, dataset, progress=False)
    early = suite.fail_steps.max(axis=1) < oracle.steps
    assert early.sum() >= 12 and (oracle.alive[early] == 1).all(), "the failure happened before the end"


def test_fault_results_do_not_depend_on_batch_size(dataset):
    suite = make_suite(dataset, n_episodes=20, max_steps=200, seed=6, faults="harsh")
    runs = [
        run_suite(make_suite_policy("greedy", suite, dataset), suite, dataset, batch_size=b, progress=False)
        for b in (20, 3)
    ]
    for key in RESULT_KEYS:
        assert np.array_equal(getattr(runs[0], key), getattr(runs[1], key)), key


def test_dead_reckoning_keeps_the_sweep_going_under_dropouts(dataset):
    """Half the messages lost: the lawnmower steers a drone out of contact by the move it gave it,
    so the sweep keeps its pace (planning from the stale cells instead found 4 of 24 here)."""
    suite = make_suite(dataset, n_episodes=24, max_steps=400, seed=7, faults=FaultConfig(dropout_probability=0.5))
    results = run_suite(make_suite_policy("lawnmower", suite, dataset), suite, dataset, progress=False)
    assert results.success.all()


def test_suites_on_maps_with_no_fly_cells(dataset):
    """Start cells are drawn among the free cells; every searcher runs, and none enters a wall."""
    blocked = np.zeros(dataset.fields.shape, dtype=bool)
    blocked[:, 4, :, 2:6] = True  # a wall across y, open below z = 2 and above z = 5
    source_flat = dataset.cells @ np.array([64, 8, 1])
    blocked.reshape(dataset.n_maps, -1)[np.arange(dataset.n_maps)[:, None], source_flat] = False
    walled = dataclasses.replace(dataset, blocked=blocked)
    suite = make_suite(walled, n_episodes=40, max_steps=150, seed=8)
    flat = suite.starts @ np.array([64, 8, 1])
    assert not blocked.reshape(6, -1)[suite.map_ids[:, None], flat].any()
    assert make_suite(dataset, n_episodes=40, seed=8).fingerprint() != suite.fingerprint()
    for name in SEARCHERS:
        results = run_suite(make_suite_policy(name, suite, walled), suite, walled, progress=False, record_paths=True)
        for path, map_id in zip(results.paths, suite.map_ids):
            assert not blocked[map_id][tuple(path.reshape(-1, 3).T)].any(), name
        if name == "oracle":  # it flies around the wall and meets the bound, which counts the detours
            assert results.success.all() and np.array_equal(results.steps, results.oracle_steps)
            manhattan = oracle_steps(suite.starts, dataset.cells[suite.map_ids], dataset.grid.shape)
            assert (results.oracle_steps >= manhattan).all() and (results.oracle_steps > manhattan).sum() >= 5
    with pytest.raises(PlumetraceError, match="checksum"):  # the walls are part of the maps
        suite.check_dataset(dataset)


def test_simulate_with_faults_and_a_walled_scenario(tmp_path):
    """simulate draws its start cells off the no-fly cells (three quarters of this grid) and
    records the episode's faults. The episodes run through what simulate runs (one_episode_suite,
    simulate_episode) without drawing them; one short CLI episode checks that simulate passes
    --faults on and writes that same record (its figures have their own test in test_eval_cli)."""
    from plumetrace.evaluation.simulate import one_episode_suite, simulate_episode
    from plumetrace.scenarios.scenario_file import load_scenario

    scenario = tmp_path / "walled.toml"
    scenario.write_text(
        "grid = [8, 8, 4]\n[[sources]]\nx = 1.0\ny = 1.0\nheight = 1.0\nemission_rate = 5.0\n"
        'wind_speed = 3.0\nstability = "C"\n[[obstacles]]\nmin = [2, 0, 0]\nmax = [7, 7, 3]\n'
    )
    walled = load_scenario(scenario)

    def record(seed: int, max_steps: int) -> dict:
        suite = one_episode_suite(walled, 0, 2, max_steps, seed, label=str(scenario), faults="failures")
        return simulate_episode(make_suite_policy("greedy", suite, walled, seed=seed), suite, walled, "greedy").record

    for seed in range(4):
        episode = record(seed, max_steps=60)
        assert np.asarray(episode["path"])[:, :, 0].max() <= 1, "no drone ever in the walled cells x >= 2"
        assert episode["faults"] == "failures" and sorted(episode["fail_steps"])[0] == 0
    out = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                "--policy",
                "greedy",
                "--scenario",
                str(scenario),
                "--agents",
                "2",
                "--seed",
                "1",
                "--max-steps",
                "3",
                "--faults",
                "failures",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads((out / "episode.json").read_text()) == json.loads(json.dumps(record(1, max_steps=3)))


def test_wall_distances_are_manhattan_without_walls_and_detour_around_them():
    open_grid = np.zeros((5, 4, 3), dtype=bool)
    coords = np.stack(np.unravel_index(np.arange(60), (5, 4, 3)), axis=-1)
    targets = np.array([0, 37])
    dist = wall_distances(open_grid, targets)
    assert np.array_equal(dist, np.abs(coords[None] - coords[targets][:, None]).sum(-1))
    wall = open_grid.copy()
    wall[2, :3, :] = True  # a wall at x = 2, open only at y = 3
    dist = wall_distances(wall, np.array([0]))[0].reshape(5, 4, 3)
    assert dist[4, 0, 0] == 4 + 2 * 3  # along x, plus up to y = 3 and back down
    assert (dist[wall] > 10**9).all()


def test_older_result_files_compare_beside_new_ones(capsys):
    """A result file from before the fault KPIs (benchmarks/results/greedy.json) shows "-" in
    their rows and still compares."""
    from pathlib import Path

    old = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / "greedy.json"
    assert "eval/moves_mean" not in json.loads(old.read_text())["metrics"]
    assert main(["compare", str(old)]) == 0
    rows = {line.split("  ")[0]: line.split()[-1] for line in capsys.readouterr().out.splitlines() if "  " in line}
    assert rows["Moves (energy, mean)"] == "-" and rows["Drones alive at end (mean)"] == "-"


def test_a_damaged_faults_entry_is_refused(dataset, tmp_path):
    from plumetrace.evaluation.suite import _checksum

    path = save_suite(make_suite(dataset, n_episodes=6, faults="failures"), tmp_path / "s.json")
    data = json.loads(path.read_text())
    data.pop("checksum")
    data["faults"]["config"]["failures"] = -1
    path.write_text(json.dumps({**data, "checksum": _checksum(data)}))
    with pytest.raises(PlumetraceError, match="failures=-1 must be an integer >= 0"):
        load_suite(path)
    data["faults"]["config"]["failures"] = 1
    data["faults"]["fail_steps"] = data["faults"]["fail_steps"][:3]
    path.write_text(json.dumps({**data, "checksum": _checksum(data)}))
    with pytest.raises(PlumetraceError, match="damaged"):
        load_suite(path)
