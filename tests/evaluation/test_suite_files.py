"""Suites: determinism, round trip, and refusal of damaged / foreign / mismatched files."""

import json

import numpy as np
import pytest

from plumetrace.errors import PlumetraceError
from plumetrace.evaluation.suite import load_suite, make_suite, save_suite
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@pytest.fixture(scope="module")
def dataset():
    return generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))


def test_same_seed_gives_identical_file_bytes(dataset, tmp_path):
    a = save_suite(make_suite(dataset, n_episodes=50, seed=3), tmp_path / "a.json")
    b = save_suite(make_suite(dataset, n_episodes=50, seed=3), tmp_path / "b.json")
    c = save_suite(make_suite(dataset, n_episodes=50, seed=4), tmp_path / "c.json")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_suite_draws_test_maps_in_equal_shares_and_round_trips(dataset, tmp_path):
    suite = make_suite(dataset, n_episodes=40, n_agents=3, max_steps=77)
    assert set(suite.map_ids.tolist()) == set(dataset.split_ids("test").tolist())
    assert np.bincount(suite.map_ids)[2:].tolist() == [10, 10, 10, 10]
    assert suite.starts.shape == (40, 3, 3) and (suite.starts >= 0).all() and (suite.starts < 8).all()
    back = load_suite(save_suite(suite, tmp_path / "s.json"))
    assert back.fingerprint() == suite.fingerprint()
    for name in ("map_ids", "starts", "noise_seeds"):
        assert np.array_equal(getattr(back, name), getattr(suite, name))
    assert (back.max_steps, back.n_agents, back.sensor) == (77, 3, "paper")


def test_damaged_or_foreign_suite_files_are_refused(dataset, tmp_path):
    path = save_suite(make_suite(dataset, n_episodes=5), tmp_path / "s.json")
    data = json.loads(path.read_text())
    data["episodes"]["map_ids"][0] = 3  # an edit the checksum catches
    path.write_text(json.dumps(data))
    with pytest.raises(PlumetraceError, match="damaged"):
        load_suite(path)
    path.write_text(path.read_text()[:100])
    with pytest.raises(PlumetraceError, match="damaged"):
        load_suite(path)
    data["version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(PlumetraceError, match="version 99"):
        load_suite(path)
    path.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(PlumetraceError, match="not a plumetrace suite"):
        load_suite(path)
    with pytest.raises(PlumetraceError, match="does not exist"):
        load_suite(tmp_path / "missing.json")


def test_suite_refuses_another_dataset_and_bad_arguments(dataset):
    suite = make_suite(dataset, n_episodes=5)
    other = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2, seed=1))
    with pytest.raises(PlumetraceError, match="suite was made for dataset"):
        suite.check_dataset(other)
    with pytest.raises(PlumetraceError):
        make_suite(dataset, n_episodes=0)
    with pytest.raises(PlumetraceError):
        make_suite(dataset, sensor="perfect")
    with pytest.raises(PlumetraceError):
        make_suite(dataset, split="valid")
