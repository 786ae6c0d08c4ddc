"""The per-trial table of a benchmark's results folder: budget, wall times and SR per scenario.

    python benchmarks/paper_trials.py [RESULTS_DIR]     # default results/paper

One row per finished trial (``trials/*/result.json`` with status ``done``), seed by seed in
the order of the benchmark's ``algos``; the markdown of docs/results/paper/README.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(folder: Path) -> list[str]:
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
             f"SR (%) on {' / '.join(scenarios)} |", "|---|---:|---:|---:|---:|:---:|---|"]
    for r in done:
        sr = " / ".join(f"{r['eval'][s]['SR']:.1f}" for s in scenarios)
        lines.append(f"| `{r['trial']}` | {r['env_steps']:,} | {r['episodes']} | {r['train_wall_s']:.0f} | "
                     f"{r['eval_wall_s']:.0f} | {'yes' if r['resumed'] else ''} | {sr} |")
    return lines


if __name__ == "__main__":
    print("\n".join(rows(Path(sys.argv[1] if len(sys.argv) > 1 else "results/paper"))))
