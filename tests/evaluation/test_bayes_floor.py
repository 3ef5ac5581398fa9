"""benchmarks/bayes_floor.py: the realistic sensor's floor and the planner's two estimates of it."""

import numpy as np


def test_the_smallest_reading_lies_above_the_floor_and_the_confirmed_sources_estimate_is_tighter(benchmark_script):
    from plumetrace.evaluation.runner import suite_task
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayes import BayesPolicy
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    bf = benchmark_script("bayes_floor")
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=8, max_steps=150, seed=3, sensor="realistic")
    gaps, maps = bf.floor_gaps(BayesPolicy(suite_task(suite, dataset), sensor="realistic"), suite, dataset)
    assert len(gaps) > 0 and np.isfinite(gaps).all() and set(maps) <= set(suite.map_ids)
    assert (gaps[:, 0] >= 0).all()  # every positive reading is at or above the floor
    assert np.median(gaps[:, 1]) < np.median(gaps[:, 0])  # from the confirmed sources: closer to it
