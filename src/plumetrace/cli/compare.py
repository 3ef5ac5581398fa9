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
    p.add_argument(
        "results",
        nargs="+",
        metavar="FILE",
        help="result files (<name>.json) from `plumetrace evaluate`; with --html also training run folders "
        "(or their metrics.csv), drawn as learning curves",
    )
    p.add_argument("--out", metavar="FILE", help="also write the table as Markdown to this FILE")
    p.add_argument(
        "--html",
        metavar="FILE",
        help="also write the results view to FILE (.html, one offline page: the table, success with its "
        "interval, steps per episode, learning curves; the [view] extra; docs/view.md)",
    )
    p.set_defaults(run=run)


def _is_run(path: str) -> bool:
    p = Path(path)
    return (p.is_dir() and (p / "metrics.csv").is_file()) or p.name == "metrics.csv"


def run(args) -> int:
    from plumetrace.errors import check
    from plumetrace.files import write_text
    from plumetrace.reports.tables import compare_markdown, read_result, screen_table

    runs = [p for p in args.results if _is_run(p)]
    check(not runs or args.html, f"{runs[0] if runs else ''!r} is a training run: runs are drawn only with --html")
    if args.html:
        from plumetrace.cli.view import check_html_out

        check_html_out("compare --html", args.html)
    files = [p for p in args.results if p not in runs]
    check(files, "compare needs at least one result file (<name>.json)")
    records = [read_result(p) for p in files]
    print(screen_table(records))
    if args.out:
        write_text(Path(args.out), compare_markdown(records))
        print(f"table -> {args.out}")
    if args.html:
        from plumetrace.reports.view import describe
        from plumetrace.reports.view_results import episodes_beside, run_metrics, write_results_view

        curves = dict(run_metrics(p) for p in runs)
        page = write_results_view(args.html, records, [episodes_beside(p) for p in files], curves)
        print(f"view: {describe(page)}")
    return 0
