#!/usr/bin/env bash
# bench serve at M = 2, 10 and 30 (from the repository root, after `make venv`), three runs
# of each on a quiet machine -> results/bench-serve-runs/<config>-<run>.json. The run with
# the middle ratio_p50 of each configuration is the committed one:
#   m2      one member per worker                      -> bench-serve-m2.json
#   m10     one member per worker (the default)        -> bench-serve.json
#   m10k5   five members per worker (2 workers)        -> bench-serve-m10-packed.json
#   m30k6   10 mapping modules x c_max 1, 5, 10, six S-LSRs (two modules) per worker, 5
#           workers                                    -> bench-serve-m30.json
# The bench's own ensemble is trained on first use (runs/bench-serve; 10 mapping modules,
# each built at c_max 20, and at 1, 5 and 10 for the 30-member deployment). The committed
# runs serve c_max 20 S-LSRs (the default before it became 10), so M = 2 and 10 name it.
# About 25 minutes on 2 cores.
set -euo pipefail
out=results/bench-serve-runs
mkdir -p "$out"
run() {  # config run args...
    local name=$1 i=$2
    shift 2
    .venv/bin/enslsr bench serve "$@" --json --quiet > "$out/$name-$i.json"
}
for i in 1 2 3; do
    run m2 "$i" --members 2 --cmax 20
    run m10 "$i" --members 10 --cmax 20
    run m10k5 "$i" --members 10 --members-per-worker 5 --cmax 20
    run m30k6 "$i" --members 30 --cmax 1 5 10 --members-per-worker 6
done
python3 - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
for cfg, name in (("m2", "bench-serve-m2"), ("m10", "bench-serve"),
                  ("m10k5", "bench-serve-m10-packed"), ("m30k6", "bench-serve-m30")):
    runs = sorted((json.loads((out / f"{cfg}-{i}.json").read_text()) for i in (1, 2, 3)),
                  key=lambda r: r["ratio_p50"])
    Path(f"results/{name}.json").write_text(json.dumps(runs[1], indent=4) + "\n")
    print(cfg, [r["ratio_p50"] for r in runs], "->", f"results/{name}.json")
PY
