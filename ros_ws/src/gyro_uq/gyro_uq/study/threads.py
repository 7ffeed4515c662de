"""Keep BLAS single-threaded while the study runs.

The study solves and exponentiates millions of 4×4 to 10×10 matrices. With OpenBLAS's default thread pool a
10×10 ``expm`` is 5-10 times slower (waking threads dominates), so BLAS gets one thread and parallelism
belongs to the numba stepping kernel (one instance per thread). The core already does this inside
``discretize``; the study extends it to its own batched solves (frequency responses, steady states).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import threadpool_info, threadpool_limits

__all__ = ["blas_threads", "limit_blas_threads"]


def blas_threads() -> list[int]:
    """Thread counts of the BLAS libraries loaded in this process."""
    return [int(info["num_threads"]) for info in threadpool_info() if info.get("user_api") == "blas"]


@contextlib.contextmanager
def limit_blas_threads(threads: int = 1) -> Iterator[None]:
    """Run the block with every loaded BLAS at ``threads`` threads, then restore the previous counts."""
    with threadpool_limits(threads, user_api="blas"):
        yield
