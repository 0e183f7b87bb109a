"""Learner speed: one update of each agent at the paper's sizes, against the machine's matmul peak.

Run: `python benchmarks/learner.py [--device cpu|cuda] [--agents dredq sac …] [--variants …]`.
Prints updates/s, the FLOPs of one update (torch's FlopCounterMode: matmuls, 2·m·n·k), achieved
GFLOP/s and its share of the peak measured in the same run. On a CPU the peak is the better of
MKL's and oneDNN's (rl/perf.py routes the agents' matmuls to oneDNN on AMD CPUs with AVX-512,
where MKL runs AVX2 code); the `-mkl` variants keep MKL, as before that route. Sizes: obs 302,
batch 128, H = H′ = K = 32, embedding 512, N = 10 for REDQ/DREDQ (the `paper` profile).
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from shared.rl.agents import make_agent
from shared.rl.config import agent_config
from shared.rl.perf import cuda_matmul_precision, mkl_matmuls, route_matmuls, tune_allocator
from shared.rl.replay import TorchBatch

OBS_DIM, ACT_DIM, BATCH = 302, 2, 128


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def matmul_peak(device: torch.device, dtype: torch.dtype, seconds: float = 2.0) -> float:
    """Best GFLOP/s of square matmuls (1024…4096) on this device in this process."""
    best = 0.0
    for n in (1024, 2048, 4096):
        a = torch.randn(n, n, device=device, dtype=dtype)
        b = torch.randn(n, n, device=device, dtype=dtype)
        a @ b
        sync(device)
        reps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds / 3:
            a @ b
            reps += 1
            sync(device)
        best = max(best, 2 * n**3 * reps / (time.perf_counter() - start) / 1e9)
    return best


def bf16_is_native(device: torch.device) -> tuple[bool, float, float]:
    """Does this device multiply bf16 at least half as fast as fp32? (native, fp32 and bf16
    GFLOP/s of a 512² matmul, ~0.3 s). A CPU without AVX-512-BF16/AMX emulates it at a small
    fraction (this project's AVX2 EPYC: ~1 GFLOP/s), and a bf16 peak there takes minutes."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported(), 0.0, 0.0
    rates = []
    for dtype in (torch.float32, torch.bfloat16):
        a = torch.randn(512, 512, dtype=dtype)
        a @ a
        reps, start = 0, time.perf_counter()
        while time.perf_counter() - start < 0.15:
            a @ a
            reps += 1
        rates.append(2 * 512**3 * reps / (time.perf_counter() - start) / 1e9)
    return rates[1] >= 0.5 * rates[0], rates[0], rates[1]


def random_batch(device: torch.device, seed: int = 0) -> TorchBatch:
    g = torch.Generator().manual_seed(seed)
    return TorchBatch(
        obs=torch.rand(BATCH, OBS_DIM, generator=g) * 2 - 1,
        action=torch.rand(BATCH, ACT_DIM, generator=g) * 2 - 1,
        reward=torch.rand(BATCH, generator=g) * 0.05,
        next_obs=torch.rand(BATCH, OBS_DIM, generator=g) * 2 - 1,
        done=(torch.rand(BATCH, generator=g) < 0.01).float(),
        cost=(torch.rand(BATCH, generator=g) < 0.1).float(),
    )


def bench_agent(
    name: str, device: torch.device, variant: dict, min_seconds: float, profile: str = "paper"
):
    variant = dict(variant)
    tune_allocator(variant.pop("allocator", "tuned") == "tuned")  # shared/rl/perf.py
    if variant.pop("matmul", None) == "mkl":
        with mkl_matmuls():
            return bench_agent(name, device, variant, min_seconds, profile)
    cfg = agent_config(name, profile, device=str(device), **variant)
    agent = make_agent(cfg, OBS_DIM, ACT_DIM, seed=0)
    batch = TorchBatch(*(t.to(device) for t in random_batch(device)))
    kwargs = {"examples": batch.obs.clone()} if name == "ebsac" else {}
    # FLOPs of one update, counted eagerly (a dispatch mode and a captured graph do not mix)
    eager = make_agent(cfg.model_copy(update={"compile": False}), OBS_DIM, ACT_DIM, seed=0)
    with FlopCounterMode(display=False) as counter:
        eager.update(batch, **kwargs)
    flops = counter.get_total_flops()
    del eager
    for _ in range(3 if variant.get("compile") else 1):  # compile / warm caches
        agent.update(batch, **kwargs)
    sync(device)
    reps, start = 0, time.perf_counter()
    while reps < 2 or time.perf_counter() - start < min_seconds:
        agent.update(batch, **kwargs)
        reps += 1
    sync(device)
    rate = reps / (time.perf_counter() - start)
    return rate, flops


VARIANTS = {
    "fp32-default-malloc": {"allocator": "default"},
    "fp32": {},
    "compile": {"compile": True},  # the whole update captured as one graph
    "fp32-mkl": {"matmul": "mkl"},  # MKL's matmuls (torch's default; before the oneDNN route)
    "compile-mkl": {"compile": True, "matmul": "mkl"},
    "bf16": {"amp": "bf16"},
    "compile-bf16": {"compile": True, "amp": "bf16"},  # captured, the critics' big layers bf16
    "tf32": {"amp": "tf32"},  # CUDA only: every fp32 matmul of the update in TF32
    "compile-tf32": {"compile": True, "amp": "tf32"},  # (the public JAX code's GPU default)
}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument(
        "--agents", nargs="+", default=["sac", "redq", "dsac", "dredq", "wcsac", "ebsac"]
    )
    parser.add_argument(
        "--variants", nargs="+", default=["fp32-default-malloc", "fp32"], choices=list(VARIANTS)
    )
    parser.add_argument("--seconds", type=float, default=5.0, help="min timing per agent")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--profile", default="paper", choices=("paper", "small"))
    parser.add_argument("--force-bf16", action="store_true", help="bf16 variants even if emulated")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(
        f"device {name}, threads {torch.get_num_threads()}, torch {torch.__version__}, "
        f"profile {args.profile}"
    )
    route = route_matmuls()  # as make_agent does (before any peak, so that it is the agents')
    peak32 = matmul_peak(device, torch.float32)
    peak = f"matmul peak: fp32 {peak32:,.0f} GFLOP/s"
    if device.type == "cpu" and route == "onednn":  # MKL's rate beside it
        with mkl_matmuls():
            mkl = matmul_peak(device, torch.float32)
        peak = f"matmul peak: fp32 {peak32:,.0f} GFLOP/s on oneDNN, {mkl:,.0f} on MKL"
        peak32 = max(peak32, mkl)
    variants = list(args.variants)
    bf16 = [v for v in variants if VARIANTS[v].get("amp") == "bf16"]
    if bf16:  # only measured when asked for, and only where bf16 is not emulated
        native, r32, r16 = bf16_is_native(device)
        if native or args.force_bf16:
            peak += f", bf16 {matmul_peak(device, torch.bfloat16):,.0f} GFLOP/s"
        else:
            print(f"bf16 is emulated here ({r16:.1f} GFLOP/s against fp32's {r32:.0f} in a 512² "
                  f"matmul): skipping {', '.join(bf16)} (--force-bf16 runs them)")  # fmt: skip
            variants = [v for v in variants if v not in bf16]
    tf32 = [v for v in variants if VARIANTS[v].get("amp") == "tf32"]
    if tf32 and device.type != "cuda":
        print(f"tf32 is a CUDA tensor-core mode: skipping {', '.join(tf32)} on {device.type}")
        variants = [v for v in variants if v not in tf32]
    elif tf32:
        with cuda_matmul_precision("tf32"):
            peak += f", tf32 {matmul_peak(device, torch.float32):,.0f} GFLOP/s"
    print(peak)
    print(
        f"{'agent':7} {'variant':19} {'updates/s':>10} {'GFLOP/update':>13} {'GFLOP/s':>9} "
        f"{'% fp32 peak':>12}"
    )
    for agent in args.agents:
        for v in variants:
            try:
                rate, flops = bench_agent(agent, device, VARIANTS[v], args.seconds, args.profile)
            except Exception as err:  # report the failed try, keep measuring the others
                print(f"{agent:7} {v:19} failed: {type(err).__name__}: {str(err)[:80]}")
                continue
            gflops = flops / 1e9
            print(
                f"{agent:7} {v:19} {rate:>10.2f} {gflops:>13.2f} {rate * gflops:>9.1f} "
                f"{100 * rate * gflops / peak32:>11.0f}%"
            )


if __name__ == "__main__":
    main()
