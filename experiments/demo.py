"""``make demo``: data -> one trained S-LSR -> roadmap -> a plan PNG -> evaluation summary.

Every step is cached in the output folder, so a second run takes seconds. The
distributed demo over Zenoh builds on the same steps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from client.strip import render_plans
from experiments.evaluate import evaluate_single, sample_pairs
from tasks import dataset as D
from worker.slsr import SLSR, build_slsr
from worker.train import TrainConfig, train_member


def run(
    out: Path,
    *,
    task: str = "stacking",
    tuples: int = 2500,
    seed: int = 0,
    cmax: int = 20,
    pairs: int = 300,
    epochs: int | None = None,
) -> dict:
    torch.set_num_threads(2)
    t0 = time.perf_counter()
    data_dir = out / f"data-{task}"
    if (data_dir / "manifest.json").is_file():
        ds = D.load(data_dir)
    else:
        print(f"[demo] rendering {tuples} {task} tuples -> {data_dir}", flush=True)
        ds = D.generate(task, tuples, seed=seed, progress=True)
        D.save(ds, data_dir)
        D.preview(ds, out / "preview.png", seed=seed)
    cfg = TrainConfig(**({"epochs": epochs} if epochs is not None else {}))
    print("[demo] training one mapping module (cached after the first run)", flush=True)
    mapping = train_member(ds, out / "models" / "member-00", member=0, seed=seed, cfg=cfg)
    slsr_path = out / "models" / "slsr" / f"m00-c{cmax}.slsr"
    if slsr_path.is_file():
        slsr = SLSR.load(slsr_path, dataset_fingerprint=ds.fingerprint)
    else:
        slsr = build_slsr(mapping, ds, cmax=cmax)
        slsr.save(slsr_path)
    print(
        f"[demo] roadmap: {slsr.manifest['nodes']} nodes, {slsr.manifest['edges']} edges, "
        f"{slsr.roadmap.n_components()} components (c_max {cmax})",
        flush=True,
    )
    _, hold_states = ds.states()
    query = sample_pairs(ds.task, hold_states, pairs, seed=seed)
    s, g = _far_pair(ds, query)
    plans = slsr.plan(ds.holdout[s], ds.holdout[g])
    rows = [
        (vp.images, vp.actions, f"{slsr.name} plan {k + 1}/{len(plans)}")
        for k, vp in enumerate(plans)
    ]
    png = render_plans(ds.task, ds.holdout[s], ds.holdout[g], rows, out / "plan.png")
    summary = evaluate_single(slsr, ds, query)
    summary.update(
        {
            "plan_png": str(png),
            "plans_in_png": len(plans),
            "wall_s": round(time.perf_counter() - t0, 1),
        }
    )
    return summary


def _far_pair(ds, query: np.ndarray) -> tuple[int, int]:
    """A query whose start and goal states differ, so the picture shows some actions."""
    _, hold = ds.states()
    for s, g in query:
        if hold[s] != hold[g]:
            return int(s), int(g)
    return int(query[0, 0]), int(query[0, 1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="demo-out")
    p.add_argument("--task", default="stacking", choices=["stacking", "harvesting"])
    p.add_argument("--tuples", type=int, default=2500)
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    summary = run(
        Path(args.out), task=args.task, tuples=args.tuples, seed=args.seed, epochs=args.epochs
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
