"""Latencies of a run of any length in bounded memory (the sim's observation → command times).

A run on a robot lasts days: 20 Hz is 1.7 million samples a day, and a list of them grows by
~55 MB a day (a Python float is 24 bytes, its slot 8). `Latencies` keeps the newest `recent`
samples exactly (the live status: percentiles of the last 2 000) and the whole run as counts in
bins of `BIN_MS`, with its exact count and maximum: the run's p50/p99 as np.percentile's, with
each order statistic known to within half a bin. Pure.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

BIN_MS = 0.05  # the whole run's percentiles to within 0.05 ms
TOP_MS = 5_000.0  # samples above land in the last bin (the max stays exact)


class Latencies:
    def __init__(self, recent: int = 2000):
        self.recent: deque[float] = deque(maxlen=recent)
        self.counts = np.zeros(int(TOP_MS / BIN_MS) + 1, np.int64)
        self.n, self.max = 0, -math.inf

    def add(self, ms: float) -> None:
        self.recent.append(ms)
        self.n += 1
        self.max = max(self.max, ms)
        self.counts[min(max(int(ms / BIN_MS), 0), len(self.counts) - 1)] += 1

    def stats_recent(self) -> dict[str, float]:
        """The newest samples, exactly (np.percentile)."""
        if not self.recent:
            return {}
        return _stats(np.percentile(self.recent, [50, 99]), max(self.recent), len(self.recent))

    def stats(self) -> dict[str, float]:
        """The whole run: p50/p99 as np.percentile's (linear between the two order statistics
        around the rank), each order statistic read as the middle of its bin, so within half a
        bin of the exact value (percentiles above TOP_MS read as TOP_MS; clipped to the max);
        the exact max and count."""
        if not self.n:
            return {}
        cum = np.cumsum(self.counts)
        ranks = np.array([0.5, 0.99]) * (self.n - 1)
        lo = np.floor(ranks)
        below = np.searchsorted(cum, lo + 1)  # the bins of order statistics lo and lo + 1
        above = np.searchsorted(cum, np.minimum(lo + 2, self.n))
        mid = lambda b: (b + 0.5) * BIN_MS  # noqa: E731
        p = mid(below) + (ranks - lo) * (mid(above) - mid(below))
        return _stats(np.minimum(p, self.max), self.max, self.n)


def _stats(p: np.ndarray, top: float, n: int) -> dict[str, float]:
    return {
        "latency_ms_p50": float(p[0]),
        "latency_ms_p99": float(p[1]),
        "latency_ms_max": float(top),
        "latency_n": n,
    }
