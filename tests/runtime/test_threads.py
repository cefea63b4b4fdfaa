"""The serving processes run numpy's BLAS on one thread (idle BLAS threads spin on 2 cores)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from aggregator import service as agg_service
from enslsr import threads, wire
from worker import service as worker_service


def test_single_thread_blas_limits_every_blas_library():
    code = (
        "from enslsr.threads import blas_threads, single_thread_blas\n"
        "assert blas_threads(), 'threadpoolctl found no BLAS library'\n"
        "single_thread_blas()\n"
        "print(blas_threads())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[1]"


class _Applied(Exception):
    pass


def _record(calls):
    def fake():
        calls.append(True)
        raise _Applied  # stop serve() before it loads anything or opens a session

    return fake


@pytest.mark.parametrize(
    "serve, cfg",
    [
        (worker_service.serve, worker_service.WorkerConfig(slsr=["missing.slsr"])),
        (agg_service.serve, agg_service.AggregatorConfig()),
    ],
    ids=["worker", "aggregator"],
)
def test_worker_and_aggregator_apply_the_limit_first(monkeypatch, serve, cfg):
    calls: list = []
    monkeypatch.setattr(threads, "single_thread_blas", _record(calls))
    with pytest.raises(_Applied):
        serve(cfg, wire.StopSignal())
    assert calls == [True]
