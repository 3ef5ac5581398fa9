"""benchmarks/bayes_eval.py: a suite file's first episodes, with their fault draws."""

import numpy as np


def test_a_suite_files_first_episodes_keep_their_fault_draws(benchmark_script, tmp_path):
    from plumetrace.evaluation.suite import make_suite, save_suite
    from plumetrace.scenarios import default_dataset

    ev = benchmark_script("bayes_eval")
    full = make_suite(default_dataset(), n_episodes=5, seed=2, faults="harsh")
    save_suite(full, tmp_path / "suite.json")
    suite, dataset = ev.suite_and_dataset(str(tmp_path / "suite.json"), None, 3)
    assert suite.n_episodes == 3 and dataset.checksum() == full.dataset_checksum
    for key in ("map_ids", "starts", "noise_seeds", "fail_steps"):
        assert np.array_equal(getattr(suite, key), getattr(full, key)[:3]), key
    assert ev.suite_and_dataset(str(tmp_path / "suite.json"), None, 10)[0].n_episodes == 5
