"""Interquartile mean and 95 % stratified-bootstrap confidence intervals (Agarwal et al. 2021)
through `rliable`, the paper's protocol; pure: arrays in, numbers out, the generator seeded."""

from __future__ import annotations

import warnings

import numpy as np

CONFIDENCE = 0.95


def _interval(scores: np.ndarray, reps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per column of `scores` (seeds × columns): IQM over the seeds and its CI (2, columns).
    Each column is its own stratum: the bootstrap resamples seeds within it."""
    from absl import logging as absl_logging
    from rliable import library as rly
    from rliable import metrics

    absl_logging.set_verbosity(absl_logging.WARNING)  # rliable logs a line per estimate

    columns = scores.shape[1]

    def iqm_per_column(m: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(m[:, j : j + 1]) for j in range(columns)])

    with warnings.catch_warnings():  # arch 7.2 warns that random_state will go; rliable uses it
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(
            {"x": scores},
            iqm_per_column,
            reps=reps,
            confidence_interval_size=CONFIDENCE,
            random_state=np.random.RandomState(seed),
        )
    return point["x"], ci["x"]


def iqm_ci(values: list[float], reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """(IQM, CI low, CI high) of one metric over seeds; a single seed gives a zero-width CI."""
    x = np.asarray(values, dtype=np.float64).reshape(-1, 1)
    if x.size == 0:
        raise ValueError("no values to summarise")
    if x.shape[0] == 1:
        return float(x[0, 0]), float(x[0, 0]), float(x[0, 0])
    point, ci = _interval(x, reps, seed)
    return float(point[0]), float(ci[0, 0]), float(ci[1, 0])


def iqm_ci_curve(
    scores: np.ndarray, reps: int = 300, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A curve's IQM and CI band at each step: scores is (seeds, steps)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape[0] == 1:
        return scores[0], scores[0], scores[0]
    point, ci = _interval(scores, reps, seed)
    return point, ci[0], ci[1]
