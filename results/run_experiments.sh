#!/usr/bin/env bash
# Reproduces the headline results in results/ (from the repository root, after
# `make venv`), at the default task settings: the paper preset (stacking: lighting range
# x1.6, 3000 steps per member; harvesting: grape contrast 0.78, 2400 steps), c_max 10. Resumable:
# data, trained members and S-LSRs are cached under runs/, so an interrupted run picks up
# where it stopped. Ten members per task take about 2 x 50 minutes of training on 2 cores
# (two single-thread trainers at once), then a few minutes of evaluation per experiment, and about an hour per task for q4's
# closed loop (its own ten members on 562 tuples included).
# Usage: bash results/run_experiments.sh [stacking] [harvesting]
set -euo pipefail
bin=.venv/bin/enslsr
tasks=${*:-stacking harvesting}
for task in $tasks; do
    # the ten q1 members (data seed 1), two single-thread trainers side by side
    [ -f "runs/$task/data/manifest.json" ] || $bin data --task "$task" --seed 1 \
        --out "runs/$task/data" --quiet
    $bin train --data "runs/$task/data" --out "runs/$task/ens" --members 5 --seed 0 \
        --threads 1 --quiet &
    $bin train --data "runs/$task/data" --out "runs/$task/ens" --members 5 --first-member 5 \
        --seed 0 --threads 1 --quiet
    wait
    $bin experiment q1 --task "$task"      # ten members, m = 3..10  -> results/q1-$task.*
    $bin experiment q1 --task "$task" --holdout-seed 7 --out results/holdout-7
    $bin experiment q2 --task "$task"      # member 0 at c_max 1..90  -> results/q2-$task.*
    $bin experiment q3 --task "$task"      # similarity ablation      -> results/q3-$task.*
    $bin experiment quality --task "$task" # roadmap/planner options  -> results/quality-$task.*
    $bin experiment cmax --task "$task"    # the ten at c_max 1..30   -> results/cmax-$task.*
    bash results/run_single.sh "$task"     # the ten members alone    -> results/single-$task.json
    # closed loop: the ten x c_max {1, 5, 10}; also trains ten members on 562 tuples
    # (runs/tuples-562/$task), about an hour per task -> results/q4-$task.*
    $bin experiment q4 --task "$task" --threads 1
    $bin experiment q4 --task "$task" --zenoh --threads 1  # -> results/q4-$task-zenoh.*
done
bash results/run_no_repeat.sh $tasks          # q4 with --no-repeat -> results/q4-no-repeat.*
K=2 bash results/run_no_repeat.sh $tasks      #                     -> results/q4-no-repeat-k2.*
