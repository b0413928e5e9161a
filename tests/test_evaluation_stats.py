import numpy as np
import pytest

from ieds_gym.evaluation.stats import iqm, mean_ci, normalized_score


def test_mean_ci_contains_mean_and_is_reproducible():
    rng = np.random.default_rng(1)
    x = rng.normal(5.0, 1.0, size=30)
    p, lo, hi = mean_ci(x)
    assert p == pytest.approx(x.mean())
    assert lo < p < hi
    # roughly the normal-theory width 2 * 1.96 * s / sqrt(n)
    assert hi - lo == pytest.approx(2 * 1.96 * x.std(ddof=1) / np.sqrt(30), rel=0.25)
    assert mean_ci(x) == (p, lo, hi)


def test_mean_ci_degenerate_and_errors():
    assert mean_ci([3.0]) == (3.0, 3.0, 3.0)
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="empty"):
        mean_ci([])
    with pytest.raises(ValueError, match="non-finite"):
        mean_ci([1.0, np.nan])
    with pytest.raises(ValueError, match="confidence = 1.5"):
        mean_ci([1.0, 2.0], confidence=1.5)


def test_iqm_trims_outliers():
    x = [1, 2, 3, 4, 5, 6, 7, 1000]
    assert iqm(x) == pytest.approx(np.mean([3, 4, 5, 6]))
    p, lo, hi = mean_ci(x, statistic="iqm")
    assert p == pytest.approx(4.5) and lo <= p <= hi


def test_normalized_score():
    assert normalized_score(2.37, 2.37, 1.30) == 0.0
    assert normalized_score(1.30, 2.37, 1.30) == pytest.approx(1.0)
    assert normalized_score(0.5, 2.37, 1.30) > 1.0
    with pytest.raises(ValueError, match="undefined"):
        normalized_score(1.0, 2.0, 2.0)


def test_iqm_ci_is_a_stratified_bootstrap():
    from ieds_gym.evaluation.stats import iqm_ci

    rng = np.random.default_rng(3)
    groups = [rng.normal(0.0, 1.0, 10), rng.normal(100.0, 1.0, 10)]
    p, lo, hi = iqm_ci(groups)
    assert p == pytest.approx(iqm(np.concatenate(groups)))
    assert lo <= p <= hi and iqm_ci(groups) == (p, lo, hi)
    # pooled resampling mixes the entries' scales (a resample may hold 14 of one entry); the
    # stratified one keeps 10 + 10, so its interval is much narrower
    _, plo, phi = mean_ci(np.concatenate(groups), statistic="iqm")
    assert hi - lo < 0.5 * (phi - plo)
    # one stratum: the percentile bootstrap of the IQM, as scipy computes it
    _, slo, shi = mean_ci(groups[0], statistic="iqm")
    _, olo, ohi = iqm_ci(groups[:1])
    assert ohi - olo == pytest.approx(shi - slo, rel=0.3)
    assert iqm_ci([[1.0, 1.0], [2.0]]) == (pytest.approx(4 / 3), pytest.approx(4 / 3),
                                           pytest.approx(4 / 3))
    with pytest.raises(ValueError, match="empty"):
        iqm_ci([[], []])
