"""The distributed demo: ``deploy up`` -> one client query over Zenoh -> PNG -> ``deploy down``.

``run(out_dir, ensemble_dir)`` expects a folder of S-LSRs (``*.slsr``) whose models folder
(its parent) holds ``train.json`` naming the dataset; the query is a holdout pair with
different true states, so the picture shows some actions. Every process it starts is
stopped again, also when something fails.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from client.api import Client
from client.strip import render_plans
from enslsr.cli import main as cli_main
from tasks import dataset as D


def _dataset(ensemble_dir: Path):
    for info in (ensemble_dir / "train.json", ensemble_dir.parent / "train.json"):
        if info.is_file():
            return D.load(json.loads(info.read_text())["data"])
    raise FileNotFoundError(f"no train.json beside {ensemble_dir} naming the dataset")


def _pair(ds, seed: int) -> tuple[int, int]:
    _, states = ds.states()
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        a, b = rng.integers(0, len(ds.holdout), 2)
        if a != b and not np.array_equal(states[a], states[b]):
            return int(a), int(b)
    return 0, 1


def run(out_dir: str | Path, ensemble_dir: str | Path, *, members: int | None = None) -> dict:
    """Deploy the ensemble on this machine, plan once over Zenoh, write ``plan.png``."""
    out, ens = Path(out_dir), Path(ensemble_dir)
    ds = _dataset(ens)
    state = out / "deploy"
    t0 = time.perf_counter()
    argv = ["deploy", "up", "--ensemble", str(ens), "--port", "0", "--state", str(state)]
    if members:
        argv += ["--members", str(members)]
    print("[demo] deploy up: router, aggregator, one worker per S-LSR", flush=True)
    if cli_main(argv) != 0:
        raise RuntimeError(f"deploy up failed; logs in {state / 'logs'}")
    try:
        endpoint = json.loads((state / "deploy.json").read_text())["endpoint"]
        a, b = _pair(ds, seed=0)
        start, goal = ds.holdout[a], ds.holdout[b]
        with Client(endpoint) as client:
            res = client.plan(start, goal, deadline=5.0)
        rows = [
            (p.images, p.actions, f"{p.member} plan {p.index + 1} (score {p.score:.2f})")
            for p in res.plans
        ]
        png = render_plans(ds.task, start, goal, rows, out / "plan.png")
        summary = {
            "plan_png": str(png),
            "plans": len(res.plans),
            "answered": res.answered,
            "missing": res.missing,
            "query_ms": res.timings_ms.get("total"),
        }
    finally:
        print("[demo] deploy down", flush=True)
        cli_main(["deploy", "down", "--state", str(state)])
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary
