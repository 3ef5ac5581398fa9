"""Tables of evaluation results: on screen, and as JSON, CSV and Markdown files.

A result file (``<policy>.json``) holds the KPIs of one policy on one suite plus what it ran on;
``compare`` lays several of them side by side as the paper's Table 2 (metrics as rows, policies
as columns). These functions read and write files only; they never run anything.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
from pathlib import Path

from plumetrace.errors import check
from plumetrace.files import read_json

RESULT_FORMAT = "plumetrace-result"
RESULT_VERSION = 1

ROWS = (  # (key, label, format) in the paper's Table 2 order, then ours
    ("eval/success_rate", "Success Rate", "pct"),
    ("eval/success_ci", "Success 95% CI (Wilson)", "ci"),
    ("eval/steps_success_mean", "Avg Epochs (successful episodes)", "f2"),
    ("eval/steps_mean", "Avg Epochs (all, failures at cap)", "f2"),
    ("eval/reward_mean", "Avg Reward", "f2"),
    ("eval/oracle_ratio", "Steps / oracle steps", "f2"),
    ("eval/oracle_ratio_success", "Steps / oracle steps (successful)", "f2"),
    ("eval/found_mean", "Sources found (mean)", "f2"),
    ("eval/visited_share", "Cells visited", "pct"),
    ("eval/collisions_mean", "Collisions (pairs, mean)", "f2"),
    ("eval/moves_mean", "Moves (energy, mean)", "f2"),
    ("eval/alive_mean", "Drones alive at end (mean)", "f2"),
    ("eval/episodes_per_s", "Episodes / s", "f0"),
)
HIDDEN_ROWS = (  # the hidden-count task's KPIs (docs/hidden-count.md), shown only for its results
    ("eval/declare_steps_mean", "Steps to declaration (declared)", "f2"),
    ("eval/missed_mean", "Sources missed at declaration (mean)", "f2"),
    ("eval/premature_rate", "Premature declarations", "pct"),
    ("eval/premature_ci", "Premature 95% CI (Wilson)", "pci"),
    ("eval/undeclared_rate", "Undeclared (cap reached)", "pct"),
)


def machine() -> str:
    """A short description of the machine, for result files and benchmark notes."""
    return f"{platform.machine()} {platform.system()}, {os.cpu_count()} CPU cores, Python {platform.python_version()}"


def result_record(name: str, metrics: dict, meta: dict) -> dict:
    """The JSON document of one evaluation."""
    return {"format": RESULT_FORMAT, "version": RESULT_VERSION, "policy": name, **meta, "metrics": metrics}


def result_file(out_dir: str | Path, name: str) -> Path:
    """Where write_result puts the JSON document of the result ``name``."""
    return Path(out_dir) / f"{_safe(name)}.json"


def write_result(out_dir: str | Path, record: dict, episodes=None) -> dict[str, Path]:
    """Write ``<policy>.json``, ``.csv`` (one row), ``.md`` and, given results, ``_episodes.csv``,
    as one set (files.write_text_set: the JSON is renamed last, and an older set's
    ``_episodes.csv`` is removed when this one has none)."""
    from plumetrace.files import write_text_set

    json_path = result_file(out_dir, record["policy"])
    stem = json_path.name.removesuffix(".json")
    paths = {"json": json_path, "csv": json_path.with_name(f"{stem}.csv"), "md": json_path.with_name(f"{stem}.md")}
    texts = {
        paths["json"]: json.dumps(record, indent=2, sort_keys=False) + "\n",
        paths["csv"]: summary_csv([record]),
        paths["md"]: compare_markdown([record]),
    }
    stale = []
    episodes_path = json_path.with_name(f"{stem}_episodes.csv")
    if episodes is not None:
        paths["episodes"] = episodes_path
        texts[episodes_path] = episodes_csv(episodes)
    else:
        stale.append(episodes_path)
    write_text_set(texts, remove=stale)
    return paths


def read_result(path: str | Path) -> dict:
    """Read a result file, refusing anything else with a one-line message."""
    path = Path(path)
    record = read_json(path, "result file")
    check(
        isinstance(record, dict) and record.get("format") == RESULT_FORMAT and "metrics" in record,
        f"file {str(path)!r} is not a plumetrace evaluation result",
    )
    check(
        record.get("version") == RESULT_VERSION,
        f"result file {str(path)!r} has version {record.get('version')!r}; this plumetrace reads {RESULT_VERSION}",
    )
    metrics = record["metrics"]
    check(
        isinstance(metrics, dict),
        f"result file {str(path)!r} is damaged: its metrics are {type(metrics).__name__}, not a table",
    )
    check(isinstance(record.get("policy"), str), f"result file {str(path)!r} is damaged: no policy name")
    for key, value in metrics.items():
        check(
            value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)),
            f"result file {str(path)!r} is damaged: metric {key!r} = {value!r} is not a number or null",
        )
    return record


def _cell(metrics: dict, key: str, fmt: str) -> str:
    if fmt in ("ci", "pci"):
        name = "success" if fmt == "ci" else "premature"
        low, high = metrics.get(f"eval/{name}_ci_low"), metrics.get(f"eval/{name}_ci_high")
        return "-" if low is None else f"[{100 * low:.2f}, {100 * high:.2f}]%"
    value = metrics.get(key)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return {"pct": f"{100 * value:.2f}%", "f2": f"{value:.2f}", "f0": f"{value:,.0f}"}[fmt]


def _grid(records: list[dict]) -> tuple[list[str], list[list[str]]]:
    header = ["Metric"] + [r["policy"] for r in records]
    hidden = any(r["metrics"].get("eval/undeclared_rate") is not None for r in records)
    shown = ROWS + HIDDEN_ROWS if hidden else ROWS
    rows = [[label] + [_cell(r["metrics"], key, fmt) for r in records] for key, label, fmt in shown]
    return header, rows


def compare_markdown(records: list[dict]) -> str:
    """Metrics as rows, policies as columns (the paper's Table 2 layout), plus the protocol line."""
    header, rows = _grid(records)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * len(records)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n\n" + _protocol(records, bullet="- ") + "\n"


def screen_table(records: list[dict]) -> str:
    """A plain aligned table for the terminal."""
    header, rows = _grid(records)
    table = [header] + rows
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]

    def fmt(row):
        return "  ".join(c.ljust(widths[0]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(row))

    lines = [fmt(header), "  ".join("-" * w for w in widths)] + [fmt(r) for r in rows]
    return "\n".join(lines) + "\n" + _protocol(records)


PROTOCOL_KEYS = (
    "suite",
    "episodes",
    "n_agents",
    "n_sources",
    "max_steps",
    "sensor",
    "faults",
    "plume",
    "task",
    "machine",
)
"""What a protocol line states about the run behind a result; results that agree on all of them share a line."""


def _protocol_fields(record: dict) -> tuple[str, ...]:
    defaults = {"faults": "none", "plume": "steady", "task": "paper"}  # unrecorded when off (evaluation.records)
    return tuple(str(record.get(key, defaults.get(key, "?"))) for key in PROTOCOL_KEYS)


def _protocol_text(fields: tuple[str, ...]) -> str:
    suite, episodes, agents, sources, cap, sensor, faults, plume, task, where = fields
    moving = "" if plume == "steady" else f", plume {plume}"
    moving += "" if task == "paper" else f", task {task} (count hidden)"
    return (
        f"Suite {suite}: {episodes} episodes, N={agents} agents, M={sources} sources, cap {cap} steps, "
        f"sensor {sensor}, faults {faults}{moving}; machine: {where}."
    )


def _protocol_groups(records: list[dict]) -> list[tuple[tuple[str, ...], list[str]]]:
    """The distinct protocols of ``records`` in first-seen order, each with the policies that ran it."""
    groups: dict[tuple[str, ...], list[str]] = {}
    for r in records:
        groups.setdefault(_protocol_fields(r), []).append(str(r.get("policy", "?")))
    return list(groups.items())


def _protocol(records: list[dict], bullet: str = "") -> str:
    """One protocol line when every result shares its protocol; otherwise one line per distinct
    protocol naming its policies, and a warning when the suites themselves differ (the machine
    alone only changes Episodes / s)."""
    groups = _protocol_groups(records)
    if len(groups) <= 1:
        return _protocol_text(groups[0][0]) if groups else "Suite ?: no results."
    lines = [f"{bullet}{', '.join(names)}: {_protocol_text(fields)}" for fields, names in groups]
    if len({fields[:-1] for fields, _ in groups}) > 1:
        note = "WARNING: results come from different suites and are not comparable."
    else:
        note = "Note: the results ran on different machines; Episodes / s is not comparable."
    return "\n".join(lines) + ("\n\n" if bullet else "\n") + note  # Markdown: the note is no list item


def summary_csv(records: list[dict]) -> str:
    """One row per result: the policy, the suite and every metric."""
    keys = list(dict.fromkeys(k for r in records for k in r["metrics"]))
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["policy", "suite"] + keys)
    for r in records:
        writer.writerow(
            [r["policy"], r.get("suite", "")] + ["" if r["metrics"].get(k) is None else r["metrics"][k] for k in keys]
        )
    return buf.getvalue()


def episodes_csv(results) -> str:
    """One row per episode of an EpisodeResults (a declare-task run adds ``declared`` and the
    episode's true count ``n_sources``)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    faults = [k for k in ("collisions", "moves", "alive") if getattr(results, k, None) is not None]
    declare = getattr(results, "declared", None) is not None and getattr(results, "source_counts", None) is not None
    hidden = ["declared", "n_sources"] if declare else []
    writer.writerow(
        ["episode", "map_id", "success", "steps", "reward", "found", "visited_share", "oracle_steps", *faults, *hidden]
    )
    for i in range(results.n_episodes):
        writer.writerow(
            [
                i,
                int(results.map_ids[i]),
                int(results.success[i]),
                int(results.steps[i]),
                f"{results.reward[i]:g}",
                int(results.found[i]),
                f"{results.visited_share[i]:.6f}",
                int(results.oracle_steps[i]),
                *(int(getattr(results, k)[i]) for k in faults),
                *((int(results.declared[i]), int(results.source_counts[i])) if declare else ()),
            ]
        )
    return buf.getvalue()


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name)) or "policy"
