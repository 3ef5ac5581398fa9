"""The demo's evaluation steps on a small suite: searchers, the packaged model and the table."""

import json

from plumetrace.cli import demo
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.pretrained import pretrained_model
from plumetrace.scenarios import GeneratorConfig, generate


def test_demo_evaluates_searchers_and_the_packaged_model_into_one_table(tmp_path, capsys):
    dataset = generate(GeneratorConfig(n_maps=2, n_train=1))  # the packaged models' 16^3 grid
    suite = make_suite(dataset, n_episodes=4, max_steps=60, dataset_label="small")
    records = demo.evaluate_step(tmp_path, dataset, suite, ("greedy", "oracle"))
    records.append(demo.evaluate_model(tmp_path, dataset, suite, "addrqn (pretrained)", pretrained_model()))
    path = demo.compare_step(tmp_path, records)
    assert [r["policy"] for r in records] == ["greedy", "oracle", "addrqn (pretrained)"]
    assert json.loads((tmp_path / "eval" / "oracle.json").read_text())["metrics"]["eval/oracle_ratio"] == 1.0
    assert "| Metric | greedy | oracle | addrqn (pretrained) |" in path.read_text()
    assert "compare: 3 policies" in capsys.readouterr().out
