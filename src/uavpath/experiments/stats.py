"""Statistics for multi-seed benchmark reports, after Agarwal et al. (2021), "Deep RL at the edge of
the statistical precipice" (`rliable <https://github.com/google-research/rliable>`_).

Scores are a ``(runs, tasks)`` matrix: one row per independent run (seed), one column per task
(scenario); a ``(runs,)`` vector is one task. Confidence intervals are percentile bootstraps,
*stratified*: each replicate resamples ``runs`` runs with replacement within every task
independently, so each task keeps its own number of runs and a task's spread never leaks into
another task's. Point estimates use :mod:`rliable.metrics`; the bootstrap is a seeded,
vectorised numpy one here, because ``rliable.library`` draws its resampling indices from numpy's
global RNG (its ``random_state`` does not reach them) and calls the statistic once per replicate.

Memory is ``O(reps * runs * tasks)`` floats per call.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

try:
    import scipy.stats
    from rliable import metrics as _rly
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        f'uavpath.experiments.stats needs rliable (and scipy): pip install "uavpath[report]" ({err})'
    ) from err

__all__ = [
    "Interval",
    "difference",
    "interval",
    "iqm",
    "performance_profile",
    "probability_of_improvement",
    "verdict",
]


@dataclass(frozen=True)
class Interval:
    """A point estimate with a confidence interval ``[low, high]``."""

    point: float
    low: float
    high: float


# --------------------------------------------------------------------------- validation


def _as_scores(scores: np.ndarray, name: str = "scores") -> np.ndarray:
    """A finite, non-empty ``(runs, tasks)`` float matrix; a ``(runs,)`` vector becomes one task."""
    a = np.asarray(scores, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{name} must be (runs,) or (runs, tasks), got shape {np.shape(scores)}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {np.shape(scores)}): need at least one run and one task")
    if not np.all(np.isfinite(a)):
        bad = int(np.sum(~np.isfinite(a)))
        raise ValueError(f"{name} contains {bad} NaN or infinite entries; drop or fill them first")
    return a


def _check_pair(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = _as_scores(x, "x"), _as_scores(y, "y")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must have the same number of tasks, got {x.shape[1]} and {y.shape[1]}")
    return x, y


def _check_bootstrap(reps: int, confidence: float) -> None:
    if int(reps) != reps or reps < 1:
        raise ValueError(f"reps must be a positive integer, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")


# --------------------------------------------------------------------------- bootstrap


def _resample(rng: np.random.Generator, scores: np.ndarray, reps: int) -> np.ndarray:
    """Stratified bootstrap replicates of a ``(runs, tasks)`` matrix, shape ``(reps, runs, tasks)``.

    Every (replicate, task) draws its own ``runs`` run indices with replacement: runs are
    resampled within each task, never across tasks.
    """
    runs, tasks = scores.shape
    idx = rng.integers(runs, size=(reps, runs, tasks))
    return scores[idx, np.arange(tasks)]


def _run_counts(rng: np.random.Generator, runs: int, tasks: int, reps: int) -> np.ndarray:
    """How often each run is drawn, per (replicate, task): ``(reps, tasks, runs)``, rows sum to ``runs``.

    The same stratified resampling as :func:`_resample`, in a form that lets a pairwise statistic be
    a weighted sum instead of a ``(runs_x, runs_y)`` gather per replicate.
    """
    return rng.multinomial(runs, np.full(runs, 1.0 / runs), size=(reps, tasks))


def _improvement_replicates(x: np.ndarray, y: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """Bootstrap replicates ``(reps,)`` of average ``P(X > Y)`` from run counts ``(reps, tasks, n)``.

    A resampled run drawn ``c`` times enters ``c`` times as many pairs, so the resampled ``U`` is a
    count-weighted sum of the original pairwise wins.
    """
    # wins[t, i, j]: 1 if run i of X beats run j of Y on task t, 1/2 on a tie.
    xt, yt = x.T[:, :, None], y.T[:, None, :]
    wins = (xt > yt) + 0.5 * (xt == yt)
    per_task = np.einsum("rti,tij,rtj->rt", cx, wins, cy) / (x.shape[0] * y.shape[0])
    return per_task.mean(axis=1)


def _percentiles(replicates: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """Percentile CI bounds along axis 0 of ``replicates`` (``(reps, ...)``)."""
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(replicates, [tail, 1.0 - tail], axis=0)
    return low, high


# Batched statistics: ``(reps, runs, tasks) -> (reps,)``. Each must equal its rliable/point
# counterpart on a single matrix (the tests check it), so replicates and point estimate agree.
def _batch_mean(s: np.ndarray) -> np.ndarray:
    return s.mean(axis=1).mean(axis=1)  # mean of per-task means, as rliable.metrics.aggregate_mean


def _batch_iqm(s: np.ndarray) -> np.ndarray:
    return scipy.stats.trim_mean(s.reshape(len(s), -1), proportiontocut=0.25, axis=1)


def _batch_median(s: np.ndarray) -> np.ndarray:
    return np.median(s.reshape(len(s), -1), axis=1)


_STATISTICS: dict[str, tuple[Callable[[np.ndarray], float], Callable[[np.ndarray], np.ndarray]]] = {
    "mean": (_rly.aggregate_mean, _batch_mean),
    "iqm": (_rly.aggregate_iqm, _batch_iqm),
    # Median of all runs x tasks, not rliable's median of per-task means: the latter is just the
    # mean on a single task, which is the common case here (one scenario, many seeds).
    "median": (lambda s: np.median(s), _batch_median),
}


# --------------------------------------------------------------------------- public API


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries of a score matrix.

    rliable's definition: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``, i.e. sort the
    flattened scores, drop ``floor(0.25 * n)`` from each end and average the rest.

    Args:
      scores: ``(runs,)`` or ``(runs, tasks)``.

    Returns:
      The IQM as a float.
    """
    return float(_rly.aggregate_iqm(_as_scores(scores)))


def interval(
    scores: np.ndarray,
    statistic: str = "mean",
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Interval:
    """An aggregate score with a percentile stratified-bootstrap confidence interval.

    Args:
      scores: ``(runs,)`` or ``(runs, tasks)``; NaN or infinite entries raise ``ValueError``.
      statistic: ``"mean"`` (mean of per-task means), ``"iqm"`` (:func:`iqm`) or ``"median"``
        (median of all runs x tasks entries).
      reps: Bootstrap replicates.
      confidence: Coverage of the interval, e.g. ``0.95``.
      seed: Seed of the resampling; the same inputs and seed give the same interval.

    Returns:
      ``Interval(point, low, high)``. With a single run there is nothing to resample and
      ``point == low == high``.
    """
    if statistic not in _STATISTICS:
        raise ValueError(f"statistic must be one of {sorted(_STATISTICS)}, got {statistic!r}")
    _check_bootstrap(reps, confidence)
    scores = _as_scores(scores)
    point_fn, batch_fn = _STATISTICS[statistic]
    point = float(point_fn(scores))
    if scores.shape[0] == 1:
        return Interval(point, point, point)
    replicates = batch_fn(_resample(np.random.default_rng(seed), scores, reps))
    low, high = _percentiles(replicates, confidence)
    return Interval(point, float(low), float(high))


def difference(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Interval:
    """``mean(x) - mean(y)`` for two independent samples of runs, with a bootstrap CI.

    The runs of ``x`` and of ``y`` are resampled independently of each other (they are different
    seeds, not paired), each stratified per task. Means are means of per-task means.

    Args:
      x: ``(n_x,)`` or ``(n_x, tasks)``.
      y: ``(n_y,)`` or ``(n_y, tasks)``, the same number of tasks as ``x``.
      reps: Bootstrap replicates.
      confidence: Coverage of the interval.
      seed: Seed of the resampling.

    Returns:
      ``Interval(point, low, high)`` of ``mean(x) - mean(y)``.
    """
    _check_bootstrap(reps, confidence)
    x, y = _check_pair(x, y)
    point = float(_rly.aggregate_mean(x) - _rly.aggregate_mean(y))
    rng = np.random.default_rng(seed)
    replicates = _batch_mean(_resample(rng, x, reps)) - _batch_mean(_resample(rng, y, reps))
    low, high = _percentiles(replicates, confidence)
    return Interval(point, float(low), float(high))


def difference_p_value(x: np.ndarray, y: np.ndarray, reps: int = 20_000, seed: int = 0) -> float:
    """Two-sided bootstrap p-value of ``mean(x) - mean(y) = 0``, resampled as :func:`difference`.

    ``p = min(1, 2 · (1 + #replicates on the far side of 0) / (reps + 1))``: the share of
    replicates that cross 0 from the point estimate's side, doubled, with the usual +1 so that
    no p is 0. Its smallest value is ``2 / (reps + 1)``, so a correction over ``m`` comparisons
    at level α needs ``reps`` well above ``2m / α`` (20 000 resolves 0.05 over 500 comparisons).
    """
    x, y = _check_pair(x, y)
    rng = np.random.default_rng(seed)
    replicates = _batch_mean(_resample(rng, x, reps)) - _batch_mean(_resample(rng, y, reps))
    point = float(_rly.aggregate_mean(x) - _rly.aggregate_mean(y))
    far = np.sum(replicates <= 0) if point > 0 else np.sum(replicates >= 0)
    return float(min(1.0, 2.0 * (1 + far) / (reps + 1)))


def holm(p_values: np.ndarray, alpha: float = 0.05) -> np.ndarray:
    """Holm-Bonferroni step-down over ``m`` p-values: which null hypotheses are rejected, ``(m,)`` bool.

    Sorted ascending, ``p_(i)`` (``i = 1 … m``) is rejected while ``p_(i) ≤ α / (m − i + 1)``;
    the first that is not stops the procedure, and it and every larger p are kept. Controls the
    family-wise error rate at ``α`` under any dependence between the comparisons (Holm 1979).
    """
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"p_values must be a vector of probabilities, got {p!r}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    order = np.argsort(p, kind="stable")
    m = p.size
    passed = p[order] <= alpha / (m - np.arange(m))
    rejected = np.zeros(m, bool)
    rejected[order] = np.cumprod(passed).astype(bool)  # stop at the first failure
    return rejected


def probability_of_improvement(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Interval:
    """Average probability of improvement ``P(X > Y)`` of algorithm X over Y, with a bootstrap CI.

    Per task, ``P(X > Y)`` is the Mann-Whitney ``U`` over ``n_x * n_y``: the fraction of (run of X,
    run of Y) pairs where X scores higher, ties counting 1/2. The result averages it over tasks
    (rliable's ``probability_of_improvement``). The CI resamples runs of ``x`` and ``y``
    independently, stratified per task.

    Args:
      x: ``(n_x, tasks)`` (or ``(n_x,)`` for one task).
      y: ``(n_y, tasks)`` (or ``(n_y,)``), the same number of tasks as ``x``.
      reps: Bootstrap replicates.
      confidence: Coverage of the interval.
      seed: Seed of the resampling.

    Returns:
      ``Interval(point, low, high)`` in ``[0, 1]``; 0.5 means neither is better.
    """
    _check_bootstrap(reps, confidence)
    x, y = _check_pair(x, y)
    (n_x, tasks), n_y = x.shape, y.shape[0]
    point = float(_rly.probability_of_improvement(x, y))
    rng = np.random.default_rng(seed)
    cx, cy = _run_counts(rng, n_x, tasks, reps), _run_counts(rng, n_y, tasks, reps)
    low, high = _percentiles(_improvement_replicates(x, y, cx, cy), confidence)
    return Interval(point, float(low), float(high))


def performance_profile(
    scores: Mapping[str, np.ndarray],
    taus: np.ndarray,
    reps: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Score distributions (rliable's performance profiles) with pointwise bootstrap CIs.

    For each threshold ``tau`` the profile is the fraction of all runs x tasks entries with
    score ``> tau``. Every algorithm is resampled with the same seed, so its result does not depend
    on which other algorithms are in ``scores`` or in what order.

    Args:
      scores: Algorithm name -> ``(runs,)`` or ``(runs, tasks)``; algorithms may differ in runs.
      taus: ``(k,)`` thresholds.
      reps: Bootstrap replicates.
      confidence: Coverage of each pointwise interval.
      seed: Seed of the resampling.

    Returns:
      Algorithm name -> ``(profile, low, high)``, each ``(k,)``.
    """
    _check_bootstrap(reps, confidence)
    taus = np.asarray(taus, dtype=np.float64)
    if taus.ndim != 1 or taus.size == 0 or not np.all(np.isfinite(taus)):
        raise ValueError(f"taus must be a non-empty 1-D array of finite thresholds, got shape {taus.shape}")
    if not scores:
        raise ValueError("scores is empty: give at least one algorithm")
    out = {}
    for name, s in scores.items():
        s = _as_scores(s, f"scores[{name!r}]")
        profile = np.array([np.mean(s > tau) for tau in taus])
        boot = _resample(np.random.default_rng(seed), s, reps)
        # One tau at a time keeps memory at one (reps, runs, tasks) mask.
        replicates = np.stack([(boot > tau).mean(axis=(1, 2)) for tau in taus], axis=1)
        low, high = _percentiles(replicates, confidence)
        out[name] = (profile, low, high)
    return out


def verdict(diff: Interval, margin: float = 0.0) -> str:
    """Whether the claim "A is better than B" is resolved by an interval of A - B.

    Args:
      diff: An interval of ``A - B`` (e.g. from :func:`difference`), or of ``P(A > B)`` from
        :func:`probability_of_improvement` with ``margin=0.5``.
      margin: How much better A must be for the claim to hold.

    Returns:
      ``"holds"`` if ``diff.low > margin``, ``"does not hold"`` if ``diff.high < margin``, else
      ``"not resolved"`` (the interval contains the margin).
    """
    if diff.low > margin:
        return "holds"
    if diff.high < margin:
        return "does not hold"
    return "not resolved"
