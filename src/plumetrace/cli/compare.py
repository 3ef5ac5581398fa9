"""``plumetrace compare``: several results side by side (the paper's Table 2 layout)."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="put several results side by side (the paper's Table 2 layout)",
        description="Put several results side by side (the paper's Table 2 layout). Below the table, "
        "one protocol line states the suite (episodes, agents, sources, step cap, sensor model, faults, "
        "machine); results that differ in any of these get one line each, naming the policies it covers.",
    )
    p.add_argument("results", nargs="+", metavar="FILE", help="result files (<name>.json) from `plumetrace evaluate`")
    p.add_argument("--out", metavar="FILE", help="also write the table as Markdown to this FILE")
    p.set_defaults(run=run)


def run(args) -> int:
    from plumetrace.files import write_text
    from plumetrace.reports.tables import compare_markdown, read_result, screen_table

    records = [read_result(p) for p in args.results]
    print(screen_table(records))
    if args.out:
        write_text(Path(args.out), compare_markdown(records))
        print(f"table -> {args.out}")
    return 0
