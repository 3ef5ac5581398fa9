"""benchmarks/faults_table.py: the policies x profiles table from result files."""

import json

import pytest


def _result(root, profile, policy, success, suite="s1"):
    folder = root / profile
    folder.mkdir(parents=True, exist_ok=True)
    doc = {
        "suite": suite,
        "n_agents": 2,
        "max_steps": 1000,
        "metrics": {"eval/episodes": 10, "eval/success_rate": success},
    }
    (folder / f"{policy}.json").write_text(json.dumps(doc))


def test_the_table_has_a_row_per_profile_and_a_dash_where_a_result_is_missing(tmp_path, capsys, benchmark_script):
    _result(tmp_path, "none", "greedy", 0.8)
    _result(tmp_path, "none", "oracle", 1.0)
    _result(tmp_path, "failures", "greedy", 0.6, suite="s2")
    assert benchmark_script("faults_table").main(["--root", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| profile | greedy | oracle |"
    assert lines[2] == "| none | 80.0 % | 100.0 % |" and lines[3] == "| failures | 60.0 % | - |"


def test_results_of_one_profile_from_two_suites_are_refused(tmp_path, benchmark_script):
    _result(tmp_path, "none", "greedy", 0.8, suite="a")
    _result(tmp_path, "none", "oracle", 1.0, suite="b")
    with pytest.raises(SystemExit, match="2 suites"):
        benchmark_script("faults_table").main(["--root", str(tmp_path)])
