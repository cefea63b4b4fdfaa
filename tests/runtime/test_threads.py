"""The serving processes run numpy's BLAS on one thread (idle BLAS threads spin on 2 cores)."""

from __future__ import annotations

import re
import subprocess
import sys


def test_single_thread_blas_limits_every_blas_library():
    code = (
        "from enslsr.runtime.threads import blas_threads, single_thread_blas\n"
        "assert blas_threads(), 'threadpoolctl found no BLAS library'\n"
        "single_thread_blas()\n"
        "print(blas_threads())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[1]"


def test_the_running_worker_and_aggregator_use_one_blas_thread(up):
    """Each service limits BLAS before it serves and logs what threadpoolctl then reports."""
    _, paths, c, _ = up
    for name in ("aggregator", paths[0].stem):
        [counts] = re.findall(r"BLAS threads: \[([0-9, ]+)\]", c.log(name))
        assert {int(n) for n in counts.split(",")} == {1}, c.log(name)
