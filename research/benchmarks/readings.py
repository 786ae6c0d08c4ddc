"""Does a reading of the paper change which algorithm wins? Two algorithms across results folders.

    python research/benchmarks/readings.py results/paper-reduced results/reading-diameter \
        results/reading-band-clamp --labels "radius 15, band ends" "diameter 15" "band clamped" \
        [--algos td3 itd3] [--seeds 0 1 2]

For each folder (one reading of the paper each, the same protocol otherwise) prints SR per
scenario and averaged over scenarios for both algorithms (mean over the given seeds), the
difference first − second with its 95% bootstrap interval over seeds, its verdict from the
interval alone (``uavpath.experiments.stats.verdict``) and after Holm–Bonferroni at 5% over
every row of the table (``stats.holm`` on bootstrap p-values), then the winner of each
reading. Only the listed seeds are used, so that folders with more seeds compare on the same
ones.
"""

from __future__ import annotations

import argparse

import numpy as np

from uavpath.experiments import report, stats


def _sr(res, algo: str, seeds: set[int], scenarios: list[str]) -> np.ndarray:
    """``(seeds, scenarios)`` SR of ``algo``'s finished trials among ``seeds``."""
    trials = [t for t in res.done(algo) if t.seed in seeds]
    return np.array([[t.eval_value(s, "SR") for s in scenarios] for t in trials], dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--labels", nargs="+")
    ap.add_argument("--algos", nargs=2, default=("td3", "itd3"))
    ap.add_argument("--seeds", nargs="+", type=int, default=(0, 1, 2))
    args = ap.parse_args()
    labels = args.labels or args.folders
    if len(labels) != len(args.folders):
        ap.error("give one label per folder")
    a, b = args.algos
    seeds = set(args.seeds)
    results = [report.load(f) for f in args.folders]
    scenarios = [s for s in results[0].scenarios if all(s in r.scenarios for r in results)]
    print(f"SR (%), mean over seeds {sorted(seeds)} [95% bootstrap interval]; {a} − {b} and the "
          f"verdict of \"{a} flies better than {b}\"\n")
    rows = []
    for label, res in zip(labels, results, strict=True):
        x, y = _sr(res, a, seeds, scenarios), _sr(res, b, seeds, scenarios)
        rows += [(label, s, x[:, i], y[:, i]) for i, s in enumerate(scenarios)]
        rows.append((label, f"mean of {scenarios[0]}–{scenarios[-1]}", x.mean(axis=1), y.mean(axis=1)))
    diffs = [stats.difference(xs, ys) for *_, xs, ys in rows]
    rejected = stats.holm(np.array([stats.difference_p_value(xs, ys) for *_, xs, ys in rows]))
    print(f"| reading | scenario | {a} | {b} | {a} − {b} | verdict (interval) "
          f"| verdict (Holm, {len(rows)} rows) |")
    print("|---|---|---:|---:|---:|---|---|")
    winners = []
    for (label, name, xs, ys), d, rej in zip(rows, diffs, rejected, strict=True):
        holm = ("holds" if d.point > 0 else "does not hold") if rej else "not resolved"
        print(f"| {label} | {name} | {xs.mean():.1f} (n={xs.size}) | {ys.mean():.1f} (n={ys.size}) | "
              f"{d.point:+.1f} [{d.low:+.1f}, {d.high:+.1f}] | {stats.verdict(d)} | {holm} |")
        if name.startswith("mean of"):
            winner = {"holds": a, "does not hold": b}.get(holm, "neither (not resolved)")
            winners.append(f"{label}: {winner}")
    print("\nwinner by mean SR over the scenarios, after the correction: " + "; ".join(winners))


if __name__ == "__main__":
    main()
