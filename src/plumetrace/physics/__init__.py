"""Gaussian plume physics: dispersion coefficients and concentration fields. No RL here."""

from plumetrace.physics.dispersion import SCHEMES, STABILITY_CLASSES, sigmas
from plumetrace.physics.plume import Source, concentration, single_plume

__all__ = ["SCHEMES", "STABILITY_CLASSES", "Source", "concentration", "sigmas", "single_plume"]
