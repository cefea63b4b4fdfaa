"""Shared test set-up: one torch thread, so tiny models do not fight other jobs for cores;
the tests stay on the CPU even where torch sees a GPU (``--device auto`` then picks cpu, in
this process and in every process a test starts)."""

import os
import signal
import threading
from pathlib import Path

os.environ["CUDA_VISIBLE_DEVICES"] = ""

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)
SIGNALS = (signal.SIGINT, signal.SIGTERM)
TEST_PROCESS_HANDLERS = {s: signal.getsignal(s) for s in SIGNALS}


@pytest.fixture(autouse=True)
def _signal_handlers_as_at_start():
    """Every test starts with the test process's own SIGINT / SIGTERM handlers. A service
    run in this process (``main(["aggregator", ...])``) ignores both once it stops, as an
    exiting service should; every process a later test started would inherit "ignored",
    and a Ctrl-C landing before its own handler was installed would be lost."""
    if threading.current_thread() is threading.main_thread():
        for sig, handler in TEST_PROCESS_HANDLERS.items():
            if signal.getsignal(sig) is not handler:
                signal.signal(sig, handler)
    yield


def another_stacking_dataset(folder: Path) -> Path:
    """A small stacking dataset of its own seed (another fingerprint than the tests'
    members), rendered with ``enslsr data``."""
    from enslsr.cli import main

    argv = ["data", "--task", "stacking", "--out", str(folder), "--tuples", "60"]
    assert main([*argv, "--holdout", "10", "--size", "32", "--seed", "9", "--quiet"]) == 0
    return folder
