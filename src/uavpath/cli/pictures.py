"""``uavpath scenarios``, ``show``, ``render`` and ``plot``: the pictures of worlds, episodes and runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from uavpath.cli import common
from uavpath.cli.common import UsageError
from uavpath.world import render
from uavpath.world.scenario import PRESETS


def show_arguments(parser: argparse.ArgumentParser) -> None:
    common.add_picture_arguments(parser, size="800x600")
    parser.add_argument("--out", default="world.png", help="PNG to write (default world.png)")
    parser.add_argument("--steps", type=int, default=0,
                        help="fly this many steps of --policy first (default 0: the reset state)")


def run_show(args: argparse.Namespace) -> int:
    """Picture of the reset state, or of the state after ``--steps`` steps with its trail."""
    if args.steps < 0:
        raise UsageError(f"--steps must be >= 0, got {args.steps}")
    common.output_file(args.out, "--out")  # before any work: a folder, a device, a missing or read-only one
    scenario, params, episode = common.run_episode(args, args.steps)
    step = len(episode.infos)
    outcome = render.outcome(episode)
    render.save_picture(
        args.out, params, episode.states[-1], trail=episode.trail if step else None,
        lidar=args.lidar, size=args.size, elev=args.elev, azim=args.azim,
        title=common.title(scenario, args.seed, step, outcome),
    )
    ended = "" if outcome == "running" else f", {outcome}"
    print(f"wrote {args.out} ({scenario.name}, step {step}{ended})")
    return 0


def render_arguments(parser: argparse.ArgumentParser) -> None:
    common.add_picture_arguments(parser, size="560x420")
    parser.add_argument("--gif", default="episode.gif", help="GIF to write (default episode.gif)")
    parser.add_argument("--max-steps", type=common.positive, default=200,
                        help="stop the episode after this many steps (default 200)")
    parser.add_argument("--fps", type=common.number_in(0, 100, open_low=True), default=10.0,
                        help="frames per second, in (0, 100] (default 10)")
    parser.add_argument("--every", type=common.positive, default=1,
                        help="draw every K-th step as a frame (default 1)")


def frame_indices(n_states: int, every: int) -> list[int]:
    """States 0, K, 2K, … drawn as frames, plus the last state so the ending is shown."""
    picks = list(range(0, n_states, every))
    if picks[-1] != n_states - 1:
        picks.append(n_states - 1)
    return picks


def run_render(args: argparse.Namespace) -> int:
    """GIF of one episode; prints its outcome, length and return."""
    common.output_file(args.gif, "--gif")
    scenario, params, episode = common.run_episode(args, args.max_steps)
    outcome = render.outcome(episode)
    frames = []
    for i in frame_indices(len(episode.states), args.every):
        last = i == len(episode.states) - 1
        frames.append(
            render.render_frame(
                params, episode.states[i], trail=episode.trail[: i + 1], lidar=args.lidar,
                size=args.size, elev=args.elev, azim=args.azim,
                title=common.title(scenario, args.seed, i, outcome if last else None),
            )
        )
    render.save_gif(args.gif, frames, fps=args.fps)
    print(
        f"{scenario.name} seed {args.seed} policy {args.policy}: {outcome}, "
        f"{len(episode.infos)} steps, return {render.episode_return(episode):.2f}"
    )
    print(f"wrote {args.gif} ({len(frames)} frames)")
    return 0


def run_scenarios(args: argparse.Namespace) -> int:
    """Print every preset with its description."""
    for name in sorted(PRESETS):
        print(f"{name:4} {PRESETS[name].description}")
    return 0


def plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", help="a run folder written by `uavpath train`")
    parser.add_argument("--out", help="PNG to write (default RUN_DIR/training.png)")


def run_plot(args: argparse.Namespace) -> int:
    """Reward curve and success rate per 100 episodes of a run."""
    from uavpath.experiments import episodes, plot, rundir

    common.run_dir(args.run_dir, check_checkpoint=False)  # the plot reads the episode log only
    plot_file = rundir.RunFile.PLOT
    common.output_file(args.out or str(Path(args.run_dir) / plot_file), "--out", [plot_file])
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


