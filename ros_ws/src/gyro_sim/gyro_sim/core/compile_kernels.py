"""``python -m gyro_sim.core.compile_kernels LAYOUT ...``: compile stepping kernels ahead of their first use.

A kernel is compiled by numba at its first call, per map layout (:mod:`gyro_sim.core.stepping`), and cached
on disk: tens of seconds to a few minutes each, once per machine. Compiling the layouts a run will need
beforehand, on a spare core, takes that out of the run (a fleet of emulators, a test session: its
``tests/conftest.py`` starts this in the background). A layout being compiled by another process is
waited for, not compiled twice. Layout names are :attr:`~gyro_sim.core.stepping.MapLayout.name`
(``degree7_shape10_dense``); ``python -m gyro_sim.core.show_kernel`` prints the one a configuration uses.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from gyro_sim.core.stepping import MapLayout, compile_kernel, kernel_cache_dir

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Compile the named layouts in order; 0 when all are ready, 2 for a name that is not a layout."""
    parser = argparse.ArgumentParser(
        prog="python -m gyro_sim.core.compile_kernels",
        description="Compile stepping kernels into the kernel cache ahead of their first use.",
    )
    parser.add_argument("layouts", nargs="+", metavar="LAYOUT", help="layout names, e.g. degree7_shape10_dense")
    args = parser.parse_args(argv)
    try:
        layouts = [MapLayout.from_name(name) for name in args.layouts]
    except ValueError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    for layout in layouts:
        start = time.perf_counter()
        compile_kernel(layout)
        print(f"{layout.name}: ready in {time.perf_counter() - start:.1f} s ({kernel_cache_dir()})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
