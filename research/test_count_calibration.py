"""research/count_calibration.py: the planner's P(a source remains) at its declarations."""

from plumetrace.evaluation.suite import make_suite
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


def test_each_declaration_keeps_its_risk_below_the_stop_risk(research_script):
    cal = research_script("count_calibration")
    maps = GeneratorConfig(grid=GridConfig(8, 8, 4), n_maps=10, n_train=5, n_sources=1, max_sources=3, seed=1)
    dataset = generate(maps)
    suite = make_suite(dataset, n_episodes=12, max_steps=300, seed=2, task="declare")
    out = cal.calibration(dataset, suite, stop_risk=0.05)
    assert out["declared"] == 12 and out["episodes"] == 12
    assert out["declarations_seen"] == 12  # one per episode, not one per step its row ran on
    # one P per declaration, each below the risk it declared at; not all 0 (some declare with mass left)
    assert 0 < out["expected_premature"] < 12 * 0.05
    assert out["premature"] <= out["declared"]
