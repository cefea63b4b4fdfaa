#!/usr/bin/env bash
# Reproduces results/q4-no-repeat.{json,md}: q4's 200 random episodes again with
# `enslsr execute --no-repeat` (no plan may begin with the pick-and-place just executed),
# for ENS-LSR, the naive ensemble and q4's best single S-LSR, on q4's 30 S-LSRs (10
# mapping modules x c_max {1, 5, 10}, min node size 4) at both data sizes, beside q4's
# own figures (the paper's protocol). Run after `enslsr experiment q4` has built the
# S-LSRs. Full records go to runs/no-repeat/. Two runs at a time (JOBS=1 for one core).
# K=2 avoids the last two actions executed (`--no-repeat 2`; written to
# results/q4-no-repeat-k2.*); SIZES="scarce" runs the 562-tuple size alone.
# Usage: [K=1] [SIZES="default scarce"] bash results/run_no_repeat.sh [stacking harvesting]
# (from the repository root).
set -euo pipefail
tasks=${*:-stacking harvesting}
bin=.venv/bin/enslsr
out=runs/no-repeat
jobs=${JOBS:-2}
k=${K:-1}
sizes=${SIZES:-default scarce}
tag=""
[ "$k" = 1 ] || tag="k$k-"
mkdir -p "$out"
run() {  # task size-label runs-folder method [single member]
    local task=$1 size=$2 folder=$3 method=$4 member=${5:-}
    local name="$out/$tag$task-$size-${member:-$method}.json"
    [ -s "$name" ] && return 0  # resumable: a finished run is kept
    local files=("$folder"/ens/slsr/m0[0-9]-c{1,5,10}-n4.slsr)
    [ -n "$member" ] && files=("$folder/ens/slsr/$member.slsr")
    $bin execute --task "$task" --episodes 200 --seed 0 --method "$method" --no-repeat "$k" \
        --slsr "${files[@]}" --data "$folder/data" --threads 1 --json --quiet > "$name.tmp"
    mv "$name.tmp" "$name"
}
for task in $tasks; do
    for size in $sizes; do
        folder=runs/$task
        [ "$size" = scarce ] && folder=runs/tuples-562/$task
        best=$(.venv/bin/python -c "import json,sys; print(json.load(open(sys.argv[1]))[sys.argv[2]]['single_best'])" "results/q4-$task.json" "$size")
        run "$task" "$size" "$folder" ensemble &
        [ "$jobs" -gt 1 ] || wait
        run "$task" "$size" "$folder" naive &
        wait
        run "$task" "$size" "$folder" single "$best"
    done
done
.venv/bin/python - "$out" "$k" "$tag" "$sizes" $tasks <<'PY'
import json, sys
from pathlib import Path
out, k, tag, sizes, tasks = Path(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4].split(), sys.argv[5:]
res = {"protocol": f"enslsr execute --no-repeat {k}, 200 random episodes, seed 0"}
md = [f"| task | data | method | % success, paper's protocol (q4) | % success, --no-repeat {k} |"
       " illegal actions (q4 / --no-repeat) | mean steps (q4 / --no-repeat) |",
       "|---|---|---|---|---|---|---|"]
for task in tasks:
    q4 = json.loads(Path(f"results/q4-{task}.json").read_text())
    for size in sizes:
        base = q4[size]
        for method, key in (("ensemble", "ensemble"), ("naive", "naive"), ("single", "single_best")):
            member = base["single_best"] if method == "single" else method
            r = json.loads((out / f"{tag}{task}-{size}-{member}.json").read_text())
            rnd = base["random"]
            b = rnd["single"][member] if method == "single" else rnd[method]
            row = {"success": r["success"], "illegal_actions": r["illegal_actions"],
                   "mean_steps": r["mean_steps"], "wrong_plans": r.get("wrong_plans"),
                   "false_stops": r["false_stops"], "stops": r["stops"],
                   "q4_success": base[f"{key}_success"]}
            for f in ("illegal_actions", "mean_steps"):
                row[f"q4_{f}"] = b.get(f)
            res.setdefault(task, {}).setdefault(size, {})[member if method != "single" else f"single_best ({member})"] = row
            label = {"ensemble": "ENS-LSR", "naive": "naive ensemble"}.get(method, f"best single ({member})")
            md.append(f"| {task} | {base['tuples']} tuples | {label} | {row['q4_success']:.1f} | "
                      f"{row['success']:.1f} | {row['q4_illegal_actions']} / {row['illegal_actions']} | "
                      f"{row['q4_mean_steps']} / {row['mean_steps']} |")
stem = "results/q4-no-repeat" + ("" if k == "1" else f"-k{k}")
Path(f"{stem}.json").write_text(json.dumps(res, indent=1) + "\n")
Path(f"{stem}.md").write_text("\n".join(md) + "\n")
print("\n".join(md))
PY
