"""DIR/table.md and DIR/learning_curves.png of a reproduced table, from trial records and run
folders only (nothing here trains or evaluates).

Each learner cell is the mean over seeds with its 95 % Student t interval (n - 1 degrees of
freedom; experiments.stats), the value of the best seed (highest test success, then fewest mean
steps: the paper's "best model") and the paper's number beside it.
"""

from __future__ import annotations

import glob
import math
from pathlib import Path

from plumetrace.experiments.stats import t_interval

# The paper's Table 2 (its own suite and machine; training time in days); it has no DQN column.
PAPER_TABLE2 = {
    "addrqn": {"success": 0.9597, "steps": 52.07, "reward": -28.07, "days": 3.16},
    "adrqn": {"success": 0.9866, "steps": 59.12, "reward": -35.12, "days": 4.02},
    "ddrqn": {"success": 0.7421, "steps": 86.92, "reward": -62.92, "days": 6.83},
    "drqn": {"success": 0.6269, "steps": 84.80, "reward": -60.80, "days": 5.35},
    "random": {"success": 0.080, "steps": 618.41, "reward": -594.41, "days": None},
}
# The paper's Table 3: ADDRQN by swarm size N.
PAPER_TABLE3 = {
    1: {"success": 0.9008, "steps": 74.78, "reward": -50.78, "days": 3.24},
    2: {"success": 0.9597, "steps": 52.06, "reward": -28.06, "days": 3.16},
    3: {"success": 0.9934, "steps": 44.63, "reward": -20.63, "days": 2.96},
    4: {"success": 0.9744, "steps": 50.19, "reward": -26.19, "days": 3.55},
    5: {"success": 0.9866, "steps": 47.54, "reward": -23.54, "days": 3.65},
}

ROWS = (  # (record key, label, format, paper key)
    ("eval/success_rate", "Success Rate", "pct", "success"),
    ("eval/steps_success_mean", "Avg Epochs (successful episodes)", "f2", "steps"),
    ("eval/steps_mean", "Avg Epochs (all, failures at cap)", "f2", None),
    ("eval/reward_mean", "Avg Reward", "f2", "reward"),
    ("eval/oracle_ratio", "Steps / oracle steps", "f2", None),
    ("eval/found_mean", "Sources found (mean)", "f2", None),
    ("eval/visited_share", "Cells visited", "pct", None),
    ("wall_s", "Training Time (s; paper: days)", "sec", "days"),
    ("updates", "Updates", "int", None),
    ("env_steps", "Env-steps", "int", None),
)


def columns(table: str, records: list[dict]) -> list[tuple[str, list[dict]]]:
    """(column label, its trials) in the paper's order: ADDRQN, ADRQN, DDRQN, DRQN, DQN for
    Table 2; N = 1..5 for Table 3."""
    if table == "table2":
        order = ("addrqn", "adrqn", "ddrqn", "drqn", "dqn")
        return [
            (a.upper(), [r for r in records if r["algo"] == a]) for a in order if any(r["algo"] == a for r in records)
        ]
    sizes = sorted({r["agents"] for r in records})
    return [(f"N = {n}", [r for r in records if r["agents"] == n]) for n in sizes]


def best_trial(trials: list[dict]) -> dict:
    """The best seed: highest test success rate, then fewest mean steps (all episodes)."""
    return min(
        trials, key=lambda r: (-(r.get("eval/success_rate") or 0.0), r.get("eval/steps_mean") or math.inf, r["seed"])
    )


def _number(value, fmt: str) -> str:
    if fmt == "pct":
        return f"{100 * value:.2f}"
    if fmt == "sec":
        return f"{value:,.1f}"
    if fmt == "int":
        return f"{value:,.0f}"
    return f"{value:.2f}"


def _fmt(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return _number(value, fmt) + ("%" if fmt == "pct" else "")


def _interval(low, high, fmt: str) -> str:
    if low is None:
        return ""
    return f" [{_number(low, fmt)}, {_number(high, fmt)}]"


def _paper(value, fmt: str) -> str:
    if value is None:
        return "-"
    return f"{100 * value:.2f}%" if fmt == "pct" else f"{value:.2f}"


BOUNDS = {
    "eval/success_rate": (0.0, 1.0),
    "eval/visited_share": (0.0, 1.0),
    "eval/found_mean": (0.0, math.inf),
    "eval/steps_success_mean": (0.0, math.inf),
    "eval/steps_mean": (0.0, math.inf),
    "eval/oracle_ratio": (0.0, math.inf),
    "wall_s": (0.0, math.inf),
    "updates": (0.0, math.inf),
    "env_steps": (0.0, math.inf),
}
"""The range a metric can take: its t interval is clipped to it in the table (said in the note)."""


def learner_cell(trials: list[dict], key: str, fmt: str, paper: dict | None, paper_key: str | None) -> str:
    mean, low, high = t_interval([r.get(key) for r in trials])
    if low is not None and key in BOUNDS:
        low, high = max(low, BOUNDS[key][0]), min(high, BOUNDS[key][1])
    best = best_trial(trials).get(key)
    text = f"{_fmt(mean, fmt)}{_interval(low, high, fmt)} · best {_fmt(best, fmt)}"
    if paper is not None and paper_key is not None:
        text += f" · paper {_paper(paper.get(paper_key), fmt)}"
    return text


def searcher_cell(record: dict, key: str, fmt: str, paper: dict | None, paper_key: str | None) -> str:
    m = record["metrics"]
    if key in ("wall_s", "updates", "env_steps"):
        text = "-"
    else:
        text = _fmt(m.get(key), fmt)
        if key == "eval/success_rate" and m.get("eval/success_ci_low") is not None:
            text += f" [{100 * m['eval/success_ci_low']:.2f}, {100 * m['eval/success_ci_high']:.2f}] (Wilson)"
    if paper is not None and paper_key is not None and paper.get(paper_key) is not None:
        text += f" · paper {_paper(paper[paper_key], fmt)}"
    return text


def stored_searchers(pattern: str | None, suite: str) -> list[dict]:
    """Stored searcher results (benchmarks/results/*.json) run on the suite with this fingerprint;
    learned models among them (not in the policy registry) are left out."""
    if not pattern:
        return []
    from plumetrace.errors import PlumetraceError
    from plumetrace.policies.registry import POLICIES
    from plumetrace.reports.tables import read_result

    found = []
    for path in sorted(glob.glob(pattern)):
        try:
            record = read_result(path)
        except PlumetraceError:
            continue
        if record.get("suite") == suite and record["policy"] in POLICIES:
            found.append(record)
    order = list(POLICIES)
    return sorted(found, key=lambda r: order.index(r["policy"]))


def table_markdown(settings: dict, records: list[dict], searchers: list[dict] = ()) -> str:
    """The paper's layout (metrics as rows, learners or swarm sizes as columns) and its note."""
    table = settings["table"]
    cols = columns(table, records)
    header = ["Metric"] + [label for label, _ in cols] + [r["policy"] for r in searchers]
    lines = [
        f"# {'Table 2: the learners' if table == 'table2' else 'Table 3: ADDRQN by swarm size'} "
        f"(preset {settings['preset']}, {settings['seeds']} seeds)",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|",
    ]
    paper_of = (
        (lambda label, trials: PAPER_TABLE2.get(trials[0]["algo"]))
        if table == "table2"
        else (lambda label, trials: PAPER_TABLE3.get(trials[0]["agents"]))
    )
    for key, label, fmt, paper_key in ROWS:
        cells = [learner_cell(trials, key, fmt, paper_of(lab, trials), paper_key) for lab, trials in cols]
        cells += [searcher_cell(r, key, fmt, PAPER_TABLE2.get(r["policy"]), paper_key) for r in searchers]
        lines.append("| " + " | ".join([label] + cells) + " |")
    lines.append(
        "| Seeds (best) | "
        + " | ".join([f"{len(trials)} (s{best_trial(trials)['seed']})" for _, trials in cols] + ["-"] * len(searchers))
        + " |"
    )
    lines += ["", note(settings, records, searchers)]
    return "\n".join(lines) + "\n"


def note(settings: dict, records: list[dict], searchers) -> str:
    suites = sorted({r["suite"] for r in records})
    first = records[0] if records else {}
    budget = settings.get("budget_s")
    updates = settings.get("budget_updates")
    budgets = (
        []
        if budget is None and updates is not None
        else ["the preset's wall-time budget" if budget is None else f"{budget:g} s"]
    )
    budgets += [] if updates is None else [f"{updates:,} updates"]
    text = (
        f"Each learner cell: the mean over seeds with its 95 % Student t interval over seeds "
        f"(mean ± t(0.975, n-1) · s/√n, clipped to the metric's possible range, e.g. 0-100 % for success; "
        f"none with one seed) · best = the value of the best seed (highest test "
        f"success, then fewest mean steps; the paper reports its best model) · paper = the paper's "
        f"Table {2 if settings['table'] == 'table2' else 3} (its own 10,000-episode suite and machine; its "
        f"'Avg Epochs' is our reading over successful episodes, docs/evaluation.md; its training time is in "
        f"days). Test suite{'s' if len(suites) > 1 else ''} {', '.join(suites)}: "
        f"{settings['test_episodes']} episodes from the test split, seed {0}, cap 1000 steps; dataset "
        f"{first.get('dataset', '?')}. Training: preset {settings['preset']}, "
        f"{' or '.join(budgets)} per trial"
        f"{', settings ' + ' '.join(settings['overrides']) if settings.get('overrides') else ''}; "
        f"machine {first.get('machine', '?')}."
    )
    if searchers:
        text += (
            " Searcher columns: one run each on the same suite (stored in benchmarks/results; their success "
            "interval is Wilson's over episodes)."
        )
    return text


# ----------------------------------------------------------------------------- the figure


def learning_curves(table: str, records: list[dict], trials_dir: Path, path: Path) -> Path | None:
    """Validation success against env-steps and against wall time, per column: the mean over
    seeds (each seed interpolated onto a common axis up to the shortest seed) with a min-max band.
    A preset that does not validate (tiny) shows the training episodes' success instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from plumetrace.files import atomic_write
    from plumetrace.reports.curves import read_metrics

    curves = {}
    use_val = True
    for label, trials in columns(table, records):
        runs = []
        for r in trials:
            file = trials_dir / r["name"] / "metrics.csv"
            if file.is_file():
                runs.append(read_metrics(file))
        curves[label] = runs
    if not any(curves.values()):
        return None
    if not any(
        any(not math.isnan(v) for v in run.get("val/success_rate", [])) for runs in curves.values() for run in runs
    ):
        use_val = False
    ykey = "val/success_rate" if use_val else "train/success"
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for (label, runs), color in zip(curves.items(), plt.rcParams["axes.prop_cycle"].by_key()["color"] * 3):
        for ax, xkey, scale in ((axes[0], "env_steps", 1.0), (axes[1], "wall_s", 1 / 60)):
            series = []
            for run in runs:
                x, y = np.array(run.get(xkey, [])) * scale, np.array(run.get(ykey, []))
                keep = ~(np.isnan(x) | np.isnan(y)) if len(y) else np.array([], dtype=bool)
                if keep.sum() >= 1:
                    series.append((x[keep], y[keep]))
            if not series:
                continue
            end = min(s[0][-1] for s in series)
            start = max(s[0][0] for s in series)
            grid = np.linspace(start, end, 100) if end > start else np.array([start])
            ys = np.array([np.interp(grid, sx, sy) for sx, sy in series])
            ax.plot(grid, ys.mean(0), color=color, lw=2, label=f"{label} (mean of {len(series)})")
            if len(series) > 1:
                ax.fill_between(grid, ys.min(0), ys.max(0), color=color, alpha=0.2, lw=0)
    axes[0].set_xlabel("env-steps")
    axes[1].set_xlabel("wall time (min)")
    axes[0].set_ylabel("validation success (training maps)" if use_val else "training episode success")
    axes[0].set_ylim(0, 1.02)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"{'Table 2' if table == 'table2' else 'Table 3'} learning curves: mean over seeds, band = min-max")
    fig.tight_layout()
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110), suffix=".png")
    plt.close(fig)
    return Path(path)
