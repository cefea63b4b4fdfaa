#!/usr/bin/env bash
# A second draw of the ten q1 members (member seed 1 instead of 0; the same data, seed 1),
# to show how much one draw of members moves the headline figures
# -> results/seed-1/q1-TASK.{json,md,png}. From the repository root, after `make venv`.
# The pairs are drawn with the same seed (1), so the members and the pairs both change.
# About 30-50 minutes of training per task on 2 cores (two single-thread trainers).
# Usage: bash results/run_second_draw.sh [harvesting] [stacking]   (default: harvesting)
set -euo pipefail
bin=.venv/bin/enslsr
tasks=${*:-harvesting}
for task in $tasks; do
    run=runs/seed-1/$task
    [ -f "$run/data/manifest.json" ] || $bin data --task "$task" --seed 1 --out "$run/data" --quiet
    $bin train --data "$run/data" --out "$run/ens" --members 5 --seed 1 --threads 1 --quiet &
    $bin train --data "$run/data" --out "$run/ens" --members 5 --first-member 5 --seed 1 \
        --threads 1 --quiet
    wait
    $bin experiment q1 --task "$task" --runs runs/seed-1 --seed 1 --out results/seed-1
done
