"""``plumetrace demo``: the main job, end to end (maps -> figures; later train -> evaluate -> report)."""

from __future__ import annotations

from pathlib import Path

from plumetrace.scenarios import GeneratorConfig, generate, save


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end into an output folder")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.set_defaults(run=run)


def run(args) -> int:
    out = Path(args.out)
    dataset = generate(GeneratorConfig())
    path = save(dataset, out / "maps" / "paper.npz")
    print(f"maps: {dataset.n_maps} maps -> {path}")
    return 0
