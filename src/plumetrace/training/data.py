"""The maps a run trains and validates on: the training split (optionally mirrored), fresh map
pools from the dataset's generator, and the validation suite. The test split is never used."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from plumetrace.errors import check
from plumetrace.evaluation.suite import Suite, make_suite
from plumetrace.scenarios.dataset import MapDataset, default_dataset, generate, load
from plumetrace.scenarios.generate import GeneratorConfig
from plumetrace.training.config import RunConfig


@dataclass(frozen=True)
class TrainingData:
    """The maps of one run."""

    dataset: MapDataset
    """The full dataset (its test split is only ever excluded)."""
    train: MapDataset
    """The maps training episodes run on (the training split minus the held-out maps, plus mirrors)."""
    val_ids: np.ndarray
    """Ids in ``dataset`` of the validation maps (training-split maps)."""


def training_data(config: RunConfig) -> TrainingData:
    """The dataset's training maps, minus ``val_holdout_maps`` kept for validation only, with
    mirrored copies when ``mirror_maps``; validation uses the held-out maps, or all training maps."""
    tc = config.train
    dataset = default_dataset() if tc.dataset == "default" else load(tc.dataset)
    train_ids = dataset.split_ids("train")
    check(
        len(train_ids) > tc.val_holdout_maps,
        f"train val_holdout_maps={tc.val_holdout_maps} leaves no training map of {len(train_ids)}",
    )
    val_ids = train_ids[len(train_ids) - tc.val_holdout_maps :] if tc.val_holdout_maps else train_ids
    train = dataset.subset(train_ids[: len(train_ids) - tc.val_holdout_maps])
    return TrainingData(dataset, with_mirrors(train) if tc.mirror_maps else train, val_ids)


def with_mirrors(ds: MapDataset) -> MapDataset:
    """The maps and their mirror images across the wind axis (y -> ny - 1 - y)."""
    cells = ds.cells.copy()
    cells[:, :, 1] = ds.grid.ny - 1 - cells[:, :, 1]
    config = GeneratorConfig.from_dict({**ds.config.to_dict(), "n_maps": 2 * ds.n_maps, "n_train": 0})
    cat = np.concatenate
    blocked = None if ds.blocked is None else cat([ds.blocked, ds.blocked[:, :, ::-1, :]])
    return MapDataset(
        config,
        cat([ds.fields, ds.fields[:, :, ::-1, :]]),
        cat([ds.cells, cells]),
        cat([ds.emission_rates] * 2),
        cat([ds.wind_speeds] * 2),
        cat([ds.stabilities] * 2),
        blocked,
    )


def fresh_maps(dataset: MapDataset, n_maps: int, seed: int) -> MapDataset:
    """``n_maps`` maps drawn from ``dataset``'s generator (grid, parameter grid, heading) with
    another seed, without any map equal to one of its test-split maps (cells and parameters)."""
    config = GeneratorConfig.from_dict(
        {**dataset.config.to_dict(), "n_maps": n_maps, "n_train": n_maps, "seed": int(seed)}
    )
    pool = generate(config)
    keep = np.ones(pool.n_maps, dtype=bool)
    for m in dataset.split_ids("test"):  # a clash is astronomically rare, but the test split is never trained on
        keep &= ~(
            (pool.cells == dataset.cells[m]).all(axis=(1, 2))
            & (pool.emission_rates == dataset.emission_rates[m]).all(1)
            & (pool.wind_speeds == dataset.wind_speeds[m]).all(1)
            & (pool.stabilities == dataset.stabilities[m]).all(1)
        )
    return pool if keep.all() else pool.subset(np.flatnonzero(keep))


def validation_suite(data: TrainingData, config: RunConfig) -> Suite:
    """A fixed suite of episodes on the validation maps, drawn by the evaluation's ``make_suite``
    (starts off no-fly cells, the training faults) from the run's seed; never the test split.

    make_suite draws from a split, so it draws on a dataset of the validation maps alone, whose
    map ids are then taken back to the full dataset's (the draws do not depend on the ids)."""
    tc = config.train
    maps = data.dataset.subset(data.val_ids)  # every map of a subset counts as a test map
    suite = make_suite(
        maps,
        n_episodes=tc.val_episodes,
        n_agents=tc.n_agents,
        max_steps=tc.val_max_steps,
        seed=config.seed,
        split="test",
        sensor=tc.sensor,
        dataset_label=tc.dataset,
        faults=tc.faults,
        puffs=tc.puffs(data.dataset),
        task=tc.task,
    )
    return replace(
        suite,
        map_ids=data.val_ids[suite.map_ids].astype(np.int64),
        split="train",
        dataset_checksum=data.dataset.checksum(),
    )
