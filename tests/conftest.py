"""Shared test set-up: one torch thread, so tiny models do not fight other jobs for cores;
the tests stay on the CPU even where torch sees a GPU (``--device auto`` then picks cpu, in
this process and in every process a test starts)."""

import os

os.environ["CUDA_VISIBLE_DEVICES"] = ""

import torch  # noqa: E402

torch.set_num_threads(1)
