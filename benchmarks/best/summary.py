"""Tables of the best-agent runs: SR per scenario over seeds, and the ablations.

    python benchmarks/best/summary.py [results/best]

Reads ``<preset>-s<seed>/eval.json`` (``uavpath evaluate RUN --episodes 2000``: each run on
the held-out worlds of its own seed) and prints Markdown:

1. per preset, SR per scenario: mean over seeds, Student-t 95 % interval of that mean
   (clipped to [0, 100]), worst seed; CR mean;
2. the ablations on the seeds every preset has: mean SR over the eight scenarios per preset,
   and the difference to ``best`` with a bootstrap 95 % interval over seeds
   (:func:`uavpath.experiments.stats.difference`, scenarios as tasks).
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats as scipy_stats

from uavpath.experiments import stats

SCENARIOS = [f"E{i}" for i in range(1, 9)]
GOALS = {**{s: 95.0 for s in SCENARIOS[:4]}, **{s: 90.0 for s in SCENARIOS[4:]}}


def load(folder: Path) -> dict[str, dict[int, dict]]:
    runs: dict[str, dict[int, dict]] = defaultdict(dict)
    for path in sorted(folder.glob("*-s*/eval.json")):
        preset, seed = re.fullmatch(r"(.+)-s(\d+)", path.parent.name).groups()
        runs[preset][int(seed)] = json.loads(path.read_text())["scenarios"]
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
    lines.append("| SR 95 % CI | " + " | ".join(f"[{lo:.1f}, {hi:.1f}]" for lo, hi in lo_hi)
                 + " | [{:.1f}, {:.1f}] |".format(*t_interval(sr.mean(1))))
    lines.append("| SR worst seed | " + " | ".join(f"{v:.1f}" for v in sr.min(0))
                 + f" | {sr.mean(1).min():.1f} |")
    lines.append("| CR mean | " + " | ".join(f"{m:.1f}" for m in cr.mean(0)) + f" | {cr.mean():.1f} |")
    met = [e for j, e in enumerate(SCENARIOS) if mean[j] >= GOALS[e]]
    lines += ["", f"Mean SR meets the goal (≥ 95 % on E1–E4, ≥ 90 % on E5–E8) on: "
              f"{', '.join(met) if met else 'none'}.", ""]
    return lines


def ablations(runs: dict[str, dict[int, dict]]) -> list[str]:
    if "best" not in runs:
        return []
    common = sorted(set.intersection(*(set(s) for s in runs.values())))
    if not common:
        return []
    base = matrix(runs["best"], common)
    lines = [f"Ablations on the seeds every preset has ({', '.join(map(str, common))}): mean SR per "
             "scenario, and the mean over E1–E8 minus `best`'s (bootstrap 95 % interval over seeds).", "",
             "| preset | " + " | ".join(SCENARIOS) + " | mean | − best |", "|---|" + "---:|" * 10]
    for preset in ["best", *sorted(p for p in runs if p != "best")]:
        sr = matrix(runs[preset], common)
        diff = stats.difference(sr, base) if preset != "best" else None
        d = "–" if diff is None else f"{diff.point:+.1f} [{diff.low:+.1f}, {diff.high:+.1f}]"
        lines.append(f"| {preset} | " + " | ".join(f"{m:.1f}" for m in sr.mean(0))
                     + f" | {sr.mean():.1f} | {d} |")
    return lines


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "results/best")
    runs = load(folder)
    lines: list[str] = []
    for preset in ["best", *sorted(p for p in runs if p != "best")]:
        if preset in runs:
            lines += per_preset(preset, runs[preset])
    lines += ablations(runs)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
