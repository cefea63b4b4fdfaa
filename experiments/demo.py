"""``make demo``: data -> a small trained ensemble -> roadmaps -> ``deploy up`` -> a client
query over Zenoh -> the plan PNG -> ``deploy down``, plus the in-process evaluation summary.

Every step is cached in the output folder (dataset, members with per-epoch checkpoints,
S-LSR artifacts), so a second run takes seconds. Sized to finish in under 10 minutes on
2 cores the first time: 3 members trained for ``DEMO_STEPS`` optimizer steps each.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

from enslsr.errors import ArtifactError
from experiments.evaluate import evaluate_ensemble, evaluate_single, sample_pairs
from tasks import dataset as D
from worker.slsr import SLSR, build_slsr
from worker.train import TrainConfig, train_member

DEMO_STEPS = 1500  # per member; the experiments use the full default (2400)


def run(
    out: Path,
    *,
    task: str = "stacking",
    tuples: int = 2500,
    members: int = 3,
    seed: int = 0,
    cmax: int = 20,
    pairs: int = 300,
    steps: int = DEMO_STEPS,
    distributed: bool = True,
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
    models = out / "models"
    models.mkdir(parents=True, exist_ok=True)
    (models / "train.json").write_text(
        json.dumps(
            {
                "data": str(data_dir.resolve()),
                "dataset_fingerprint": ds.fingerprint,
                "task": task,
                "seed": seed,
            },
            indent=2,
        )
        + "\n"
    )
    cfg = TrainConfig(steps=steps)
    slsrs = []
    for m in range(members):
        print(f"[demo] mapping module {m + 1}/{members} (cached after the first run)", flush=True)
        path = models / "slsr" / f"m{m:02d}-c{cmax}.slsr"
        mapping = _cached_member(ds, models / f"member-{m:02d}", path, m, seed, cfg)
        if path.is_file():
            slsr = SLSR.load(path, dataset_fingerprint=ds.fingerprint)
        else:
            slsr = build_slsr(mapping, ds, cmax=cmax)
            slsr.save(path)
        print(
            f"[demo] {slsr.name}: {slsr.manifest['nodes']} nodes, {slsr.manifest['edges']} "
            f"edges, {slsr.roadmap.n_components()} components",
            flush=True,
        )
        slsrs.append(slsr)
    _, hold_states = ds.states()
    query = sample_pairs(ds.task, hold_states, pairs, seed=seed)
    summary = {
        "single_all": [evaluate_single(s, ds, query)["all"] for s in slsrs],
        "ensemble": evaluate_ensemble(slsrs, ds, query),
        "naive_all": evaluate_ensemble(slsrs, ds, query, method="naive")["all"],
    }
    if distributed:
        from experiments.demo_distributed import run as run_distributed

        summary["distributed"] = run_distributed(out, models / "slsr")
    else:
        from client.strip import render_plans

        s, g = _far_pair(ds, query)
        plans = slsrs[0].plan(ds.holdout[s], ds.holdout[g])
        rows = [
            (vp.images, vp.actions, f"{slsrs[0].name} plan {k + 1}") for k, vp in enumerate(plans)
        ]
        summary["plan_png"] = str(
            render_plans(ds.task, ds.holdout[s], ds.holdout[g], rows, out / "plan.png")
        )
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    return summary


def _cached_member(ds, folder: Path, slsr_path: Path, m: int, seed: int, cfg: TrainConfig):
    """The demo's member ``m``, trained or taken from its cache. A cache the current settings
    do not match (left by an older version of the demo, or damaged) is the demo's own to
    redo: it and the S-LSR built from it are deleted and the member trained again."""
    try:
        return train_member(ds, folder, member=m, seed=seed, cfg=cfg)
    except ArtifactError as e:
        print(f"[demo] {e}: training member {m} again", flush=True)
        shutil.rmtree(folder)
        slsr_path.unlink(missing_ok=True)
        return train_member(ds, folder, member=m, seed=seed, cfg=cfg)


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
    p.add_argument("--members", type=int, default=3)
    p.add_argument("--steps", type=int, default=DEMO_STEPS, help="training steps per member")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--in-process", action="store_true", help="skip the Zenoh deployment")
    args = p.parse_args(argv)
    summary = run(
        Path(args.out),
        task=args.task,
        tuples=args.tuples,
        members=args.members,
        seed=args.seed,
        steps=args.steps,
        distributed=not args.in_process,
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
