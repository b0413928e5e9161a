"""Statistics for the leaderboard: bootstrap confidence intervals, IQM, normalised scores.

Uses ``scipy.stats.bootstrap`` (percentile method, fixed seed so tables are reproducible) and
``scipy.stats.trim_mean`` for the interquartile mean.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20250806  # fixed: two runs of the leaderboard give identical tables


def _check(x: Sequence[float], name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    if a.size == 0:
        raise ValueError(f"{name}: empty sample; need at least one value")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite values {a[~np.isfinite(a)][:3]} in the sample")
    return a


def mean_ci(x: Sequence[float], confidence: float = 0.95,
            statistic: str = "mean") -> tuple[float, float, float]:
    """(point, low, high) of the mean (or IQM) with a percentile bootstrap interval.

    With one value, or identical values, the interval collapses to the point.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed range (0, 1)")
    a = _check(x, "x")
    fn = {"mean": np.mean, "iqm": iqm}.get(statistic)
    if fn is None:
        raise ValueError(f"statistic = {statistic!r}: allowed 'mean', 'iqm'")
    point = float(fn(a))
    if a.size < 2 or np.ptp(a) == 0.0:
        return point, point, point
    res = stats.bootstrap((a,), lambda s, axis=-1: np.apply_along_axis(fn, axis, s)
                          if statistic == "iqm" else np.mean(s, axis=axis),
                          n_resamples=BOOTSTRAP_RESAMPLES, confidence_level=confidence,
                          method="percentile", random_state=BOOTSTRAP_SEED,  # pyright: ignore
                          vectorized=True)
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return point, lo, hi


def iqm(x: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50 % (trim 25 % each side)."""
    a = _check(x, "x")
    return float(stats.trim_mean(a, 0.25))


def normalized_score(value: float, none_value: float, reference_value: float) -> float:
    """0 = no compensation, 1 = the reference controller (QPMR+FFHC); lower metric is better.

    Returns NaN-free results only: raises when the reference does not differ from no
    compensation (the score would be undefined).
    """
    den = none_value - reference_value
    if not math.isfinite(den) or abs(den) < 1e-12 * max(abs(none_value), 1e-30):
        raise ValueError(f"normalized_score: reference ({reference_value!r}) equals no "
                         f"compensation ({none_value!r}); the score is undefined")
    return (none_value - value) / den
