"""``uavpath evaluate`` and ``uavpath export``: a run's (or a baseline's) test figures, and its
greedy policy as ONNX."""

from __future__ import annotations

import argparse
from pathlib import Path

from uavpath import baselines
from uavpath.cli import common
from uavpath.cli.common import UsageError
from uavpath.validate import (
    ConfigError,
    check_memory,
)


def evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("run_dir", nargs="?", help="a run folder written by `uavpath train`")
    which.add_argument("--policy", choices=(*baselines.NAMES, "best"),
                       help="a baseline instead of a run: goal (fly straight at it), reactive "
                       "(LIDAR rules), oracle (A* knowing the whole map; slow, one episode at a time), "
                       "seen (the oracle's planner knowing only the obstacles its LIDAR has hit; slower); "
                       "or best, the trained agent shipped in the package")
    parser.add_argument("--scenarios", default="E1,E2,E3,E4,E5,E6,E7,E8",
                        help="comma-separated presets or TOML files (default E1..E8)")
    parser.add_argument("--episodes", type=common.positive, default=2000,
                        help="per scenario, at most 10 000 000 (2000)")
    parser.add_argument("--seed", type=common.seed_number,
                        help="evaluation seed S: the worlds are drawn from S + 1 000 000, which "
                        "training never uses (default: the run's seed; 0 with --policy)")
    parser.add_argument("--json", help="write every figure to this JSON file")
    # Research's, not the everyday help's: it lowers the shipped agent's SR on every scenario
    # (research/shield.md); it helped only weak policies.
    parser.add_argument("--shield", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--checkpoint", choices=("auto", "selected", "last"), default="auto",
                        help="which weights of RUN_DIR: selected (the model selection of a run trained "
                        "with validate_every), last (the latest checkpoint), auto (selected where the run "
                        "has it; default)")


def run_evaluate(args: argparse.Namespace) -> int:
    """Test the run's greedy policy or a baseline on the same worlds; print Tables 2-3 figures."""
    from uavpath.experiments import checkpoint, evaluate, rollout

    scenarios = [s.strip() for s in args.scenarios.split(",")]
    if not any(scenarios):
        raise UsageError(f"--scenarios names no scenario: {args.scenarios!r}")
    if not all(scenarios):
        raise UsageError(f"--scenarios has an empty name in its comma-separated list: {args.scenarios!r}")
    if args.episodes > rollout.MAX_EPISODES:
        raise UsageError(f"--episodes must be at most {rollout.MAX_EPISODES} per scenario, "
                         f"got {args.episodes}")
    check_memory(rollout.memory_estimate(args.episodes), "--episodes",
                 f"the totals of {args.episodes} episodes per scenario")
    if args.run_dir is not None:
        common.run_dir(args.run_dir)
    elif args.checkpoint != "auto":
        raise UsageError("--checkpoint picks the weights of a run folder: give RUN_DIR")
    elif args.shield and args.policy != "best":
        raise UsageError("--shield protects a learned policy: give RUN_DIR or --policy best, not a baseline")
    if args.json:
        common.output_file(args.json, "--json")
    for name in scenarios:
        common.load_scenario(name)
    try:
        seed = 0 if args.seed is None else args.seed
        if args.policy == "best":
            from uavpath.experiments import shipped

            results = shipped.evaluate_shipped(common.shipped_agent(), scenarios, args.episodes, seed,
                                               progress=True, shield=args.shield)
        elif args.policy is not None:
            results = evaluate.evaluate_policy(args.policy, scenarios, args.episodes, seed, progress=True)
        else:
            results = evaluate.evaluate_run(args.run_dir, scenarios, args.episodes, args.seed, progress=True,
                                            shield=args.shield, which=args.checkpoint)
    except (checkpoint.CheckpointError, FileNotFoundError, ConfigError) as exc:
        raise UsageError(str(exc)) from None
    print(evaluate.table(results))
    if args.json:
        evaluate.write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


def export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR|best",
                        help="a run folder written by `uavpath train`, or best: the agent shipped "
                        "in the package")
    parser.add_argument("--onnx", required=True, metavar="FILE",
                        help="ONNX file to write; its manifest goes beside it as FILE.json")


def run_export(args: argparse.Namespace) -> int:
    """Write the run's greedy policy as an ONNX graph, with a JSON manifest beside it."""
    from uavpath.experiments import export

    shipped = args.run_dir == "best" and not Path("best").is_dir()
    if not shipped:
        common.run_dir(args.run_dir)
    common.output_file(args.onnx, "--onnx")  # first: "." or "/" is a folder, and has no name to add .json to
    common.output_file(str(export.manifest_path(args.onnx)), "--onnx")  # the manifest it writes beside it
    if shipped:
        m = export.export_shipped(common.shipped_agent(), args.onnx)
    else:
        m = export.export_run(args.run_dir, args.onnx)  # errors: UserError / OSError, reported by main
    obs, act = m["input"]["shape"][1], m["output"]["shape"][1]
    shapes = f"observation (N, {obs}) -> action (N, {act})"
    if "state" in m:  # a recurrent policy's memory, in and out
        h = m["state"]["input"]["shape"][1]
        shapes = f"observation (N, {obs}), hidden (N, {h}) -> action (N, {act}), next_hidden (N, {h})"
    print(f"wrote {args.onnx} ({m['algo']}, {m['env_steps_trained']} env steps: {shapes}, "
          f"opset {m['opset']}) and {export.manifest_path(args.onnx)}")
    return 0


