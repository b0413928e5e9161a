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
    # a reference worse than no compensation (Condition 2): it scores -1, and a lower ripple
    # still scores higher (the plain ratio would rank a policy higher the worse it does)
    assert normalized_score(3.0, 2.0, 2.5) == pytest.approx(-2.0)
    assert normalized_score(2.5, 2.0, 2.5) == pytest.approx(-1.0)
    assert normalized_score(1.0, 2.0, 2.5) == pytest.approx(2.0)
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


def test_probability_of_improvement_pairs_the_seeds_and_weighs_entries_equally():
    from ieds_gym.evaluation.stats import iqm_ci, probability_of_improvement

    # X wins every seed of the first entry and loses every seed of the second (of 3 and 7
    # seeds): each entry weighs the same, so P = 0.5 however many seeds each holds
    x = [[2.0, 3.0, 4.0], [0.0] * 7]
    y = [[1.0, 2.0, 3.0], [1.0] * 7]
    assert probability_of_improvement(x, y) == (0.5, 0.5, 0.5)
    # ties count one half; NaN drops its pair; a diverged run (-inf) loses and ties with itself
    assert probability_of_improvement([[1.0, 2.0]], [[1.0, 1.0]])[0] == 0.75
    assert probability_of_improvement([[np.nan, 2.0]], [[5.0, 1.0]])[0] == 1.0
    assert probability_of_improvement([[-np.inf, -np.inf]], [[0.0, -np.inf]])[0] == 0.25
    # pairing: a 1 % gain on every drive of a widely spread group is certain, although the
    # two groups' IQM intervals overlap almost entirely
    rng = np.random.default_rng(5)
    drives = [rng.uniform(1.0, 3.0, 10) for _ in range(3)]
    better = [-0.99 * d for d in drives]
    p, lo, hi = probability_of_improvement(better, [-d for d in drives])
    assert (p, lo, hi) == (1.0, 1.0, 1.0)
    a, b = iqm_ci([-v for v in better]), iqm_ci(drives)
    assert a[2] > b[1]  # the unpaired intervals overlap
    # one stratum of 40 seeds, 30 wins: the bootstrap interval of a share is about
    # p +- 1.96 sqrt(p (1 - p) / n), and reproducible
    w = np.r_[np.ones(30), -np.ones(10)]
    p, lo, hi = probability_of_improvement([w], [np.zeros(40)])
    half = 1.96 * np.sqrt(0.75 * 0.25 / 40)
    assert p == 0.75 and lo == pytest.approx(p - half, abs=0.03)
    assert hi == pytest.approx(p + half, abs=0.03)
    assert probability_of_improvement([w], [np.zeros(40)]) == (p, lo, hi)


def test_probability_of_improvement_errors_name_the_problem():
    from ieds_gym.evaluation.stats import probability_of_improvement

    with pytest.raises(ValueError, match="x_groups has 2 strata, y_groups 1"):
        probability_of_improvement([[1.0], [2.0]], [[1.0]])
    with pytest.raises(ValueError, match="stratum 0: 2 values of X against 1 of Y"):
        probability_of_improvement([[1.0, 2.0]], [[1.0]])
    with pytest.raises(ValueError, match=r"\+inf"):
        probability_of_improvement([[np.inf]], [[1.0]])
    with pytest.raises(ValueError, match="no pair without NaN"):
        probability_of_improvement([[np.nan]], [[1.0]])
    with pytest.raises(ValueError, match="confidence = 1.5: allowed range"):
        probability_of_improvement([[1.0]], [[0.0]], confidence=1.5)
