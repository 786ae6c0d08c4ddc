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
subcommand is a :class:`~uavpath.cli.common.Command` in :data:`COMMANDS`, its code in one module
of this package (:mod:`~uavpath.cli.pictures`, :mod:`~uavpath.cli.training`,
:mod:`~uavpath.cli.evaluation`, :mod:`~uavpath.cli.benchmarking`; what they share in
:mod:`~uavpath.cli.common`); add one there to extend the CLI.

Errors the user can fix print one line naming the file, field or option and exit with 2:
every :class:`uavpath.validate.UserError` (bad settings, missing, wrong-kind or damaged
files and folders, foreign checkpoints, a folder another process writes to), bad arguments,
and paths the operating system refuses. Output paths are checked before any work starts.
A signal ends a command with the shell's status for it: 130 after SIGINT (Ctrl+C), 143 after
SIGTERM; ``train`` and ``benchmark`` write their checkpoints first. Tracebacks are left for bugs.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

import uavpath
from uavpath.cli import benchmarking, common, evaluation, pictures, training
from uavpath.validate import UserError
from uavpath.world import compile_cache

EXIT_USAGE = common.EXIT_USAGE
EXIT_INTERRUPTED = common.EXIT_INTERRUPTED
frame_indices = pictures.frame_indices  # the frames `render` draws (tests, research scripts)


Command = common.Command
COMMANDS: dict[str, Command] = {
    "scenarios": Command("list the preset scenarios", lambda parser: None, pictures.run_scenarios),
    "show": Command("draw a picture of a scenario", pictures.show_arguments, pictures.run_show),
    "render": Command("make a GIF of one episode", pictures.render_arguments, pictures.run_render),
    "train": Command("train an agent (I-TD3, TD3, DDPG, SAC, ...)", training.train_arguments,
                     training.run_train),
    "presets": Command("list the training presets (uavpath train --preset NAME)", lambda parser: None,
                       training.run_presets),
    "evaluate": Command("test a trained policy (AR, LR, CR, SR)", evaluation.evaluate_arguments,
                        evaluation.run_evaluate),
    "plot": Command("plot the training curves of a run", pictures.plot_arguments, pictures.run_plot),
    "export": Command("write a run's greedy policy as ONNX", evaluation.export_arguments,
                      evaluation.run_export),
    "benchmark": Command("run a multi-seed benchmark (TOML)", benchmarking.benchmark_arguments,
                         benchmarking.run_benchmark_command),
    "report": Command("write the report of a benchmark", benchmarking.report_arguments,
                      benchmarking.run_report),
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per entry of :data:`COMMANDS`."""
    parser = common.Parser(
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
    except UserError as exc:  # common.UsageError, ConfigError, RunDirError, CheckpointError, ...
        _error(args.command, str(exc))
        return EXIT_USAGE
    except BrokenPipeError:  # `uavpath scenarios | head -1`: the reader left; nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's own recipe
        return 1
    except OSError as exc:  # a path the system refuses: permissions, a read-only or full disk
        where = f"{exc.filename}: " if exc.filename else ""
        _error(args.command, f"{where}{exc.strerror or exc}")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # checkpoint.Interrupted says which signal, and what was kept
        why = f" ({exc})" if str(exc) else ""
        print(f"\nuavpath {args.command}: interrupted{why}", file=sys.stderr)
        return getattr(exc, "exit_status", common.EXIT_INTERRUPTED)


def _error(command: str, message: str) -> None:
    """Print ``message`` as the one line of a user error."""
    one_line = " ".join(message.split())
    print(f"uavpath {command}: error: {one_line}", file=sys.stderr)


