"""The paper's claims put to the test: one :class:`Tested` per claim of :data:`paper.CLAIMS`.

Each claim becomes comparisons (:class:`Check`): intervals of differences the claim says are
positive (:func:`uavpath.experiments.stats.difference`, 95% bootstrap over seeds) with a
bootstrap p-value. :func:`verdicts` tests every claim, then corrects the verdicts of all the
report's comparisons together (Holm-Bonferroni at 5%, :func:`uavpath.experiments.stats.holm`):
a comparison holds or does not hold only if its p survives the correction, and keeps its
uncorrected interval and verdict beside the corrected one. A claim holds if all its
comparisons hold, does not hold if any does not, and is "not resolved" otherwise; one that
needs an algorithm or a scenario the benchmark lacks is "not tested", with the reason.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from uavpath.experiments import paper, stats
from uavpath.experiments.report.results import (
    Results,
    Trial,
    learning_curve,
    per_trial,
    sr_matrices,
    trial_bias,
)
from uavpath.experiments.report.text import algo_name, ci_text

OTHER_PAPER_ALGOS = ("ddpg", "td3", "sac")  # the baselines I-TD3 is compared with
HIGHER_IS_BETTER = {"AR": True, "LR": False, "CR": False, "SR": True}
FAMILY_ALPHA = 0.05  # Holm-Bonferroni level over every comparison of a report


@dataclass
class Check:
    """One comparison a claim needs: an interval that must lie above 0 for the claim to hold."""

    label: str
    diff: stats.Interval
    runs: int  # the fewer runs of the two sides
    paper: float | None = None
    p: float | None = None  # two-sided bootstrap p of "no difference" (None below 2 runs)
    corrected: str | None = None  # the verdict after Holm-Bonferroni, set by :func:`verdicts`

    @property
    def uncorrected(self) -> str:
        """The verdict of the 95% interval alone."""
        return stats.verdict(self.diff) if self.runs >= 2 else "not resolved"

    @property
    def verdict(self) -> str:
        return self.corrected if self.corrected is not None else self.uncorrected

    def text(self, digits: int = 1) -> str:
        published = "" if self.paper is None else f" (paper {self.paper:+.2f})"
        if self.p is None:
            return f"{self.label}: {ci_text(self.diff, self.runs, digits, True)} → {self.verdict}{published}"
        return (f"{self.label}: {ci_text(self.diff, self.runs, digits, True)} "
                f"(uncorrected: {self.uncorrected}; p = {self.p:.2g}) → {self.verdict}{published}")


@dataclass
class Tested:
    """How a claim was tested: a description, the checks, notes, or why it could not be tested."""

    tested: str
    checks: list[Check] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    untested: str | None = None
    digits: int = 1

    @property
    def verdict(self) -> str:
        """``holds`` if all checks hold, ``does not hold`` if any does not, else ``not resolved ...``."""
        if self.untested:
            return f"not tested ({self.untested})"
        if not self.checks:
            return "not tested (no comparison possible)"
        verdicts = [c.verdict for c in self.checks]
        if "does not hold" in verdicts:
            return "does not hold"
        if all(v == "holds" for v in verdicts):
            return "holds"
        n = min(c.runs for c in self.checks)
        if n < 2:
            return "not resolved at 1 seed (1 seed: no interval)"
        return f"not resolved at {n} seeds"


def _diff(x: np.ndarray, y: np.ndarray, label: str, reps: int,
          paper_diff: float | None = None) -> Check | None:
    """A check of ``mean(x) - mean(y) > 0``; None when a side has no run."""
    if x.size == 0 or y.size == 0:
        return None
    runs = min(x.size, y.size)
    p = stats.difference_p_value(x, y) if runs >= 2 else None
    return Check(label, stats.difference(x, y, reps=reps), runs, paper_diff, p)


def _paper_diff(a: str, b: str, scenario: str, key: str) -> float | None:
    pa, pb = paper.published(a, scenario), paper.published(b, scenario)
    return pa[key] - pb[key] if pa and pb else None


def _require(res: Results, algos: Sequence[str], scenarios: Sequence[str] = ()) -> str | None:
    """Why a claim cannot be tested (a needed algorithm or every scenario missing), else None."""
    for a in algos:
        if a not in res.algos_done:
            return res.why_missing(a)
    if scenarios and not any(s in res.scenarios for s in scenarios):
        return f"scenarios {scenarios[0]}–{scenarios[-1]} not evaluated"
    return None


def _coverage_notes(res: Results, algos: Sequence[str], scenarios: Sequence[str]) -> list[str]:
    notes = [f"{s} not evaluated" for s in scenarios if s not in res.scenarios]
    return notes + [f"{algo_name(a)}: {res.why_missing(a)}" for a in algos if a not in res.algos_done]


def _baselines(res: Results, out: Tested) -> list[str]:
    """The paper's baselines with results; marks ``out`` untested when there are none."""
    others = [a for a in OTHER_PAPER_ALGOS if a in res.algos_done]
    if not out.untested and not others:
        out.untested = "DDPG, TD3 and SAC not in this benchmark"
    return others


def claim_best(res: Results, key: str, scenarios: Sequence[str], reps: int) -> Tested:
    """I-TD3 better than each other paper algorithm on ``key`` in each scenario."""
    higher = HIGHER_IS_BETTER[key]
    out = Tested(f"for each of {', '.join(scenarios)} and each X of DDPG, TD3, SAC: "
                 + (f"{key}(I-TD3) − {key}(X) > 0" if higher else f"{key}(X) − {key}(I-TD3) > 0"))
    out.untested = _require(res, ["itd3"], scenarios)
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, scenarios)
    for s in (s for s in scenarios if s in res.scenarios):
        for o in others:
            x, y = res.values("itd3", s, key), res.values(o, s, key)
            if higher:
                a, b, p = x, y, _paper_diff("itd3", o, s, key)
            else:
                a, b, p = y, x, _paper_diff(o, "itd3", s, key)
            sign = f"I-TD3 − {algo_name(o)}" if higher else f"{algo_name(o)} − I-TD3"
            check = _diff(a, b, f"{s} {key} {sign}", reps, p)
            out.checks += [check] if check else []
    return out


def _drops(res: Results, algo: str, first: str, last: str) -> np.ndarray:
    """Per trial of ``algo``: SR on ``first`` minus SR on ``last`` (same policy, so paired)."""
    def drop(t: Trial) -> float | None:
        a, b = t.eval_value(first, "SR"), t.eval_value(last, "SR")
        return None if a is None or b is None else a - b
    return per_trial(res.done(algo), drop)


def _paper_drop(algo: str, first: str, last: str) -> float | None:
    a, b = paper.published(algo, first), paper.published(algo, last)
    return a["SR"] - b["SR"] if a and b else None


def claim_declines(res: Results, first: str, last: str, reps: int) -> Tested:
    """SR on ``first`` above SR on ``last`` for every paper algorithm present (paired per seed)."""
    out = Tested(f"for each of DDPG, TD3, SAC, I-TD3 present: SR({first}) − SR({last}) > 0, per seed "
                 "(the same policy is evaluated on both), mean over seeds")
    missing = [s for s in (first, last) if s not in res.scenarios]
    present = [a for a in paper.ALGOS if a in res.algos_done]
    if missing:
        out.untested = f"{' and '.join(missing)} not evaluated"
    elif not present:
        out.untested = "none of DDPG, TD3, SAC, I-TD3 in this benchmark"
    if out.untested:
        return out
    out.notes = _coverage_notes(res, paper.ALGOS, ())
    for a in present:
        d = _drops(res, a, first, last)
        if d.size:
            out.checks.append(Check(f"{algo_name(a)} SR({first}) − SR({last})", stats.interval(d, reps=reps),
                                    d.size, _paper_drop(a, first, last)))
    return out


def claim_smallest_drop(res: Results, first: str, last: str, reps: int) -> Tested:
    """I-TD3's SR drop from ``first`` to ``last`` smaller than each other paper algorithm's."""
    out = Tested(f"drop = SR({first}) − SR({last}) per seed; for each X of DDPG, TD3, SAC: "
                 "drop(X) − drop(I-TD3) > 0")
    missing = [s for s in (first, last) if s not in res.scenarios]
    out.untested = f"{' and '.join(missing)} not evaluated" if missing else _require(res, ["itd3"])
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, ())
    mine = _drops(res, "itd3", first, last)
    for o in others:
        po, pm = _paper_drop(o, first, last), _paper_drop("itd3", first, last)
        check = _diff(_drops(res, o, first, last), mine, f"drop {algo_name(o)} − drop I-TD3", reps,
                      None if po is None or pm is None else po - pm)
        out.checks += [check] if check else []
    return out


def claim_lower_ar(res: Results, reps: int) -> Tested:
    """The AR half of "higher SR but lower AR than TD3 and SAC" (the SR half is highest-sr-env1)."""
    scenarios = paper.ENVIRONMENT_I
    out = Tested(f"for each of {', '.join(scenarios)} and X in TD3, SAC: AR(X) − AR(I-TD3) > 0 (the "
                 "higher-SR half is the claim highest-sr-env1)", digits=2)
    out.untested = _require(res, ["itd3"], scenarios)
    others = [a for a in ("td3", "sac") if a in res.algos_done]
    if not out.untested and not others:
        out.untested = "TD3 and SAC not in this benchmark"
    if out.untested:
        return out
    out.notes = _coverage_notes(res, ("td3", "sac"), scenarios)
    for s in (s for s in scenarios if s in res.scenarios):
        for o in others:
            check = _diff(res.values(o, s, "AR"), res.values("itd3", s, "AR"),
                          f"{s} AR {algo_name(o)} − I-TD3", reps, _paper_diff(o, "itd3", s, "AR"))
            out.checks += [check] if check else []
    return out


def curve_area(t: Trial) -> float | None:
    """Mean greedy SR over a trial's learning-curve evaluations (area under the curve), or None."""
    sr = learning_curve(t)[2]
    return float(sr.mean()) if sr.size else None


def claim_faster(res: Results, reps: int) -> Tested:
    """Faster convergence, read as a larger area under the greedy-SR learning curve."""
    out = Tested("convergence speed as the mean greedy SR over the learning-curve evaluations (area under "
                 "the SR curve, same evaluation steps for all): for each X of DDPG, TD3, SAC: "
                 "area(I-TD3) − area(X) > 0")
    out.untested = _require(res, ["itd3"])
    mine = per_trial(res.done("itd3"), curve_area) if not out.untested else np.array([])
    if not out.untested and mine.size == 0:
        out.untested = "I-TD3 trials recorded no learning curve"
    others = _baselines(res, out)
    if out.untested:
        return out
    out.notes = _coverage_notes(res, OTHER_PAPER_ALGOS, ())
    for o in others:
        check = _diff(mine, per_trial(res.done(o), curve_area), f"area I-TD3 − {algo_name(o)}", reps)
        if check is None:
            out.notes.append(f"{algo_name(o)} recorded no learning curve")
        out.checks += [check] if check else []
    return out


def claim_bias_order(res: Results, high: str, low: str, reps: int, absolute: bool = False) -> Tested:
    """Bias of ``high`` above that of ``low`` (bias averaged over evaluation scenarios per trial);
    with ``absolute``, ``|bias|`` of ``high`` above that of ``low`` (``low`` is more accurate)."""
    bar = "|" if absolute else ""
    what = f"{bar}bias({algo_name(high)}){bar} − {bar}bias({algo_name(low)}){bar}"
    out = Tested(f"bias(Q − discounted return, mean over evaluation scenarios) per seed: {what} > 0",
                 digits=2)
    measure = (lambda t: None if trial_bias(t) is None else abs(trial_bias(t))) if absolute else trial_bias  # type: ignore[arg-type]  # why: trial_bias(t) is pure, checked for None first
    return _score_above(out, res, high, low, measure, reps,
                        f"{bar}bias {algo_name(high)}{bar} − {bar}bias {algo_name(low)}{bar}",
                        "no Q-value bias recorded")


def _all_of(first: Tested, second: Tested) -> Tested:
    """One claim tested two ways: it holds only if both tests' comparisons hold."""
    return Tested(f"{first.tested}; and {second.tested}", first.checks + second.checks,
                  first.notes + second.notes, first.untested or second.untested, first.digits)


def mean_sr(res: Results) -> Callable[[Trial], float | None]:
    """Per trial, SR averaged over the scenarios every finished trial evaluated."""
    tasks, _ = sr_matrices(res)
    return lambda t: float(np.mean([t.eval_value(s, "SR") for s in tasks])) if tasks else None  # type: ignore[arg-type]  # why: every task has a value (no None); numpy's stubs fall to timedelta64


def claim_ablation(res: Results, variant: str, base: str, reps: int) -> Tested:
    """Our ablation: ``variant`` beats ``base`` in SR averaged over the evaluation scenarios."""
    out = Tested(f"our ablation: SR averaged over the evaluation scenarios per seed: "
                 f"SR({variant}) − SR({base}) > 0")
    return _score_above(out, res, variant, base, mean_sr(res), reps, f"mean SR {variant} − {base}",
                        "no scenario evaluated by every trial")


def _score_above(out: Tested, res: Results, high: str, low: str, score: Callable[[Trial], float | None],
                 reps: int, label: str, unscored: str) -> Tested:
    """``out`` with the one check ``mean score(high) − mean score(low) > 0`` over finished trials;
    not tested when either algorithm is missing, or (``unscored``) when a side has no score."""
    out.untested = _require(res, [high, low])
    if out.untested:
        return out
    check = _diff(per_trial(res.done(high), score), per_trial(res.done(low), score), label, reps)
    if check is None:
        out.untested = unscored
    out.checks += [check] if check else []
    return out


_TESTS: dict[str, Callable[[Results, int], Tested]] = {
    "highest-sr-env1": lambda r, n: claim_best(r, "SR", paper.ENVIRONMENT_I, n),
    "sr-declines-env1": lambda r, n: claim_declines(r, "E1", "E4", n),
    "smallest-drop-env1": lambda r, n: claim_smallest_drop(r, "E1", "E4", n),
    "lower-ar-env1": claim_lower_ar,
    "sr-declines-env2": lambda r, n: claim_declines(r, "E5", "E8", n),
    "smallest-drop-env2": lambda r, n: claim_smallest_drop(r, "E5", "E8", n),
    "highest-sr-env2": lambda r, n: claim_best(r, "SR", paper.ENVIRONMENT_II, n),
    "lowest-cr-env2": lambda r, n: claim_best(r, "CR", paper.ENVIRONMENT_II, n),
    "faster-convergence": claim_faster,
    # the mean target raises TD3's estimate (first) and that makes it more accurate (second)
    "no-underestimation": lambda r, n: _all_of(claim_bias_order(r, "itd3", "td3", n),
                                               claim_bias_order(r, "td3", "itd3", n, absolute=True)),
    "no-overestimation": lambda r, n: claim_bias_order(r, "ddpg", "itd3", n),
    "ablation-mean-target": lambda r, n: claim_ablation(r, "td3-mean", "td3", n),
    "ablation-per": lambda r, n: claim_ablation(r, "td3-per", "td3", n),
}


def verdicts(res: Results, reps: int = 2000) -> dict[str, Tested]:
    """Every claim of :data:`uavpath.experiments.paper.CLAIMS` tested on ``res``, by claim id,
    with every comparison's verdict corrected over all of them (:func:`correct`)."""
    tested = {c.id: _TESTS[c.id](res, reps) for c in paper.CLAIMS}
    correct([ch for t in tested.values() for ch in t.checks])
    return tested


def correct(checks: Sequence[Check], alpha: float = FAMILY_ALPHA) -> None:
    """Set each check's ``corrected`` verdict by Holm-Bonferroni over the checks with a p-value:
    one whose null survives is "not resolved", one rejected holds or does not by its sign."""
    family = [ch for ch in checks if ch.p is not None]
    if not family:
        return
    for ch, rejected in zip(family, stats.holm(np.array([ch.p for ch in family]), alpha), strict=True):
        ch.corrected = ("holds" if ch.diff.point > 0 else "does not hold") if rejected else "not resolved"


def family_size(tested: dict[str, Tested]) -> int:
    """How many comparisons the Holm-Bonferroni correction covered."""
    return sum(ch.p is not None for t in tested.values() for ch in t.checks)
