"""The pretrained models shipped with the package, found by name.

A packaged model is a folder ``models/<name>/`` holding ``model.pt`` (with its config.toml and
README.md). A wheel ships them as ``plumetrace/models/<name>/``; in the source tree
``src/plumetrace/models`` is a link to the repository's ``models/``. Both are found with
importlib.resources, so an installed package and a checkout answer alike.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from plumetrace.errors import check

DEFAULT_MODEL = "addrqn-fast-n2"
"""The committed fast-preset ADDRQN model for N = 2 (models/addrqn-fast-n2/README.md)."""

MODEL_FILE = "model.pt"


def models_folder() -> Path:
    """The folder of the packaged models (it may not exist in a stripped install)."""
    return Path(str(resources.files("plumetrace").joinpath("models")))


def packaged_models() -> dict[str, Path]:
    """Every packaged model's name and model file, sorted by name."""
    folder = models_folder()
    if not folder.is_dir():
        return {}
    return {p.name: p / MODEL_FILE for p in sorted(folder.iterdir()) if (p / MODEL_FILE).is_file()}


def pretrained_model(name: str = DEFAULT_MODEL) -> Path:
    """The model file of the packaged model ``name``; unknown names list the installed ones."""
    models = packaged_models()
    check(
        name in models,
        f"pretrained model {name!r} is not installed (installed: "
        f"{', '.join(models) or 'none'}; looked in {str(models_folder())!r})",
    )
    return models[name]


def model_summary(path: Path) -> str:
    """The first heading of a packaged model's README.md (what it is), or '' without one."""
    readme = path.parent / "README.md"
    if not readme.is_file():
        return ""
    for line in readme.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return ""


def load_suite_policy(model_path, suite, dataset, rng, epsilon: float = 0.0, novelty: float = 0.0):
    """The policy of the model file ``model_path`` built for ``suite`` on ``dataset``, with ``rng``
    as its own random stream (drawn from only with ``epsilon`` > 0) and ``epsilon``/``novelty``
    as ``learning.policy.load_policy`` takes them."""
    from plumetrace.evaluation.runner import suite_task
    from plumetrace.learning.policy import load_policy

    return load_policy(Path(model_path), suite_task(suite, dataset), rng, epsilon=epsilon, novelty=novelty)
