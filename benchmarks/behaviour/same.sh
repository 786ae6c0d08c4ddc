#!/usr/bin/env bash
# Does a change keep behaviour? Runs the same commands on the sources of two commits and
# compares what they write, byte for byte:
#   uavpath evaluate --policy best --scenarios E1,E6 --episodes 200 --json eval.json
#   uavpath evaluate --policy best --shield --scenarios E6 --episodes 50 --json eval-shield.json
#   uavpath train --config benchmarks/behaviour/sac.toml  --seed 0 --out sac  --no-progress
#   uavpath train --config benchmarks/behaviour/itd3.toml --seed 0 --out itd3 --no-progress
#   uavpath train --config benchmarks/behaviour/ppo.toml --teacher results/best/ppo-teacher-s1 \
#       --seed 0 --out ppo --no-progress                # DAgger, then PPO, privileged critic
# then the JSON files, episodes.csv (or the rows of episodes.csv.gz), validation.jsonl,
# metrics.jsonl (but env_steps_per_s) and every array of the checkpoints and of the
# model-selected weights (best.npz / selected.npz).
#   benchmarks/behaviour/same.sh BEFORE AFTER [PYTHON]   (commits; PYTHON has uavpath's deps)
# About 15 minutes on 2 busy cores. Exit status 0 if everything is identical.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(git -C "$here" rev-parse --show-toplevel)"
python="${3:-python3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for side in before after; do
    commit=$([ "$side" = before ] && echo "$1" || echo "$2")
    mkdir -p "$work/$side/out"
    git -C "$repo" archive "$commit" src | tar -x -C "$work/$side"
    out="$work/$side/out"
    run() { PYTHONPATH="$work/$side/src" "$python" -m uavpath.cli "$@" > /dev/null 2>&1; }
    run evaluate --policy best --scenarios E1,E6 --episodes 200 --json "$out/eval.json"
    run evaluate --policy best --shield --scenarios E6 --episodes 50 --json "$out/eval-shield.json"
    run train --config "$here/sac.toml" --seed 0 --out "$out/sac" --no-progress
    run train --config "$here/itd3.toml" --seed 0 --out "$out/itd3" --no-progress
    run train --config "$here/ppo.toml" --teacher "$repo/results/best/ppo-teacher-s1" --seed 0 \
        --out "$out/ppo" --no-progress
done
"$python" - "$work/before/out" "$work/after/out" <<'PY'
import gzip, json, sys
from pathlib import Path

import numpy as np

a, b = map(Path, sys.argv[1:])
bad = 0
def report(same, what):
    global bad
    bad += not same
    print("identical " if same else "DIFFERENT ", what)
def text(path):  # a finished run's log is episodes.csv.gz since the lighter clone; compare its rows
    packed = path.with_name(path.name + ".gz")
    return gzip.decompress(packed.read_bytes()) if not path.exists() and packed.exists() else path.read_bytes()
for name in ("eval.json", "eval-shield.json", "sac/episodes.csv", "sac/validation.jsonl", "itd3/episodes.csv",
             "ppo/episodes.csv", "ppo/validation.jsonl", "ppo/teacher.json"):
    report(text(a / name) == text(b / name), name)
for run in ("sac", "itd3", "ppo"):
    rows = [[{k: v for k, v in json.loads(line).items() if k != "env_steps_per_s"}
             for line in (side / run / "metrics.jsonl").read_text().splitlines()] for side in (a, b)]
    report(rows[0] == rows[1], f"{run}/metrics.jsonl (but env_steps_per_s)")
def weights(folder, names):
    path = next(folder / n for n in names if (folder / n).is_file())
    with np.load(path) as z:
        return {k: z[k] for k in z.files if k.startswith("leaf_")}
for run, names in (("sac", ("selected.npz", "best.npz")), ("sac", ("checkpoint.npz",)),
                   ("itd3", ("checkpoint.npz",)), ("ppo", ("selected.npz",)), ("ppo", ("checkpoint.npz",))):
    x, y = weights(a / run, names), weights(b / run, names)
    report(x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x),
           f"{run}/{names[0]}: {len(x)} arrays")
sys.exit(1 if bad else 0)
PY
