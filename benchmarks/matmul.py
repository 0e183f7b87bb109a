"""fp32 matmul rate on one CPU core, MKL against oneDNN, for the networks' shapes.

Run: `python benchmarks/matmul.py [--seconds 0.3] [--threads 1]`. torch calls MKL for fp32 CPU
matmuls; shared/rl/perf.py sends them to oneDNN instead where that is exact fp32 (an AMD CPU with
AVX-512: MKL runs its AVX2 code there). For each shape (m × k) @ (k × n), as one product and as a
batch of 10 (an ensemble's bmm), this prints GFLOP/s on each library, their ratio, and each one's
largest error against float64 relative to the largest entry (fp32 rounding: ~1e-6; bf16: ~1e-3).
"""

from __future__ import annotations

import argparse
import time

import torch

from shared.rl.perf import mkl_matmuls, relative_error, route_matmuls

# (m, k, n): SAC `small`'s critic and actor layers, the paper's, a batch and a half, and DREDQ's
# quantile layers (rows = batch × quantiles)
SHAPES = [(128, 302, 128), (128, 128, 128), (256, 128, 128), (128, 302, 256), (256, 256, 256)]
SHAPES += [(4096, 512, 256), (4096, 64, 128), (4096, 512, 512)]
MEMBERS = 10


def rate(a: torch.Tensor, b: torch.Tensor, flop: float, seconds: float) -> float:
    a @ b
    reps, start = 0, time.perf_counter()
    while reps < 3 or time.perf_counter() - start < seconds:
        a @ b
        reps += 1
    return flop * reps / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=0.3, help="timing per cell")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    route = route_matmuls()
    cap = torch.backends.cpu.get_cpu_capability()
    print(f"torch {torch.__version__}, {args.threads} thread(s), CPU capability {cap}")
    print(f"the agents' route here: {route}")
    if route != "onednn":
        print("(oneDNN is not taken here: both columns are MKL's)")
    print(f"{'shape m×k×n':16} {'batch':>5} {'MKL GF/s':>9} {'oneDNN':>8} {'×':>5} {'err MKL':>8} "
          f"{'err oneDNN':>10}")  # fmt: skip
    g = torch.Generator().manual_seed(0)
    for m, k, n in SHAPES:
        for batch in ((), (MEMBERS,)):
            a = torch.randn(*batch, m, k, generator=g)
            b = torch.randn(*batch, k, n, generator=g)
            exact = a.double() @ b.double()
            flop = 2.0 * m * k * n * (batch[0] if batch else 1)
            with mkl_matmuls():
                mkl = rate(a, b, flop, args.seconds)
                err_mkl = relative_error(a @ b, exact)
            fast = rate(a, b, flop, args.seconds)
            err_fast = relative_error(a @ b, exact)
            size = f"{m}×{k}×{n}"
            print(f"{size:16} {batch[0] if batch else 1:>5} {mkl:>9.0f} {fast:>8.0f} "
                  f"{fast / mkl:>5.2f} {err_mkl:>8.1e} {err_fast:>10.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
