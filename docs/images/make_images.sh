#!/usr/bin/env bash
# Regenerate every image in docs/images/ with the uavpath CLI, one command per image, with
# the seeds, sizes and frame rates that README.md and docs/ quote.
#
#   docs/images/make_images.sh        (from anywhere; UAVPATH=... picks the executable)
#
# training-itd3-e1.png needs a trained run: the script trains runs/itd3-e1 (30 000 env steps,
# a few minutes on a 2-core CPU) unless that folder already holds a run, in which case it
# plots that one (delete runs/itd3-e1 to retrain). It then prints the evaluation table that
# docs/training.md quotes as "What a run prints".
set -euo pipefail

cd "$(dirname "$0")/../.."
if [[ -z "${UAVPATH:-}" ]]; then
    if [[ -x .venv/bin/uavpath ]]; then UAVPATH=.venv/bin/uavpath; else UAVPATH=uavpath; fi
fi
run() { echo "+ uavpath $*" >&2; "$UAVPATH" "$@"; }

# README: the first command (written there to episode.gif): the shipped agent in E6
run render E6 --policy best --every 2 --fps 8 --gif docs/images/e6-best.gif
# README: the shipped agent in E8 (every obstacle moving at 20 m/s), seed 0
run render E8 --policy best --every 2 --fps 8 --gif docs/images/e8-best.gif
# docs/environment.md: the scripted goal-seeking policy for contrast
run render E6 --policy goal --seed 21 --every 2 --fps 8 --gif docs/images/e6.gif
# docs/environment.md: "E4, a static scenario" (the reset state; default size 800x600)
run show E4 --seed 0 --out docs/images/e4.png
# docs/environment.md: "E7 after 15 steps" of the goal-seeking policy
run show E7 --seed 4 --steps 15 --out docs/images/e7.png

# docs/training.md: "What a run prints"
RUN_DIR=runs/itd3-e1
if [[ -e "$RUN_DIR/run.json" ]]; then
    echo "using the existing run $RUN_DIR (delete it to retrain)" >&2
else
    run train --algo itd3 --scenario E1 --steps 30000 --seed 2 --out "$RUN_DIR"
fi
run plot "$RUN_DIR" --out docs/images/training-itd3-e1.png
run evaluate "$RUN_DIR" --scenarios E1,E2,E5,E8 --episodes 500
