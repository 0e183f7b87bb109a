"""`srrl report DIR`: IQM and 95 % CIs of each seed's final `eval` line, as summary.csv and as
the paper's Tables 1-3 (Markdown and CSV, the paper's numbers beside ours), plus Fig. 3-5."""

from __future__ import annotations

import csv
import logging
from pathlib import Path

import yaml

from ..storage.run_folder import RunFolder
from .paper import PAPER, PAPER_STEPS
from .provenance import UNRECORDED, mixed_note, versions_of
from .runs import RunGroup, load_experiment
from .stats import iqm_ci

log = logging.getLogger(__name__)

# (metric in the eval line, column title); the arrows say which way is better, as the paper.
TABLES = {
    "table1": (
        "standalone",
        "Table 1: standalone agents, final training counts and eval return",
        [
            ("return_mean", "Return ↑"),
            ("violations", "Violations ↓"),
            ("hard_resets", "Hard resets ↓"),
        ],
    ),
    "table2": (
        "srrl",
        "Table 2: resetless training (forward and reset agents)",
        [
            ("forward_return_mean", "Forward return ↑"),
            ("forward_violations", "Forward violations ↓"),
            ("reset_violations", "Reset violations ↓"),
            ("reset_violations_after_takeover", "…within 50 steps of takeover"),
            ("hard_resets", "Hard resets ↓"),
            ("soft_reset_share_last100", "Soft-reset share (last 100) ↑"),
            ("steps_per_hard_reset", "Steps per hard reset ↑"),
        ],
    ),
    "table3": (
        "srrl",
        "Table 3: the forward agent's final deviation from the target pose",
        [
            ("forward_delta_x", "Δx [m] ↓"),
            ("forward_delta_y", "Δy [m] ↓"),
            ("forward_delta_theta_deg", "Δθ [°] ↓"),
            ("forward_delta_v", "Δv [m/s] ↓"),
        ],
    ),
}
# summary.csv also carries these, where the runs have them.
EXTRA = {
    "standalone": [
        "violations_collision",
        "violations_out_of_bounds",
        "eval_violations",
        "delta_x",
        "delta_y",
        "delta_theta_deg",
        "delta_v",
    ],
    "srrl": ["rejected_actions", "resets_requested", "soft_reset_successes", "eval_violations"],
}
SUMMARY_COLUMNS = ("run", "metric", "iqm", "ci_low", "ci_high", "n")


def _cell(iqm: float, lo: float, hi: float) -> str:
    return f"{iqm:.2f} [{lo:.2f}, {hi:.2f}]"


def summarise(groups: list[RunGroup], reps: int, seed: int = 0) -> list[dict]:
    """One row per (run, metric) with a number in at least one seed's final eval line."""
    rows = []
    for g in groups:
        metrics = [m for t in TABLES.values() if t[0] == g.kind for m, _ in t[2]]
        for metric in dict.fromkeys([*metrics, *EXTRA[g.kind]]):
            values = g.final_values(metric)
            if values:
                iqm, lo, hi = iqm_ci(values, reps, seed)
                rows.append(dict(run=g.name, metric=metric, iqm=iqm, ci_low=lo, ci_high=hi))
                rows[-1]["n"] = len(values)
    return rows


def table(name: str, rows: list[dict], groups: list[RunGroup], paper: dict | None):
    """(Markdown, CSV rows) of one of the paper's tables; None when no run is of its kind."""
    kind, title, columns = TABLES[name]
    by = {(r["run"], r["metric"]): r for r in rows}
    runs = [g.name for g in groups if g.kind == kind]
    runs = [r for r in runs if any((r, m) in by for m, _ in columns)]
    if not runs:
        return None
    head, csv_rows = ["Run", "n"], []
    # A "(paper)" column only where the paper reports the metric.
    cited = {m for m, _ in columns if paper and any(m in p for p in paper.values())}
    for metric, label in columns:
        head += [label] + ([f"{label} (paper)"] if metric in cited else [])
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for run in runs:
        n = max((by[(run, m)]["n"] for m, _ in columns if (run, m) in by), default=0)
        cells, row = [run, str(n)], {"run": run, "n": n}
        for metric, _ in columns:
            r = by.get((run, metric))
            cells.append("–" if r is None else _cell(r["iqm"], r["ci_low"], r["ci_high"]))
            for k in ("iqm", "ci_low", "ci_high"):
                row[f"{metric}_{k}"] = None if r is None else r[k]
            if metric in cited:
                ref = paper.get(run, {}).get(metric)
                cells.append("–" if ref is None else _cell(*ref))
                for k, v in zip(("iqm", "ci_low", "ci_high"), ref or (None,) * 3, strict=True):
                    row[f"{metric}_paper_{k}"] = v
        lines.append("| " + " | ".join(cells) + " |")
        csv_rows.append(row)
    return "\n".join(lines) + "\n", csv_rows


def _write_csv(path: Path, rows: list[dict], columns: list[str] | tuple[str, ...]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)


def _plan_info(root: Path) -> tuple[dict, str | None, int | None]:
    """The plan's runs (in order), its `paper` and its steps, when DIR/plan.yaml exists."""
    path = root / "plan.yaml"
    if not path.is_file():
        return {}, None, None
    data = yaml.safe_load(path.read_text()) or {}
    return dict(data.get("runs") or {}), data.get("paper"), data.get("steps")


def finished_only(groups: list[RunGroup], runs: dict, steps: int | None) -> list[RunGroup]:
    """Drop seeds whose last eval line is short of the plan's steps (still running, or
    interrupted): a final line must be final. Without a plan, every seed counts."""
    if steps is None:
        return groups
    kept = []
    for g in groups:
        want = (runs.get(g.name) or {}).get("steps") or steps
        done = [s for s in g.seeds if s.final.get("step", 0) >= want]
        if len(done) < len(g.seeds):
            log.warning(
                "%s: %d of %d seeds unfinished, left out",
                g.name,
                len(g.seeds) - len(done),
                len(g.seeds),
            )
        if done:
            kept.append(RunGroup(g.name, g.kind, done))
    if not kept:
        raise ValueError(f"no run has reached the plan's {steps} steps yet")
    return kept


def write_report(
    root: Path, out: Path | None = None, reps: int = 2000, paper: str | None = None
) -> Path:
    """Everything into out (default root/report); returns the folder."""
    root = Path(root)
    out = root / "report" if out is None else Path(out)
    groups = load_experiment(root)
    plan_runs, plan_paper, steps = _plan_info(root)
    groups, order = finished_only(groups, plan_runs, steps), list(plan_runs)
    groups.sort(key=lambda g: order.index(g.name) if g.name in order else len(order))
    paper = plan_paper if paper is None else (None if paper == "none" else paper)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarise(groups, reps)
    _write_csv(out / "summary.csv", rows, SUMMARY_COLUMNS)
    parts = [f"# Report of {root}", ""]
    if steps is not None:
        parts.append(f"Final eval line of each seed; plan of {steps} steps per run.\n")
    versions = versions_of(RunFolder(s.folder).done for g in groups for s in g.seeds)
    if len(versions) == 1 and UNRECORDED not in versions:
        parts.append(f"Code: {next(iter(versions))} (every seed).\n")
    elif (note := mixed_note(versions)) is not None:
        parts.append(note)
    for name in TABLES:
        ref = PAPER.get(paper or "") if _paper_matches(paper, name) else None
        made = table(name, rows, groups, ref)
        if made is None:
            continue
        md, csv_rows = made
        if ref is not None and steps is not None and steps != PAPER_STEPS[paper]:
            md = (
                f"{md}\n> The (paper) columns are the paper's results after {PAPER_STEPS[paper]:,} "
                f"steps; these runs had {steps:,}: a target, not a like-for-like comparison.\n"
            )
        (out / f"{name}.md").write_text(md)
        _write_csv(out / f"{name}.csv", csv_rows, list(csv_rows[0]))
        parts.append(md)
    from .figures import write_figures

    for png in write_figures(groups, out):
        parts.append(f"![{png.stem}]({png.name})\n")
    (out / "report.md").write_text("\n".join(parts))
    seeds = sum(len(g.seeds) for g in groups)
    log.info("report of %d configurations (%d seed runs)", len(groups), seeds)
    return out


def _paper_matches(paper: str | None, table_name: str) -> bool:
    return (paper == "table1" and table_name == "table1") or (
        paper == "tables23" and table_name in ("table2", "table3")
    )
