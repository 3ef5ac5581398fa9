"""Policies x fault profiles: one markdown table of a metric from stored result files.

    .venv/bin/python benchmarks/faults_table.py                       # success, benchmarks/results/faults
    .venv/bin/python benchmarks/faults_table.py --metric eval/steps_mean

Reads ``ROOT/<profile>/<policy>.json`` (written by ``plumetrace evaluate --out ROOT/<profile>``);
a policy without a result for a profile gets "-". Every result of one profile must come from the
same suite, or the table would compare different episodes: that is refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

PROFILES = ("none", "failures", "blackouts", "battery", "harsh")


def load(root: Path) -> dict[str, dict[str, dict]]:
    """{profile: {policy: result document}} for the profiles present under ``root``."""
    table = {}
    for profile in PROFILES:
        folder = root / profile
        if folder.is_dir():
            table[profile] = {path.stem: json.loads(path.read_text()) for path in sorted(folder.glob("*.json"))}
    return table


def markdown(table: dict[str, dict[str, dict]], metric: str) -> str:
    policies = sorted({name for results in table.values() for name in results})
    percent = metric == "eval/success_rate"
    lines = ["| profile | " + " | ".join(policies) + " |", "|---|" + "---:|" * len(policies)]
    for profile, results in table.items():
        suites = {doc["suite"] for doc in results.values()}
        if len(suites) > 1:
            raise SystemExit(
                f"faults_table: the results of profile {profile!r} come from {len(suites)} suites "
                f"({', '.join(sorted(suites))}); rerun them on one"
            )
        cells = []
        for name in policies:
            value = results.get(name, {}).get("metrics", {}).get(metric)
            cells.append("-" if value is None else f"{100 * value:.1f} %" if percent else f"{value:.2f}")
        lines.append(f"| {profile} | " + " | ".join(cells) + " |")
    one_each = {profile: next(iter(results.values())) for profile, results in table.items() if results}
    first = next(iter(one_each.values()), {})
    suites = ", ".join(f"{profile} {doc['suite']}" for profile, doc in one_each.items())
    episodes = first.get("metrics", {}).get("eval/episodes", "?")
    lines += [
        "",
        f"{metric}; {first.get('n_agents', '?')} drones, {episodes} episodes per profile, "
        f"cap {first.get('max_steps', '?')}; suites {suites}.",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="benchmarks/results/faults", help="folder of <profile>/<policy>.json")
    parser.add_argument("--metric", default="eval/success_rate", help="a metric of the result files")
    args = parser.parse_args(argv)
    table = load(Path(args.root))
    if not table:
        print(f"faults_table: no <profile>/*.json under {args.root!r}", file=sys.stderr)
        return 2
    print(markdown(table, args.metric))
    return 0


if __name__ == "__main__":
    sys.exit(main())
