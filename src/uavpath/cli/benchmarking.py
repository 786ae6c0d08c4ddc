"""``uavpath benchmark`` and ``uavpath report``: a multi-seed benchmark's trials, and its report."""

from __future__ import annotations

import argparse
import sys

from uavpath.cli import common
from uavpath.cli.common import UsageError
from uavpath.validate import (
    check_output_folder,
    extra_hint,
    require_extra,
)


def benchmark_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="NAME|FILE", help="a benchmark shipped in the package (paper: the "
                        "paper's protocol at ten seeds, hours of trials; smoke: a minute), or a benchmark "
                        "TOML file")
    parser.add_argument("--out", required=True, help="results folder (rerun it to resume)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=common.positive, help="trials run at once here (default: CPUs)")
    where.add_argument("--ray-address", metavar="ADDR",
                       help="run trials as Ray tasks on this cluster ('auto', host:port, or 'local')")
    parser.add_argument("--report", nargs="?", const=True, metavar="DIR",  # True: into the results folder
                        help="then write the report (into DIR, default the results folder)")


def run_benchmark_command(args: argparse.Namespace) -> int:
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
        return run_benchmark(args, bench)


def run_benchmark(args: argparse.Namespace, bench) -> int:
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
        return getattr(exc, "exit_status", common.EXIT_INTERRUPTED)
    failed = [k for k, v in states.items() if v == "failed"]
    print(f"{len(states) - len(failed)} of {len(states)} trials done" +
          (f"; failed: {', '.join(failed)} (see trials/<id>/error.json; rerun to retry)" if failed else ""))
    if args.report is not None:
        write_report(args.out, None if args.report is True else args.report)
    return 1 if failed else 0


def report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results_dir", help="a results folder written by `uavpath benchmark`")
    parser.add_argument("--out", help="folder for report.md, report.html, figures/ (default RESULTS_DIR)")


def write_report(results_dir: str, out: str | None) -> None:
    if out:
        check_output_folder(out, "--out")
    try:
        from uavpath.experiments import report

        md, html = report.write(results_dir, out)
    except ImportError as exc:
        missing = missing_module(exc)
        raise UsageError(
            f"the report needs the 'report' extra{f' (missing: {missing})' if missing else ''}; "
            f"install it with: {extra_hint('report')}"
        ) from None
    except (FileNotFoundError, ValueError, RuntimeError) as exc:  # report.ReportError is a RuntimeError
        raise UsageError(str(exc)) from None
    print(f"wrote {md} and {html}")


def missing_module(exc: BaseException | None) -> str | None:
    """The name of the module whose absence raised ``exc`` (or its cause), if one says."""
    while exc is not None:
        if isinstance(exc, ImportError) and exc.name:
            return exc.name
        exc = exc.__cause__ or exc.__context__
    return None


def run_report(args: argparse.Namespace) -> int:
    """Tables 2-3, statistics, figures and verdicts of a benchmark's results."""
    write_report(args.results_dir, args.out)
    return 0


