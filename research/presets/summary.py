"""Tables of the best-agent runs: SR per scenario over seeds, and the ablations.

    python research/presets/summary.py [results/best]      # per preset, and the ablations
    python research/presets/summary.py --readme             # the README's results table

Reads ``<preset>-s<seed>/eval.json`` (``uavpath evaluate RUN --episodes 2000``: each run on
the held-out worlds of its own seed) and prints Markdown:

1. per preset, SR per scenario: mean over seeds, Student-t 95 % interval of that mean
   (clipped to [0, 100]), median, worst seed; CR mean;
2. the ablations, each preset against the one it changes (:data:`REFERENCE`, else ``best``)
   on the seeds both have: mean SR over the eight scenarios per preset, and the difference
   with a bootstrap 95 % interval over seeds (:func:`uavpath.experiments.stats.difference`,
   scenarios as tasks);
3. seed by seed, E6 and E8 of the presets measured against ``sac-small`` beside its same seed;
4. run by run, the ``ppo*`` presets' training: env steps, chunk rates, chunks' wall time, the
   env step validation selected;
5. seed by seed, what model selection chose (``selected`` against ``best``).
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats as scipy_stats

from uavpath import files
from uavpath.experiments import benchmark, evaluate, paper, stats

SCENARIOS = [f"E{i}" for i in range(1, 9)]
SEEN = Path(__file__).resolve().parents[2] / "docs/results/baselines/seen.json"
# Issue 31's SR goals for the five-seed mean: 95 % on E1-E4, 90 % on E5-E8, lowered to
# 0.95 x `seen`'s SR where that is below 94.7 % (docs/results/baselines.md: E6, E7, E8).
_seen = {e: r["SR"] for e, r in evaluate.read_json(SEEN)["scenarios"].items()}
GOALS = {**{e: 95.0 for e in SCENARIOS[:4]},
         **{e: 90.0 if _seen[e] >= 94.7 else 0.95 * _seen[e] for e in SCENARIOS[4:]}}


def load(folder: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = defaultdict(dict)
    for path in sorted(folder.glob("*-s*/eval.json")):
        preset, seed = re.fullmatch(r"(.+)-s(\d+)", path.parent.name).groups()
        runs[preset][int(seed)] = evaluate.read_json(path)["scenarios"]
    return runs


def t_interval(x: np.ndarray) -> tuple[float, float]:
    if len(x) < 2:
        return float("nan"), float("nan")
    half = scipy_stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return max(0.0, x.mean() - half), min(100.0, x.mean() + half)


def matrix(seeds: dict[int, dict], which: list[int], key: str = "SR") -> np.ndarray:
    """``(seeds, scenarios)`` of ``key``."""
    return np.array([[seeds[s][e][key] for e in SCENARIOS] for s in which])


def per_preset(preset: str, seeds: dict[int, dict]) -> list[str]:
    which = sorted(seeds)
    sr, cr = matrix(seeds, which), matrix(seeds, which, "CR")
    lines = [f"**{preset}**, seeds {', '.join(map(str, which))} (2000 episodes per scenario and seed)", "",
             "| | " + " | ".join(SCENARIOS) + " | mean |", "|---|" + "---:|" * 9]
    mean = sr.mean(0)
    lo_hi = [t_interval(sr[:, j]) for j in range(len(SCENARIOS))]
    lines.append("| SR mean | " + " | ".join(f"{m:.1f}" for m in mean) + f" | {mean.mean():.1f} |")
    if len(which) > 1:
        lines.append("| SR 95 % CI | " + " | ".join(f"[{lo:.1f}, {hi:.1f}]" for lo, hi in lo_hi)
                     + " | [{:.1f}, {:.1f}] |".format(*t_interval(sr.mean(1))))
    median = np.median(sr, 0)
    lines.append("| SR median | " + " | ".join(f"{m:.1f}" for m in median)
                 + f" | {np.median(sr.mean(1)):.1f} |")
    lines.append("| SR worst seed | " + " | ".join(f"{v:.1f}" for v in sr.min(0))
                 + f" | {sr.mean(1).min():.1f} |")
    lines.append("| CR mean | " + " | ".join(f"{m:.1f}" for m in cr.mean(0)) + f" | {cr.mean():.1f} |")
    met = [e for j, e in enumerate(SCENARIOS) if mean[j] >= GOALS[e]]
    itd3 = np.array([paper.PUBLISHED["itd3"][e]["SR"] for e in SCENARIOS])
    above = [s for s, row in zip(which, sr, strict=True) if np.all(row > itd3)]
    lines += ["", "Mean SR meets the goal (≥ 95 % on E1–E4, 90 % on E5, 0.95 × `seen` on E6–E8: "
              + ", ".join(f"{GOALS[e]:.1f}" for e in SCENARIOS[5:])
              + f") on: {', '.join(met) if met else 'none'}. "
              f"Seeds above the paper's I-TD3 on every scenario: {len(above)} of {len(which)}"
              + (f" ({', '.join(map(str, above))})" if above else "") + ".", ""]
    return lines


# What each preset is measured against: the preset it changes in one ingredient (or several).
REFERENCE = {"selected": "best", "rear": "selected", "weighted": "selected", "layernorm": "selected",
             "utd2": "selected", "range100": "selected", "crash25": "selected", "nstep3": "selected",
             "utd2-layernorm": ("utd2", "selected"), "privileged": "selected", "ramp": "selected",
             "reset": "utd2-layernorm", "buffer1m": "utd2-layernorm", "sac": "utd2-layernorm",
             "sac-weighted": "sac", "sac-pink": "sac", "sac-e8": "sac-weighted",
             "sac-utd3": "sac-weighted", "sac-batch256": "sac-weighted",
             "sac-e8-privileged": "sac-e8", "sac-demos": "sac-weighted", "sac-small": "sac-weighted",
             "sac-gamma995": "sac-weighted", "sac-small-lr3e4": "sac-small", "sac-tiny": "sac-small",
             "sac-average": "sac-small", "sac-per": "sac-small", "ppo": "sac-small",
             "ppo-teacher": "sac-small", "ppo-dagger": ("sac-small", "ppo-critic"),
             "ppo-dagger-round1": "sac-small", "ppo-dagger-150m": ("sac-small", "ppo-dagger"),
             "ppo-dagger-e6e8": ("sac-small", "ppo-dagger"),
             "ppo-critic": ("sac-small", "ppo"), "ppo-gru": ("sac-small", "ppo")}


def references(preset: str) -> tuple[str, ...]:
    """The presets ``preset`` is measured against (:data:`REFERENCE`, else ``best``)."""
    found = REFERENCE.get(preset, "best")
    return (found,) if isinstance(found, str) else found


def ablations(runs: dict[str, dict[int, dict]]) -> list[str]:
    """Each preset against its reference (:data:`REFERENCE`, else ``best``) on the seeds both have."""
    lines = ["Ablations: each preset against the preset it changes (in one ingredient, or in two for "
             "`utd2-layernorm` against `selected`), on the seeds both "
             "have. SR per scenario (mean over those seeds), the mean over E1–E8, and that mean minus the "
             "reference's on the same seeds (bootstrap 95 % interval over seeds, scenarios as tasks; the "
             "point alone with one seed).", "",
             "| preset | against | seeds | " + " | ".join(SCENARIOS) + " | mean | difference |",
             "|---|---|---|" + "---:|" * 10]
    pairs = []
    for preset in sorted(p for p in runs if p != "best"):
        pairs += [(preset, r) for r in references(preset)]
    for preset, reference in pairs:
        common = sorted(set(runs[preset]) & set(runs.get(reference, {})))
        if not common:
            continue
        sr, base = matrix(runs[preset], common), matrix(runs[reference], common)
        if len(common) > 1:
            diff = stats.difference(sr, base)
            d = f"{diff.point:+.1f} [{diff.low:+.1f}, {diff.high:+.1f}]"
        else:
            d = f"{sr.mean() - base.mean():+.1f}"
        seeds = ", ".join(map(str, common))
        lines.append(f"| {preset} | {reference} | {seeds} | " + " | ".join(f"{m:.1f}" for m in sr.mean(0))
                     + f" | {sr.mean():.1f} | {d} |")
    return lines


def against_sac_small(runs: dict[str, dict[int, dict]]) -> list[str]:
    """Seed by seed, E6 and E8 of each preset measured against ``sac-small`` (:data:`REFERENCE`)
    beside ``sac-small``'s same seed: issue 31's goal is a recipe above it on both."""
    lines = ["Against `sac-small` on the same seeds (held-out worlds of that seed, 2000 episodes each): "
             "SR on E6 and E8, and the mean over E1–E8, preset − `sac-small`.", "",
             "| preset | seed | E6 | E6 − sac-small | E8 | E8 − sac-small | mean − sac-small |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    base = runs.get("sac-small", {})
    for preset in sorted(runs):
        if "sac-small" not in references(preset):
            continue
        for seed in sorted(set(runs[preset]) & set(base)):
            sr, ref = matrix(runs[preset], [seed])[0], matrix(base, [seed])[0]
            lines.append(f"| {preset} | {seed} | {sr[5]:.2f} | {sr[5] - ref[5]:+.2f} | {sr[7]:.2f} | "
                         f"{sr[7] - ref[7]:+.2f} | {sr.mean() - ref.mean():+.2f} |")
    return lines


def training(folder: Path, prefix: str = "ppo") -> list[str]:
    """Run by run, for the presets named ``prefix*``: env steps trained, the chunks' rate
    (``metrics.jsonl``'s ``env_steps_per_s``, the compiling first chunk left out), the wall time
    of those chunks (:func:`uavpath.experiments.benchmark.train_wall`: no set-up, validation or
    checkpoints), the env step whose weights validation selected, the validation mean SR there
    and at the last validation (a run that fell apart late shows here), and the policy's
    entropy and approximate KL of the last iteration."""
    lines = ["Training, run by run: chunk rates in env steps/s (the first, compiling chunk left out), "
             "wall time of the chunks (no validations or checkpoints), the env step validation selected, "
             "validation mean SR (200 episodes a scenario) there and at the end, the last iteration's "
             "entropy and approximate KL.",
             "", "| run | env steps | rate median | rate min–max | chunks' wall (min) | selected at | "
             "validation SR selected / end | entropy | approx KL |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for run in sorted(folder.glob(f"{prefix}*-s*/metrics.jsonl")):
        run = run.parent
        rows = files.read_jsonl(run / "metrics.jsonl")
        rate = np.array([r["env_steps_per_s"] for r in rows[1:]])
        validations = files.read_jsonl(run / "validation.jsonl")
        chosen = [r for r in validations if r.get("best")][-1]
        lines.append(f"| {run.name} | {rows[-1]['env_step']:,} | {np.median(rate):,.0f} | "
                     f"{rate.min():,.0f}–{rate.max():,.0f} | {benchmark.train_wall(run)[-1][1] / 60:.1f} | "
                     f"{chosen['env_step'] / 1e6:.1f} M | {chosen['score'][0]:.1f} / "
                     f"{validations[-1]['score'][0]:.1f} | {rows[-1]['entropy']:.2f} | "
                     f"{rows[-1]['approx_kl']:.4f} |")
    return lines


def selection(folder: Path) -> list[str]:
    """Seed by seed, ``best`` (the last weights) against ``selected`` (the same training, the
    weights with the best validation score): the env step chosen and SR."""
    lines = ["Seed by seed: `best` (the last weights) and `selected` (the same training; the weights "
             "whose validation was best). SR in %.", "",
             "| seed | chosen at env step | validation mean SR there / at the end | E1 best → selected | "
             "E8 best → selected | mean best → selected |", "|---:|---:|---:|---:|---:|---:|"]
    for path in sorted(folder.glob("selected-s*/eval.json")):
        seed = path.parent.name.removeprefix("selected-s")
        last_path = folder / f"best-s{seed}" / "eval.json"
        if not last_path.exists():
            continue
        chosen, last = evaluate.read_json(path), evaluate.read_json(last_path)
        rows = files.read_jsonl(path.parent / "validation.jsonl")
        at = {r["env_step"]: r["score"][0] for r in rows}
        a, b = last["scenarios"], chosen["scenarios"]
        mean = lambda ev: np.mean([ev[e]["SR"] for e in SCENARIOS])  # noqa: E731
        lines.append(f"| {seed} | {chosen['env_steps_trained']:,} | {at[chosen['env_steps_trained']]:.1f} / "
                     f"{at[max(at)]:.1f} | {a['E1']['SR']:.1f} → {b['E1']['SR']:.1f} | "
                     f"{a['E8']['SR']:.1f} → {b['E8']['SR']:.1f} | {mean(a):.1f} → {mean(b):.1f} |")
    return lines


def steadiness(folder: Path, presets: tuple[str, ...] = ("sac-small", "sac-average"),
               after: int = 2_000_000) -> list[str]:
    """Seed by seed, how much the mean validation SR moves after ``after`` env steps: its low
    and high, the largest change between two successive validations, and the last one (the
    last weights)."""
    lines = [f"Validation after {after:,} env steps, seed by seed: mean SR over E1–E8 on the "
             "validation worlds (200 per scenario), in %.", "",
             "| preset | seed | low | high | largest change between two validations | last |",
             "|---|---:|---:|---:|---:|---:|"]
    for preset in presets:
        for path in sorted(folder.glob(f"{preset}-s*/validation.jsonl")):
            if not re.fullmatch(rf"{re.escape(preset)}-s\d+", path.parent.name):
                continue
            rows = files.read_jsonl(path)
            score = np.array([r["score"][0] for r in rows if r["env_step"] >= after])
            if len(score) < 2:
                continue
            seed = path.parent.name.removeprefix(f"{preset}-s")
            lines.append(f"| {preset} | {seed} | {score.min():.1f} | {score.max():.1f} | "
                         f"{np.abs(np.diff(score)).max():.1f} | {score[-1]:.1f} |")
    return lines


# The README's recipe rows: the research preset of each packaged one (same settings), its row.
README_RECIPES = (("ppo-dagger-e6e8", "**the recommended recipe**, `--preset ppo-dagger`"),
           ("sac-small", "the best off-policy recipe, `--preset sac-mixture`"))


def readme_table(root: Path = Path(".")) -> list[str]:
    """The README's table: greedy SR per scenario and its mean over E1-E8, means over seeds only.

    Rows: the baselines (docs/results/baselines/*.json, ``seen`` among them), the paper's I-TD3
    (Tables 2-3), our itd3 under the paper's protocol (results/paper, every finished seed), the recommended
    recipe and the best off-policy one (:data:`README_RECIPES`: results/best, every seed, each on its own
    seed's worlds)."""
    rows = []
    for name, what in (("goal", "`goal`, straight at the goal"),
                       ("reactive", "`reactive`, a LIDAR rule policy"),
                       ("oracle", "`oracle`, space-time A* knowing every obstacle's motion"),
                       ("seen", "`seen`, the oracle's planner around the obstacles its LIDAR has hit")):
        ev = evaluate.read_json(root / f"docs/results/baselines/{name}.json")["scenarios"]
        rows.append((what, [ev[e]["SR"] for e in SCENARIOS]))
    rows.append(("I-TD3, the paper's Tables 2–3", [paper.PUBLISHED["itd3"][e]["SR"] for e in SCENARIOS]))
    trials = sorted((root / "results/paper/trials").glob("itd3-E1-s*/result.json"))
    evals = [ev for ev in (json.loads(t.read_text())["eval"] for t in trials) if ev]
    if evals:
        rows.append((f"our `itd3`, the paper's protocol ({len(evals)} seeds)",
                     [np.mean([ev[e]["SR"] for ev in evals]) for e in SCENARIOS]))
    best = load(root / "results/best")
    for preset, what in README_RECIPES:
        runs = best.get(preset, {})
        if runs:
            rows.append((f"{what} ({len(runs)} seeds)", list(matrix(runs, sorted(runs)).mean(0))))
    lines = ["| SR (%), mean over seeds | " + " | ".join(SCENARIOS) + " | mean |",
             "|---|" + "---:|" * (len(SCENARIOS) + 1)]
    for what, cells in rows:
        lines.append(f"| {what} | " + " | ".join(f"{a:.1f}" for a in cells) + f" | {np.mean(cells):.1f} |")
    return lines


def main() -> None:
    if sys.argv[1:] == ["--readme"]:
        print("\n".join(readme_table()))
        return
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "results/best")
    runs = load(folder)
    lines: list[str] = []
    first = ["sac-small", "sac-weighted", "sac", "utd2-layernorm", "selected", "best", "rear"]
    for preset in [*first, *sorted(p for p in runs if p not in first)]:
        if preset in runs:
            lines += per_preset(preset, runs[preset])
    lines += ablations(runs)
    lines += ["", *against_sac_small(runs)]
    lines += ["", *training(folder)]
    lines += ["", *selection(folder)]
    lines += ["", *steadiness(folder)]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
