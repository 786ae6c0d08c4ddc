"""``uavpath train`` and ``uavpath presets``: one run from a preset, a TOML, options or a resume."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from pathlib import Path

from uavpath.cli import common
from uavpath.cli.common import UsageError
from uavpath.validate import (
    check_output_folder,
)

# The [run] fields of RunConfig that `uavpath train` takes as options (--n-envs for n_envs, ...):
# each one's help; its type and its default are the field's (uavpath.experiments.config).
RUN_OPTIONS = {
    "algo": "learner preset",
    "scenario": "training scenario: preset or TOML, or several comma-separated, trained on together "
                "(--n-envs a multiple of their number)",
    "episodes": "stop after this many episodes",
    "steps": "stop after this many environment steps",
    "seed": "seed of networks, exploration and worlds",
    "n_envs": "environments stepped together",
    "chunk": "env steps per jitted chunk",
    "checkpoint_every": "chunks between checkpoints",
    "snapshot_every": "save a 3-D picture of one greedy episode every K episodes (0: none)",
    "teacher": "DAgger's teacher (with [agent] distill_steps): a ppo run trained with [env] "
               "obs_obstacles on the same scenarios",
}
_METAVARS = {"snapshot_every": "K", "teacher": "RUN_DIR"}


def _run_option(parser, name: str) -> None:
    """``--name`` for the RunConfig field ``name``: an integer field takes a positive integer
    (a seed its range, a count that may be 0 a non-negative one), and the help ends with the
    field's default."""
    from uavpath.experiments.config import RunConfig  # here: `uavpath -h` builds every parser

    field = next(f for f in dataclasses.fields(RunConfig) if f.name == name)
    kind = typing.get_type_hints(RunConfig)[name]
    if name == "algo":
        from uavpath.agents import PRESETS

        kwargs: dict = {"choices": sorted(PRESETS)}
    elif name == "seed":
        kwargs = {"type": common.seed_number}
    elif int in typing.get_args(kind) or kind is int:
        kwargs = {"type": common.positive if field.default else common.non_negative}
    else:
        kwargs = {}
    default = "" if field.default is None else f" (default {field.default})"
    parser.add_argument("--" + name.replace("_", "-"), metavar=_METAVARS.get(name),
                        help=RUN_OPTIONS[name] + default, **kwargs)


def train_arguments(parser: argparse.ArgumentParser) -> None:
    _run_option(parser, "algo")
    _run_option(parser, "scenario")
    budget = parser.add_mutually_exclusive_group()
    _run_option(budget, "episodes")
    _run_option(budget, "steps")
    _run_option(parser, "seed")
    recipe = parser.add_mutually_exclusive_group()
    recipe.add_argument("--config", help="TOML file with [run], [agent] and [env] tables")
    recipe.add_argument("--preset", help="a named recipe shipped in the package (`uavpath presets` "
                        "lists them): the paper's algorithms at Table 1's settings, or ppo-dagger, the "
                        "recommended one (with --teacher, a run of ppo-teacher)")
    parser.add_argument("--out", help="run folder (default runs/<algo>-<scenario>-<time>)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its checkpoint")
    for name in ("n_envs", "chunk", "checkpoint_every", "snapshot_every", "teacher"):
        _run_option(parser, name)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_train(args: argparse.Namespace) -> int:
    """Train one agent; the run folder gets logs, checkpoints and run.json."""
    from uavpath.experiments import config, train

    if args.resume:
        for option, value in (("--config", args.config), ("--preset", args.preset), ("--out", args.out)):
            if value is not None:
                raise UsageError(
                    f"{option} cannot be used with --resume: a resumed run keeps the config of "
                    f"its run.json and its folder {args.resume} (only --steps, --episodes, "
                    "--checkpoint-every, --snapshot-every, --teacher and --no-progress may change)"
                )
        common.run_dir(args.resume, "--resume")
    elif args.out is not None:
        from uavpath.experiments import rundir

        check_output_folder(args.out, "--out")
        rundir.check_new(args.out)  # before any JAX work

    overrides = {name: getattr(args, name) for name in RUN_OPTIONS if name not in ("episodes", "steps")}
    overrides = {k: v for k, v in {**overrides, "progress": False if args.no_progress else None}.items()
                 if v is not None}
    if args.steps is not None:
        overrides.update(steps=args.steps, episodes=None)
    elif args.episodes is not None:
        overrides.update(episodes=args.episodes, steps=None)
    if args.resume:
        cfg = config.RunConfig(**{**config.manifest_config(args.resume).to_dict(), **overrides})
    elif args.config or args.preset:
        from uavpath.experiments import presets

        source = args.config or presets.path(args.preset)
        cfg = config.RunConfig.from_toml(source, **overrides)
        note_overrides(f"the preset {args.preset}" if args.preset else str(source), source, overrides)
    else:
        cfg = config.RunConfig(**overrides)
    if not args.resume:
        for name in cfg.scenarios:
            common.load_scenario(name)
    planned = config.planned_steps(cfg)  # at least one chunk (train.run checks it too)
    cfg.check_memory()  # before any JAX work (train.run checks it too)
    if args.resume:
        train.check_resume_budget(cfg, args.resume)  # before the warnings below
    if planned != cfg.steps and (not args.resume or args.steps is not None):
        print(f"uavpath train: note: training stops between chunks of {cfg.chunk * cfg.n_envs} env steps "
              f"(chunk x n_envs): the budget of {cfg.steps} runs to {planned}", file=sys.stderr)
    # The first update is at env step `starts` (ppo's after its first rollout: 0).
    starts = getattr(cfg.agent_config(), "learning_starts", 0)
    if planned is not None and planned <= starts:
        warn_no_learning(f"the budget of {cfg.steps} env steps", starts)
    try:
        run_dir = train.run(cfg, out=args.out, resume=args.resume, command=sys.argv, preset=args.preset)
    except train.TrainingDiverged as exc:
        print(f"uavpath train: {exc}", file=sys.stderr)
        return 1
    s = train.summary(run_dir)
    if s["env_steps"] <= starts and (planned is None or planned > starts):
        warn_no_learning(f"training, stopped at {s['env_steps']} env steps,", starts)
    print(f"{run_dir}: {s['episodes']} episodes, {s['env_steps']} env steps, "
          f"success rate of the last 100: {100 * s['success_rate_last_100']:.1f} %")
    return 0


def note_overrides(what: str, source: str | Path, overrides: dict) -> None:
    """Say which options replace a value that the ``[run]`` table of ``source`` sets (``--preset
    td3 --algo sac`` trains SAC: a note, not a surprise)."""
    from uavpath.validate import read_toml

    table = read_toml(source).get("run", {})
    for key, value in overrides.items():  # the budget and the seed are the run's, not the recipe's
        if key in table and value is not None and value != table[key] and key not in (
                "progress", "seed", "steps", "episodes"):
            option = "--" + key.replace("_", "-")
            print(f"uavpath train: note: {option} {value} overrides {what}'s {key} = {table[key]!r}",
                  file=sys.stderr)


def warn_no_learning(what: str, starts: int) -> None:
    print(f"uavpath train: warning: {what} ends before learning starts (agent.learning_starts = "
          f"{starts}): no update is made and the policy stays untrained; train longer or set a "
          "lower learning_starts in the [agent] table of a --config file", file=sys.stderr)


def run_presets(args: argparse.Namespace) -> int:
    """One line per training preset of the package."""
    from uavpath.experiments import presets

    names = presets.names()
    width = max(map(len, names))
    for name in names:
        print(f"{name:<{width}}  {presets.summary(name)}")
    return 0


