"""Shared test set-up: one torch thread, so tiny models do not fight other jobs for cores."""

import torch

torch.set_num_threads(1)
