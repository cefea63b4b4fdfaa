#!/usr/bin/env bash
# Reproduces the variants in results/easy/ (the tasks' own rendering, the defaults before
# the paper preset), results/lighting-*/ and results/contrast-*/
# (from the repository root, after `make venv`): the same experiments as
# run_experiments.sh with a wider random lighting range or grape colours closer together,
# where members start to return wrong plans. Resumable like the main run (each variant
# caches its data and members under its own runs/ folder). About 25-30 minutes of
# training per variant on 2 cores, then a few minutes per experiment.
set -euo pipefail
bin=.venv/bin/enslsr
# the committed variants were run at c_max 20 (the default until 2026-12-17), so q1 and q3
# name it (q2 sweeps its own c_max values)
for q in q1 q2 q3; do
    for task in stacking harvesting; do  # today's easy setting: the tasks' own rendering
        $bin experiment $q --cmax 20 --task $task --preset easy --runs runs/easy --out results/easy
    done
    $bin experiment $q --cmax 20 --task stacking --preset easy --lighting 1.6 --steps 2400 \
        --runs runs/lighting-1.6 --out results/lighting-1.6
    $bin experiment $q --cmax 20 --task stacking --preset easy --lighting 1.6 --steps 3000 \
        --runs runs/lighting-1.6-steps-3000 --out results/lighting-1.6-steps-3000
    $bin experiment $q --cmax 20 --task harvesting --preset easy --lighting 1.3 --steps 3000 \
        --runs runs/lighting-1.3-steps-3000 --out results/lighting-1.3-steps-3000
    $bin experiment $q --cmax 20 --task harvesting --preset easy --contrast 0.78 \
        --runs runs/contrast-0.78 --out results/contrast-0.78
done
