"""Thread limits for the serving processes.

numpy's OpenBLAS starts one thread per core and lets them spin for a while after each
matrix product. In the aggregator (Algorithm 1's similarity matrices, many queries at once
on its own threads) and in a worker, those spinning threads burn a core that the other
processes on the machine need (the figures are in results/README.md, Benchmarks).
"""

from __future__ import annotations

_limits = None  # kept alive: threadpoolctl restores the old limits when it is collected


def single_thread_blas() -> None:
    """Limit the BLAS libraries loaded in this process (numpy's, scipy's) to one thread."""
    global _limits
    import numpy  # noqa: F401  (loads the BLAS library so that threadpoolctl finds it)
    from threadpoolctl import threadpool_limits

    _limits = threadpool_limits(limits=1, user_api="blas")


def blas_threads() -> list[int]:
    """The thread count of each BLAS library loaded in this process."""
    import numpy  # noqa: F401
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info() if i.get("user_api") == "blas"]
