"""Start-up: seconds from a fresh process to the first thing a user sees, cold and warm.

    python benchmarks/startup.py [--repeats 3] [--run RUN_DIR] [--episodes 2000]

Each case runs in a fresh Python process with its own empty ``UAVPATH_COMPILE_CACHE`` folder
(cold), then again with that folder filled (warm):

* ``gym``: ``gymnasium.make("uavpath/E4-v0")``, ``reset`` and the first ``step``, timed in the
  child from before ``import uavpath`` (the child prints its own figures);
* ``train``: ``uavpath train --algo itd3 --scenario E1 --steps 2000``: seconds until the
  progress bar first appears on stderr, and until the command ends;
* ``evaluate`` (with ``--run``): ``uavpath evaluate RUN --scenarios E1,...,E8 --episodes N``,
  the whole command.

``--repeats`` warm runs each (the median is printed, with the load average before and after,
as this machine's speed drifts). Cold runs once per case. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GYM = """
import time
t0 = time.perf_counter()
import gymnasium, numpy as np, uavpath
t1 = time.perf_counter()
env = gymnasium.make("uavpath/E4-v0")
t2 = time.perf_counter()
env.reset(seed=0)
t3 = time.perf_counter()
env.step(np.zeros(4, np.float32))
t4 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f} {t4 - t3:.3f} {t4 - t0:.3f}")
"""
UAVPATH = [sys.executable, "-c", "import sys; from uavpath.cli import main; sys.exit(main())"]


def _env(cache: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION", "UAVPATH_"))}
    env["UAVPATH_COMPILE_CACHE"] = str(cache)
    return env


def gym_case(cache: Path) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", GYM], env=_env(cache), capture_output=True,
                         text=True, check=True).stdout.split()
    names = ("import", "make", "reset", "step", "total")
    return dict(zip(names, map(float, out), strict=True))


def train_case(cache: Path, work: Path) -> dict[str, float]:
    out = work / f"run-{time.monotonic_ns()}"
    cmd = [*UAVPATH, "train", "--algo", "itd3", "--scenario", "E1", "--steps", "2000",
           "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=_env(cache), stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    bar = None
    while True:
        chunk = proc.stderr.read1(4096)
        if not chunk:
            break
        if bar is None and b"%|" in chunk:  # tqdm's bar
            bar = time.perf_counter() - t0
    proc.wait()
    total = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}")
    shutil.rmtree(out, ignore_errors=True)
    return {"bar": bar if bar is not None else float("nan"), "total": total}


def evaluate_case(cache: Path, run: str, episodes: int) -> dict[str, float]:
    cmd = [*UAVPATH, "evaluate", run, "--scenarios", "E1,E2,E3,E4,E5,E6,E7,E8",
           "--episodes", str(episodes)]
    t0 = time.perf_counter()
    subprocess.run(cmd, env=_env(cache), capture_output=True, check=True)
    return {"total": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--run", help="a trained run folder for the evaluate case")
    ap.add_argument("--episodes", type=int, default=2000)
    args = ap.parse_args()
    load0 = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cases = [("gym (make + reset + step)", gym_case, ()), ("train (--steps 2000)", train_case, (work,))]
        if args.run:
            cases.append((f"evaluate (E1-E8 x {args.episodes})", evaluate_case, (args.run, args.episodes)))
        for name, case, extra in cases:
            cache = work / f"cache-{len(rows)}"
            cold = case(cache, *extra)
            warm = [case(cache, *extra) for _ in range(args.repeats)]
            med = {k: statistics.median(w[k] for w in warm) for k in cold}
            rows.append((name, cold, med))
    load1 = os.getloadavg()
    print(f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average {load0[0]:.2f} before, {load1[0]:.2f} after; warm: median of {args.repeats}")
    print()
    print("| case | cold (s) | warm (s) |")
    print("|---|---|---|")
    for name, cold, med in rows:
        fmt = lambda d: ", ".join(f"{k} {v:.2f}" for k, v in d.items())  # noqa: E731
        print(f"| {name} | {fmt(cold)} | {fmt(med)} |")


if __name__ == "__main__":
    main()
