"""Maps and datasets: generation (the paper's Experimental Design), storage, splits."""

from plumetrace.scenarios.dataset import MapDataset, default_dataset, from_sources, generate, load, save
from plumetrace.scenarios.generate import GeneratorConfig, GridConfig

__all__ = ["GeneratorConfig", "GridConfig", "MapDataset", "default_dataset", "from_sources", "generate", "load", "save"]
