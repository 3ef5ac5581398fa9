"""Suite-wide test settings.

Hypothesis runs derandomized (the same examples every run) so CI is repeatable; set
HYPOTHESIS_PROFILE=explore for fresh random examples. Figures use the Agg backend.
"""

import os

import matplotlib
from hypothesis import HealthCheck, settings

matplotlib.use("Agg")

settings.register_profile("ci", derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
