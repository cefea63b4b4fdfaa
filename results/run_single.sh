#!/usr/bin/env bash
# Reproduces results/single-<task>.json: paper-sized data, three members with default
# settings (the first three of the q1 ensemble), c_max = 20, 1000 holdout pairs.
# Resumable: finished steps are skipped.
# Usage: bash results/run_single.sh [stacking|harvesting] (from the repository root, after
# `make venv`). Takes about 3 x (training time) + a minute per task on 2 cores.
set -euo pipefail
task=${1:-stacking}
run=runs/$task
bin=.venv/bin/enslsr
[ -f "$run/data/manifest.json" ] || $bin data --task "$task" --seed 1 --out "$run/data" \
    --preview "$run/preview.png"
$bin train --data "$run/data" --members 3 --seed 0 --out "$run/ens"
ls "$run"/ens/slsr/m0[0-2]-c20.slsr >/dev/null 2>&1 || $bin build --models "$run/ens" --cmax 20
$bin evaluate --data "$run/data" --slsr "$run"/ens/slsr/m0[0-2]-c20.slsr --pairs 1000 \
    --seed 0 --json | tee "results/single-$task.json"
