"""Statistics for the leaderboard: bootstrap confidence intervals, IQM, normalised scores and
the probability of improvement between two policies.

Per (policy, entry, metric): the mean over seeds with a percentile bootstrap interval
(``scipy.stats.bootstrap``). Aggregated over the suite: the interquartile mean (IQM,
``scipy.stats.trim_mean``) with a *stratified* bootstrap over (entry, seed), the field's norm
(Agarwal et al., "Deep RL at the edge of the statistical precipice", NeurIPS 2021; rliable's
``StratifiedBootstrap``): each resample redraws the seeds within every entry, so the interval
covers the seed-to-seed variation without mixing the entries' very different scales. Fixed
seeds make two runs of the leaderboard give identical tables.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20250806  # fixed: two runs of the leaderboard give identical tables


def _check(x: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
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


def iqm_ci(groups: Sequence[Sequence[float]], confidence: float = 0.95
           ) -> tuple[float, float, float]:
    """(IQM, low, high) over all values, with a stratified percentile bootstrap interval.

    Args:
        groups: the values of each stratum (a suite entry: one value per seed); empty groups
            are skipped, groups may differ in size (a diverged seed has no value).
        confidence: interval coverage, in (0, 1).

    Each of :data:`BOOTSTRAP_RESAMPLES` resamples draws, within every group, as many values as
    it holds, with replacement, and takes the IQM of their union; the interval is the
    percentile interval of those IQMs. This is rliable's ``StratifiedBootstrap`` with
    ``aggregate_iqm`` (tasks = entries, runs = seeds), written with numpy because rliable
    1.2.0 (the latest) needs ``arch``, which does not import with pandas 3.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed range (0, 1)")
    arrays = [_check(g, f"groups[{i}]") for i, g in enumerate(groups) if len(g)]
    if not arrays:
        raise ValueError("groups: empty sample; need at least one value")
    point = iqm(np.concatenate(arrays))
    if all(a.size < 2 or np.ptp(a) == 0.0 for a in arrays):
        return point, point, point  # no resample differs from the sample
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    draws = np.concatenate([a[rng.integers(0, a.size, (BOOTSTRAP_RESAMPLES, a.size))]
                            for a in arrays], axis=1)
    boot = stats.trim_mean(draws, 0.25, axis=1)
    lo, hi = np.percentile(boot, [50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)])
    return point, float(lo), float(hi)


def probability_of_improvement(x_groups: Sequence[Sequence[float]],
                               y_groups: Sequence[Sequence[float]],
                               confidence: float = 0.95) -> tuple[float, float, float]:
    """(P, low, high): the probability that X does better than Y on a seed of an entry, with a
    stratified percentile bootstrap interval; higher values are better (negate a cost).

    Args:
        x_groups: per stratum (a suite entry), policy X's values on its seeds.
        y_groups: policy Y's values on the same seeds, in the same order. NaN is a missing
            value (its pair is dropped; a stratum with no pair is skipped); ``-inf`` is the
            worst value (a diverged run), which loses to any other and ties with itself.
        confidence: interval coverage, in (0, 1).

    Per stratum, P is the share of its seeds on which X is better (a tie counts one half);
    the point is the mean over strata, so that every entry weighs the same. This is rliable's
    ``probability_of_improvement`` (Agarwal et al. 2021) for *paired* runs: the leaderboard runs
    every policy on the same drives and seeds, so each seed is compared with its own pair, not
    with every run of the other policy (the Mann-Whitney form rliable uses for unpaired runs).
    Each resample redraws the seeds within every stratum, the same draw for both policies.
    P = 0.5 is a tie; an interval that holds 0.5 does not tell the two apart.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence!r}: allowed range (0, 1)")
    if len(x_groups) != len(y_groups):
        raise ValueError(f"x_groups has {len(x_groups)} strata, y_groups {len(y_groups)}; "
                         "they must pair up")
    wins = []
    for i, (xg, yg) in enumerate(zip(x_groups, y_groups, strict=True)):
        x, y = np.asarray(xg, dtype=float), np.asarray(yg, dtype=float)
        if x.shape != y.shape or x.ndim != 1:
            raise ValueError(f"stratum {i}: {x.size} values of X against {y.size} of Y; "
                             "they must pair up seed by seed")
        ok = ~np.isnan(x) & ~np.isnan(y)
        if np.isposinf(x[ok]).any() or np.isposinf(y[ok]).any():
            raise ValueError(f"stratum {i}: +inf among the values; the worst value is -inf")
        if ok.any():
            wins.append((x[ok] > y[ok]) + 0.5 * (x[ok] == y[ok]))
    if not wins:
        raise ValueError("x_groups, y_groups: no pair without NaN; need at least one")
    point = float(np.mean([w.mean() for w in wins]))
    if all(w.size < 2 or np.ptp(w) == 0.0 for w in wins):
        return point, point, point
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    boot = np.mean([w[rng.integers(0, w.size, (BOOTSTRAP_RESAMPLES, w.size))].mean(axis=1)
                    for w in wins], axis=0)
    lo, hi = np.percentile(boot, [50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)])
    return point, float(lo), float(hi)


def iqm(x: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (trim 25 % each side)."""
    a = _check(x, "x")
    return float(stats.trim_mean(a, 0.25))


def normalized_score(value: float, none_value: float, reference_value: float) -> float:
    """The improvement over no compensation in units of the reference's distance from it:
    ``(none - value) / |none - reference|``; 0 = no compensation, 1 = the reference controller
    (QPMR+FFHC) where it helps; lower metric is better, higher score is better on every entry.

    Where the reference is *worse* than no compensation (Condition 2: QPMR+FFHC raises the
    ripple under the load shock) it scores -1, and a policy that lowers the ripple still
    scores above 0: the plain ratio ``(none - value) / (none - reference)`` would flip sign
    there and rank a policy higher the more it raised the ripple.

    Returns NaN-free results only: raises when the reference does not differ from no
    compensation by more than 1e-9 of it (the score would be undefined).
    """
    den = none_value - reference_value
    if not math.isfinite(den) or abs(den) <= 1e-9 * abs(none_value):
        raise ValueError(f"normalized_score: reference ({reference_value!r}) equals no "
                         f"compensation ({none_value!r}); the score is undefined")
    return (none_value - value) / abs(den)
