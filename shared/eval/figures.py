"""The paper's figures from an experiment: Fig. 3 (standalone: return and violations over steps,
return vs violations), Fig. 4 (resetless: forward return, hard resets, soft-reset share over
steps, return vs violations), IQM lines with 95 % CI bands; Fig. 5 (trajectories) per pairing."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..storage.run_folder import RunFolder
from .runs import RunGroup
from .stats import iqm_ci_curve

log = logging.getLogger(__name__)

FIG3 = [("return_mean", "return"), ("violations", "violations (training)")]
FIG4 = [
    ("forward_return_mean", "forward return"),
    ("hard_resets", "hard resets"),
    ("soft_reset_share_last100", "soft-reset share (last 100)"),
]


def curve(group: RunGroup, metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, seeds × steps) at the eval steps every seed has a number for."""
    per_seed = [
        {e["step"]: e[metric] for e in s.evals if isinstance(e.get(metric), int | float)}
        for s in group.seeds
    ]
    steps = sorted(set.intersection(*(set(d) for d in per_seed))) if per_seed else []
    return np.array(steps), np.array([[d[t] for t in steps] for d in per_seed], np.float64)


def _violations(group: RunGroup, kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind == "standalone":
        return curve(group, "violations")
    steps_f, fwd = curve(group, "forward_violations")
    steps_r, rst = curve(group, "reset_violations")
    if not np.array_equal(steps_f, steps_r):
        return steps_f, fwd
    return steps_f, fwd + rst


def _panel(ax, groups: list[RunGroup], metric: str, label: str, reps: int) -> None:
    for i, g in enumerate(groups):  # colour by configuration, the same in every panel
        steps, values = curve(g, metric)
        if steps.size == 0:
            continue
        mid, lo, hi = iqm_ci_curve(values, reps)
        ax.plot(steps, mid, label=g.name, lw=1.4, color=f"C{i}")
        ax.fill_between(steps, lo, hi, color=f"C{i}", alpha=0.2, lw=0)
    ax.set_xlabel("environment steps")
    from matplotlib.ticker import FuncFormatter

    ax.xaxis.set_major_formatter(FuncFormatter(_steps_label))  # 150k: no labels running together
    ax.set_ylabel(label)


def _steps_label(x: float, _pos: int) -> str:
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"


def _tradeoff(ax, groups: list[RunGroup], kind: str, reps: int) -> None:
    """Return over the IQM of the accumulated violations (log scale, as the paper)."""
    ret = "return_mean" if kind == "standalone" else "forward_return_mean"
    for i, g in enumerate(groups):
        steps_v, viol = _violations(g, kind)
        steps_r, values = curve(g, ret)
        common = np.intersect1d(steps_v, steps_r)
        if common.size == 0:
            continue
        v = iqm_ci_curve(viol[:, np.isin(steps_v, common)], reps)[0]
        r = iqm_ci_curve(values[:, np.isin(steps_r, common)], reps)[0]
        ax.plot(np.maximum(v, 0.5), r, marker=".", lw=1.2, label=g.name, color=f"C{i}")
    ax.set_xscale("log")
    from matplotlib.ticker import LogFormatter

    # Plain numbers ("20", "100"), not 2×10¹: a span of under a decade labels its minor ticks,
    # and the scientific labels overlapped there.
    ax.xaxis.set_major_formatter(LogFormatter())
    ax.xaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1, 0.4)))
    ax.set_xlabel("violations (IQM, log)")
    ax.set_ylabel("return (IQM)")


def _figure(groups: list[RunGroup], kind: str, panels, title: str, path: Path, reps: int) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(4.2 * (len(panels) + 1), 3.6), dpi=110)
    for ax, (metric, label) in zip(axes, panels, strict=False):
        _panel(ax, groups, metric, label, reps)
    _tradeoff(axes[-1], groups, kind, reps)
    axes[0].legend(fontsize=7)
    fig.suptitle(title + " — IQM, shaded: 95 % CI")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_figures(groups: list[RunGroup], out: Path, reps: int = 300) -> list[Path]:
    """fig3.png, fig4.png and fig5-<name>.png for the kinds of runs present; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    from shared.srrl.plots import plot_trajectories

    written = []
    standalone = [g for g in groups if g.kind == "standalone"]
    resetless = [g for g in groups if g.kind == "srrl"]
    if standalone:
        title = "Fig. 3: standalone agents"
        written.append(_figure(standalone, "standalone", FIG3, title, out / "fig3.png", reps))
    if resetless:
        title = "Fig. 4: resetless training"
        written.append(_figure(resetless, "srrl", FIG4, title, out / "fig4.png", reps))
    for g in resetless:
        seed = next((s for s in g.seeds if RunFolder(s.folder).trajectories.is_file()), None)
        if seed is not None:
            written.append(plot_trajectories(seed.folder, out / f"fig5-{g.name}.png"))
    return written
