"""research/bayes_footprints.py: where a source can show, and the cover estimates built on it."""

import numpy as np

from plumetrace.physics import Source
from plumetrace.scenarios import from_sources


def test_a_last_plane_source_shows_only_at_its_cell_and_the_realistic_floor_shrinks_a_plume(research_script):
    fp = research_script("bayes_footprints")
    dataset = from_sources(
        [
            Source(x=3, y=8, height=4, emission_rate=10, wind_speed=4, stability="D"),
            Source(x=15, y=2, height=6, emission_rate=10, wind_speed=4, stability="D"),
        ]
    )
    upwind, last = fp.footprints(dataset, 0, "paper", 0.05)
    assert last.tolist() == [(15 * 16 + 2) * 16 + 6]  # its plume never enters the grid
    real_upwind, real_last = fp.footprints(dataset, 0, "realistic", 0.05)
    assert real_last.tolist() == last.tolist()
    assert set(real_upwind) < set(upwind) and (3 * 16 + 8) * 16 + 4 in set(real_upwind)


def test_greedy_cover_and_the_expected_steps_of_a_cover(research_script):
    fp = research_script("bayes_footprints")
    sets = [np.array([0, 1]), np.array([1, 2]), np.array([5])]
    share, chosen = fp.greedy_cover(sets, 8)
    assert chosen[0] == 1 and share.tolist() == [2 / 3, 1.0]  # cell 1 reveals two maps, then cell 5
    # one agent: P(T > 0) = 1 - 2/3, P(T > 1) = 0
    assert np.isclose(fp.expected_steps(share, 1), 1 / 3)
    # the hitting bound double-counts: the top cell holds 2/3 of the maps, the next two 1/3 each
    assert np.isclose(fp.hitting_floor(sets, 8, 1), 1 / 3)


def test_the_sweep_heads_for_the_most_prior_footprints_per_move_and_finds_by_hand(research_script):
    fp = research_script("bayes_footprints")
    shape = (5, 1, 1)
    prior = [np.array([4]), np.array([4]), np.array([0])]  # two prior maps show at cell 4, one at cell 0
    trail = fp.sweep(prior, shape, np.array([[2, 0, 0]]), steps=3)
    # from cell 2 both ends are 2 moves away; cell 4 reveals two footprints, so it goes there first
    # and then turns back for cell 0
    assert trail[:, 0].tolist() == [2, 3, 4, 3]
    assert fp.sweep_find_step(trail, np.array([4]), np.array([4, 0, 0]), shape) == 2  # read at step 2, standing on it
    assert fp.sweep_find_step(trail, np.array([3]), np.array([1, 0, 0]), shape) == 1 + 2  # read at step 1, 2 moves on
    assert fp.sweep_find_step(trail, np.array([0]), np.array([0, 0, 0]), shape) == float("inf")  # not read yet


def test_the_sweep_covers_the_nearest_unvisited_cells_once_it_has_read_every_prior_footprint(research_script):
    fp = research_script("bayes_footprints")
    prior, start = [np.array([8])], np.array([[2, 1, 0]])  # a 3 x 3 grid; the one footprint is cell (2, 2)
    # after (2, 2) and (1, 2) the unvisited cells (0, 2) and (1, 1) are nearest: the first of them
    assert fp.sweep(prior, (3, 3, 1), start, 3, fallback=1e-3)[:, 0].tolist() == [7, 8, 5, 2]
    assert fp.rollout_sweep(prior, (3, 3, 1), start, 3, 2)[:, 0].tolist() == [7, 8, 5, 2]
    # without the fallback every unvisited cell is worth 0, and the goal is cell (0, 0)
    assert fp.sweep(prior, (3, 3, 1), start, 3, fallback=0.0)[:, 0].tolist() == [7, 8, 5, 4]


def test_the_rollout_sweep_sees_past_the_greedy_goal(research_script):
    fp = research_script("bayes_footprints")
    shape, start = (9, 1, 1), np.array([[4, 0, 0]])
    prior = [np.array([2])] * 3 + [np.array([c]) for c in (5, 6, 7, 8) for _ in range(2)]

    def hit_times(trail):
        return sum(int(np.flatnonzero(np.isin(trail[:, 0], c))[0]) for c in prior)

    # greedy: cell 2 (3 footprints, 2 moves: 3 / 2 ** 0.5 = 2.12) beats cell 5 (2 footprints, 1 move)
    greedy = fp.sweep(prior, shape, start, 10, fallback=0.0)
    assert greedy[:3, 0].tolist() == [4, 3, 2] and hit_times(greedy) == 3 * 2 + 2 * (5 + 6 + 7 + 8)
    # the right side first reads the prior footprints sooner: 2 x (1 + 2 + 3 + 4) + 3 x 10
    rolled = fp.rollout_sweep(prior, shape, start, 10, 10, fallback=0.0)
    assert rolled[:, 0].tolist() == [4, 5, 6, 7, 8, 7, 6, 5, 4, 3, 2] and hit_times(rolled) == 50


def test_with_simulated_readings_a_footprint_counts_as_read_only_where_the_reading_is_positive(research_script):
    fp = research_script("bayes_footprints")
    shape, source = (9, 1, 1), np.array([8, 0, 0])
    trail = np.array([[3], [2], [1], [0]])  # flying away from the source
    footprint = np.array([1, 3])
    assert fp.sweep_find_step(trail, footprint, source, shape) == 0 + 5
    positive = np.array([[False], [False], [True], [False]])  # the reading at cell 3 was a zero
    assert fp.sweep_find_step(trail, footprint, source, shape, positive) == 2 + 7
    assert fp.sweep_find_step(trail, footprint, source, shape, np.zeros_like(positive)) == float("inf")
    # standing on the source finds it, whatever it reads (a source cell reads 0)
    assert fp.sweep_find_step(np.array([[8]]), np.array([8]), source, shape, np.array([[False]])) == 0


def test_simulated_readings_follow_the_sensor_models(research_script):
    fp = research_script("bayes_footprints")
    dataset = from_sources([Source(x=3, y=8, height=4, emission_rate=10, wind_speed=4, stability="D")])
    field = dataset.fields[0].reshape(-1)
    trail = np.arange(field.size).reshape(-1, 2)  # every cell once
    rng = np.random.default_rng(0)
    paper = fp.positive_readings(dataset, 0, "paper", trail, rng)
    assert np.array_equal(paper, field[trail] > 0)  # multiplicative noise: positive wherever C > 0
    real = fp.positive_readings(dataset, 0, "realistic", trail, rng)
    below = field[trail] < 1e-3 * field.max() / 1.6  # below the floor even with the largest noise
    assert not real[below].any() and real.any()
    strong = field[trail] > 2e-3 * field.max()  # well above it: positive but for the 5 % misses
    assert 0.9 < real[strong].mean() < 1.0


def test_the_sweep_without_a_prior_is_a_usage_error(research_script, monkeypatch, capsys):
    import pytest

    fp = research_script("bayes_footprints")
    monkeypatch.setattr("sys.argv", ["bayes_footprints.py", "--sweep", "3"])
    with pytest.raises(SystemExit) as exit_info:
        fp.main()
    assert exit_info.value.code == 2
    assert "--sweep needs --prior" in capsys.readouterr().err


def test_a_missing_prior_file_is_a_one_line_usage_error(research_script, monkeypatch, capsys, tmp_path):
    import pytest

    fp = research_script("bayes_footprints")
    monkeypatch.setattr("sys.argv", ["bayes_footprints.py", "--sweep", "1", "--prior", str(tmp_path / "none.npz")])
    with pytest.raises(SystemExit) as exit_info:
        fp.main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "Traceback" not in err


def test_a_negative_rollout_horizon_is_a_one_line_usage_error(research_script, monkeypatch, capsys):
    import pytest

    fp = research_script("bayes_footprints")
    monkeypatch.setattr("sys.argv", ["bayes_footprints.py", "--sweep", "1", "--prior", "maps.npz", "--rollout", "-1"])
    with pytest.raises(SystemExit) as exit_info:
        fp.main()
    assert exit_info.value.code == 2
    assert "--rollout -1 must be >= 0" in capsys.readouterr().err
