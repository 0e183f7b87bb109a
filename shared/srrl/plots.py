"""Fig. 5 of the paper from a run folder: the last forward and reset trajectories, relative to
the bay, with their starts and collisions marked (`srrl plot trajectories DIR`)."""

from __future__ import annotations

import json
from pathlib import Path

# Fig. 5's colours: forward blue, starts green, collisions red; reset orange, turquoise, purple.
STYLE = {
    "forward": {"line": "tab:blue", "start": "green", "crash": "red"},
    "reset": {"line": "tab:orange", "start": "turquoise", "crash": "purple"},
}
COLLISIONS = ("forward_violation", "reset_violation")


def plot_trajectories(run_dir: Path, out: Path | None = None) -> Path:
    """Read run_dir/trajectories.json, write a PNG (default run_dir/trajectories.png)."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    from shared.env.config import make_config
    from shared.env.world import wall_segments
    from shared.storage.run_folder import RunFolder

    run_dir = Path(run_dir)
    path = RunFolder(run_dir).trajectories
    if not path.is_file():
        raise ValueError(f"{path} does not exist: is {run_dir} an SRRL run folder?")
    data = json.loads(path.read_text())
    out = run_dir / "trajectories.png" if out is None else Path(out)
    # The corridor's ends move with g; draw it long enough to pass beyond the view.
    cfg = make_config("paper", corridor_x_min=-60.0, corridor_x_max=60.0)
    fig, ax = plt.subplots(figsize=(12, 3.2), dpi=120)
    for x0, y0, x1, y1 in wall_segments(cfg, 0.0):  # x relative to the bay's left edge g
        ax.plot([x0, x1], [y0, y1], color="black", lw=1.5)
    counts = {}
    for role, style in STYLE.items():
        phases = data.get(role, [])
        counts[role] = len(phases)
        for phase in phases:
            poses = phase["poses"]
            if not poses:
                continue
            xs = [p[0] - phase["bay_x"] for p in poses]
            ys = [p[1] for p in poses]
            ax.plot(xs, ys, color=style["line"], lw=0.6, alpha=0.6)
            ax.plot(xs[0], ys[0], "o", ms=3, color=style["start"])
            if phase["end"] in COLLISIONS:
                ax.plot(xs[-1], ys[-1], "x", ms=6, mew=1.5, color=style["crash"])
    ax.set_xlim(-12.0, 36.0)
    ax.set_ylim(-cfg.corridor_half_width - 0.3, cfg.corridor_half_width + cfg.bay_depth + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x − g [m] (g: the bay's left edge)")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"last {counts.get('forward', 0)} forward (blue) and "
        f"{counts.get('reset', 0)} reset (orange) trajectories"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
