#!/usr/bin/env bash
# Reproduces results/single-<task>.json: every member of the q1 ensemble alone (enslsr
# evaluate), c_max 10 (the default), 1000 holdout pairs, with % exists - % all per member. Run after
# run_experiments.sh has trained the members (it trains them if missing, the same way).
# Usage: bash results/run_single.sh [stacking|harvesting] (from the repository root).
set -euo pipefail
task=${1:-stacking}
run=runs/$task
bin=.venv/bin/enslsr
[ -f "$run/ens/member-09/mapping.pt" ] || $bin experiment q1 --task "$task" --quiet >/dev/null
ls "$run"/ens/slsr/m0[0-9]-c10.slsr >/dev/null 2>&1 || $bin build --models "$run/ens" --cmax 10
$bin evaluate --data "$run/data" --slsr "$run"/ens/slsr/m0[0-9]-c10.slsr --pairs 1000 \
    --seed 0 --json | tee "results/single-$task.json"
