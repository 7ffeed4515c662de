"""Keep OpenBLAS single-threaded while the study runs.

The study solves and exponentiates millions of 4×4 to 10×10 matrices (``scipy.linalg.expm`` in
:func:`gyro_sim.core.discretization.discretize`, batched ``numpy.linalg.solve``). With OpenBLAS's default
thread pool on this machine a 10×10 ``expm`` takes about 8 ms instead of 20 µs (thread start-up and
spinning dominate), which made building a 100-instance simulator take ~10 s. Parallelism belongs to the
numba stepping kernel instead (one instance per thread), so BLAS gets one thread.

Both numpy and scipy bundle their own OpenBLAS; the environment variable only helps if set before they
load, so the loaded libraries are also found in ``/proc/self/maps`` and set through their C API.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
from collections.abc import Iterator

__all__ = ["blas_threads", "limit_blas_threads"]

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)
_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads64_",
    "openblas_get_num_threads",
)


def _loaded_openblas() -> list[ctypes.CDLL]:
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    libraries = []
    for path in sorted(paths):
        with contextlib.suppress(OSError):
            libraries.append(ctypes.CDLL(path))
    return libraries


def _function(library: ctypes.CDLL, names: tuple[str, ...]) -> ctypes._CFuncPtr | None:
    for name in names:
        function = getattr(library, name, None)
        if function is not None:
            return function
    return None


def _get(library: ctypes.CDLL) -> int | None:
    getter = _function(library, _GETTERS)
    return None if getter is None else int(getter())


def _set(library: ctypes.CDLL, threads: int) -> None:
    setter = _function(library, _SETTERS)
    if setter is not None:
        setter(int(threads))


def blas_threads() -> list[int]:
    """Thread counts of the OpenBLAS libraries loaded in this process (empty if none is found)."""
    counts = [_get(library) for library in _loaded_openblas()]
    return [count for count in counts if count is not None]


@contextlib.contextmanager
def limit_blas_threads(threads: int = 1) -> Iterator[None]:
    """Run the block with every loaded OpenBLAS at ``threads`` threads, then restore the previous counts."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", str(threads))
    libraries = _loaded_openblas()
    previous = [_get(library) for library in libraries]
    for library in libraries:
        _set(library, threads)
    try:
        yield
    finally:
        for library, count in zip(libraries, previous, strict=True):
            if count is not None:
                _set(library, count)
