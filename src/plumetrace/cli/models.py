"""``plumetrace models list``: the pretrained models shipped with the package, usable by name as
``--checkpoint NAME`` in evaluate and simulate."""

from __future__ import annotations

from plumetrace.cli.common import Parser


def register(sub) -> None:
    p = sub.add_parser("models", help="list the packaged pretrained models (usable as --checkpoint NAME)")
    models_sub = p.add_subparsers(dest="models_command", required=True, parser_class=Parser)
    listing = models_sub.add_parser("list", help="print each packaged model's name, what it is and its file")
    listing.set_defaults(run=run_list)


def run_list(args) -> int:
    from plumetrace.learning.pretrained import model_summary, models_folder, packaged_models

    models = packaged_models()
    if not models:
        print(f"no packaged models in {models_folder()}")
        return 0
    width = max(len(name) for name in models)
    for name, path in models.items():
        print(f"{name:<{width}}  {model_summary(path)}  ({path})")
    return 0
