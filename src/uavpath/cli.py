"""The ``uavpath`` command line: pictures and GIFs of scenarios, the list of presets.

::

    uavpath scenarios
    uavpath show E5 --seed 0 --out world.png [--no-lidar] [--steps K --policy goal]
    uavpath render E5 --policy random --gif episode.gif [--max-steps N] [--fps 10] [--every K]
    uavpath render RUN_DIR --scenario E5 --gif episode.gif      # the trained policy of a run
    uavpath show RUN_DIR --scenario E4 --steps 1000 --out trajectory.png
    uavpath train / evaluate / plot                             # see `uavpath train -h`
    uavpath export RUN_DIR --onnx policy.onnx                   # greedy policy as ONNX (+ .json)
    uavpath render E6 --policy best --gif best.gif              # the agent shipped in the package
    uavpath export best --onnx best.onnx
    uavpath benchmark paper --out runs/paper [--workers N | --ray-address A]  # or a benchmark TOML
    uavpath report results/paper                                # report.md, report.html

Scenario arguments are preset names (``E0`` … ``E8``) or paths to scenario TOML files. Each
subcommand is a :class:`Command` in :data:`COMMANDS`; add one there to extend the CLI.

Errors the user can fix print one line naming the file, field or option and exit with 2:
every :class:`uavpath.validate.UserError` (bad settings, missing, wrong-kind or damaged
files and folders, foreign checkpoints, a folder another process writes to), bad arguments,
and paths the operating system refuses. Output paths are checked before any work starts.
A signal ends a command with the shell's status for it: 130 after SIGINT (Ctrl+C), 143 after
SIGTERM; ``train`` and ``benchmark`` write their checkpoints first. Tracebacks are left for bugs.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import jax

import uavpath
from uavpath import baselines, files
from uavpath.validate import (
    ConfigError,
    UserError,
    check_memory,
    check_output_file,
    check_output_folder,
    extra_hint,
    require_extra,
)
from uavpath.world import compile_cache, env, render
from uavpath.world.catalog import get
from uavpath.world.scenario import PRESETS, Scenario

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
MAX_SEED = 2**31 - 1  # JAX folds larger seeds onto smaller ones; evaluation adds 1 000 000


class UsageError(UserError):
    """A problem with the command's arguments or inputs, reported as one line."""


def _nonempty(text: str) -> str:
    """Every text argument (argparse's type of an option without one): an empty value
    (``--preset=``, ``--json ""``) is an error, never read as "not given" or as the current folder."""
    if not text:
        raise argparse.ArgumentTypeError("expected a value, got an empty one")
    return text


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line (``PROG: error: ...``) and exit status 2, an
    empty value is refused (:func:`_nonempty`), and an option is never abbreviated (``--episod``
    is an error, not ``--episodes``)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.register("type", None, _nonempty)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


@dataclass(frozen=True)
class Command:
    """A subcommand: its one-line help, how to add its arguments, and what it runs."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# ---------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------
def load_scenario(name_or_path: str) -> Scenario:
    """A preset or TOML scenario; any problem becomes a :class:`UsageError`."""
    try:
        return get(name_or_path)
    except (ConfigError, ValueError) as exc:  # ConfigError is a ValueError; named for clarity
        raise UsageError(str(exc)) from None


def _output_file(path: str, option: str, may_replace: Sequence[str] = ()) -> None:
    """Refuse, before any work, an output file that cannot be written (a folder, a device or
    pipe such as ``/dev/null`` or ``/dev/stdout``, a missing or read-only folder) or that names a
    file a run or results folder's owner writes (``RUN/checkpoint.npz``)."""
    from uavpath.experiments import rundir

    check_output_file(path, option)
    rundir.check_not_owned(path, option, may_replace)


def _size(text: str) -> tuple[int, int]:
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


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    """A seed: an integer in [0, 2^31 - 1]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}], got {text}")
    return value


def _number_in(low: float, high: float, open_low: bool = False) -> Callable[[str], float]:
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


def _run_dir(path: str, option: str = "RUN_DIR", check_checkpoint: bool = True) -> None:
    """Refuse a path that is not a readable run folder of ``uavpath train`` (missing, a file,
    a folder without ``run.json``, a ``run.json`` that is damaged or holds an invalid config)
    and, with ``check_checkpoint``, one whose checkpoint was written by another run."""
    from uavpath.experiments import resume_checks, train

    p = Path(path)
    if not p.exists():
        raise UsageError(f"{option} {path}: no such folder")
    if not p.is_dir():
        raise UsageError(f"{option} {path}: {files.kind(p)}, not a run folder of `uavpath train`")
    if not (p / "run.json").exists():
        raise UsageError(f"{option} {path}: not a run folder of `uavpath train` (it has no run.json)")
    train.manifest_config(p)
    if check_checkpoint:
        resume_checks.check_checkpoint_belongs(p)


def _shipped():
    """The best agent shipped in the package (``uavpath.experiments.shipped``)."""
    from uavpath.experiments import shipped

    return shipped.load()


def _add_common(parser: argparse.ArgumentParser, size: str) -> None:
    """Arguments every picture-making subcommand takes."""
    parser.add_argument("scenario", help="preset name (E0 … E8), path to a scenario .toml, "
                        "or a run folder of `uavpath train` to fly its trained policy")
    parser.add_argument("--scenario", dest="run_scenario",
                        help="with a run folder: the scenario to fly in (default: the training one)")
    parser.add_argument("--seed", type=_seed, default=0, help="episode seed (default 0)")
    parser.add_argument("--policy", choices=(*render.POLICIES, *baselines.JITTABLE, "best"), default="goal",
                        help="who flies the UAV without a run folder (default goal: turn toward "
                        "the goal and fly; best: the trained agent shipped in the package)")
    parser.add_argument("--no-lidar", dest="lidar", action="store_false",
                        help="do not draw the LIDAR rays")
    parser.add_argument("--size", type=_size, default=_size(size),
                        help=f"picture size in pixels, WIDTHxHEIGHT (default {size})")
    parser.add_argument("--elev", type=_number_in(-90, 90), default=28.0,
                        help="camera elevation (degrees, default 28)")
    parser.add_argument("--azim", type=_number_in(-360, 360), default=-50.0,
                        help="camera azimuth (degrees, default -50)")


def _run_episode(args: argparse.Namespace, max_steps: int):
    """Scenario, params and the rollout the arguments ask for."""
    if Path(args.scenario).is_dir():
        from uavpath.experiments import evaluate, train

        _run_dir(args.scenario, "scenario")
        cfg, agent_cfg, agent, _ = evaluate.load_run(args.scenario)
        scenario = load_scenario(args.run_scenario or cfg.scenarios[0])
        params = env.make_params(scenario, **cfg.env)
        policy = train.greedy_policy(agent_cfg, agent)
        args.policy = f"{cfg.algo} ({args.scenario})"
    else:
        if args.run_scenario:
            raise UsageError("--scenario goes with a run folder; give the scenario directly")
        scenario = load_scenario(args.scenario)
        if args.policy == "best":
            best = _shipped()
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


def _title(scenario: Scenario, seed: int, step: int, outcome: str | None) -> str:
    parts = [f"{scenario.name}", f"seed {seed}", f"step {step}"]
    if outcome and outcome != "running":
        parts.append(outcome.replace("_", " "))
    return "  ·  ".join(parts)


# ---------------------------------------------------------------------------------------
# Subcommands
# ---------------------------------------------------------------------------------------
def _show_arguments(parser: argparse.ArgumentParser) -> None:
    _add_common(parser, size="800x600")
    parser.add_argument("--out", default="world.png", help="PNG to write (default world.png)")
    parser.add_argument("--steps", type=int, default=0,
                        help="fly this many steps of --policy first (default 0: the reset state)")


def _show(args: argparse.Namespace) -> int:
    """Picture of the reset state, or of the state after ``--steps`` steps with its trail."""
    if args.steps < 0:
        raise UsageError(f"--steps must be >= 0, got {args.steps}")
    _output_file(args.out, "--out")  # before any work: a folder, a device, a missing or read-only one
    scenario, params, episode = _run_episode(args, args.steps)
    step = len(episode.infos)
    outcome = render.outcome(episode)
    render.save_picture(
        args.out, params, episode.states[-1], trail=episode.trail if step else None,
        lidar=args.lidar, size=args.size, elev=args.elev, azim=args.azim,
        title=_title(scenario, args.seed, step, outcome),
    )
    ended = "" if outcome == "running" else f", {outcome}"
    print(f"wrote {args.out} ({scenario.name}, step {step}{ended})")
    return 0


def _render_arguments(parser: argparse.ArgumentParser) -> None:
    _add_common(parser, size="560x420")
    parser.add_argument("--gif", default="episode.gif", help="GIF to write (default episode.gif)")
    parser.add_argument("--max-steps", type=_positive, default=200,
                        help="stop the episode after this many steps (default 200)")
    parser.add_argument("--fps", type=_number_in(0, 100, open_low=True), default=10.0,
                        help="frames per second, in (0, 100] (default 10)")
    parser.add_argument("--every", type=_positive, default=1,
                        help="draw every K-th step as a frame (default 1)")


def frame_indices(n_states: int, every: int) -> list[int]:
    """States 0, K, 2K, … drawn as frames, plus the last state so the ending is shown."""
    picks = list(range(0, n_states, every))
    if picks[-1] != n_states - 1:
        picks.append(n_states - 1)
    return picks


def _render(args: argparse.Namespace) -> int:
    """GIF of one episode; prints its outcome, length and return."""
    _output_file(args.gif, "--gif")
    scenario, params, episode = _run_episode(args, args.max_steps)
    outcome = render.outcome(episode)
    frames = []
    for i in frame_indices(len(episode.states), args.every):
        last = i == len(episode.states) - 1
        frames.append(
            render.render_frame(
                params, episode.states[i], trail=episode.trail[: i + 1], lidar=args.lidar,
                size=args.size, elev=args.elev, azim=args.azim,
                title=_title(scenario, args.seed, i, outcome if last else None),
            )
        )
    render.save_gif(args.gif, frames, fps=args.fps)
    print(
        f"{scenario.name} seed {args.seed} policy {args.policy}: {outcome}, "
        f"{len(episode.infos)} steps, return {render.episode_return(episode):.2f}"
    )
    print(f"wrote {args.gif} ({len(frames)} frames)")
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    """Print every preset with its description."""
    for name in sorted(PRESETS):
        print(f"{name:4} {PRESETS[name].description}")
    return 0


def _train_arguments(parser: argparse.ArgumentParser) -> None:
    from uavpath.agents import PRESETS as ALGOS

    parser.add_argument("--algo", choices=sorted(ALGOS), help="learner preset (default itd3)")
    parser.add_argument("--scenario", help="training scenario: preset or TOML (default E1), or several "
                        "comma-separated, trained on together (--n-envs a multiple of their number)")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=_positive, help="stop after this many episodes (2000)")
    budget.add_argument("--steps", type=_positive, help="stop after this many environment steps")
    parser.add_argument("--seed", type=_seed, help="seed of networks, exploration and worlds (0)")
    recipe = parser.add_mutually_exclusive_group()
    recipe.add_argument("--config", help="TOML file with [run], [agent] and [env] tables")
    recipe.add_argument("--preset", help="a named recipe shipped in the package (`uavpath presets` "
                        "lists them): the paper's algorithms at Table 1's settings, or ppo-dagger, the "
                        "recommended one (with --teacher, a run of ppo-teacher)")
    parser.add_argument("--out", help="run folder (default runs/<algo>-<scenario>-<time>)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its checkpoint")
    parser.add_argument("--n-envs", type=_positive, help="environments stepped together (1)")
    parser.add_argument("--chunk", type=_positive, help="env steps per jitted chunk (1000)")
    parser.add_argument("--checkpoint-every", type=_positive, help="chunks between checkpoints (10)")
    parser.add_argument("--snapshot-every", type=int, metavar="K",
                        help="save a 3-D picture of one greedy episode every K episodes (0: none, "
                        "the default)")
    parser.add_argument("--teacher", metavar="RUN_DIR", help="DAgger's teacher (with [agent] distill_steps): "
                        "a ppo run trained with [env] obs_obstacles on the same scenarios")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _train(args: argparse.Namespace) -> int:
    """Train one agent; the run folder gets logs, checkpoints and run.json."""
    from uavpath.experiments import train

    if args.resume:
        for option, value in (("--config", args.config), ("--preset", args.preset), ("--out", args.out)):
            if value is not None:
                raise UsageError(
                    f"{option} cannot be used with --resume: a resumed run keeps the config of "
                    f"its run.json and its folder {args.resume} (only --steps, --episodes, "
                    "--checkpoint-every, --snapshot-every, --teacher and --no-progress may change)"
                )
        _run_dir(args.resume, "--resume")
    elif args.out is not None:
        from uavpath.experiments import rundir

        check_output_folder(args.out, "--out")
        rundir.check_new(args.out)  # before any JAX work

    overrides = {
        "algo": args.algo, "scenario": args.scenario, "seed": args.seed,
        "n_envs": args.n_envs, "chunk": args.chunk, "checkpoint_every": args.checkpoint_every,
        "snapshot_every": args.snapshot_every, "progress": False if args.no_progress else None,
        "teacher": args.teacher,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.steps is not None:
        overrides.update(steps=args.steps, episodes=None)
    elif args.episodes is not None:
        overrides.update(episodes=args.episodes, steps=None)
    if args.resume:
        cfg = train.RunConfig(**{**train.manifest_config(args.resume).to_dict(), **overrides})
    elif args.config or args.preset:
        from uavpath.experiments import presets

        source = args.config or presets.path(args.preset)
        cfg = train.RunConfig.from_toml(source, **overrides)
        _note_overrides(f"the preset {args.preset}" if args.preset else str(source), source, overrides)
    else:
        cfg = train.RunConfig(**overrides)
    if not args.resume:
        for name in cfg.scenarios:
            load_scenario(name)
    planned = train.planned_steps(cfg)  # at least one chunk (train.run checks it too)
    if args.resume:
        train.check_resume_budget(cfg, args.resume)  # before the warnings below
    if planned != cfg.steps and (not args.resume or args.steps is not None):
        print(f"uavpath train: note: training stops between chunks of {cfg.chunk * cfg.n_envs} env steps "
              f"(chunk x n_envs): the budget of {cfg.steps} runs to {planned}", file=sys.stderr)
    # The first update is at env step `starts` (ppo's after its first rollout: 0).
    starts = getattr(cfg.agent_config(), "learning_starts", 0)
    if planned is not None and planned <= starts:
        _warn_no_learning(f"the budget of {cfg.steps} env steps", starts)
    try:
        run_dir = train.run(cfg, out=args.out, resume=args.resume, command=sys.argv, preset=args.preset)
    except train.TrainingDiverged as exc:
        print(f"uavpath train: {exc}", file=sys.stderr)
        return 1
    s = train.summary(run_dir)
    if s["env_steps"] <= starts and (planned is None or planned > starts):
        _warn_no_learning(f"training, stopped at {s['env_steps']} env steps,", starts)
    print(f"{run_dir}: {s['episodes']} episodes, {s['env_steps']} env steps, "
          f"success rate of the last 100: {100 * s['success_rate_last_100']:.1f} %")
    return 0


def _note_overrides(what: str, source: str | Path, overrides: dict) -> None:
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


def _warn_no_learning(what: str, starts: int) -> None:
    print(f"uavpath train: warning: {what} ends before learning starts (agent.learning_starts = "
          f"{starts}): no update is made and the policy stays untrained; train longer or set a "
          "lower learning_starts in the [agent] table of a --config file", file=sys.stderr)


def _presets(args: argparse.Namespace) -> int:
    """One line per training preset of the package."""
    from uavpath.experiments import presets

    names = presets.names()
    width = max(map(len, names))
    for name in names:
        print(f"{name:<{width}}  {presets.summary(name)}")
    return 0


def _plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="a run folder written by `uavpath train`")
    parser.add_argument("--out", help="PNG to write (default RUN_DIR/training.png)")


def _plot(args: argparse.Namespace) -> int:
    """Reward curve and success rate per 100 episodes of a run."""
    from uavpath.experiments import episodes, plot, rundir

    _run_dir(args.run_dir, check_checkpoint=False)  # the plot reads the episode log only
    _output_file(args.out or str(Path(args.run_dir) / rundir.RunFile.PLOT), "--out", [rundir.RunFile.PLOT])
    try:
        out = plot.plot_run(args.run_dir, args.out)
    except FileNotFoundError as exc:
        raise UsageError(f"{args.run_dir}: {exc.filename or exc}: no such file") from None
    except episodes.DamagedLog:  # a .gz that does not decompress: its message names the file
        raise
    except (ValueError, KeyError, UnicodeDecodeError) as exc:  # a damaged episodes.csv
        name = episodes.log_file(args.run_dir).name
        raise UsageError(f"{args.run_dir}: the episode log {name} is not readable: {exc}") from None
    print(f"wrote {out}")
    return 0


def _evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("run_dir", nargs="?", help="a run folder written by `uavpath train`")
    which.add_argument("--policy", choices=(*baselines.NAMES, "best"),
                       help="a baseline instead of a run: goal (fly straight at it), reactive "
                       "(LIDAR rules), oracle (A* knowing the whole map; slow, one episode at a time), "
                       "seen (the oracle's planner knowing only the obstacles its LIDAR has hit; slower); "
                       "or best, the trained agent shipped in the package")
    parser.add_argument("--scenarios", default="E1,E2,E3,E4,E5,E6,E7,E8",
                        help="comma-separated presets or TOML files (default E1..E8)")
    parser.add_argument("--episodes", type=_positive, default=2000,
                        help="per scenario, at most 10 000 000 (2000)")
    parser.add_argument("--seed", type=_seed,
                        help="evaluation seed S: the worlds are drawn from S + 1 000 000, which "
                        "training never uses (default: the run's seed; 0 with --policy)")
    parser.add_argument("--json", help="write every figure to this JSON file")
    parser.add_argument("--shield", action="store_true",
                        help="fly the run's policy behind the safety layer: the reactive policy takes "
                        "over while the LIDAR shows contact ahead within 1.5 s (RUN_DIR or --policy best)")
    parser.add_argument("--checkpoint", choices=("auto", "selected", "last"), default="auto",
                        help="which weights of RUN_DIR: selected (the model selection of a run trained "
                        "with validate_every), last (the latest checkpoint), auto (selected where the run "
                        "has it; default)")


def _evaluate(args: argparse.Namespace) -> int:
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
        _run_dir(args.run_dir)
    elif args.checkpoint != "auto":
        raise UsageError("--checkpoint picks the weights of a run folder: give RUN_DIR")
    elif args.shield and args.policy != "best":
        raise UsageError("--shield protects a learned policy: give RUN_DIR or --policy best, not a baseline")
    if args.json:
        _output_file(args.json, "--json")
    for name in scenarios:
        load_scenario(name)
    try:
        seed = 0 if args.seed is None else args.seed
        if args.policy == "best":
            from uavpath.experiments import shipped

            results = shipped.evaluate_shipped(_shipped(), scenarios, args.episodes, seed, progress=True,
                                               shield=args.shield)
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


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR|best",
                        help="a run folder written by `uavpath train`, or best: the agent shipped "
                        "in the package")
    parser.add_argument("--onnx", required=True, metavar="FILE",
                        help="ONNX file to write; its manifest goes beside it as FILE.json")


def _export(args: argparse.Namespace) -> int:
    """Write the run's greedy policy as an ONNX graph, with a JSON manifest beside it."""
    from uavpath.experiments import export

    shipped = args.run_dir == "best" and not Path("best").is_dir()
    if not shipped:
        _run_dir(args.run_dir)
    _output_file(args.onnx, "--onnx")  # first: "." or "/" is a folder, and has no name to add .json to
    _output_file(str(export.manifest_path(args.onnx)), "--onnx")  # the manifest it writes beside it
    if shipped:
        m = export.export_shipped(_shipped(), args.onnx)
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


def _benchmark_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="NAME|FILE", help="a benchmark shipped in the package (paper: the "
                        "paper's protocol at ten seeds, hours of trials; smoke: a minute), or a benchmark "
                        "TOML file")
    parser.add_argument("--out", required=True, help="results folder (rerun it to resume)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive, help="trials run at once here (default: CPUs)")
    where.add_argument("--ray-address", metavar="ADDR",
                       help="run trials as Ray tasks on this cluster ('auto', host:port, or 'local')")
    parser.add_argument("--report", nargs="?", const=True, metavar="DIR",  # True: into the results folder
                        help="then write the report (into DIR, default the results folder)")


def _benchmark(args: argparse.Namespace) -> int:
    """Train and test every (algorithm, seed) trial of a benchmark file."""
    from uavpath.experiments import benchmark

    bench = benchmark.BenchmarkConfig.from_toml(benchmark.benchmark_file(args.file))
    check_output_folder(args.out, "--out")
    if isinstance(args.report, str):
        check_output_folder(args.report, "--report")
    # the extras it will need, before the first trial (the paper's file runs for hours)
    if args.report is not None:
        require_extra("report", "--report")
    if args.ray_address:
        require_extra("ray", "--ray-address")
    from uavpath.experiments import checkpoint

    # one writer per results folder, until the report is written; SIGTERM ends it as SIGINT does
    with benchmark.hold(args.out), checkpoint.sigterm_interrupts():
        benchmark.prepare(bench, args.out, sys.argv)
        return _run_benchmark(args, bench)


def _run_benchmark(args: argparse.Namespace, bench) -> int:
    import time

    from uavpath.experiments import benchmark

    trials = bench.trials()
    todo = sum(benchmark.status(args.out, t.id) != "done" for t in trials)
    if args.ray_address:
        where = f"Ray ({args.ray_address})"
    elif args.workers == 1:
        where = "1 worker (this process)"
    else:
        where = f"{args.workers or 'one per CPU'} workers, each pinned to its share of the cores"
    print(f"{bench.name}: {len(trials)} trials, {len(trials) - todo} already done, {todo} to run on {where}")
    start, finished = time.perf_counter(), 0

    def on_done(outcome: dict, done: int, total: int) -> None:
        nonlocal finished
        finished += 1
        left = total - done
        eta = (time.perf_counter() - start) / finished * left
        line = f"[{done}/{total}] {outcome['trial']}: {outcome['status']} in {outcome['wall_s']:.0f} s"
        if outcome["status"] == "failed":
            line += f" ({outcome['error']})"
        print(line + (f", ETA {eta / 60:.1f} min" if left else ""), flush=True)

    try:
        states = benchmark.run(bench, args.out, workers=args.workers, ray_address=args.ray_address,
                               command=sys.argv, on_done=on_done)
    except ImportError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:  # SIGINT, or checkpoint.Interrupted (SIGINT/SIGTERM)
        print(f"\ninterrupted: running trials checkpointed; rerun the same command to resume "
              f"(finished trials are skipped): uavpath benchmark {args.file} --out {args.out}",
              file=sys.stderr)
        return getattr(exc, "exit_status", EXIT_INTERRUPTED)
    failed = [k for k, v in states.items() if v == "failed"]
    print(f"{len(states) - len(failed)} of {len(states)} trials done" +
          (f"; failed: {', '.join(failed)} (see trials/<id>/error.json; rerun to retry)" if failed else ""))
    if args.report is not None:
        _write_report(args.out, None if args.report is True else args.report)
    return 1 if failed else 0


def _report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results_dir", help="a results folder written by `uavpath benchmark`")
    parser.add_argument("--out", help="folder for report.md, report.html, figures/ (default RESULTS_DIR)")


def _write_report(results_dir: str, out: str | None) -> None:
    if out:
        check_output_folder(out, "--out")
    try:
        from uavpath.experiments import report

        md, html = report.write(results_dir, out)
    except ImportError as exc:
        missing = _missing_module(exc)
        raise UsageError(
            f"the report needs the 'report' extra{f' (missing: {missing})' if missing else ''}; "
            f"install it with: {extra_hint('report')}"
        ) from None
    except (FileNotFoundError, ValueError, RuntimeError) as exc:  # report.ReportError is a RuntimeError
        raise UsageError(str(exc)) from None
    print(f"wrote {md} and {html}")


def _missing_module(exc: BaseException) -> str | None:
    """The name of the module whose absence raised ``exc`` (or its cause), if one says."""
    while exc is not None:
        if isinstance(exc, ImportError) and exc.name:
            return exc.name
        exc = exc.__cause__ or exc.__context__
    return None


def _report(args: argparse.Namespace) -> int:
    """Tables 2-3, statistics, figures and verdicts of a benchmark's results."""
    _write_report(args.results_dir, args.out)
    return 0


COMMANDS: dict[str, Command] = {
    "scenarios": Command("list the preset scenarios", lambda parser: None, _scenarios),
    "show": Command("draw a picture of a scenario", _show_arguments, _show),
    "render": Command("make a GIF of one episode", _render_arguments, _render),
    "train": Command("train an agent (I-TD3, TD3, DDPG, SAC, ...)", _train_arguments, _train),
    "presets": Command("list the training presets (uavpath train --preset NAME)", lambda parser: None,
                       _presets),
    "evaluate": Command("test a trained policy (AR, LR, CR, SR)", _evaluate_arguments, _evaluate),
    "plot": Command("plot the training curves of a run", _plot_arguments, _plot),
    "export": Command("write a run's greedy policy as ONNX", _export_arguments, _export),
    "benchmark": Command("run a multi-seed benchmark (TOML)", _benchmark_arguments, _benchmark),
    "report": Command("write the report of a benchmark", _report_arguments, _report),
}


# ---------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per entry of :data:`COMMANDS`."""
    parser = _Parser(
        prog="uavpath", description="UAV path planning in 3-D worlds with moving obstacles."
    )
    parser.add_argument("--version", action="version", version=f"uavpath {uavpath.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.type = str  # argparse converts the command's arguments with it too: the subparser checks them
    for name, command in COMMANDS.items():
        p = sub.add_parser(name, help=command.help, description=command.help)
        command.add_arguments(p)
        p.set_defaults(run=command.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for usage errors)."""
    args = build_parser().parse_args(argv)
    compile_cache.enable()  # a second command skips most compilation
    try:
        return args.run(args)
    except UserError as exc:  # UsageError, ConfigError, RunDirError, CheckpointError, ...
        _error(args.command, str(exc))
        return EXIT_USAGE
    except OSError as exc:  # a path the system refuses: permissions, a read-only or full disk
        where = f"{exc.filename}: " if exc.filename else ""
        _error(args.command, f"{where}{exc.strerror or exc}")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # checkpoint.Interrupted says which signal, and what was kept
        why = f" ({exc})" if str(exc) else ""
        print(f"\nuavpath {args.command}: interrupted{why}", file=sys.stderr)
        return getattr(exc, "exit_status", EXIT_INTERRUPTED)


def _error(command: str, message: str) -> None:
    """Print ``message`` as the one line of a user error."""
    one_line = " ".join(message.split())
    print(f"uavpath {command}: error: {one_line}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
