"""benchmarks/bayes_support.py: the spread of the belief (cells holding a share of its mass)."""

import numpy as np


def test_credible_cells_counts_the_smallest_set_holding_the_mass(benchmark_script):
    bs = benchmark_script("bayes_support")
    posterior = np.array([[0.5, 0.3, 0.1, 0.1], [0.25, 0.25, 0.25, 0.25], [0.0, 1.0, 0.0, 0.0]])
    assert bs.credible_cells(posterior, 0.9).tolist() == [3, 4, 1]
    assert bs.credible_cells(2 * posterior, 0.5).tolist() == [1, 2, 1]  # unnormalised rows too
