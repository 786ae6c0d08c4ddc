"""Ship a run's actor as the package's best agent (``uavpath.experiments.shipped``).

    python research/presets/ship.py results/best/best-s0 [--preset research/presets/td3-mixture.toml]

Reads the run's ``eval.json`` (``uavpath evaluate RUN --episodes 2000 --json RUN/eval.json``)
into the manifest and writes ``src/uavpath/experiments/policies/best/{actor.npz,manifest.json}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from uavpath.experiments import evaluate, shipped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--preset", default="research/presets/td3-mixture.toml")
    parser.add_argument("--note", default="")
    args = parser.parse_args()
    evaluation = evaluate.read_json(Path(args.run_dir) / "eval.json")
    m = shipped.ship(args.run_dir, evaluation, args.preset, note=args.note)
    sha = m["files"][shipped.WEIGHTS]["sha256"]
    print(f"shipped {args.run_dir} ({m['algo']}, seed {m['seed']}, {m['env_steps_trained']} env steps) "
          f"into {shipped.DIR}: {shipped.WEIGHTS} sha256 {sha[:16]}…")


if __name__ == "__main__":
    main()
