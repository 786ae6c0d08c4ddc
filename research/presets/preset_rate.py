"""Training speed of presets side by side: env steps/s of each, in its own process, in turns.

    python research/presets/preset_rate.py research/presets/sac-small.toml research/presets/sac-average.toml

Each repeat trains every preset once, in the order given (so a slow spell of the machine hits
all of them), for ``--steps`` env steps from seed 0 with validation off, each in a fresh
``uavpath train`` process, and reads the ``env_steps_per_s`` of its chunks from
``metrics.jsonl`` (the first chunk, which compiles, left out). Prints the median over every
such chunk per preset, its ratio to the first preset's, and the load average before each
run (benchmark on a quiet machine: another process on a core slows every JAX program).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path


def toml_text(config: dict) -> str:
    """The TOML of a two-level config (``[run]``, ``[agent]``, ``[env]``) read by tomllib."""
    lines = []
    for table, values in config.items():
        lines.append(f"[{table}]")
        lines += [f"{key} = {json.dumps(value)}" for key, value in values.items()
                  if not isinstance(value, dict)]
        lines += [f"[{table}.{key}]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in value.items())
                  for key, value in values.items() if isinstance(value, dict)]
    return "\n".join(lines) + "\n"


def rates(preset: Path, steps: int, work: Path) -> list[float]:
    config = tomllib.loads(preset.read_text())
    config.setdefault("run", {})["validate_every"] = 0
    path = work / f"{preset.stem}.toml"
    path.write_text(toml_text(config))
    out = work / f"run-{preset.stem}"
    subprocess.run([sys.executable, "-m", "uavpath.cli", "train", "--config", str(path), "--steps",
                    str(steps), "--seed", "0", "--out", str(out), "--no-progress"], check=True,
                   capture_output=True)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return [row["env_steps_per_s"] for row in rows[1:]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("presets", nargs="+", type=Path)
    ap.add_argument("--steps", type=int, default=88_000)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    found: dict[Path, list[float]] = {p: [] for p in args.presets}
    for repeat in range(args.repeats):
        for preset in args.presets:
            with tempfile.TemporaryDirectory() as work:
                load = "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
                found[preset] += rates(preset, args.steps, Path(work))
                print(f"repeat {repeat}: {preset} done (load average before: {load})", flush=True)
    first = statistics.median(found[args.presets[0]])
    for preset, values in found.items():
        median = statistics.median(values)
        print(f"{preset}: median {median:.0f} env steps/s over {len(values)} chunks, "
              f"{median / first:.3f} of the first")


if __name__ == "__main__":
    main()
