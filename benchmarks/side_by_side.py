"""Side by side on this CPU: one gradient update of the public JAX code's SAC, EBSAC and DREDQ
against ours (eager and `compile: true`), in alternating rounds, one thread per side.

Run (from the repository root, with our venv):

    .venv/bin/python benchmarks/side_by_side.py --jax-repo /tmp/jaxbench/srrl \\
        [--jax-python /tmp/jaxbench/venv/bin/python] [--agents sac ebsac dredq] \\
        [--profiles paper small] [--ours eager compile compile-bf16] [--rounds 2] \\
        [--seconds 3] [--pin 0]

Set-up, once: the public code's snapshot (e.g. `git clone https://github.com/tgottwald/srrl
/tmp/jaxbench/srrl`; measured at commit b019d30dad37) and its venv (`python3 -m venv
/tmp/jaxbench/venv && /tmp/jaxbench/venv/bin/pip install -r
benchmarks/side_by_side_requirements.txt`).

The JAX code is the public reference implementation, github.com/tgottwald/srrl (`src/SAC.py`,
`src/ExampleBasedSAC.py`, `src/DREDQ.py`), imported from the snapshot directory given as
`--jax-repo` (not copied into this repository) and run in its own interpreter (`--jax-python`,
a venv with CPU jax/jaxlib, flax, optax, distrax, chex, gymnasium and omegaconf; the table's
last line prints the versions). A file SNAPSHOT_COMMIT in the snapshot, if there, names its
commit in the header. Each side is a persistent worker process (`side_by_side_worker.py` for ours,
`side_by_side_jax.py` for JAX)
per agent and profile, so compilation happens once (ours compiled: ~30 s on a cold Inductor
cache, seconds on a warm one); the driver then asks the workers in turn to time updates for
`--seconds` (at least `--min-reps` updates): ours eager, ours compiled, JAX, and the reverse
order in the next round. Reported: the median over
rounds of updates/s per side, and ours/JAX (median over median). Every worker runs with
OMP_NUM_THREADS = MKL_NUM_THREADS = 1, XLA_FLAGS="--xla_cpu_multi_thread_eigen=false
intra_op_parallelism_threads=1" and torch.set_num_threads(1); `--pin CORE` also pins all workers
to one core. Only one worker computes at a time; the others wait on a pipe.

Configuration. The agents are built by the public classes themselves (their `__init__`: the
networks, AdaBelief for actor and critics, Adam for α, the inits) from the public `cfg/*.yaml`
files, with the fields that set sizes and hyper-parameters overridden from our `agent_config(name,
profile)` (N, M, H = H′ = K, embedding width, κ, CVaR level, γ, τ, learning rates, batch 128;
obs 302, action 2). The public networks hard-code their hidden widths (256): for `small` the
worker maps those literals to our widths in the public modules (`ActorNetwork`, `CriticNetwork`,
`DistributionalCriticNetwork`); every case checks that the per-tensor parameter counts of actor
and critic equal ours, and says so in the table (`params`). EBSAC: the public agent also has an
RND exploration bonus, which ours does not; it is off (`rnd.beta = 0`, as `--jax-ebsac-rnd`
turns it on). The public modules' logging/plotting imports (torch's SummaryWriter, tqdm,
`src/logging_util.py`) are replaced by no-op stand-ins; nothing that is timed uses them.

What is timed, per update. JAX: a jitted key split and the public jitted `_train_step` on a
list of one batch (critic loss and AdaBelief step, actor loss and step, α step, Polyak update
of the target critics, the metrics), then `jax.block_until_ready` on its outputs; the batch is
already on the device (jnp arrays, reused). Ours: `agent.update(batch)` (host draws of the
noise/fractions/subset, critics, actor, α, Polyak, the stats as floats: one sync), on a batch
already in torch tensors (reused; EBSAC's examples: a copy of the batch's observations, 128 as
the public code's example batch). Not timed: replay sampling and host-to-device copies on
either side, building the agents, JIT / torch.compile and the warm-up updates, process start.
`--jax-utd L` passes L batches to one `_train_step` (the public code unrolls its UTD loop in one
jit) and reports L·calls/s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from side_by_side_worker import PUBLIC_CFG, REPO

XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


# --- driver --------------------------------------------------------------------------------------
class Worker:
    def __init__(self, python: str, side: str, args, log):
        here = Path(__file__).resolve().parent
        if side == "jax":
            cmd = [python, str(here / "side_by_side_jax.py"), "--jax-repo", str(args.jax_repo)]
        else:
            cmd = [python, str(here / "side_by_side_worker.py")]
        cmd += ["--pin", str(args.pin)] if args.pin is not None else []
        cmd += ["--jax-tuned-malloc"] if args.jax_tuned_malloc else []
        env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", XLA_FLAGS=XLA_FLAGS)
        env.update(OPENBLAS_NUM_THREADS="1", JAX_PLATFORMS="cpu", TF_CPP_MIN_LOG_LEVEL="2")
        env.pop("PYTHONPATH", None)
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=log,
            text=True,
            bufsize=1,
        )

    def ask(self, **cmd) -> dict:
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            return {"error": f"worker exited ({self.proc.wait()}); see the log"}
        return json.loads(line)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


def run_case(profile: str, agent: str, args, log) -> list[dict]:
    """Set up ours (each variant) and JAX for one agent and profile; alternate the rounds."""
    sides = {f"ours-{v}": Worker(args.ours_python, "ours", args, log) for v in args.ours}
    if not args.no_jax:
        sides["jax"] = Worker(args.jax_python, "jax", args, log)
    rows = {name: {"profile": profile, "agent": agent, "side": name, "rates": []} for name in sides}
    try:
        ours_config = None
        for name, worker in sides.items():
            if name == "jax":
                if ours_config is None:
                    ours_config = _config_only(agent, profile)
                reply = worker.ask(
                    cmd="setup",
                    agent=agent,
                    ours_config=ours_config,
                    utd=args.jax_utd,
                    rnd=args.jax_ebsac_rnd,
                )
            else:
                variant = name.removeprefix("ours-")
                reply = worker.ask(cmd="setup", agent=agent, profile=profile, variant=variant)
                ours_config = ours_config or reply.get("config")
            rows[name].update(reply)
            print(
                f"  setup {profile}/{agent}/{name}: "
                + (
                    f"failed: {reply['error']}" if "error" in reply else f"{reply['setup_s']:.1f} s"
                ),
                flush=True,
            )
        live = [n for n in sides if "error" not in rows[n]]
        for r in range(args.rounds):
            for name in live if r % 2 == 0 else live[::-1]:
                reply = sides[name].ask(cmd="time", seconds=args.seconds, min_reps=args.min_reps)
                if "error" in reply:
                    rows[name]["error"] = reply["error"]
                    continue
                rows[name]["rates"].append(reply["reps"] / reply["elapsed"])
    finally:
        for worker in sides.values():
            worker.close()
    ours_numels = next((row["numels"] for row in rows.values() if "config" in row), None)
    for row in rows.values():
        if "numels" in row:
            row["params"] = sum(map(sum, row["numels"].values()))
            if ours_numels is not None:
                row["params_ok"] = row["numels"] == ours_numels
    return list(rows.values())


def _config_only(agent: str, profile: str) -> dict:
    """Our configuration when no ours worker ran (`--ours` empty): through our interpreter."""
    code = (
        "import json, sys; sys.path.insert(0, '.'); from shared.rl.config import agent_config; "
        f"print(json.dumps(agent_config({agent!r}, {profile!r}).model_dump(mode='json')))"
    )
    return json.loads(subprocess.check_output([sys.executable, "-c", code], cwd=REPO, text=True))


def report(rows: list[dict]) -> None:
    print()
    print(
        f"{'profile':7} {'agent':6} {'side':17} {'params':>9} {'match':>5} {'updates/s':>10} "
        f"{'ours/JAX':>9}  rounds (updates/s)"
    )
    for row in rows:
        if row.get("error") and not row["rates"]:
            print(f"{row['profile']:7} {row['agent']:6} {row['side']:17} failed: {row['error']}")
            continue
        med = statistics.median(row["rates"]) if row["rates"] else float("nan")
        row["median"] = med
        jax_row = next(
            (
                o
                for o in rows
                if (o["profile"], o["agent"], o["side"]) == (row["profile"], row["agent"], "jax")
                and o.get("rates")
            ),
            None,
        )
        ratio = ""
        if row["side"] != "jax" and jax_row is not None:
            ratio = f"{med / statistics.median(jax_row['rates']):.2f}"
        match = {True: "yes", False: "NO"}.get(row.get("params_ok"), "?")
        params = f"{row['params'] / 1e6:.3f}M" if "params" in row else "?"
        rates = " ".join(f"{x:.2f}" for x in row["rates"])
        print(
            f"{row['profile']:7} {row['agent']:6} {row['side']:17} {params:>9} {match:>5} "
            f"{med:>10.2f} {ratio:>9}  {rates}"
        )
    notes = sorted({d for row in rows for d in row.get("differ", [])})
    if notes:
        print("config differences (ours vs public):", "; ".join(notes))
    versions = sorted({row["versions"] for row in rows if "versions" in row})
    print("versions:", " | ".join(versions))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--jax-repo", type=Path, help="snapshot of github.com/tgottwald/srrl")
    parser.add_argument("--jax-python", default="/tmp/jaxbench/venv/bin/python")
    parser.add_argument("--ours-python", default=sys.executable)
    parser.add_argument(
        "--agents", nargs="+", default=["sac", "ebsac", "dredq"], choices=list(PUBLIC_CFG)
    )
    parser.add_argument(
        "--profiles", nargs="+", default=["paper", "small"], choices=("paper", "small")
    )
    parser.add_argument(
        "--ours",
        nargs="*",
        default=["eager", "compile"],
        choices=("eager", "compile", "compile-bf16"),
        help="our variants (none: JAX only; compile-bf16: amp=bf16, the public code is fp32)",
    )
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=3.0, help="per side per round")
    parser.add_argument("--min-reps", type=int, default=2, help="updates per side per round, min")
    parser.add_argument("--pin", type=int, default=None, help="pin every worker to this core")
    parser.add_argument("--jax-utd", type=int, default=1, help="batches per public _train_step")
    parser.add_argument("--jax-ebsac-rnd", action="store_true", help="public EBSAC's RND bonus on")
    parser.add_argument(
        "--jax-tuned-malloc",
        action="store_true",
        help="JAX worker: glibc tuned as ours (heap, no trim)",
    )
    parser.add_argument("--no-jax", action="store_true", help="ours only")
    parser.add_argument(
        "--log",
        type=Path,
        default=Path("/tmp/jaxbench/side_by_side.log"),
        help="the workers' stderr",
    )
    args = parser.parse_args()
    if not args.no_jax:
        if args.jax_repo is None or not (args.jax_repo / "src" / "SAC.py").is_file():
            parser.error("--jax-repo must be a snapshot of tgottwald/srrl (with src/SAC.py)")
        args.jax_repo = args.jax_repo.resolve()
    commit = ""
    if args.jax_repo is not None and (args.jax_repo / "SNAPSHOT_COMMIT").is_file():
        commit = " @ " + (args.jax_repo / "SNAPSHOT_COMMIT").read_text().strip()[:12]
    print(
        f"side by side: {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}, pin {args.pin}, "
        f"JAX code {args.jax_repo}{commit}; {args.rounds} rounds x {args.seconds} s "
        f"(≥ {args.min_reps} updates) per side, JAX UTD {args.jax_utd} per call; "
        f"worker logs: {args.log}"
    )
    args.log.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    with open(args.log, "a") as log:
        for profile in args.profiles:
            for agent in args.agents:
                rows += run_case(profile, agent, args, log)
    report(rows)


if __name__ == "__main__":
    main()
