"""What every subcommand of ``uavpath`` shares: the parser that reports a bad argument in one
line, the argument types, the checks of scenarios, run folders and output files made before
any work, and the episode a picture-making command flies."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jax

from uavpath import baselines, files
from uavpath.validate import (
    MAX_SEED,
    ConfigError,
    UserError,
    check_output_file,
)
from uavpath.world import env, render
from uavpath.world.catalog import get
from uavpath.world.scenario import Scenario

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(UserError):
    """A problem with the command's arguments or inputs, reported as one line."""


def nonempty(text: str) -> str:
    """Every text argument (argparse's type of an option without one): an empty value
    (``--preset=``, ``--json ""``) is an error, never read as "not given" or as the current folder."""
    if not text:
        raise argparse.ArgumentTypeError("expected a value, got an empty one")
    return text


class Parser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line (``PROG: error: ...``) and exit status 2, an
    empty value is refused (:func:`nonempty`), and an option is never abbreviated (``--episod``
    is an error, not ``--episodes``)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.register("type", None, nonempty)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


@dataclass(frozen=True)
class Command:
    """A subcommand: its one-line help, how to add its arguments, and what it runs."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def load_scenario(name_or_path: str) -> Scenario:
    """A preset or TOML scenario; any problem becomes a :class:`UsageError`."""
    try:
        return get(name_or_path)
    except (ConfigError, ValueError) as exc:  # ConfigError is a ValueError; named for clarity
        raise UsageError(str(exc)) from None


def output_file(path: str, option: str, may_replace: Sequence[str] = ()) -> None:
    """Refuse, before any work, an output file that cannot be written (a folder, a device or
    pipe such as ``/dev/null`` or ``/dev/stdout``, a missing or read-only folder) or that names a
    file a run or results folder's owner writes (``RUN/checkpoint.npz``)."""
    from uavpath.experiments import rundir

    check_output_file(path, option)
    rundir.check_not_owned(path, option, may_replace)


def picture_size(text: str) -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT`` (pixels)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"a picture needs at least 64x64 pixels, got {text!r}")
    if w > 8192 or h > 8192:
        raise argparse.ArgumentTypeError(f"a picture has at most 8192x8192 pixels, got {text!r}")
    return w, h


def positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def seed_number(text: str) -> int:
    """A seed: an integer in [0, 2^31 - 1]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}], got {text}")
    return value


def number_in(low: float, high: float, open_low: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float in [low, high] (``(low, high]`` with ``open_low``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (low < value if open_low else low <= value) and value <= high):
            left = "(" if open_low else "["
            raise argparse.ArgumentTypeError(
                f"must be a finite number in {left}{low:g}, {high:g}], got {text!r}"
            )
        return value

    return parse


def run_dir(path: str, option: str = "RUN_DIR", check_checkpoint: bool = True) -> None:
    """Refuse a path that is not a readable run folder of ``uavpath train`` (missing, a file,
    a folder without ``run.json``, a ``run.json`` that is damaged or holds an invalid config)
    and, with ``check_checkpoint``, one whose checkpoint was written by another run."""
    from uavpath.experiments import config, resume_checks

    p = Path(path)
    if not p.exists():
        raise UsageError(f"{option} {path}: no such folder")
    if not p.is_dir():
        raise UsageError(f"{option} {path}: {files.kind(p)}, not a run folder of `uavpath train`")
    if not (p / "run.json").exists():
        raise UsageError(f"{option} {path}: not a run folder of `uavpath train` (it has no run.json)")
    config.manifest_config(p)
    if check_checkpoint:
        resume_checks.check_checkpoint_belongs(p)


def shipped_agent():
    """The best agent shipped in the package (``uavpath.experiments.shipped``)."""
    from uavpath.experiments import shipped

    return shipped.load()


def add_picture_arguments(parser: argparse.ArgumentParser, size: str) -> None:
    """Arguments every picture-making subcommand takes."""
    parser.add_argument("scenario", help="preset name (E0 … E8), path to a scenario .toml, "
                        "or a run folder of `uavpath train` to fly its trained policy")
    parser.add_argument("--scenario", dest="run_scenario",
                        help="with a run folder: the scenario to fly in (default: the training one)")
    parser.add_argument("--seed", type=seed_number, default=0, help="episode seed (default 0)")
    parser.add_argument("--policy", choices=(*render.POLICIES, *baselines.JITTABLE, "best"), default="goal",
                        help="who flies the UAV without a run folder (default goal: turn toward "
                        "the goal and fly; best: the trained agent shipped in the package)")
    parser.add_argument("--no-lidar", dest="lidar", action="store_false",
                        help="do not draw the LIDAR rays")
    parser.add_argument("--size", type=picture_size, default=picture_size(size),
                        help=f"picture size in pixels, WIDTHxHEIGHT (default {size})")
    parser.add_argument("--elev", type=number_in(-90, 90), default=28.0,
                        help="camera elevation (degrees, default 28)")
    parser.add_argument("--azim", type=number_in(-360, 360), default=-50.0,
                        help="camera azimuth (degrees, default -50)")


def run_episode(args: argparse.Namespace, max_steps: int):
    """Scenario, params and the rollout the arguments ask for."""
    if Path(args.scenario).is_dir():
        from uavpath.experiments import evaluate, rollout

        run_dir(args.scenario, "scenario")
        cfg, agent_cfg, agent, _ = evaluate.load_run(args.scenario)
        scenario = load_scenario(args.run_scenario or cfg.scenarios[0])
        params = env.make_params(scenario, **cfg.env)
        policy = rollout.greedy_policy(agent_cfg, agent)
        args.policy = f"{cfg.algo} ({args.scenario})"
    else:
        if args.run_scenario:
            raise UsageError("--scenario goes with a run folder; give the scenario directly")
        scenario = load_scenario(args.scenario)
        if args.policy == "best":
            best = shipped_agent()
            params = best.make_params(scenario)
            policy = render.jitted(best.actor)
        else:
            params = env.make_params(scenario)
            if args.policy in baselines.JITTABLE:
                policy = render.jitted(baselines.make(args.policy, params))
            else:
                policy = render.make_policy(args.policy, params)
    episode = render.rollout(params, jax.random.PRNGKey(args.seed), policy, max_steps)
    return scenario, params, episode


def title(scenario: Scenario, seed: int, step: int, outcome: str | None) -> str:
    parts = [f"{scenario.name}", f"seed {seed}", f"step {step}"]
    if outcome and outcome != "running":
        parts.append(outcome.replace("_", " "))
    return "  ·  ".join(parts)


