#!/usr/bin/env bash
# Reproduces every committed result of issues 2, 3 and 13 (from the repository root, after
# `make venv`). Resumable: data, trained members and S-LSRs are cached under runs/, so an
# interrupted run picks up where it stopped. About 25 minutes of training per task
# (ten members) on 2 cores, then a few minutes of evaluation per experiment.
set -euo pipefail
bin=.venv/bin/enslsr
tasks=${*:-stacking harvesting}
for task in $tasks; do
    $bin experiment q1 --task "$task"      # trains the ten members, -> results/q1-$task.*
    $bin experiment q2 --task "$task"      # member 0 at c_max 1..90  -> results/q2-$task.*
    $bin experiment q3 --task "$task"      # similarity ablation      -> results/q3-$task.*
    bash results/run_single.sh "$task"     # members 0-2 alone        -> results/single-$task.json
    # closed loop (issue 13): q1's ten members at c_max 1, 5, 10 (min node size 4), plus ten
    # members trained on 562 tuples under runs/tuples-562/ -> results/q4-$task.* and -strip.png
    $bin experiment q4 --task "$task"
    # the same 200 random episodes over a deployment, clean and with faults -> results/q4-$task-zenoh.*
    $bin experiment q4 --task "$task" --zenoh
done
