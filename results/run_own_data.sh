#!/usr/bin/env bash
# Issue 12's acceptance figures (from the repository root, after `make venv`):
#  1. the default stacking dataset exported to both formats and imported back; member 0
#     trained with one seed on the original and on each import, built at c_max 20 and
#     evaluated on 1000 holdout pairs -> results/own-data-stacking.json (the three % all
#     must be equal: the imports hold the same content, so the same weights);
#  2. `enslsr bench train` at 64, 128 and 256 px on this machine's device
#     -> results/bench-train-<cpu|cuda>.json.
# Resumable: finished steps are skipped. About 3 x (one member's training) on 2 cores.
# STEPS=N trains each of the three members for N optimizer steps instead of the paper
# preset's 3000 (the claim is equality, which holds at any budget; the committed result
# says which budget it used). The budget is passed to all three explicitly: an import that
# does not record the render settings would otherwise get the default 2400.
set -euo pipefail
bin=.venv/bin/enslsr
run=runs/own-data${STEPS:+-$STEPS}
steps=${STEPS:-3000}
[ -f "$run/orig/manifest.json" ] || $bin data --task stacking --seed 1 --out "$run/orig" --quiet
[ -f "$run/folder/tuples.csv" ] || $bin data export --format folder --data "$run/orig" \
    --out "$run/folder"
[ -f "$run/export.pkl" ] || $bin data export --format lsr-pickle --data "$run/orig" \
    --out "$run/export.pkl"
[ -f "$run/from-folder/manifest.json" ] || $bin data import --format folder "$run/folder" \
    --out "$run/from-folder"
[ -f "$run/from-pickle/manifest.json" ] || $bin data import --format lsr-pickle \
    "$run/export.pkl" --holdout-from "$run/export.holdout.pkl" --task stacking \
    --out "$run/from-pickle"
rows=()
for name in orig from-folder from-pickle; do
    $bin train --data "$run/$name" --members 1 --seed 0 --out "$run/$name-ens" --quiet \
        ${steps:+--steps "$steps"}
    [ -f "$run/$name-ens/slsr/m00-c20.slsr" ] || $bin build --models "$run/$name-ens" --cmax 20
    rows+=("$($bin evaluate --data "$run/$name" --slsr "$run/$name-ens/slsr/m00-c20.slsr" \
        --pairs 1000 --seed 0 --json)")
done
python3 - "${steps:-preset}" "${rows[@]}" > results/own-data-stacking.json <<'EOF'
import json, sys
names = ["original", "folder import", "lsr-pickle import"]
steps, raw = sys.argv[1], sys.argv[2:]
rows = [dict(json.loads(r), dataset=n) for n, r in zip(names, raw)]
same = len({r["all"] for r in rows}) == 1
print(json.dumps({"steps": steps, "same_pct_all": same, "rows": rows}, indent=2))
EOF
cat results/own-data-stacking.json
dev=$($bin bench train --json | tee /tmp/bench-train.json | python3 -c \
    'import json,sys; print(json.load(sys.stdin)["device"])')
cp /tmp/bench-train.json "results/bench-train-$dev.json"
cat "results/bench-train-$dev.json"
