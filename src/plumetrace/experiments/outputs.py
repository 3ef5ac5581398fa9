"""The files a table reproduction leaves in its sweep folder: results.json (every finished trial),
table.md (the paper's layout, with stored searcher columns when they ran on the same suite) and
learning_curves.png."""

from __future__ import annotations

import json
from pathlib import Path

from plumetrace.experiments.reproduce import Settings, results_document
from plumetrace.experiments.tables import learning_curves, stored_searchers, table_markdown
from plumetrace.files import write_text


def write_sweep_outputs(settings: Settings, records: list[dict], out: Path, searchers_glob: str) -> list[Path]:
    """Write results.json, and with any finished trial table.md and the learning curves, into
    ``out``; returns the paths written."""
    written = [out / "results.json"]
    write_text(written[0], json.dumps(results_document(settings, records), indent=2) + "\n")
    if not records:
        return written
    suites = sorted({r["suite"] for r in records})
    same_suite = settings.table == "table2" and len(suites) == 1
    searchers = stored_searchers(searchers_glob, suites[0]) if same_suite else []
    written.append(out / "table.md")
    write_text(written[-1], table_markdown(settings.to_dict(), records, searchers))
    figure = learning_curves(settings.table, records, out / "trials", out / "learning_curves.png")
    if figure:
        written.append(figure)
    return written
