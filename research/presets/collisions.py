"""Where a policy's collisions come from: could its LIDAR see what hit it?

    python research/presets/collisions.py [RUN_DIR] [--scenarios E6,E8] [--episodes 500] [--seed S]

Flies the shipped policy (``--policy best``), or the policy of a run folder (its weights as
``uavpath evaluate RUN_DIR`` picks them), on the first ``--episodes`` held-out test worlds of
each scenario (the worlds of ``uavpath evaluate``, the same reset and step keys; ``--seed``
defaults to the run's seed, 0 for the shipped policy) and, for every episode that ends in a
collision, finds the obstacle it hit (the one nearest the UAV at the end) and looks at the
last ``LOOKBACK`` control steps before it:

* the hitter's bearing from the UAV's heading at the step before the collision, in sectors:
  front (|bearing| ≤ 30°), side (30–90°: still inside the LIDAR's horizontal fan), rear-side
  (90–150°) and rear (> 150°), the last two outside every ray's field;
* whether the hitter was ever in view during the lookback: within ``lidar_range`` of the UAV
  and inside the horizontal fan (|bearing| ≤ 90°). This is geometry, not a ray cast: an
  obstacle "in view" may still fall between two rays 30° apart.

and, in a second table, what kind of obstacle hit (cylinder or mid-air box), how early in the
episode (within ``EARLY`` control steps of the reset, where the UAV starts at rest with a
random heading), at what height, and for how many control steps before the contact the
hitter had first come within ``lidar_range`` (median); and the heights the UAV flies at over all
episodes (every control step from the fifth on; 10th, 50th and 90th percentile).

Prints one Markdown row per scenario in each table.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from uavpath.experiments import evaluate, rollout, shipped
from uavpath.world import env as core
from uavpath.world import geometry

LOOKBACK = 4  # control steps (2 s at the default 0.5 s): what a reactive avoidance has to work with
SECTORS = (("front", 0, 30), ("side", 30, 90), ("rear-side", 90, 150), ("rear", 150, 181))
EARLY = 15  # control steps (7.5 s): the UAV is still leaving the start region


def surface_distances(state, params) -> np.ndarray:
    """Distance from the UAV to each obstacle's surface, (N,)."""
    nc = params.n_cylinders
    xy = state.obstacle_xy
    d_cyl = geometry.point_cylinder_distance(state.pos, xy[:nc], params.cyl_radius, 0.0, params.cyl_height)
    lo, hi = geometry.box_bounds(xy[nc:], params.box_half, state.box_base)
    return np.concatenate([np.asarray(d_cyl), np.asarray(geometry.point_box_distance(state.pos, lo, hi))])


def bearing(state, i: int) -> float:
    """Bearing of obstacle ``i``'s centre from the UAV's heading, degrees in [0, 180]."""
    d = np.asarray(state.obstacle_xy[i]) - np.asarray(state.pos[:2])
    angle = np.degrees(np.arctan2(d[1], d[0]) - float(state.yaw))
    return float(abs((angle + 180.0) % 360.0 - 180.0))


def analyse(policy, env: dict, name: str, episodes: int, seed: int) -> dict:
    """Collisions of ``policy`` (``obs (E, n) -> action (E, 4)``) on scenario ``name`` with the
    env options ``env``."""
    params = core.make_params(name, **env)
    reset_keys, k_act = rollout.episode_keys(rollout.scenario_key(seed + evaluate.EVAL_SEED_OFFSET, name),
                                             episodes)
    reset, step = jax.jit(core.reset), jax.jit(core.step)
    act = jax.jit(lambda obs: policy(obs[None])[0])
    lidar_range = float(params.lidar_range)
    counts = {s: 0 for s, *_ in SECTORS}
    collisions = seen = boxes = early = 0
    heights, warned, flown = [], [], []
    for i in range(episodes):
        obs, state = reset(reset_keys[i], params)
        history = [jax.device_get(state)]
        while True:
            obs, state, _, terminated, truncated, info = step(k_act, state, act(obs), params)
            history.append(jax.device_get(state))
            if terminated or truncated:
                break
        flown += [float(h.pos[2]) for h in history[5:]]
        if not bool(info["collision"]):
            continue
        collisions += 1
        hitter = int(np.argmin(surface_distances(history[-1], params)))
        before = history[-LOOKBACK - 1:-1]
        b = bearing(before[-1], hitter)
        counts[next(s for s, lo, hi in SECTORS if lo <= b < hi)] += 1
        seen += any(surface_distances(s, params)[hitter] <= lidar_range and bearing(s, hitter) <= 90.0
                    for s in before)
        boxes += hitter >= params.n_cylinders
        early += len(history) - 1 <= EARLY
        heights.append(float(history[-1].pos[2]))
        in_range = [surface_distances(s, params)[hitter] <= lidar_range for s in history[:-1]]
        warned.append(len(in_range) - next(k for k, x in enumerate(in_range + [True]) if x))
    return {"episodes": episodes, "collisions": collisions, "seen": seen, "sectors": counts,
            "boxes": boxes, "early": early, "height": float(np.median(heights)) if heights else float("nan"),
            "warned": float(np.median(warned)) if warned else float("nan"),
            "flown": np.percentile(flown, [10, 50, 90])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", nargs="?", help="a run folder (default: the shipped policy)")
    parser.add_argument("--scenarios", default="E6,E8")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int)
    args = parser.parse_args()
    if args.run_dir:
        cfg, agent_cfg, agent, _ = evaluate.load_run(args.run_dir)
        policy, env, seed = rollout.Greedy(agent_cfg, agent), cfg.env, cfg.seed
    else:
        best = shipped.load()
        policy, env, seed = best.actor, best.env, 0
    seed = seed if args.seed is None else args.seed
    print(f"| scenario | episodes | collisions | hitter in view in the last {LOOKBACK} steps | "
          + " | ".join(f"hit from {s} ({lo}–{min(hi, 180)}°)" for s, lo, hi in SECTORS) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(SECTORS))
    results = []
    for name in args.scenarios.split(","):
        r = analyse(policy, env, name, args.episodes, seed)
        results.append((name, r))
        cells = [r["seen"], *(r["sectors"][s] for s, *_ in SECTORS)]
        print(f"| {name} | {r['episodes']} | {r['collisions']} | " + " | ".join(_shares(cells, r)) + " |",
              flush=True)
    print(f"\n| scenario | collisions | hit by a box | within {EARLY} steps of the reset "
          "| median height at contact (m) | median control steps since the hitter first came within range "
          "| height flown, 10/50/90 % (m) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, r in results:
        flown = " / ".join(f"{z:.0f}" for z in r["flown"])
        print(f"| {name} | {r['collisions']} | " + " | ".join(_shares([r["boxes"], r["early"]], r))
              + f" | {r['height']:.1f} | {r['warned']:.0f} | {flown} |")


def _shares(counts: list[int], r: dict) -> list[str]:
    return [f"{n} ({100 * n / max(r['collisions'], 1):.0f} %)" for n in counts]


if __name__ == "__main__":
    main()
