"""The per-trial table of a benchmark's results folder: budget, wall times and SR per scenario.

    python research/benchmarks/paper_trials.py [RESULTS_DIR] [--metric KEY]   # default results/paper, SR

One row per finished trial (``trials/*/result.json`` with status ``done``), seed by seed in
the order of the benchmark's ``algos``; the markdown of research/paper/README.md. ``--metric``
picks the per-scenario column from each scenario's results (``SR``, ``CR``,
``collision_rate``, ``out_of_bounds_rate``, ...).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def rows(folder: Path, metric: str = "SR") -> list[str]:
    algos = json.loads((folder / "benchmark.json").read_text())["config"]["algos"]
    done = []
    for path in folder.glob("trials/*/result.json"):
        r = json.loads(path.read_text())
        if r.get("status") == "done":
            done.append(r)
    done.sort(key=lambda r: (r["seed"], algos.index(r["algo"])))
    scenarios = list(done[0]["eval"]) if done else []
    lines = [f"| trial | env steps | episodes | training (s) | test, {len(scenarios)} × "
             f"{done[0]['eval'][scenarios[0]]['episodes'] if done else 0} episodes (s) | resumed | "
             f"{metric} (%) on {' / '.join(scenarios)} |", "|---|---:|---:|---:|---:|:---:|---|"]
    for r in done:
        sr = " / ".join(f"{r['eval'][s][metric]:.1f}" for s in scenarios)
        lines.append(f"| `{r['trial']}` | {r['env_steps']:,} | {r['episodes']} | {r['train_wall_s']:.0f} | "
                     f"{r['eval_wall_s']:.0f} | {'yes' if r['resumed'] else ''} | {sr} |")
    return lines


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results_dir", nargs="?", default="results/paper")
    parser.add_argument("--metric", default="SR")
    args = parser.parse_args()
    print("\n".join(rows(Path(args.results_dir), args.metric)))
