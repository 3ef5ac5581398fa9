"""CLI: suite make -> evaluate -> compare, simulate, packaged models, and one-line exit-2 errors."""

import json

import pytest

from plumetrace.cli import main
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    data = save(generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2)), root / "maps.npz")
    suite = root / "suite.json"
    assert (
        main(["suite", "make", "--dataset", str(data), "--episodes", "20", "--max-steps", "200", "--out", str(suite)])
        == 0
    )
    (root / "broken.json").write_text('{"format": "plumetrace-suite", "vers')
    save(generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2, seed=9)), root / "other.npz")
    (root / "afile").write_text("x")
    return root, data, suite


def test_evaluate_and_compare(files, capsys):
    root, data, suite = files
    for name in ("random", "oracle"):
        assert main(["evaluate", "--policy", name, "--suite", str(suite), "--out", str(root / "res"), "--quiet"]) == 0
    record = json.loads((root / "res" / "oracle.json").read_text())
    assert record["metrics"]["eval/success_rate"] == 1.0 and record["metrics"]["eval/oracle_ratio"] == 1.0
    assert (root / "res" / "random_episodes.csv").read_text().count("\n") == 21
    assert (
        main(
            [
                "compare",
                str(root / "res" / "random.json"),
                str(root / "res" / "oracle.json"),
                "--out",
                str(root / "table.md"),
            ]
        )
        == 0
    )
    table = (root / "table.md").read_text()
    assert "| Metric | random | oracle |" in table and "Success Rate" in table
    assert "Steps / oracle steps" in capsys.readouterr().out


def test_simulate_writes_png_and_gif(files, tmp_path):
    _, data, _ = files
    assert (
        main(["simulate", "--policy", "oracle", "--scenario", str(data), "--max-steps", "50", "--out", str(tmp_path)])
        == 0
    )
    assert (tmp_path / "trajectory.png").stat().st_size > 0 and (tmp_path / "trajectory.gif").stat().st_size > 0
    assert json.loads((tmp_path / "episode.json").read_text())["success"] is True


@pytest.mark.parametrize(
    "argv,message",
    [
        (["evaluate", "--policy", "random", "--suite", "{root}/missing.json"], "does not exist"),
        (["evaluate", "--policy", "random", "--suite", "{root}/broken.json"], "damaged"),
        (
            ["evaluate", "--policy", "random", "--suite", "{suite}", "--dataset", "{root}/other.npz"],
            "suite was made for",
        ),
        (
            ["evaluate", "--policy", "random", "--suite", "{suite}", "--epsilon", "0.1"],
            "--epsilon applies to --checkpoint",
        ),
        (
            ["evaluate", "--checkpoint", "{suite}", "--suite", "{suite}", "--epsilon", "1.5"],
            "--epsilon 1.5 must be in [0, 1)",
        ),
        (
            ["evaluate", "--policy", "random", "--suite", "{suite}", "--novelty", "0.1"],
            "--novelty applies to --checkpoint",
        ),
        (
            ["evaluate", "--checkpoint", "{suite}", "--suite", "{suite}", "--novelty", "-1"],
            "--novelty -1.0 must be >= 0",
        ),
        (["compare", "{suite}"], "not a plumetrace evaluation result"),
        (["suite", "make", "--dataset", "{data}", "--episodes", "0", "--out", "{root}/x.json"], "episodes 0"),
    ],
)
def test_bad_input_exits_2_with_one_line(files, capsys, argv, message):
    root, data, suite = files
    argv = [a.format(root=root, data=data, suite=suite) for a in argv]
    assert main(argv + (["--quiet"] if argv[0] == "evaluate" else [])) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--policy", "random", "--suite", "{suite}", "--out", "{root}/afile"],
        ["simulate", "--policy", "random", "--scenario", "{data}", "--out", "{root}/afile"],
    ],
    ids=["evaluate", "simulate"],
)
def test_an_out_that_is_a_file_is_refused_before_any_episode(files, capsys, monkeypatch, argv):
    import plumetrace.evaluation.runner as runner
    import plumetrace.evaluation.simulate as simulate

    def no_episode(*args, **kwargs):
        pytest.fail("no episode may run before --out is checked")

    monkeypatch.setattr(runner, "run_suite", no_episode)
    monkeypatch.setattr(simulate, "simulate_episode", no_episode)
    root, data, suite = files
    assert main([a.format(root=root, data=data, suite=suite) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "afile" in err and "is a file" in err and len(err.splitlines()) == 1
    assert (root / "afile").read_text() == "x"


def test_compare_warns_when_suites_differ():
    from plumetrace.reports.tables import compare_markdown, result_record

    metrics = {"eval/success_rate": 0.5, "eval/success_ci_low": 0.4, "eval/success_ci_high": 0.6}
    a = result_record("a", metrics, {"suite": "s1", "episodes": 10})
    b = result_record("b", metrics, {"suite": "s2", "episodes": 10})
    assert "not comparable" in compare_markdown([a, b])
    assert "not comparable" not in compare_markdown([a, a])
    assert "| Success Rate | 50.00% | 50.00% |" in compare_markdown([a, b])


def test_compare_states_each_suite_with_its_sensor(files, capsys):
    root, data, suite = files
    other = root / "suite_ideal.json"
    argv = ["suite", "make", "--dataset", str(data), "--episodes", "7", "--max-steps", "60", "--sensor", "ideal"]
    assert main(argv + ["--out", str(other)]) == 0
    for name, where in (("random", suite), ("oracle", suite), ("greedy", other)):
        assert main(["evaluate", "--policy", name, "--suite", str(where), "--out", str(root / "mixed"), "--quiet"]) == 0
    results = [str(root / "mixed" / f"{name}.json") for name in ("random", "greedy", "oracle")]
    capsys.readouterr()
    assert main(["compare", *results, "--out", str(root / "mixed.md")]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if "Suite " in line]
    assert len(lines) == 2, out
    assert lines[0].startswith("random, oracle: Suite ") and "20 episodes" in lines[0] and "cap 200 steps" in lines[0]
    assert "sensor paper" in lines[0] and "faults none" in lines[0]
    assert lines[1].startswith("greedy: Suite ") and "7 episodes" in lines[1] and "cap 60 steps" in lines[1]
    assert "sensor ideal" in lines[1]
    assert "not comparable" in out
    table = (root / "mixed.md").read_text()
    assert "- random, oracle: Suite " in table and "- greedy: Suite " in table and "\n\nWARNING" in table
    assert main(["compare", results[0], results[2]]) == 0
    out = capsys.readouterr().out
    (line,) = [line for line in out.splitlines() if "Suite " in line]
    assert line.startswith("Suite ") and "20 episodes" in line and "sensor paper" in line
    assert "not comparable" not in out


def test_an_existing_result_is_kept_unless_forced(files, capsys):
    root, _, suite = files
    out = root / "kept"
    argv = ["evaluate", "--policy", "random", "--suite", str(suite), "--out", str(out), "--quiet"]
    assert main(argv) == 0
    (out / "random.json").write_text((out / "random.json").read_text().replace('"episodes": 20', '"episodes": 10000'))
    before = {p.name: p.read_text() for p in out.iterdir()}
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "random.json" in err and "--force" in err and "--name" in err
    assert {p.name: p.read_text() for p in out.iterdir()} == before, "nothing was touched"
    assert main(argv + ["--name", "random-again"]) == 0 and (out / "random-again.json").is_file()
    assert main(argv + ["--force"]) == 0
    assert '"episodes": 20' in (out / "random.json").read_text()


def test_a_packaged_model_is_found_by_name(tmp_path, capsys):
    from plumetrace.learning.pretrained import pretrained_model

    root = tmp_path
    data = save(generate(GeneratorConfig(n_maps=2, n_train=1)), root / "maps16.npz")  # the models' 16^3 grid
    suite = root / "suite16.json"
    assert (
        main(["suite", "make", "--dataset", str(data), "--episodes", "6", "--max-steps", "60", "--out", str(suite)])
        == 0
    )
    by_file = ["evaluate", "--checkpoint", str(pretrained_model("addrqn-fast-n2")), "--suite", str(suite), "--quiet"]
    by_name = ["evaluate", "--checkpoint", "addrqn-fast-n2", "--suite", str(suite), "--quiet"]
    assert main(by_file + ["--out", str(root / "by_file")]) == 0
    assert main(by_name + ["--out", str(root / "by_name")]) == 0
    episodes = "addrqn-fast-n2_episodes.csv"
    assert (root / "by_name" / episodes).read_text() == (root / "by_file" / episodes).read_text()
    capsys.readouterr()
    assert main(["evaluate", "--checkpoint", "addrqn-fast-n9", "--suite", str(suite), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'addrqn-fast-n9'" in err and "addrqn-fast-n2" in err


def test_models_list_names_every_packaged_model(capsys):
    from plumetrace.learning.pretrained import packaged_models

    assert main(["models", "list"]) == 0
    out = capsys.readouterr().out
    assert len(packaged_models()) >= 1
    for name, path in packaged_models().items():
        assert name in out and str(path) in out
    assert "ADDRQN, fast preset, N = 2" in out
