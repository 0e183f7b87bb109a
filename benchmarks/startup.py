"""The CPU a service spends before its first message: imports, the env built for its spaces, its
agent (optimisers and all), its run records and a checkpoint — each in a fresh interpreter, as
`srrl up` starts it. Optionally beside another tree, in one run, alternating.

    python benchmarks/startup.py [--before REV_OR_DIR] [--rounds 3]

Prints per service the median CPU seconds over the rounds and which heavy modules it loaded
(torch, torch._dynamo, numba). `--before` is a git revision (a temporary worktree, removed at
the end) or a checkout; each side runs with its tree first on PYTHONPATH (this venv).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo (run as a script)

from benchmarks.before_after import HERE, tree

HEAVY = ("torch", "torch._dynamo", "numba")
PROBE = """
import json, resource, sys
from pathlib import Path
out = Path.cwd()  # (a TemporaryDirectory of probe's: nothing is left behind)
service = sys.argv[1]
from shared.runtime.flags import service_parser, spec_of
from shared.runtime.service import env_dims
if service == "supervisor":
    import services.supervisor.service
    from shared.storage import checkpoint
    from shared.storage.metrics import MetricsWriter
    args = service_parser("t", "t").parse_args(["--profile", "small"])
    env_dims(spec_of(args, "supervisor").run)
    MetricsWriter(out).close()
    checkpoint.load(checkpoint.save(out / "s.ckpt", "supervisor", {"a": [1, 2]}), "supervisor")
else:
    __import__(f"services.{service}.service")
    from shared.rl.agents import make_agent
    flags = ["--role", "forward", "--profile", "small"]
    spec = spec_of(service_parser("t", "t", role=True).parse_args(flags), service)
    dims = env_dims(spec.run)
    cfg = spec.agent("forward").model_copy(update={"device": "cpu"})
    make_agent(cfg, dims.obs_dim, dims.act_dim, 0)
r = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"cpu": r.ru_utime + r.ru_stime, **{m: m in sys.modules for m in %r}}))
""" % (HEAVY,)  # noqa: UP031  (a literal tuple into the probe's source)

SERVICES = ("supervisor", "learner", "actor")


def probe(root: Path, service: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as cwd:
        out = subprocess.run([sys.executable, "-c", PROBE, service], cwd=cwd, env=env,
                             capture_output=True, text=True, timeout=300)  # fmt: skip
    if out.returncode != 0:
        raise SystemExit(f"{service} probe failed in {root}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="a git revision or a directory: measured beside this tree")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with tree(args.before) as before:
        sides = {"before": before, "this": HERE} if args.before else {"this": HERE}
        seen: dict[tuple[str, str], list[dict]] = {}
        for _ in range(args.rounds):
            for service in SERVICES:
                for side, root in sides.items():
                    seen.setdefault((side, service), []).append(probe(root, service))
    print(f"| service | side | CPU s (median of {args.rounds}) | " + " | ".join(HEAVY) + " |")
    print("| --- | --- | --- |" + " --- |" * len(HEAVY))
    for (side, service), runs in seen.items():
        cpu = statistics.median(r["cpu"] for r in runs)
        loaded = " | ".join("yes" if runs[-1][m] else "no" for m in HEAVY)
        print(f"| {service} | {side} | {cpu:.2f} | {loaded} |")


if __name__ == "__main__":
    main()
