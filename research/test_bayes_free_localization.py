"""research/bayes_footprints.py: the planner's paths scored with localization at no cost."""

from types import SimpleNamespace

import numpy as np

from plumetrace.physics import Source
from plumetrace.scenarios import from_sources


def test_free_localization_scores_the_planners_paths_as_the_sweep_estimate_does(research_script):
    fp = research_script("bayes_footprints")
    # two sources in the last downwind plane: their plumes never enter the grid, so each shows
    # only at its own cell
    dataset = from_sources(
        [
            Source(x=15, y=2, height=6, emission_rate=10, wind_speed=4, stability="D"),
            Source(x=15, y=4, height=6, emission_rate=10, wind_speed=4, stability="D"),
        ]
    )
    walk = np.array([[[15, 1, 6]], [[15, 2, 6]], [[15, 3, 6]], [[15, 4, 6]]])  # (T + 1, N = 1, 3)
    lost = np.array([[[0, 0, 0]], [[1, 0, 0]]])
    res = SimpleNamespace(
        paths=[walk, lost], map_ids=np.array([0, 0]), success=np.array([True, False]), steps=np.array([3, 1000])
    )
    for sensor in ("paper", "realistic"):
        # found at steps 1 and 3, on the cells themselves: nothing to locate; the failure is left out
        assert fp.free_localization(dataset, res, sensor) == {"read": 3.0, "positive": 3.0, "found": 3.0}
