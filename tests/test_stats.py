"""Benchmark-report statistics: IQM, stratified bootstrap intervals, probability of improvement,
performance profiles and verdicts."""

from __future__ import annotations

import numpy as np
import pytest

rly = pytest.importorskip("rliable.metrics", reason='needs the report extra: pip install "uavpath[report]"')

from uavpath.experiments import stats  # noqa: E402
from uavpath.experiments.stats import Interval  # noqa: E402


def normal(seed: int, shape, loc=0.0, scale=1.0) -> np.ndarray:
    return np.random.default_rng(seed).normal(loc, scale, size=shape)


# --------------------------------------------------------------------------- iqm


def test_iqm_eight_values_is_mean_of_middle_four():
    x = np.array([100.0, 1.0, 7.0, 3.0, -50.0, 5.0, 2.0, 6.0])  # sorted: -50 1 2 3 5 6 7 100
    assert stats.iqm(x) == pytest.approx((2 + 3 + 5 + 6) / 4)


def test_iqm_flattens_a_runs_by_tasks_matrix():
    m = np.array([[0.0, 10.0, 1.0, 9.0], [2.0, 8.0, 3.0, 1000.0]])  # sorted: 0 1 2 3 8 9 10 1000
    assert stats.iqm(m) == pytest.approx((2 + 3 + 8 + 9) / 4)
    # Not the mean of per-task IQMs, nor of per-run IQMs.
    assert stats.iqm(m) != pytest.approx(np.mean([stats.iqm(m[:, t]) for t in range(4)]))


def test_iqm_matches_rliable():
    m = normal(0, (7, 5))
    assert stats.iqm(m) == pytest.approx(float(rly.aggregate_iqm(m)), abs=1e-12)


@pytest.mark.parametrize("name", ["mean", "iqm", "median"])
def test_batched_statistic_equals_point_statistic(name):
    # The bootstrap replicates are computed by a vectorised twin of the point statistic.
    point_fn, batch_fn = stats._STATISTICS[name]
    ms = normal(1, (3, 6, 4))
    np.testing.assert_allclose(batch_fn(ms), [point_fn(m) for m in ms], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- interval


@pytest.mark.parametrize(
    ("name", "plain"),
    [("mean", np.mean), ("iqm", lambda a: float(rly.aggregate_iqm(a))), ("median", np.median)],
)
def test_interval_point_is_the_plain_statistic_and_inside_the_ci(name, plain):
    m = normal(2, (12, 3), loc=5.0)
    ci = stats.interval(m, name, reps=500)
    assert ci.point == pytest.approx(plain(m), abs=1e-12)
    assert ci.low < ci.point < ci.high


def test_interval_accepts_a_vector_as_one_task():
    x = normal(3, 9)
    assert stats.interval(x, reps=300) == stats.interval(x[:, None], reps=300)


def test_interval_is_seeded():
    x = normal(4, (10, 2))
    assert stats.interval(x, reps=300, seed=1) == stats.interval(x, reps=300, seed=1)
    assert stats.interval(x, reps=300, seed=1) != stats.interval(x, reps=300, seed=2)


def test_interval_single_run_is_degenerate():
    ci = stats.interval(np.array([[1.0, 2.0, 4.0]]), "iqm")
    assert ci.point == ci.low == ci.high


def test_interval_coverage_of_the_mean():
    # 1000 synthetic experiments of 20 runs from N(3, 2^2). The percentile bootstrap of the mean
    # undercovers a little with few runs (plug-in sd, normal tails): ~92-93% expected at 20 runs.
    rng = np.random.default_rng(0)
    hits = []
    for k in range(1000):
        ci = stats.interval(rng.normal(3.0, 2.0, size=20), reps=500, seed=k)
        hits.append(ci.low <= 3.0 <= ci.high)
    assert 0.88 <= np.mean(hits) <= 0.975


def test_interval_shrinks_with_more_runs():
    x = normal(5, 160, scale=2.0)

    def width(ci: Interval) -> float:
        return ci.high - ci.low

    w10, w40, w160 = (width(stats.interval(x[:n], reps=1000)) for n in (10, 40, 160))
    assert w160 < w40 < w10
    assert w160 < w10 / 2  # ~1/sqrt(16) = 1/4 expected


# --------------------------------------------------------------------------- stratification


def test_a_zero_variance_task_adds_no_width():
    # Task 1 is constant at 1000, task 0 is N(0, 1). Resampling runs within each task leaves
    # task 1's mean at 1000 in every replicate, so the CI of the mean over both tasks is exactly
    # half as wide as task 0's alone. Pooling entries across tasks would mix 0s and 1000s: width ~ 100s.
    n = 10
    noisy = normal(6, n)
    both = np.stack([noisy, np.full(n, 1000.0)], axis=1)
    for name in ("mean", "iqm", "median"):
        ci = stats.interval(both, name, reps=1000)
        assert ci.high - ci.low < 5.0, name
    ci_both = stats.interval(both, reps=2000)
    ci_one = stats.interval(noisy, reps=2000)
    assert ci_both.point == pytest.approx((ci_one.point + 1000.0) / 2)
    assert ci_both.high - ci_both.low == pytest.approx((ci_one.high - ci_one.low) / 2, rel=0.15)


def test_all_tasks_constant_gives_a_degenerate_interval():
    m = np.tile([1.0, 50.0, -3.0], (6, 1))
    ci = stats.interval(m, reps=300)
    assert ci.low == pytest.approx(ci.point) and ci.high == pytest.approx(ci.point)


def test_resample_keeps_every_task_and_its_runs():
    # Each replicate's column t holds only task t's values, `runs` of them.
    runs, tasks = 5, 3
    m = np.arange(runs * tasks, dtype=float).reshape(runs, tasks)
    boot = stats._resample(np.random.default_rng(0), m, 200)
    assert boot.shape == (200, runs, tasks)
    for t in range(tasks):
        assert set(np.unique(boot[:, :, t])) <= set(m[:, t])
    # Runs are drawn independently per task: the row structure is not kept.
    assert not np.all((boot[:, :, 1] - boot[:, :, 0]) == 1.0)


# --------------------------------------------------------------------------- difference


def test_difference_of_shifted_copy_is_the_shift():
    y = normal(7, (8, 3))
    d = stats.difference(y + 2.5, y, reps=500)
    assert d.point == pytest.approx(2.5)
    assert d.low < 2.5 < d.high


def test_difference_sign_on_separated_samples():
    x, y = normal(8, (10, 2), loc=5.0), normal(9, (7, 2), loc=0.0)
    d = stats.difference(x, y, reps=1000)
    assert d.point == pytest.approx(x.mean() - y.mean())
    assert d.low > 0.0
    assert stats.difference(y, x, reps=1000).high < 0.0


def test_difference_of_overlapping_samples_contains_zero():
    x, y = normal(10, 10), normal(11, 12)
    d = stats.difference(x, y, reps=1000)
    assert d.low < 0.0 < d.high


# --------------------------------------------------------------------------- probability of improvement


def test_probability_of_improvement_hand_case():
    # x=1 beats only 0 (1); x=2 ties 2 twice (1/2 + 1/2) and beats 0 (1); x=3 beats all three (3).
    p = stats.probability_of_improvement(np.array([1.0, 2.0, 3.0]), np.array([2.0, 2.0, 0.0]), reps=500)
    assert p.point == pytest.approx(6 / 9)
    assert 0.0 <= p.low <= p.point <= p.high <= 1.0


def test_probability_of_improvement_dominating_and_identical():
    x, y = normal(12, (6, 3), loc=10.0), normal(13, (5, 3))
    assert stats.probability_of_improvement(x, y, reps=300) == Interval(1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(y, x, reps=300) == Interval(0.0, 0.0, 0.0)
    assert stats.probability_of_improvement(y, y, reps=300).point == pytest.approx(0.5)


def test_probability_of_improvement_averages_tasks_and_matches_rliable():
    x = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    y = np.array([[2.0, 1.0], [2.0, 1.0], [0.0, 1.0]])
    assert stats.probability_of_improvement(x, y, reps=200).point == pytest.approx((6 / 9 + 0.0) / 2)
    x, y = normal(14, (9, 4)), normal(15, (6, 4), loc=0.3)
    p = stats.probability_of_improvement(x, y, reps=500)
    assert p.point == pytest.approx(float(rly.probability_of_improvement(x, y)))
    assert p.low < p.point < p.high


def test_probability_of_improvement_bootstrap_replicate_matches_brute_force():
    # The count-weighted replicate equals P(X > Y) recomputed on the resampled runs themselves.
    x, y = np.round(normal(16, (5, 2)), 1), np.round(normal(17, (4, 2)), 1)
    x[0, 0] = y[0, 0]  # at least one tie
    rng = np.random.default_rng(0)
    cx, cy = stats._run_counts(rng, 5, 2, 3), stats._run_counts(rng, 4, 2, 3)
    assert np.all(cx.sum(axis=2) == 5) and np.all(cy.sum(axis=2) == 4)
    expected = []
    for r in range(3):
        per_task = []
        for t in range(2):
            xs, ys = np.repeat(x[:, t], cx[r, t]), np.repeat(y[:, t], cy[r, t])
            per_task.append(np.mean([(a > b) + 0.5 * (a == b) for a in xs for b in ys]))
        expected.append(np.mean(per_task))
    np.testing.assert_allclose(stats._improvement_replicates(x, y, cx, cy), expected)


def test_probability_of_improvement_all_ties_is_one_half_everywhere():
    ci = stats.probability_of_improvement(np.ones((4, 2)), np.ones((3, 2)), reps=200)
    assert ci == Interval(0.5, 0.5, 0.5)


# --------------------------------------------------------------------------- performance profile


def test_performance_profile_matches_brute_force_count():
    a = np.round(normal(18, (6, 3)), 1)
    b = np.round(normal(19, 9, loc=0.5), 1)
    taus = np.linspace(-3.0, 3.0, 25)
    out = stats.performance_profile({"a": a, "b": b}, taus, reps=300)
    assert list(out) == ["a", "b"]
    for name, s in (("a", a), ("b", b)):
        flat = s.ravel().tolist()
        brute = [sum(v > tau for v in flat) / len(flat) for tau in taus]
        profile, low, high = out[name]
        assert profile.shape == low.shape == high.shape == (len(taus),)
        np.testing.assert_allclose(profile, brute)
        assert np.all(low <= profile + 1e-12) and np.all(profile <= high + 1e-12)
        assert np.all(np.diff(profile) <= 0)


def test_performance_profile_extreme_taus_are_certain_and_order_independent():
    a, b = normal(20, (5, 2)), normal(21, (7, 2))
    taus = np.array([-100.0, 0.0, 100.0])
    out = stats.performance_profile({"a": a, "b": b}, taus, reps=300)
    profile, low, high = out["a"]
    assert (profile[0], low[0], high[0]) == (1.0, 1.0, 1.0)
    assert (profile[2], low[2], high[2]) == (0.0, 0.0, 0.0)
    # Each algorithm is resampled on its own seeded stream: others in the dict change nothing.
    alone = stats.performance_profile({"a": a}, taus, reps=300)["a"]
    for got, want in zip(alone, out["a"], strict=True):
        np.testing.assert_array_equal(got, want)


# --------------------------------------------------------------------------- verdict


@pytest.mark.parametrize(
    ("diff", "margin", "expected"),
    [
        (Interval(1.0, 0.2, 1.8), 0.0, "holds"),
        (Interval(-1.0, -1.8, -0.2), 0.0, "does not hold"),
        (Interval(0.3, -0.1, 0.7), 0.0, "not resolved"),
        (Interval(1.0, 0.2, 1.8), 0.5, "not resolved"),
        (Interval(0.8, 0.6, 0.9), 0.5, "holds"),
        (Interval(0.3, 0.1, 0.45), 0.5, "does not hold"),
        (Interval(0.0, 0.0, 0.0), 0.0, "not resolved"),  # touching the margin does not resolve
    ],
)
def test_verdict(diff, margin, expected):
    assert stats.verdict(diff, margin) == expected


# --------------------------------------------------------------------------- bad input


def test_nan_is_rejected_everywhere():
    bad = np.array([[1.0, 2.0], [np.nan, 3.0]])
    good = np.ones((2, 2))
    for call in (
        lambda: stats.iqm(bad),
        lambda: stats.interval(bad),
        lambda: stats.difference(bad, good),
        lambda: stats.difference(good, bad),
        lambda: stats.probability_of_improvement(good, bad),
        lambda: stats.performance_profile({"a": bad}, np.array([0.0])),
    ):
        with pytest.raises(ValueError, match="NaN"):
            call()


@pytest.mark.parametrize("empty", [np.array([]), np.zeros((0, 3)), np.zeros((4, 0))])
def test_empty_is_rejected(empty):
    with pytest.raises(ValueError, match="empty"):
        stats.interval(empty)
    with pytest.raises(ValueError, match="empty"):
        stats.difference(np.ones(3), empty)


def test_mismatched_tasks_are_rejected():
    with pytest.raises(ValueError, match="same number of tasks"):
        stats.difference(np.ones((4, 2)), np.ones((4, 3)))
    with pytest.raises(ValueError, match="same number of tasks"):
        stats.probability_of_improvement(np.ones((4, 2)), np.ones(4))


def test_other_bad_arguments_are_rejected():
    x = np.ones((3, 2))
    with pytest.raises(ValueError, match="statistic"):
        stats.interval(x, "mode")
    with pytest.raises(ValueError, match="shape"):
        stats.interval(np.ones((2, 2, 2)))
    with pytest.raises(ValueError, match="confidence"):
        stats.interval(x, confidence=95)
    with pytest.raises(ValueError, match="reps"):
        stats.difference(x, x, reps=0)
    with pytest.raises(ValueError, match="taus"):
        stats.performance_profile({"a": x}, np.array([]))
    with pytest.raises(ValueError, match="at least one algorithm"):
        stats.performance_profile({}, np.array([0.0]))


# --------------------------------------------------------------------------- p-values and Holm
def test_p_value_of_separated_identical_and_null_samples():
    reps = 4000
    separated = stats.difference_p_value(np.array([10.0, 11, 12]), np.array([0.0, 1, 2]), reps=reps)
    assert separated == pytest.approx(2 / (reps + 1))  # no replicate crosses 0: the floor
    assert stats.difference_p_value(np.array([1.0, 2, 3]), np.array([1.0, 2, 3]), reps=reps) == 1.0
    # Under the null (both samples from one distribution) p is about uniform: P(p <= 0.05) ≈ 5 %.
    rng = np.random.default_rng(0)
    ps = [stats.difference_p_value(rng.normal(size=20), rng.normal(size=20), reps=1000, seed=i)
          for i in range(300)]
    assert 0.02 <= np.mean(np.array(ps) <= 0.05) <= 0.12
    assert 0.4 <= np.mean(ps) <= 0.6


def test_p_value_agrees_with_the_interval():
    rng = np.random.default_rng(1)
    for i in range(40):
        x, y = rng.normal(0.6, 1, 6), rng.normal(0, 1, 6)
        iv = stats.difference(x, y, reps=4000, seed=i)
        p = stats.difference_p_value(x, y, reps=4000, seed=i)  # the same replicates
        if p < 0.05:
            assert iv.low > 0 or iv.high < 0
        if iv.low > 0.05 or iv.high < -0.05:
            assert p < 0.1


def _holm_by_definition(p, alpha):
    """Reject H_i iff every p_j <= p_i passes its own step-down threshold."""
    m = len(p)
    order = sorted(range(m), key=lambda i: (p[i], i))
    rank = {i: r for r, i in enumerate(order)}
    return [all(p[j] <= alpha / (m - rank[j]) for j in order[: rank[i] + 1]) for i in range(m)]


def test_holm_textbook_case_and_against_its_definition():
    # Sorted 0.005 <= 0.05/4, 0.01 <= 0.05/3, then 0.03 > 0.05/2 stops: 0.03 and 0.04 are kept.
    assert stats.holm(np.array([0.01, 0.04, 0.03, 0.005])).tolist() == [True, False, False, True]
    assert stats.holm(np.array([0.04, 0.04])).tolist() == [False, False]  # Bonferroni would keep both too
    assert stats.holm(np.array([0.02, 0.04]), alpha=0.05).tolist() == [True, True]  # 0.02<=.025, 0.04<=.05
    rng = np.random.default_rng(2)
    for _ in range(200):
        p = rng.uniform(0, 0.1, rng.integers(1, 12)) ** rng.uniform(0.5, 3)
        assert stats.holm(p, 0.05).tolist() == _holm_by_definition(p.tolist(), 0.05)
    with pytest.raises(ValueError, match="probabilities"):
        stats.holm(np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match="alpha"):
        stats.holm(np.array([0.5]), alpha=0.0)
