"""`srrl render` (the bird's-eye view of the charging bay) and `srrl plot trajectories|heatmap`
(a run folder's figures: Fig. 5 and the public code's heat maps)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from .train import non_negative_int, positive_int

log = logging.getLogger("srrl")

PRESETS = ("paper", "carenv")  # = shared.env.config.PRESETS; importing that loads the env
RENDER_ACTION = (0.0, 0.3)  # (steer, throttle): straight ahead, gently, for `render --steps`


def cmd_render(args: argparse.Namespace) -> int:
    """Reset the env, optionally drive a few steps, and write its bird's-eye view (a PNG, or the
    format --out's extension names)."""
    from PIL import Image

    from shared.env import ChargingBayEnv

    out: Path = args.out
    image_format = Image.registered_extensions().get(out.suffix.lower())
    if image_format is None:
        log.error("--out %s: expected an image file name (.png, .jpg, …), got %r", out, out.suffix)
        return 2
    env = ChargingBayEnv(preset=args.preset, render_mode="rgb_array")
    env.reset(seed=args.seed)
    taken = 0
    for _ in range(args.steps):
        _, _, terminated, truncated, info = env.step(RENDER_ACTION)
        taken += 1
        if terminated or truncated:
            why = "terminated" if terminated else "truncated"
            log.info("episode %s after %d steps (collision=%s)", why, taken, info["collision"])
            break
    rgb = env.render()
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        Image.fromarray(rgb).save(out, format=image_format)  # the format its extension names
    except (KeyError, OSError, ValueError) as err:  # a format Pillow reads but cannot write
        log.error("--out %s: cannot write %s images: %s", out, image_format, err)
        return 2
    s = env.state
    log.info(
        "wrote %s (%dx%d px, preset=%s, seed=%s, %d steps, pose x=%.2f y=%.2f theta=%.3f)",
        *(out, rgb.shape[1], rgb.shape[0], args.preset, args.seed, taken, s.x, s.y, s.theta),
    )
    return 0


def add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="write a bird's-eye PNG of the charging bay")
    p.add_argument("--preset", choices=PRESETS, default="paper", help="env preset (paper)")
    p.add_argument("--seed", type=int, default=None, help="reset seed (default: random)")
    p.add_argument(
        "--out", type=Path, default=Path("bay.png"), help="image path (bay.png; .jpg, …)"
    )
    p.add_argument(
        "--steps",
        type=non_negative_int,
        default=0,
        help=f"steps of action {list(RENDER_ACTION)} before drawing (0)",
    )
    p.set_defaults(func=cmd_render)


def written(make) -> int:
    """Run a figure function; its refusal (a folder without what it needs) is one line, exit 2."""
    try:
        out = make()
    except (ValueError, FileNotFoundError) as err:
        log.error("%s", err)
        return 2
    log.info("wrote %s", out)
    return 0


def cmd_plot_trajectories(args: argparse.Namespace) -> int:
    from shared.srrl.plots import plot_trajectories

    return written(lambda: plot_trajectories(args.dir, args.out))


def cmd_plot_heatmap(args: argparse.Namespace) -> int:
    from shared.eval.heatmap import heatmaps

    return written(
        lambda: heatmaps(args.dir, args.out, args.nx, args.ny, args.bay_x, args.steps, args.seed)
    )


def add_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="figures from a run folder")
    plot_sub = p.add_subparsers(dest="plot_command", metavar="FIGURE", required=True)
    t = plot_sub.add_parser("trajectories", help="the last forward and reset trajectories (Fig. 5)")
    t.add_argument("dir", type=Path, metavar="DIR", help="an SRRL run folder")
    t.add_argument("--out", type=Path, default=None, help="PNG path (DIR/trajectories.png)")
    t.set_defaults(func=cmd_plot_trajectories)
    h = plot_sub.add_parser("heatmap", help="forward/reset return over a grid of start poses")
    h.add_argument("dir", type=Path, metavar="DIR", help="a run folder with a checkpoint")
    h.add_argument("--out", type=Path, default=None, help="PNG path (DIR/heatmap.png)")
    h.add_argument(
        "--nx", type=positive_int, default=45, help="grid points over x ∈ [−22, 22] (45)"
    )
    h.add_argument("--ny", type=positive_int, default=3, help="grid points over y ∈ [−1, 1] (3)")
    h.add_argument("--seed", type=int, default=0, help="the start headings' generator (0)")
    h.add_argument("--bay-x", type=float, default=-10.0, help="the bay's left edge g (−10)")
    h.add_argument(
        "--steps", type=positive_int, default=None, help="episode length (the run's limits)"
    )
    h.set_defaults(func=cmd_plot_heatmap)
