"""One algorithm in two benchmark results folders, scenario by scenario (e.g. two network sizes).

    python research/benchmarks/compare_results.py results/paper-reduced results/network-size \
        --algo itd3 --labels "256-256" "64-64" [--metric SR]

Prints a Markdown table: per evaluation scenario, the mean over seeds with its 95% bootstrap
interval in each folder, the difference B − A with its interval and the verdict of "B is
better than A" (``uavpath.experiments.stats.verdict``), then the same over all scenarios (mean over
scenarios per seed) and the training wall time per trial. Both folders should share seeds and
evaluation worlds (same benchmark protocol), as `research/benchmarks/network-size.toml` does.
"""

from __future__ import annotations

import argparse

import numpy as np

from uavpath.experiments import report, stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--algo", default="itd3")
    ap.add_argument("--labels", nargs=2, default=("A", "B"))
    ap.add_argument("--metric", default="SR", choices=("AR", "LR", "CR", "SR"))
    args = ap.parse_args()
    ra, rb = report.load(args.a), report.load(args.b)
    la, lb = args.labels
    m = args.metric
    better = "higher" if m in ("AR", "SR") else "lower"
    print(f"{args.algo}, {m} (%), mean over seeds [95% bootstrap interval]; verdict of "
          f"\"{lb} is better ({better} {m}) than {la}\"\n")
    print(f"| scenario | {la} | {lb} | {lb} − {la} | verdict |\n|---|---:|---:|---:|---|")
    per_seed_a, per_seed_b = [], []
    for s in [s for s in ra.scenarios if s in rb.scenarios]:
        a, b = ra.values(args.algo, s, m), rb.values(args.algo, s, m)
        per_seed_a.append(a)
        per_seed_b.append(b)
        _row(s, a, b, better == "lower")
    if per_seed_a and all(len(x) == len(per_seed_a[0]) for x in per_seed_a + per_seed_b):
        _row("all (mean over scenarios)", np.mean(per_seed_a, axis=0), np.mean(per_seed_b, axis=0),
             better == "lower")
    wall = {label: [t.result.get("train_wall_s") for t in r.done(args.algo)]
            for label, r in ((la, ra), (lb, rb))}
    print("\ntraining wall time per trial (s): " + "; ".join(
        f"{k}: median {np.median(v):.0f} (n={len(v)})" for k, v in wall.items() if v))


def _row(name: str, a: np.ndarray, b: np.ndarray, lower_is_better: bool) -> None:
    d = stats.difference(b, a) if len(a) > 1 and len(b) > 1 else None
    cell = lambda x: report.ci_text(stats.interval(x), len(x))  # noqa: E731
    diff = "–" if d is None else f"{d.point:+.1f} [{d.low:+.1f}, {d.high:+.1f}]"
    if d is None:
        verdict = "–"
    else:
        verdict = stats.verdict(stats.Interval(-d.point, -d.high, -d.low) if lower_is_better else d)
    print(f"| {name} | {cell(a)} | {cell(b)} | {diff} | {verdict} |")


if __name__ == "__main__":
    main()
