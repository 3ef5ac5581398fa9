"""Damaged or hostile files (edited by hand, checksums recomputed) are refused when they are read,
in one line naming the value and what is allowed, before any work: datasets, scenario files,
suite files, model files, run checkpoints and fault profiles."""

import json
from dataclasses import replace

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.errors import PlumetraceError
from plumetrace.scenarios.dataset import generate, load, save
from plumetrace.scenarios.generate import MAX_SOURCES, GeneratorConfig, GridConfig


def one_line(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and "Warning" not in err, err
    for word in words:
        assert word in err, err
    return err


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2))
    return dataset, save(dataset, root / "maps.npz")


# ----------------------------------------------------------------------------- datasets


def _forged(dataset, name, index, value):
    arr = getattr(dataset, name).copy()
    arr.reshape(-1)[index] = value
    return replace(dataset, **{name: arr})


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("fields", np.nan, ["NaN or infinite"]),
        ("fields", np.inf, ["NaN or infinite"]),
        ("fields", -1.0, ["negative concentrations"]),
        ("emission_rates", -5.0, ["-5.0", "0..1e+06 g/s"]),
        ("emission_rates", np.inf, ["inf", "0..1e+06 g/s"]),
        ("wind_speeds", np.nan, ["nan", "0.01..100 m/s"]),
        ("stabilities", "Z", ["'Z'", "A, B"]),
    ],
)
def test_a_dataset_with_bad_values_and_a_recomputed_checksum_is_refused(maps, tmp_path, capsys, name, value, words):
    dataset, _ = maps
    path = save(_forged(dataset, name, 3, value), tmp_path / "forged.npz")  # save() recomputes the checksum
    with pytest.raises(PlumetraceError, match="is inconsistent"):
        load(path)
    assert main(["suite", "make", "--dataset", str(path), "--episodes", "2", "--out", str(tmp_path / "s.json")]) == 2
    one_line(capsys, "forged.npz", name, *words)
    assert not (tmp_path / "s.json").exists()


def test_a_dataset_with_more_sources_than_the_oracle_plans_for_is_refused_when_made(tmp_path, capsys):
    out = tmp_path / "m.npz"
    argv = ["maps", "generate", "--sources", str(MAX_SOURCES + 1), "--grid", "8", "8", "8", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 2
    one_line(capsys, f"n_sources {MAX_SOURCES + 1}", f"1..{MAX_SOURCES}")
    assert not out.exists()


def test_the_oracle_plans_for_every_map_a_file_may_hold():
    from plumetrace.policies.oracle import MAX_EXACT_SOURCES

    assert MAX_EXACT_SOURCES == MAX_SOURCES


# ----------------------------------------------------------------------------- scenario files

SOURCE = dict(x=4.0, y=4.0, height=1.0, emission_rate=10.0, wind_speed=4.0, stability="C")


@pytest.mark.parametrize(
    "scenario, words",
    [
        ({"sources": [dict(SOURCE, emission_rate=1e308)]}, ["sources[0]", "1e+308", "0..1e+06"]),
        ({"sources": [dict(SOURCE, wind_speed=1e-300)]}, ["sources[0]", "1e-300", "0.01..100"]),
        ({"sources": [dict(SOURCE, height=1e20)]}, ["1e+20", "outside the grid"]),
        ({"grid": [100000, 100000, 100000], "sources": [SOURCE]}, ["100000x100000x100000", "memory", "cells fit"]),
        (
            {"grid": [10**5] * 3, "sources": [SOURCE], "obstacles": [{"min": [0, 0, 0], "max": [1, 1, 1]}]},
            ["100000x100000x100000", "memory"],
        ),
        (
            {"sources": [dict(SOURCE, x=float(i)) for i in range(MAX_SOURCES + 1)]},
            [f"{MAX_SOURCES + 1} sources", f"at most {MAX_SOURCES}"],
        ),
    ],
)
def test_a_scenario_out_of_range_is_refused_before_its_field(tmp_path, capsys, scenario, words):
    path = tmp_path / "site.json"
    path.write_text(json.dumps(scenario))
    out = tmp_path / "sim"
    assert main(["simulate", "--policy", "random", "--scenario", str(path), "--out", str(out)]) == 2
    one_line(capsys, "site.json", *words)
    assert not out.exists()


def test_the_strongest_allowed_source_gives_a_finite_field():
    """Within the ranges a field stays finite (the check after computing it is a last guard)."""
    from plumetrace.physics import Source
    from plumetrace.scenarios.dataset import from_sources

    strongest = Source(x=0.0, y=0.0, height=0.0, emission_rate=1e6, wind_speed=0.01, stability="F")
    dataset = from_sources([strongest], GridConfig(8, 8, 8, cell_size=1e-3))
    assert np.isfinite(dataset.fields).all()


# ----------------------------------------------------------------------------- suite files


def _forge_suite(path, edit):
    from plumetrace.evaluation.suite import _checksum

    body = json.loads(path.read_text())
    body.pop("checksum")
    edit(body)
    path.write_text(json.dumps({**body, "checksum": _checksum(body)}))


def _set(*keys_and_value):
    *keys, last, value = keys_and_value

    def edit(body):
        node = body
        for key in keys:
            node = node[key]
        node[last] = value(node[last]) if callable(value) else value

    return edit


def _first(value):
    return lambda items: [value, *items[1:]]


@pytest.mark.parametrize(
    "edit, words",
    [
        (_set("episodes", "starts", lambda s: [[[0.5, 1, 1]] + s[0][1:]] + s[1:]), ["episodes.starts", "got floats"]),
        (_set("episodes", "map_ids", lambda m: [m[0] + 0.0] + m[1:]), ["episodes.map_ids", "got floats"]),
        (_set("episodes", "map_ids", lambda m: [[m[0]]] + m[1:]), ["episodes.map_ids", "nested"]),
        (_set("episodes", "noise_seeds", _first(2**64)), ["episodes.noise_seeds", "beyond 2**63-1"]),
        (_set("max_steps", 20.0), ["max_steps=20.0", "integer"]),
        (_set("n_agents", 0), ["n_agents=0", "1..2**63-1"]),
        (_set("n_agents", True), ["n_agents=True", "integer"]),
        (_set("faults", "failures"), ["faults='failures'", "table"]),
        (_set("seed", -1), ["seed=-1"]),
        (_set("grid_shape", [8, 8]), ["grid_shape=[8, 8]", "three integers"]),
    ],
)
def test_a_suite_edited_by_hand_is_refused_in_one_line_naming_the_key(maps, tmp_path, capsys, edit, words):
    from plumetrace.evaluation.suite import make_suite, save_suite

    dataset, path = maps
    suite = save_suite(make_suite(dataset, n_episodes=4, max_steps=20, dataset_label=str(path)), tmp_path / "s.json")
    _forge_suite(suite, edit)
    out = tmp_path / "res"
    assert main(["evaluate", "--policy", "random", "--suite", str(suite), "--out", str(out), "--quiet"]) == 2
    one_line(capsys, "s.json", *words)
    assert not out.exists()


def test_an_untouched_suite_loads_as_it_was_made(maps, tmp_path):
    from plumetrace.evaluation.suite import load_suite, make_suite, save_suite

    dataset, path = maps
    suite = make_suite(dataset, n_episodes=5, max_steps=20, n_agents=3, faults="failures")
    back = load_suite(save_suite(suite, tmp_path / "s.json"))
    assert back.fingerprint() == suite.fingerprint() and back.faults == suite.faults
    for name in ("map_ids", "starts", "noise_seeds", "fail_steps"):
        assert getattr(back, name).dtype == np.int64 and np.array_equal(getattr(back, name), getattr(suite, name))


# ----------------------------------------------------------------------------- fault profiles


@pytest.mark.parametrize(
    "text, words",
    [
        (
            "failures = 1\nfailure_step_high = 18446744073709551616\n",
            ["failure_step_high=18446744073709551616", "2**62"],
        ),
        ("failures = 1\nfailure_step_high = 9223372036854775807\n", ["failure_step_high=9223372036854775807", "2**62"]),
        ("failures = 1.5\n", ["failures=1.5", "integer"]),
        ("batteries = 3\n", ["unknown key 'batteries'"]),
    ],
)
def test_a_fault_profile_out_of_range_is_refused_in_one_line(maps, tmp_path, capsys, text, words):
    _, path = maps
    profile = tmp_path / "mine.toml"
    profile.write_text(text)
    out = tmp_path / "s.json"
    argv = ["suite", "make", "--dataset", str(path), "--episodes", "2", "--faults", str(profile), "--out", str(out)]
    assert main(argv) == 2
    one_line(capsys, *words)
    assert not out.exists()


# ----------------------------------------------------------------------------- model files and run checkpoints


@pytest.fixture(scope="module")
def run(maps, tmp_path_factory):
    """A finished tiny run on the small maps: its best.pt and checkpoint.pt are the files edited."""
    _, path = maps
    out = tmp_path_factory.mktemp("run") / "run"
    argv = ["train", "--preset", "tiny", "--quiet", "--out", str(out), "--set", "train.episodes=8"]
    assert main([*argv, "--set", f"train.dataset={str(path)!r}"]) == 0
    return out


def _edited(source, target, edit):
    import torch

    data = torch.load(source, weights_only=True)
    edit(data)
    torch.save(data, target)
    return target


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: m.pop("n_agents"), ["n_agents=None", "1..64"]),
        (lambda m: m.__setitem__("n_agents", 10**6), ["n_agents=1000000", "1..64"]),
        (lambda m: m.__setitem__("grid_shape", [0, 8]), ["grid_shape=[0, 8]", "three integers"]),
        (lambda m: m.pop("state_dict"), ["no 'state_dict'"]),
        (lambda m: m["state_dict"].pop("head_w"), ["Missing key", "head_w"]),
        (lambda m: m["state_dict"].__setitem__("head_w", __import__("torch").zeros(2, 3)), ["size mismatch", "head_w"]),
        (lambda m: m["state_dict"]["head_b"].fill_(float("nan")), ["head_b", "NaN"]),
        (lambda m: m["learner"].__setitem__("hidden", 10**12), ["hidden=1000000000000", "memory", "at most"]),
        (lambda m: m["learner"].__setitem__("gamma", 2.0), ["learner", "gamma=2.0"]),
    ],
)
def test_a_damaged_model_file_is_refused_in_one_line(maps, run, tmp_path, capsys, edit, words):
    _, path = maps
    model = _edited(run / "best.pt", tmp_path / "model.pt", edit)
    out = tmp_path / "sim"
    argv = ["simulate", "--checkpoint", str(model), "--scenario", str(path), "--out", str(out)]
    assert main(argv) == 2
    one_line(capsys, "model.pt", *words)
    assert not out.exists()
    fresh = tmp_path / "fresh"  # the same file as train.init_from
    argv = ["train", "--preset", "tiny", "--quiet", "--out", str(fresh), "--set", f"train.init_from={str(model)!r}"]
    assert main([*argv, "--set", f"train.dataset={str(path)!r}"]) == 2
    one_line(capsys, "model.pt", *words)
    assert not fresh.exists()


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda c: c.pop("learner"), ["no 'learner'"]),
        (lambda c: c["learner"].pop("optimizer"), ["learner has no 'optimizer'"]),
        (lambda c: c["learner"].__setitem__("n_updates", -3), ["n_updates=-3"]),
        (lambda c: c["learner"]["optimizer"].pop("state"), ["learner", "'state'"]),
        (lambda c: c["learner"]["online"].pop("head_w"), ["learner", "head_w"]),
        (lambda c: c["loop"].pop("rng"), ["loop state has no 'rng'"]),
        (lambda c: c["replay"].pop("obs"), ["replay buffer has no 'obs'"]),
        (lambda c: c["config"].pop("train"), ["config has no 'train' table"]),
    ],
)
def test_a_run_checkpoint_with_a_part_missing_is_refused_and_left_as_it_was(run, tmp_path, capsys, edit, words):
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(run, folder)
    _edited(run / "checkpoint.pt", folder / "checkpoint.pt", edit)
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert main(["train", "--resume", "--quiet", "--out", str(folder), "--set", "train.episodes=12"]) == 2
    one_line(capsys, *words)
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()} == before
