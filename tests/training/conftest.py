import pytest

from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save


@pytest.fixture(scope="session")
def tiny_maps(tmp_path_factory):
    """A 4 x 4 x 1 grid, one source, 2 maps (1 train, 1 test), as a dataset file."""
    ds = generate(GeneratorConfig(grid=GridConfig(4, 4, 1), n_sources=1, n_maps=2, n_train=1, seed=3))
    return str(save(ds, tmp_path_factory.mktemp("maps") / "tiny.npz"))
