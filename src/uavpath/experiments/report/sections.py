"""The report's sections, in order, and :func:`write`, which renders them to both files.

Each ``section_*`` function adds its heading, text, tables and figures to a
:class:`~uavpath.experiments.report.document.Doc` from the parsed results
(:mod:`~uavpath.experiments.report.results`), the verdicts
(:mod:`~uavpath.experiments.report.claims`) and the figures
(:mod:`~uavpath.experiments.report.figures`); each says what it could not show.
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uavpath import files
from uavpath.experiments import paper, stats
from uavpath.experiments.episodes import read_episodes
from uavpath.experiments.report import figures
from uavpath.experiments.report.claims import HIGHER_IS_BETTER, Tested, family_size, verdicts
from uavpath.experiments.report.document import Doc
from uavpath.experiments.report.results import (
    Results,
    Trial,
    learning_curve,
    load,
    per_trial,
    scenario_key,
    sr_matrices,
    trial_bias,
)
from uavpath.experiments.report.text import algo_name, ci_text
from uavpath.experiments.rundir import ResultsFile

DEFAULT_THRESHOLD = paper.TABLE2["itd3"]["E1"]["SR"]  # 82.55: I-TD3's published SR on E1
_METRIC_TITLES = {"AR": "AR (average return)", "LR": "LR (%, timeouts)", "CR": "CR (%, crashes)",
                  "SR": "SR (%, goal reached)"}


def _digits(key: str) -> int:
    return 2 if key == "AR" else 1


def _paper_number(value: float | None) -> str:
    return "–" if value is None else format(value, "g")


def estimate(values: np.ndarray, reps: int = 2000, statistic: str = "mean") -> stats.Interval | None:
    """``statistic`` of ``values`` (``(runs,)`` or ``(runs, tasks)``) with a bootstrap CI; None if empty."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return None
    return stats.interval(values, statistic=statistic, reps=reps)


@dataclass
class Context:
    """What the sections share: the results, output folder, colours and bootstrap replicates."""

    results: Results
    out: Path
    colour: dict[str, str]
    reps: int


def _command_lines(res: Results) -> str:
    """The command that made the folder (from ``benchmark.json``) and the one that makes the report."""
    command = [str(a) for a in res.bench.get("command") or []]
    if command and Path(command[0]).name == "uavpath":
        command[0] = "uavpath"
    out = command[command.index("--out") + 1] if "--out" in command[:-1] else str(res.dir)
    first = shlex.join(command) if command else "(benchmark.json records no command)"
    return f"{first}\nuavpath report {shlex.quote(out)}"


def _budget(config: dict[str, Any]) -> str:
    parts = []
    if config.get("steps") is not None:
        parts.append(f"{int(config['steps']):,} env steps")
    if config.get("episodes") is not None:
        parts.append(f"{int(config['episodes']):,} episodes")
    return " or ".join(parts) + " per trial" if parts else "not recorded"


def _mapping_text(mapping: Any) -> str:
    if isinstance(mapping, dict):
        return "; ".join(f"{k}: {v}" for k, v in mapping.items() if v is not None) or "not recorded"
    return str(mapping) if mapping else "not recorded"


def section_header(doc: Doc, ctx: Context) -> None:
    """What was run, on which machine and versions, trial outcomes, and how to reproduce it."""
    res, cfg = ctx.results, ctx.results.config
    doc.heading("What was run")
    seeds = cfg.get("seeds") or sorted({t.seed for t in res.trials if t.seed is not None})
    doc.bullets([
        "Algorithms: " + (", ".join(f"{algo_name(a)} (`{a}`)" for a in res.algos) or "none"),
        f"Seeds: {', '.join(map(str, seeds)) or 'none'} ({len(seeds)} per algorithm)",
        f"Training: on {cfg.get('train_scenario', '?')}, {_budget(cfg)}",
        f"Evaluation: {cfg.get('eval_episodes', '?')} greedy episodes per scenario on "
        f"{', '.join(cfg.get('eval_scenarios') or res.scenarios) or 'no scenario'}",
        f"Learning curves: greedy evaluation every {cfg.get('curve_every', '?')} env steps over "
        f"{cfg.get('curve_episodes', '?')} episodes; success threshold "
        f"{cfg.get('success_threshold', DEFAULT_THRESHOLD)}% SR",
        f"Machine: {_mapping_text(res.bench.get('machine'))}",
        f"Versions: {_mapping_text(res.bench.get('versions'))}",
        f"Created: {res.bench.get('created', 'not recorded')}",
    ])
    by_status = {s: [t for t in res.trials if t.status == s]
                 for s in ("done", "failed", "unfinished", "not started")}
    unfinished = by_status["unfinished"] + by_status["not started"]
    doc.para(f"**Trials:** {len(by_status['done'])} done, {len(by_status['failed'])} failed, "
             f"{len(unfinished)} not finished (of {len(res.trials)}).")
    doc.bullets([f"failed `{t.id}`: {_error_line(t.error)}" for t in by_status["failed"]]
                + [f"not finished `{t.id}`" + (f" ({t.error})" if t.error else f" ({t.status})")
                   for t in unfinished])
    doc.para("Reproduce the results folder, then this report:")
    doc.code(_command_lines(res))


def _error_line(error: str | None) -> str:
    """The most telling line of an error message: its last non-empty line."""
    lines = [line.strip() for line in (error or "").splitlines() if line.strip()]
    return lines[-1] if lines else "no error message"


def _paper_groups(scenarios: Sequence[str]) -> list[tuple[str, list[str]]]:
    titles = {"Table 2": "Table 2 (Environment I, static obstacles)",
              "Table 3": "Table 3 (Environment II, moving obstacles)",
              None: "Scenarios the paper did not test"}
    groups = [(title, [s for s in scenarios if paper.table_of(s) == key]) for key, title in titles.items()]
    return [(title, group) for title, group in groups if group]


def section_tables(doc: Doc, ctx: Context) -> None:
    """Tables 2 and 3: per metric, rows of scenarios, columns of algorithms; ours then the paper's."""
    res = ctx.results
    doc.heading("Tables 2 and 3: test results")
    algos = res.algos_done
    if not algos or not res.scenarios:
        doc.para("No finished trial has evaluation results yet.")
        return
    runs = ", ".join(f"{algo_name(a)} {len(res.done(a))}" for a in algos)
    doc.para("Each scenario has two rows: **ours**, the mean over seeds with its 95% stratified-bootstrap "
             "interval in brackets, and **paper**, the published number ('–' where the paper has none). "
             f"The best mean of each row is in bold. Seeds per algorithm: {runs}.")
    for title, group in _paper_groups(res.scenarios):
        doc.heading(title, 3)
        for key in paper.METRICS:
            header = [_METRIC_TITLES[key]] + [algo_name(a) for a in algos]
            rows = []
            for s in group:
                ours = {a: res.values(a, s, key) for a in algos}
                ivs = {a: estimate(ours[a], ctx.reps) for a in algos}
                published = {a: (paper.published(a, s) or {}).get(key) for a in algos}
                best_ours = _best({a: iv.point for a, iv in ivs.items() if iv}, key)
                best_paper = _best({a: v for a, v in published.items() if v is not None}, key)
                rows.append([f"{s} ours"] + [
                    _bold(ci_text(ivs[a], len(ours[a]), _digits(key)), a == best_ours) for a in algos])
                rows.append([f"{s} paper"] + [_bold(_paper_number(published[a]), a == best_paper)
                                              for a in algos])
            doc.table(header, rows)
    section_extras(doc, ctx)


def _best(points: dict[str, float], key: str) -> str | None:
    if len(points) < 2:
        return None
    pick = max if HIGHER_IS_BETTER[key] else min
    return pick(points, key=points.__getitem__)


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on and text != "–" else text


_EXTRAS = (("out_of_bounds_rate", "out of bounds (%)", 1), ("collision_rate", "collision (%)", 1),
           ("mean_path_length", "path length (m)", 1), ("mean_steps_to_goal", "steps to goal", 1),
           ("mean_min_clearance", "min clearance (m)", 2))


def section_extras(doc: Doc, ctx: Context) -> None:
    """Measures beyond the paper's, as plain means over the seeds that have them."""
    res = ctx.results
    rows = []
    for a in res.algos_done:
        for s in res.scenarios:
            cells = []
            for key, _, d in _EXTRAS:
                v = res.values(a, s, key)
                cells.append(f"{v.mean():.{d}f}" if v.size else "–")
            rows.append([algo_name(a), s, *cells])
    doc.table(["algorithm", "scenario", *(title for _, title, _ in _EXTRAS)], rows, left=2,
              caption="Beyond the paper: mean over seeds (path length and steps over successful episodes; "
                      "CR above counts collisions and leaving the flight band together). '–': no value.")


def section_aggregate(doc: Doc, ctx: Context) -> None:
    """Mean and IQM of SR, probability of improvement of I-TD3, and a performance profile."""
    res = ctx.results
    doc.heading("Aggregate over evaluation scenarios")
    tasks, scores = sr_matrices(res)
    if not scores:
        doc.para("No scenario was evaluated by every finished trial, so there is nothing to aggregate.")
        return
    doc.para(f"Scores: SR (%) of each finished trial on {', '.join(tasks)}. Intervals: 95% stratified "
             "bootstrap over seeds. IQM: interquartile mean of all runs × scenarios (Agarwal et al., "
             "2021). P(I-TD3 > X): probability that a run of I-TD3 beats a run of X on a scenario, "
             "averaged over scenarios; 0.5 means neither is better.")
    rows = []
    for a, s in scores.items():
        n = s.shape[0]
        poi = "–"
        if "itd3" in scores and a != "itd3":
            iv = stats.probability_of_improvement(scores["itd3"], s, reps=ctx.reps)
            poi = ci_text(iv, min(n, scores["itd3"].shape[0]), 2)
        rows.append([algo_name(a), str(n), ci_text(stats.interval(s, "mean", reps=ctx.reps), n),
                     ci_text(stats.interval(s, "iqm", reps=ctx.reps), n), poi])
    doc.table(["algorithm", "seeds", "mean SR (%)", "IQM SR (%)", "P(I-TD3 > algorithm)"], rows)
    taus = np.linspace(0.0, 100.0, 101)
    profiles = stats.performance_profile(scores, taus, reps=ctx.reps)
    doc.figure(figures.performance_profile(taus, profiles, ctx.colour, ctx.out),
               f"Performance profile: fraction of runs × scenarios ({', '.join(tasks)}) whose SR exceeds "
               "τ; band: pointwise 95% stratified-bootstrap interval.")


def _episodes(ctx: Context) -> tuple[dict[str, list[dict[str, np.ndarray]]], list[str]]:
    """Training logs (``run/episodes.csv`` or ``.csv.gz``) per algorithm, and notes on trials without one."""
    logs: dict[str, list[dict[str, np.ndarray]]] = {}
    missing = []
    for a in ctx.results.algos_done:
        for t in ctx.results.done(a):
            try:
                ep = read_episodes(t.path / "run")
            except (OSError, ValueError, KeyError) as e:
                missing.append(f"`{t.id}` ({type(e).__name__})")
                continue
            if len(ep["episode"]):
                logs.setdefault(a, []).append(ep)
            else:
                missing.append(f"`{t.id}` (no episodes)")
    return logs, missing


def section_training(doc: Doc, ctx: Context) -> None:
    """Fig. 9 (average training return) and Fig. 10 (training success rate per block of episodes)."""
    doc.heading("Training curves (Figs. 9 and 10)")
    logs, missing = _episodes(ctx)
    if missing:
        doc.para("No training log for " + ", ".join(missing) + ".")
    if not logs:
        doc.para("No finished trial has a training log (`run/episodes.csv.gz`): Figs. 9 and 10 skipped.")
        return
    counts = [len(ep["episode"]) for group in logs.values() for ep in group]
    by_steps = len(set(counts)) > 1
    end = min(int(ep["env_step"][-1]) for group in logs.values() for ep in group)
    edges = np.linspace(0, max(end, 1), 41)
    path = figures.training_return(logs, by_steps, edges, min(counts), ctx.colour, ctx.out)
    how = (f"episodes binned by the env step at which they ended into 40 bins up to {end:,} steps (where "
           "the shortest seed ends); per seed the mean return of each bin" if by_steps else
           f"per seed the trailing mean return over {figures.smoothing_window(min(counts))} episodes, "
           f"all seeds have {min(counts)} episodes")
    doc.figure(path,
               f"Fig. 9: training return on {ctx.results.config.get('train_scenario', 'the training world')}"
               f"; {how}. Line: mean over seeds; band: 95% t-interval over seeds (none with 1 seed).")
    section_success_blocks(doc, ctx, logs, min(counts))


def section_success_blocks(doc: Doc, ctx: Context, logs: dict[str, list[dict[str, np.ndarray]]],
                           shortest: int) -> None:
    """Fig. 10: success rate per block of 100 training episodes (smaller if a seed has fewer)."""
    block = 100 if shortest >= 5 * 100 else max(1, shortest // 5)
    path = figures.training_success(logs, block, ctx.colour, ctx.out)
    note = ("" if block == 100 else f" The shortest seed has only {shortest} episodes, too few for 5 blocks "
            f"of 100, so blocks are {block} episodes (the paper uses 100).")
    doc.figure(path,
               f"Fig. 10: share of training episodes that reached the goal, per block of {block} episodes, "
               "up to the last block every seed of the algorithm completed; line: mean over seeds; band: "
               f"95% t-interval over seeds.{note}")


def _key_scenario(res: Results) -> str | None:
    train = res.config.get("train_scenario")
    if train in res.scenarios:
        return train
    return "E1" if "E1" in res.scenarios else (res.scenarios[0] if res.scenarios else None)


def _figure_files(t: Trial) -> dict[str, Path]:
    saved = (t.result or {}).get("figures") or {}
    found = {s: t.path / p for s, p in saved.items() if isinstance(p, str)}
    return {s: p for s, p in sorted(found.items(), key=lambda kv: scenario_key(kv[0])) if p.is_file()}


def _ranked(res: Results, algo: str) -> list[Trial]:
    """The finished trials of ``algo`` by SR on the key scenario (the training one, E1 in the paper)."""
    key = _key_scenario(res)
    return sorted(res.done(algo), key=lambda t: (t.eval_value(key, "SR") or 0.0) if key else 0.0)


def pick_trajectory_trial(res: Results) -> Trial | None:
    """The I-TD3 trial (else another algorithm's) with trajectory PNGs whose SR is nearest the median.

    SR on the training scenario (E1 in the paper) ranks the trials of an algorithm; the median
    seed (the lower one of an even number) is taken, or the seed nearest to it in rank that has
    pictures.
    """
    for a in ["itd3"] + [a for a in res.algos_done if a != "itd3"]:
        trials = _ranked(res, a)
        middle = (len(trials) - 1) // 2
        for i in sorted(range(len(trials)), key=lambda i: (abs(i - middle), i)):
            if _figure_files(trials[i]):
                return trials[i]
    return None


def section_trajectories(doc: Doc, ctx: Context) -> None:
    """Fig. 11: the pictures of a typical successful greedy episode, copied into ``figures/``."""
    doc.heading("Fig. 11: a typical successful episode")
    t = pick_trajectory_trial(ctx.results)
    if t is None:
        doc.para("No finished trial saved a trajectory picture: Fig. 11 skipped.")
        return
    key = _key_scenario(ctx.results)
    sr = t.eval_value(key, "SR") if key else None
    ranked = _ranked(ctx.results, t.algo)
    median = ranked[(len(ranked) - 1) // 2] is t
    if sr is None:
        why = "a finished trial"
    elif median:
        why = f"the seed whose {key} SR ({sr:.1f}%) is the median of its algorithm's seeds"
    else:
        why = f"{key} SR {sr:.1f}%, the seed nearest the median that saved pictures"
    if t.algo != "itd3":
        why += " (no I-TD3 trial saved pictures)"
    for scenario, path in _figure_files(t).items():
        doc.figure(figures.copy_picture(path, ctx.out, f"fig11_{t.id}_{scenario}.png"),
                   f"Fig. 11: a successful greedy episode of {algo_name(t.algo)} (`{t.id}`, {why}) "
                   f"on {scenario}.")


def first_reaching(t: Trial, threshold: float) -> tuple[float, float] | None:
    """(env steps, training wall seconds) of the first curve point with SR >= ``threshold``, or None."""
    steps, wall, sr = learning_curve(t)
    hits = np.flatnonzero(sr >= threshold)
    return (float(steps[hits[0]]), float(wall[hits[0]])) if hits.size else None


def section_time_to_threshold(doc: Doc, ctx: Context) -> None:
    """When each algorithm's greedy SR first reached the success threshold, and the SR curves."""
    res = ctx.results
    threshold = float(res.config.get("success_threshold") or DEFAULT_THRESHOLD)
    doc.heading("Time to a good policy")
    curves = {a: [t for t in res.done(a) if learning_curve(t)[0].size] for a in res.algos_done}
    curves = {a: ts for a, ts in curves.items() if ts}
    if not curves:
        doc.para("No finished trial recorded a learning curve: nothing to show.")
        return
    rows = []
    for a, trials in curves.items():
        hits = [h for h in (first_reaching(t, threshold) for t in trials) if h is not None]
        steps = f"{np.median([h[0] for h in hits]):,.0f}" if hits else "–"
        walls = [h[1] for h in hits if np.isfinite(h[1])]
        wall = f"{np.median(walls):,.1f}" if walls else "–"
        final = np.array([learning_curve(t)[2][-1] for t in trials])
        rows.append([algo_name(a), f"{len(hits)} of {len(trials)}", steps, wall, f"{final.mean():.1f}"])
    doc.table(["algorithm", f"seeds reaching SR ≥ {threshold:g}%", "median env steps",
               "median train wall (s)", "last curve SR (%), mean"], rows,
              caption=f"First greedy evaluation during training with SR ≥ {threshold:g}% (median over the "
                      "seeds that reached it; '–': none did). Wall time counts training only.")
    train_scenario = res.config.get("train_scenario", "E1")
    goal_sr = res.baseline_sr("goal", train_scenario)
    reference = ("" if goal_sr is None else
                 f" Dotted: the straight-line `goal` policy's SR on {train_scenario} "
                 f"({goal_sr:.1f}%, `baselines/goal.json`), the bar any learner must clear.")
    doc.figure(figures.learning_curve_sr(curves, threshold, ctx.colour, ctx.out, goal_sr),
               f"Greedy SR on {train_scenario} during training, "
               f"{res.config.get('curve_episodes', '?')} episodes per point; line: mean over seeds (curves "
               "interpolated onto common env steps); band: 95% t-interval over seeds." + reference)


def section_q_bias(doc: Doc, ctx: Context) -> None:
    """The critics' bias on visited evaluation states, per algorithm, with a bar figure."""
    res = ctx.results
    doc.heading("Q-value bias")
    doc.para("Bias: the critic's estimate Q(s, π(s)) minus the discounted Monte-Carlo return actually "
             "obtained from s, averaged over the states the greedy policy visited in the evaluation "
             "scenarios; normalized bias divides by |mean return|. Positive = overestimation, "
             "negative = underestimation. Per trial the mean over scenarios; intervals: 95% bootstrap "
             "over seeds.")
    data = {a: (per_trial(res.done(a), trial_bias),
                per_trial(res.done(a), lambda t: trial_bias(t, "normalized_bias"))) for a in res.algos_done}
    data = {a: d for a, d in data.items() if d[0].size or d[1].size}
    if not data:
        doc.para("No finished trial recorded a Q-value bias.")
        return
    ivs = {a: (estimate(b, ctx.reps), estimate(nb, ctx.reps)) for a, (b, nb) in data.items()}
    doc.table(["algorithm", "seeds", "bias", "normalized bias"],
              [[algo_name(a), str(len(b)), ci_text(ivs[a][0], len(b), 2, True),
                ci_text(ivs[a][1], len(nb), 3, True)] for a, (b, nb) in data.items()])
    doc.figure(figures.q_bias_bars(ivs, ctx.colour, ctx.out),
               "Q-value bias per algorithm: mean over seeds; error bars: 95% bootstrap interval over seeds "
               "(none with 1 seed). Above 0: the critic overestimates.")


def section_verdicts(doc: Doc, ctx: Context, tested: dict[str, Tested]) -> None:
    """One row per claim: the paper's words, what we tested, the numbers and the verdict."""
    doc.heading("Verdicts on the paper's claims")
    doc.para("Each comparison is a difference that the claim says is positive, with its 95% bootstrap "
             "interval over seeds and a two-sided bootstrap p-value of no difference. The verdicts are "
             f"**corrected for multiple comparisons**: Holm–Bonferroni at 5% over all {family_size(tested)} "
             "comparisons of this report (every one is listed below). A comparison **holds** if its "
             "p survives the correction and the difference is positive, **does not hold** if it survives "
             "and the difference is negative, and is **not resolved** otherwise (more seeds would "
             "narrow it); its uncorrected verdict (the interval alone) stands beside it. A claim holds "
             "if all its comparisons hold and does not hold if any does not; with 1 seed there is no "
             "interval and nothing is resolved. The paper's own difference is in parentheses. "
             "Rows marked *ours* are ablations this project adds, not claims of the paper.")
    rows = []
    for c in paper.CLAIMS:
        t = tested[c.id]
        numbers = [ch.text(t.digits) for ch in t.checks] + [f"note: {n}" for n in t.notes]
        rows.append([f"`{c.id}`" + ("" if c.paper else " (ours)"), [f"“{c.quote}”", f"({c.where})"],
                     t.tested, numbers or ["–"], f"**{t.verdict}**"])
    doc.table(["claim", "paper's words", "what we tested", "numbers", "verdict"], rows, left=5)


def _summary(tested: dict[str, Tested]) -> str:
    counts: dict[str, int] = {}
    for t in tested.values():
        v = t.verdict
        label = next((k for k in ("not resolved", "not tested") if v.startswith(k)), v)
        counts[label] = counts.get(label, 0) + 1
    order = ("holds", "does not hold", "not resolved", "not tested")
    return ", ".join(f"{counts[k]} {k}" for k in order if k in counts)


def build(results_dir: str | Path, out_dir: str | Path | None = None, reps: int = 2000) -> Doc:
    """The report of ``results_dir`` as a :class:`Doc`; its figures are written under ``<out>/figures/``."""
    res = load(results_dir)
    out = Path(out_dir) if out_dir is not None else res.dir
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(res, out, figures.colours(res.algos), reps)
    tested = verdicts(res, reps)
    doc = Doc(f"Benchmark report: {res.bench.get('name') or res.dir.name}")
    ours = sum(not c.paper for c in paper.CLAIMS)
    doc.para(f"Results folder `{res.dir}`. Verdicts on {len(tested) - ours} claims of the paper and {ours} "
             f"ablations of ours: {_summary(tested)} (details in the last section).")
    section_header(doc, ctx)
    section_tables(doc, ctx)
    section_aggregate(doc, ctx)
    section_training(doc, ctx)
    section_trajectories(doc, ctx)
    section_time_to_threshold(doc, ctx)
    section_q_bias(doc, ctx)
    section_verdicts(doc, ctx, tested)
    return doc


def write(results_dir: str | Path, out_dir: str | Path | None = None, reps: int = 2000) -> tuple[Path, Path]:
    """Write ``report.md`` and a self-contained ``report.html`` for a benchmark results folder.

    Args:
      results_dir: the ``--out`` folder of ``uavpath benchmark``.
      out_dir: where to write the report and its ``figures/``; default ``results_dir``.
      reps: bootstrap replicates of every interval.

    Returns:
      The paths of ``report.md`` and ``report.html``.

    Raises:
      ReportError: ``results_dir`` has no readable ``benchmark.json``.
    """
    out = Path(out_dir) if out_dir is not None else Path(results_dir)
    doc = build(results_dir, out, reps)
    md, page = out / ResultsFile.REPORT_MD, out / ResultsFile.REPORT_HTML
    files.atomic_write_text(md, doc.markdown())
    files.atomic_write_text(page, doc.html(out))
    return md, page
