"""Process-level speed settings: glibc's allocator on Linux (`tune_allocator`), and which library
does the fp32 CPU matmuls (`route_matmuls`, applied by `make_agent`).

The allocator.

A DREDQ update at the paper's sizes allocates and frees tensors of ~80 MB many times. glibc serves
blocks that large with fresh `mmap`s, so every update page-faults ~2 GB of memory in anew and hands
it back; measured on the 2-core CPU here that is ~30 % of the update time. Keeping large blocks on
the heap (no mmap) and never trimming it makes them reuse the same pages (without it DREDQ does
~25 % fewer updates/s: benchmarks/learner.py). The price: a learner's peak memory stays reserved.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import torch

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # from <malloc.h>
_DEFAULT_MMAP_MAX = 65536


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc if hasattr(libc, "mallopt") else None  # musl has no mallopt
    except OSError:
        return None


def tune_allocator(enabled: bool = True) -> bool:
    """Keep large allocations on the heap and untrimmed (True), or restore glibc's defaults
    (False). Returns whether the setting was applied (False off glibc)."""
    libc = _libc()
    if libc is None:
        return False
    if enabled:
        ok = libc.mallopt(_M_MMAP_MAX, 0) == 1 and libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    else:
        ok = libc.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX) == 1
        ok = ok and libc.mallopt(_M_TRIM_THRESHOLD, 128 * 1024) == 1
    log.debug("glibc allocator tuning %s: %s", "on" if enabled else "off", ok)
    return ok


def trim_heap() -> bool:
    """Hand the heap's free pages back to the system once (`malloc_trim`): after a one-off
    big transient — a checkpoint read or written — that the tuned allocator would otherwise
    keep for good (a restarted learner held its replay twice). False off glibc."""
    libc = _libc()
    if libc is None or not hasattr(libc, "malloc_trim"):
        return False
    return bool(libc.malloc_trim(0))


# The matmuls. torch's fp32 CPU matmuls (mm, bmm, addmm and linear, in eager code and from
# Inductor's graphs alike; products of m·k·n ≤ 4096 stay on MKL either way) call MKL, which on an
# AMD CPU runs its AVX2 code: on the AVX-512 EPYCs here (Zen 5) that is ~70 GFLOP/s a core, where
# oneDNN, which torch also carries, does 111–196 for the networks' shapes (benchmarks/matmul.py)
# and the public code's XLA ~110. torch sends fp32 matmuls to oneDNN when
# `torch.backends.mkldnn.matmul.fp32_precision` is "bf16": that setting *allows* oneDNN to compute
# in bf16, and on a CPU with AMX (recent Intel Xeons) it does. On these AMD CPUs oneDNN has no
# such kernel and computes fp32 (its avx512_core brgemm), which a probe checks before the route is
# taken: fp32 products agree with float64 to ~1e-6 relative, bf16 ones to ~1e-3. (With the route
# on, torch's legacy `torch.get_float32_matmul_precision()` raises — Inductor's max-autotune calls
# it; the default compile does not — and `torch.set_float32_matmul_precision` would undo it.)
MATMUL_ROUTES = ("auto", "mkl", "onednn")
PROBE_RTOL = 1e-5  # fp32 rounding of these probes ≤ ~2e-6; bf16 inputs give ~1e-3
_route: dict[str, str] = {}  # {"taken": route}: the decision, once per process


def _avx512() -> bool:
    return torch.backends.cpu.get_cpu_capability() == "AVX512"


def _amd() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return "AuthenticAMD" in f.read(4096)
    except OSError:
        return False


def relative_error(got: torch.Tensor, exact: torch.Tensor) -> float:
    """The largest error of a product against its float64 value, relative to its largest entry."""
    return ((got.double() - exact).abs().max() / exact.abs().max()).item()


def _probe_is_fp32() -> bool:
    """Products with the oneDNN route on, against float64: True where they are fp32's. A batch
    row (acting), the layers' shapes, a batched product, a transposed operand (as every
    backward has), a large square."""
    g = torch.Generator().manual_seed(0)
    worst = 0.0
    cases = [((), 1, 302, 256), ((), 128, 302, 256), ((4,), 256, 512, 64), ((), 512, 512, 512)]
    for batch, m, k, n in cases:
        a = torch.randn(*batch, m, k, generator=g)
        b = torch.randn(*batch, k, n, generator=g)
        column_major = (a.mT.contiguous().mT, b.mT.contiguous().mT)  # the same values
        for x, y in ((a, b), column_major):
            exact = torch.matmul(x.double(), y.double())
            worst = max(worst, relative_error(torch.matmul(x, y), exact))
    return worst <= PROBE_RTOL


def route_matmuls(requested: str | None = None) -> str:
    """Send this process's fp32 CPU matmuls to oneDNN where that is faster and exact: "auto"
    (the default; env SRRL_MATMUL) takes it on an AMD CPU with AVX-512 when the probe passes,
    "onednn" on any AVX-512 CPU where the probe passes (else ValueError), "mkl" never. Decided
    once per process (a later request for the other route raises); returns the route taken,
    "onednn" or "mkl"."""
    source = "matmul route" if requested else "SRRL_MATMUL"
    want = requested or os.environ.get("SRRL_MATMUL", "auto")
    if want not in MATMUL_ROUTES:
        raise ValueError(f"{source}={want!r}: expected one of {', '.join(MATMUL_ROUTES)}")
    if _route:
        if want != "auto" and want != _route["taken"]:
            raise ValueError(f"matmuls already routed to {_route['taken']}, not {want!r}")
        return _route["taken"]
    taken = "mkl"
    if want == "onednn" and not (torch.backends.mkldnn.is_available() and _avx512()):
        raise ValueError(f"{source}=onednn: torch sends fp32 matmuls to oneDNN on AVX-512 CPUs "
                         f"only (this one: {torch.backends.cpu.get_cpu_capability()})")  # fmt: skip
    if want == "onednn" or (want == "auto" and _avx512() and _amd()):
        before = torch.backends.mkldnn.matmul.fp32_precision
        exact = False
        try:
            torch.backends.mkldnn.matmul.fp32_precision = "bf16"
            exact = _probe_is_fp32()
        finally:
            if not exact:
                torch.backends.mkldnn.matmul.fp32_precision = before
        if exact:
            taken = "onednn"
        elif want == "onednn":
            raise ValueError(f"{source}=onednn: oneDNN computes fp32 matmuls in bf16 here")
    _route["taken"] = taken
    log.info("fp32 CPU matmuls on %s (asked: %s; shared/rl/perf.py)", taken, want)
    return taken


@contextmanager
def mkl_matmuls() -> Iterator[None]:
    """MKL for the fp32 CPU matmuls inside the block, whatever the route (benchmarks: before
    and after in one process; the route is read at every matmul, captured graphs' too). The
    route is decided first, so that a `make_agent` inside the block cannot turn it back on."""
    route_matmuls()
    before = torch.backends.mkldnn.matmul.fp32_precision
    torch.backends.mkldnn.matmul.fp32_precision = "none"
    try:
        yield
    finally:
        torch.backends.mkldnn.matmul.fp32_precision = before


@contextmanager
def cuda_matmul_precision(precision: str | None) -> Iterator[None]:
    """The fp32 CUDA matmuls inside the block in `precision` ("tf32": tensor cores, inputs
    rounded to TF32's 10-bit mantissa, fp32 range and accumulation; "ieee": fp32), then as they
    were; None leaves them alone. An agent with `amp=tf32` runs its updates in such a block, so
    a second agent of the process (the SRRL trainer's other role) keeps its own."""
    if precision is None:
        yield
        return
    before = torch.backends.cuda.matmul.fp32_precision
    torch.backends.cuda.matmul.fp32_precision = precision
    try:
        yield
    finally:
        torch.backends.cuda.matmul.fp32_precision = before
