"""Shared test set-up: one torch thread, so tiny models do not fight other jobs for cores;
the tests stay on the CPU even where torch sees a GPU (``--device auto`` then picks cpu, in
this process and in every process a test starts)."""

import os
from pathlib import Path

os.environ["CUDA_VISIBLE_DEVICES"] = ""

import torch  # noqa: E402

torch.set_num_threads(1)


def another_stacking_dataset(folder: Path) -> Path:
    """A small stacking dataset of its own seed (another fingerprint than the tests'
    members), rendered with ``enslsr data``."""
    from enslsr.cli import main

    argv = ["data", "--task", "stacking", "--out", str(folder), "--tuples", "60"]
    assert main([*argv, "--holdout", "10", "--size", "32", "--seed", "9", "--quiet"]) == 0
    return folder
