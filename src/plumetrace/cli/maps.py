"""``plumetrace maps ...``: generate a dataset, show a map (Fig. 1), list a dataset.

    plumetrace maps generate [--out FILE] [--seed N] [--n-maps N] [--n-train N] [--sources M|LO-HI]
                             [--grid NX NY NZ] [--cell-size DX] [--scheme S]
                             [--wind-direction DEG] [--config PRESET_OR_TOML]
    plumetrace maps show --dataset FILE --map ID [--height Z] [--out PNG]
    plumetrace maps info --dataset FILE

FILE is a map dataset (.npz) or a scenario file (.toml or .json, read as `simulate --scenario`
reads it: one map, id 0).

Settings come from the defaults (the paper's 40-map, 20/20 dataset), then the ``[maps]`` table
of --config, then the flags.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from plumetrace.cli.common import Parser
from plumetrace.physics.dispersion import SCHEMES

DEFAULT_OUT = "maps/paper.npz"
SCENARIO_SUFFIXES = (".toml", ".json")
DATASET_HELP = "map dataset file (.npz) or scenario file (.toml/.json, as simulate --scenario reads)"


def register(sub) -> None:
    p = sub.add_parser(
        "maps",
        help="generate and inspect map datasets",
        description="Generate and inspect map datasets (the paper's Experimental Design).",
    )
    maps_sub = p.add_subparsers(dest="maps_command", required=True, parser_class=Parser)
    _register_generate(maps_sub)
    s = maps_sub.add_parser(
        "show",
        help="render the paper's Fig. 1 for one map to PNG",
        description="Render Fig. 1 of the paper for one map: (a) a 3-D scatter of the "
        "plume coloured by log10 concentration, (b) a contour plot at a height.",
    )
    s.add_argument("--dataset", required=True, metavar="FILE", help=DATASET_HELP)
    s.add_argument("--map", type=int, default=0, dest="map_id", help="map id (0..n_maps-1; default 0)")
    s.add_argument(
        "--height",
        type=float,
        help="height of the contour plot in metres (nearest grid layer; default: the first source's height)",
    )
    s.add_argument(
        "--decades", type=float, default=8.0, help="decades of concentration below the peak to show (default 8)"
    )
    s.add_argument("--out", metavar="FILE", help="PNG FILE to write (default: map<ID>.png)")
    s.set_defaults(run=run_show)
    i = maps_sub.add_parser(
        "info",
        help="print a table of a dataset's maps and their sources",
        description="Print the generator settings and a table of every map's sources.",
    )
    i.add_argument("--dataset", required=True, metavar="FILE", help=DATASET_HELP)
    i.set_defaults(run=run_info)


def _register_generate(maps_sub) -> None:
    g = maps_sub.add_parser(
        "generate",
        help="generate a seeded map dataset (default: the paper's 40 maps)",
        description="Generate a map dataset. Defaults reproduce the paper's 40 maps "
        "(20 train / 20 test) on a 16x16x16 grid with 2 sources each.",
    )
    g.add_argument(
        "--out",
        metavar="FILE",
        help=f"dataset FILE to write (default: {DEFAULT_OUT} for the paper's settings, "
        "maps/<config name>.npz with --config, else maps/custom.npz: other settings never "
        f"overwrite {DEFAULT_OUT})",
    )
    g.add_argument(
        "--config", help="TOML file or preset name whose [maps] table sets the defaults (e.g. maps_paper, maps_small)"
    )
    g.add_argument("--seed", type=int, help="root seed (default 0): the same seed gives the same maps")
    g.add_argument("--n-maps", type=int, help="number of maps (default 40)")
    g.add_argument("--n-train", type=int, help="maps in the train split (default: half of --n-maps)")
    g.add_argument(
        "--sources",
        type=source_range,
        metavar="M|LO-HI",
        help="sources M per map (default 2), or a range LO-HI: each map draws its count uniformly from it "
        "(docs/hidden-count.md)",
    )
    g.add_argument("--grid", type=int, nargs=3, metavar=("NX", "NY", "NZ"), help="cells per axis (default 16 16 16)")
    g.add_argument("--cell-size", type=float, help="cell edge in metres (default 1)")
    g.add_argument("--scheme", choices=SCHEMES, help="sigma scheme (default briggs_rural)")
    g.add_argument("--wind-direction", type=float, help="heading the wind blows towards, degrees from +x (default 0)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(run=run_generate)


def source_range(text: str) -> tuple[int, int]:
    """``--sources``: "M" (every map has M sources) or "LO-HI" (each map draws its count)."""
    lo, sep, hi = text.partition("-")
    try:
        low, high = int(lo), int(hi if sep else lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a count M or a range LO-HI (e.g. 2 or 1-4)") from None
    if low > high:
        raise argparse.ArgumentTypeError(f"{text!r}: the range's low end {low} exceeds its high end {high}")
    return low, high


def config_from_args(args: argparse.Namespace):
    """The GeneratorConfig of defaults < --config [maps] table < flags."""
    from plumetrace.config import load_preset, section
    from plumetrace.scenarios.generate import generator_config_from_dict

    data = section(load_preset(args.config), "maps") if args.config else {}
    flags = {
        "seed": args.seed,
        "n_maps": args.n_maps,
        "n_train": args.n_train,
        "n_sources": None if args.sources is None else args.sources[0],
        "scheme": args.scheme,
        "wind_direction": args.wind_direction,
    }
    if args.n_maps is not None and args.n_train is None:
        data.pop("n_train", None)  # a new map count gets the paper's 50/50 split unless told
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.sources is not None:  # a count on the command line replaces a preset's range
        data.pop("max_sources", None)
        if args.sources[1] > args.sources[0]:
            data["max_sources"] = args.sources[1]
    grid = dict(data.get("grid", {}))
    if args.grid is not None:
        grid.update(zip(("nx", "ny", "nz"), args.grid))
    if args.cell_size is not None:
        grid["cell_size"] = args.cell_size
    if grid:
        data["grid"] = grid
    return generator_config_from_dict(data)


def default_out(args: argparse.Namespace, config) -> str:
    """Where generate writes without --out: maps/paper.npz only for the paper's settings."""
    from plumetrace.scenarios.generate import GeneratorConfig

    if config == GeneratorConfig():
        return DEFAULT_OUT
    if args.config:
        return f"maps/{Path(args.config).stem}.npz"
    return "maps/custom.npz"


def run_generate(args: argparse.Namespace) -> int:
    from plumetrace.progress import progress_bar
    from plumetrace.scenarios.dataset import generate, save

    config = config_from_args(args)
    config.check_drawable()
    with progress_bar(config.n_maps, desc="maps", unit="map", enabled=not args.quiet) as bar:
        dataset = generate(config, progress=bar.update)
    path = save(dataset, args.out or default_out(args, config))
    print(
        f"wrote {dataset.n_maps} maps ({len(dataset.split_ids('train'))} train / "
        f"{len(dataset.split_ids('test'))} test, {config.grid.nx}x{config.grid.ny}x{config.grid.nz} grid, "
        f"{count_text(config)} sources each, seed {config.seed}) -> {path}"
    )
    return 0


def count_text(config) -> str:
    """ "2", or "1-4" when each map draws its count."""
    return f"{config.n_sources}-{config.max_sources}" if config.varying else str(config.n_sources)


def read_maps(path: str):
    """The maps of a --dataset FILE: a scenario file (by its suffix) through the reader
    ``simulate --scenario`` uses, anything else as a dataset file (so a damaged one is named so)."""
    if Path(path).suffix.lower() in SCENARIO_SUFFIXES:
        from plumetrace.scenarios.scenario_file import load_scenario

        return load_scenario(path)
    from plumetrace.scenarios.dataset import load

    return load(path)


def run_show(args: argparse.Namespace) -> int:
    from plumetrace.reports.maps import save_fig1

    dataset = read_maps(args.dataset)
    map_id = dataset.check_map_id(args.map_id)
    out = Path(args.out) if args.out else Path(f"map{map_id}.png")
    path = save_fig1(dataset, map_id, out, height=args.height, decades=args.decades)
    print(f"map {map_id} -> {path}")
    return 0


def run_info(args: argparse.Namespace) -> int:
    from plumetrace.reports.maps import info_table

    scenario = Path(args.dataset).suffix.lower() in SCENARIO_SUFFIXES
    print(info_table(read_maps(args.dataset), scenario=scenario))
    return 0
