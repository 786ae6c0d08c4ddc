"""Tune the constants of the ``reactive`` baseline on training worlds only.

Coordinate search: from :data:`START`, each constant in turn takes every value of its
:data:`GRID` with the others fixed, and keeps the one with the highest objective (ties keep
the current value); ``--sweeps`` passes over all constants. The objective is the mean success
rate over E1–E8 of ``--episodes`` episodes each on the keys ``scenario_key(SEED, name)``
(``--seed``, default 0), which are not held-out keys: ``uavpath evaluate`` draws its worlds
from ``scenario_key(S + EVAL_SEED_OFFSET, name)``. The constants found go into
``uavpath.baselines.REACTIVE`` by hand.

    nice -n 19 python benchmarks/tune_reactive.py            # prints every trial and the result

Constants are pytree leaves of the policy, so the rollout compiles once per scenario.
"""

from __future__ import annotations

import argparse
import json
import time

from uavpath import baselines
from uavpath.experiments import evaluate
from uavpath.world import env as core

SCENARIOS = ("E1", "E2", "E3", "E4", "E5", "E6", "E7", "E8")
START = {"half_width": 6.0, "reach": 40.0, "free_weight": 3.0, "momentum": 0.5, "stop": 8.0,
         "brake": 0.5, "floor": 8.0}
GRID = {
    "half_width": (4.0, 5.0, 6.0, 7.0, 8.0, 10.0),
    "reach": (25.0, 30.0, 40.0, 50.0),
    "free_weight": (1.5, 2.0, 3.0, 5.0),
    "momentum": (0.0, 0.25, 0.5, 1.0),
    "stop": (4.0, 6.0, 8.0, 12.0),
    "brake": (0.3, 0.5, 0.7, 1.0),
    "floor": (5.0, 8.0, 12.0),
}


def objective(constants: dict[str, float], episodes: int, seed: int) -> dict[str, float]:
    """SR (%) per scenario of the reactive policy with ``constants`` on the training keys."""
    out = {}
    for name in SCENARIOS:
        params = core.make_params(name)
        policy = baselines.make("reactive", params, **constants)
        acc = evaluate.rollout_episodes(policy, params, evaluate.scenario_key(seed, name), episodes)
        out[name] = evaluate.summarize(acc)["SR"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=512, help="per scenario (512)")
    parser.add_argument("--sweeps", type=int, default=2, help="passes over the constants (2)")
    parser.add_argument("--seed", type=int, default=0, help="training key seed (0)")
    args = parser.parse_args()
    assert args.seed < evaluate.EVAL_SEED_OFFSET, "tune on training keys, never held-out ones"

    seen: dict[tuple, float] = {}

    def score(constants: dict[str, float]) -> float:
        key = tuple(sorted(constants.items()))
        if key not in seen:
            start = time.time()
            sr = objective(constants, args.episodes, args.seed)
            seen[key] = sum(sr.values()) / len(sr)
            per = " ".join(f"{k} {v:.1f}" for k, v in sr.items())
            took = time.time() - start
            print(f"{seen[key]:6.2f}  {json.dumps(constants)}  [{per}]  {took:.0f} s", flush=True)
        return seen[key]

    best = dict(START)
    for _ in range(args.sweeps):
        for name, values in GRID.items():
            scores = {v: score({**best, name: v}) for v in values}
            top = max(scores.values())
            if scores.get(best[name], -1.0) < top:  # ties keep the current value
                best[name] = next(v for v in values if scores[v] == top)
    print("best", json.dumps(best), f"mean SR {score(best):.2f}")


if __name__ == "__main__":
    main()
