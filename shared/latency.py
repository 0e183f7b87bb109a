"""Latencies of a run of any length in bounded memory (the sim's observation → command times).

A run on a robot lasts days: 20 Hz is 1.7 million samples a day, and a list of them grows by
~55 MB a day (a Python float is 24 bytes, its slot 8). `Latencies` keeps the newest `recent`
samples exactly (the live status: percentiles of the last 2 000) and the whole run as counts in
bins of `BIN_MS`, with its exact count and maximum: the run's p50/p99 to within one bin. Pure.
"""

from __future__ import annotations

from collections import deque

import numpy as np

BIN_MS = 0.05  # the whole run's percentiles to within 0.05 ms
TOP_MS = 5_000.0  # samples above land in the last bin (the max stays exact)


class Latencies:
    def __init__(self, recent: int = 2000):
        self.recent: deque[float] = deque(maxlen=recent)
        self.counts = np.zeros(int(TOP_MS / BIN_MS) + 1, np.int64)
        self.n, self.max = 0, 0.0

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
        """The whole run: p50/p99 as the middle of the bin that holds them (clipped to the
        exact max), the exact max and count."""
        if not self.n:
            return {}
        cum = np.cumsum(self.counts)
        ranks = [q * (self.n - 1) for q in (0.5, 0.99)]  # np.percentile's order statistics
        bins = np.searchsorted(cum, np.floor(ranks) + 1)
        return _stats(np.minimum((bins + 0.5) * BIN_MS, self.max), self.max, self.n)


def _stats(p: np.ndarray, top: float, n: int) -> dict[str, float]:
    return {
        "latency_ms_p50": float(p[0]),
        "latency_ms_p99": float(p[1]),
        "latency_ms_max": float(top),
        "latency_n": n,
    }
