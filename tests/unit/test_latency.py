"""shared/runtime/latency.py: the sim's latencies in bounded memory, the run's percentiles within
a bin."""

from __future__ import annotations

import numpy as np
import pytest

from shared.runtime.latency import BIN_MS, Latencies


@pytest.mark.timeout(60)
def test_whole_run_percentiles_within_one_bin_and_recent_exact():
    rng = np.random.default_rng(0)
    samples = np.concatenate([rng.gamma(4.0, 2.0, 50_000), [0.0, 80.0, 9_999.0]])
    lat = Latencies(recent=2000)
    for ms in samples:
        lat.add(float(ms))
    whole, exact = lat.stats(), np.percentile(samples, [50, 99])
    assert whole["latency_n"] == len(samples) and whole["latency_ms_max"] == 9_999.0
    assert abs(whole["latency_ms_p50"] - exact[0]) <= BIN_MS
    assert abs(whole["latency_ms_p99"] - exact[1]) <= BIN_MS
    recent = lat.stats_recent()
    tail = samples[-2000:]
    assert recent["latency_n"] == 2000 and recent["latency_ms_max"] == tail.max()
    assert recent["latency_ms_p99"] == pytest.approx(np.percentile(tail, 99))


@pytest.mark.timeout(60)
def test_memory_does_not_grow_with_the_run():
    lat = Latencies(recent=100)
    size = lat.counts.nbytes
    for i in range(20_000):
        lat.add(i % 97 / 3.0)
    assert len(lat.recent) == 100 and lat.counts.nbytes == size and lat.n == 20_000


def test_sparse_samples_interpolate_as_numpy():
    lat = Latencies()
    for ms in (1.0, 100.0):
        lat.add(ms)
    s, exact = lat.stats(), np.percentile([1.0, 100.0], [50, 99])
    assert abs(s["latency_ms_p50"] - exact[0]) <= BIN_MS / 2 + 1e-9
    assert abs(s["latency_ms_p99"] - exact[1]) <= BIN_MS / 2 + 1e-9


def test_empty_and_one_sample():
    lat = Latencies()
    assert lat.stats() == {} and lat.stats_recent() == {}
    lat.add(7.3)
    s = lat.stats()
    assert s["latency_n"] == 1 and s["latency_ms_max"] == 7.3
    assert abs(s["latency_ms_p50"] - 7.3) <= BIN_MS and s["latency_ms_p99"] <= 7.3
