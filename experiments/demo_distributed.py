"""The distributed demo: deploy the ensemble -> one client query over Zenoh -> PNG -> down.

``run(out_dir, paths)`` deploys those S-LSR files, which lie in the ``slsr/`` folder of a
models folder whose ``train.json`` names the dataset; the query is a holdout pair with
different true states, so the picture shows some actions. Every process it starts is
stopped again, also when something fails.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from enslsr.client.strip import plan_rows, render_plans
from enslsr.deploy.deployment import Deployment
from enslsr.worker.workspace import dataset_for


def far_pair(ds, seed: int) -> tuple[int, int]:
    """Two holdout observations of different true states (drawn with ``seed``)."""
    _, states = ds.states()
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        a, b = rng.integers(0, len(ds.holdout), 2)
        if a != b and not np.array_equal(states[a], states[b]):
            return int(a), int(b)
    return 0, 1


def run(out_dir: str | Path, paths: list[Path], *, say=print) -> dict:
    """Deploy exactly the S-LSR files ``paths`` on this machine (the demo passes the ones it
    evaluated, so a file left in their folder by an earlier run with more members is not
    deployed), plan once over Zenoh, write ``plan.png``."""
    out, paths = Path(out_dir), [Path(p) for p in paths]
    ds = dataset_for(paths[0].parent)
    t0 = time.perf_counter()
    say("[demo] deploy up: router, aggregator, one worker per S-LSR", flush=True)
    dep = Deployment.up(paths, out / "deploy", port=0, owned=True)  # ends with the demo
    try:
        a, b = far_pair(ds, seed=0)
        start, goal = ds.holdout[a], ds.holdout[b]
        with dep.client() as client:
            reply = client.plan(start, goal, deadline=5.0)
        png = render_plans(ds.task, start, goal, plan_rows(reply.plans), out / "plan.png")
        summary = {
            "plan_png": str(png),
            "plans": len(reply.plans),
            "answered": reply.answered,
            "missing": reply.missing,
            "query_ms": reply.timings_ms.get("total"),
        }
    finally:
        say("[demo] deploy down", flush=True)
        dep.down()
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary
