#!/usr/bin/env bash
# How much `make demo`'s figures depend on its seed and on its training budget: the demo
# (in this process, no Zenoh) for seeds 0, 1 and 2 at its default 1800 steps of 32 tuples,
# and at the default before that (900 steps of 64 tuples) with 1200 and 1500 steps and with
# the lighting range x1.3 instead of x1.4 -> results/demo-seeds.json and a Markdown table
# on stdout. From the repository root, after `make venv`. About 60-70 minutes on 2 cores
# (each run trains 3 members side by side; runs cached under runs/demo-seeds/ are reused).
set -euo pipefail
bin=.venv/bin/enslsr
root=runs/demo-seeds
mkdir -p "$root"
for s in 0 1 2; do
    for setting in "1800 32" "900 64" "1200 64" "1500 64" "900 64 1.3"; do
        set -- $setting
        steps=$1
        batch=$2
        light=${3:-}
        name=steps$steps-b$batch${light:+-lighting$light}-seed$s
        [ -s "$root/$name.json" ] && continue
        $bin demo --out "$root/$name" --seed "$s" --steps "$steps" --batch-size "$batch" \
            ${light:+--lighting "$light"} --in-process --json --quiet > "$root/$name.json.part"
        mv "$root/$name.json.part" "$root/$name.json"
    done
done
.venv/bin/python - "$root" <<'PY'
import json, sys
from pathlib import Path

rows = []
for f in sorted(Path(sys.argv[1]).glob("*.json")):
    d = json.loads(f.read_text())
    rows.append({
        "run": f.stem,
        "seed": int(f.stem.rsplit("seed", 1)[1]),
        "steps": d["steps"],
        "batch_size": d.get("batch_size", 64),  # runs before the option: the default 64
        "lighting": d["render"]["lighting"],
        "single_all": [r["all"] for r in d["single"]],
        "naive_all": d["naive"]["all"],
        "ensemble_all": d["ensemble"]["all"],
        "train_s": d["phases_s"]["train"],
    })
rows.sort(key=lambda r: (r["batch_size"] != 32, r["lighting"] != 1.4, r["steps"], r["seed"]))
Path("results/demo-seeds.json").write_text(json.dumps(rows, indent=1) + "\n")
print("| steps | batch | lighting | seed | single % all | naive | ENS-LSR | training s |")
print("|---|---|---|---|---|---|---|---|")
for r in rows:
    single = " / ".join(f"{a:.1f}" for a in r["single_all"])
    print(f"| {r['steps']} | {r['batch_size']} | x{r['lighting']} | {r['seed']} | {single} "
          f"| {r['naive_all']:.1f} "
          f"| {r['ensemble_all']:.1f} | {r['train_s']:.0f} |")
PY
