#!/usr/bin/env bash
# The numbers of research/pendulum-test.md: pendulum_seeds.py under several XLA CPU code paths
# and one core, then the broken learners, each in its own process. ~25 min on a 2-core VM.
#   research/benchmarks/pendulum_seeds.sh [OUT_DIR] [SEEDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-/tmp/pendulum-seeds}; seeds=${2:-60}
py=${PYTHON:-.venv/bin/python}
mkdir -p "$out"
run() {  # name, then the command's prefix
    local name=$1; shift
    "$@" "$py" research/benchmarks/pendulum_seeds.py --seeds "$seeds" --json "$out/$name.json" "${extra[@]}"
}
extra=()
XLA_FLAGS= run default env
XLA_FLAGS=--xla_cpu_max_isa=AVX2 run avx2 env
XLA_FLAGS=--xla_cpu_max_isa=SSE4_2 run sse4_2 env
XLA_FLAGS=--xla_cpu_enable_fast_math=true run fast-math env
XLA_FLAGS= run one-core taskset -c 0
for broken in no-learning tiny-learning far-sighted; do
    extra=(--broken "$broken" --seeds 20)
    XLA_FLAGS= run "broken-$broken" env
done
