"""The distributed demo: deploy the ensemble -> one client query over Zenoh -> PNG -> down.

``run(out_dir, slsr_dir)`` expects a folder of S-LSRs (``*.slsr``) inside a models folder
whose ``train.json`` names the dataset; the query is a holdout pair with different true
states, so the picture shows some actions. Every process it starts is stopped again, also
when something fails.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from enslsr.client.strip import plan_rows, render_plans
from enslsr.deploy.deployment import Deployment
from enslsr.worker.workspace import dataset_for, slsr_files


def far_pair(ds, seed: int) -> tuple[int, int]:
    """Two holdout observations of different true states (drawn with ``seed``)."""
    _, states = ds.states()
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        a, b = rng.integers(0, len(ds.holdout), 2)
        if a != b and not np.array_equal(states[a], states[b]):
            return int(a), int(b)
    return 0, 1


def run(
    out_dir: str | Path,
    slsr_dir: str | Path,
    *,
    members: int | None = None,
    paths: list[Path] | None = None,
    say=print,
) -> dict:
    """Deploy the ensemble on this machine, plan once over Zenoh, write ``plan.png``.
    ``paths``: exactly these S-LSR files of ``slsr_dir`` (the demo passes the ones it
    evaluated, so a file left in the folder by an earlier run with more members is not
    deployed); else the folder's first ``members`` files."""
    out, folder = Path(out_dir), Path(slsr_dir)
    ds = dataset_for(folder)
    paths = [Path(p) for p in paths] if paths is not None else slsr_files([folder])[:members]
    t0 = time.perf_counter()
    say("[demo] deploy up: router, aggregator, one worker per S-LSR", flush=True)
    dep = Deployment.up(paths, out / "deploy", port=0)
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
