#!/usr/bin/env bash
# bench serve at M = 2, 10 and 30 (from the repository root, after `make venv`), three runs
# of each on a quiet machine -> results/bench-serve-runs/m<M>-<run>.json. The run with the
# middle ratio_p50 of each M is the committed one: bench-serve-m2.json, bench-serve.json
# (M = 10) and bench-serve-m30.json. The bench's own ensemble is trained on first use
# (runs/bench-serve; 10 mapping modules, each built at c_max 20, and at 1, 5 and 10 for
# the 30-member deployment). About 25 minutes on 2 cores.
set -euo pipefail
out=results/bench-serve-runs
mkdir -p "$out"
for i in 1 2 3; do
    for m in 2 10 30; do
        extra=()
        [ "$m" = 30 ] && extra=(--cmax 1 5 10)
        .venv/bin/enslsr bench serve --members "$m" "${extra[@]}" --json --quiet > "$out/m$m-$i.json"
    done
done
python3 - "$out" <<'PY'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
for m, name in ((2, "bench-serve-m2"), (10, "bench-serve"), (30, "bench-serve-m30")):
    runs = sorted((json.loads((out / f"m{m}-{i}.json").read_text()) for i in (1, 2, 3)),
                  key=lambda r: r["ratio_p50"])
    Path(f"results/{name}.json").write_text(json.dumps(runs[1], indent=4) + "\n")
    print(m, [r["ratio_p50"] for r in runs], "->", f"results/{name}.json")
PY
