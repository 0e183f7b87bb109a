"""A learner checkpoint at size: the paper-profile forward learner (DREDQ) with N transitions of
the paper's observation (302 floats) in its replay, written and read the way the service does.

Run: `python benchmarks/checkpoint.py [--rows 300000] [--role forward] [--dir DIR]`.
Printed: file size, `Learner.state_dict()` time, write time (torch.save + fsync + rename), read
time (torch.load(weights_only=True)) and restore time (`load_state_dict`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from services.learner.learner import Learner
from shared.runtime.flags import service_parser, spec_of
from shared.runtime.service import env_dims
from shared.storage import checkpoint


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rows", type=int, default=300_000)
    p.add_argument("--role", default="forward", choices=("forward", "reset"))
    p.add_argument("--dir", type=Path, default=None, help="where to write (a temporary folder)")
    args = p.parse_args()
    flags = ["--role", args.role, "--profile", "paper", "--pacing", "realtime"]
    spec = spec_of(service_parser("b", "b", role=True).parse_args(flags), "learner")
    dims = env_dims(spec.run)
    obs_dim, act_dim = dims.obs_dim, dims.act_dim
    learner = Learner(spec, args.role, obs_dim, act_dim, "cpu")
    rng = np.random.default_rng(0)
    chunk = rng.uniform(-1, 1, (1000, obs_dim)).astype(np.float32)
    for i in range(args.rows):
        o = chunk[i % 1000]
        learner.buffer.add(o, np.zeros(act_dim, np.float32), 0.0, o, 0.0, 0.0)
    learner.last_seq = {"r0": args.rows}
    folder = args.dir or Path(tempfile.mkdtemp(prefix="srrl-ckpt-"))
    path = folder / f"learner-{args.role}.ckpt"
    t0 = time.perf_counter()
    state = learner.state_dict()
    t1 = time.perf_counter()
    checkpoint.save(path, "learner", state)
    t2 = time.perf_counter()
    back = checkpoint.load(path, "learner")
    t3 = time.perf_counter()
    fresh = Learner(spec, args.role, obs_dim, act_dim, "cpu")
    fresh.load_state_dict(back)
    t4 = time.perf_counter()
    assert len(fresh.buffer) == args.rows
    print(f"\n| learner checkpoint ({args.role}, {spec.agent(args.role).agent}, paper sizes, "
          f"{args.rows:,} rows of obs {obs_dim}) | figure |\n|---|---:|")  # fmt: skip
    print(f"| file size | {path.stat().st_size / 1e6:,.0f} MB |")
    print(f"| state_dict (copies) | {t1 - t0:.2f} s |")
    print(f"| write: torch.save + fsync + rename | {t2 - t1:.2f} s |")
    print(f"| read: torch.load(weights_only=True) | {t3 - t2:.2f} s |")
    print(f"| restore: load_state_dict | {t4 - t3:.2f} s |")
    path.unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
