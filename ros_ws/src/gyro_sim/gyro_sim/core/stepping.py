"""The hot loop: N instances in blocks of eight SIMD lanes, advanced by K exact steps.

Memory layout. Instances are packed eight to a block; a block is one flat float64 array of rows, each row
holding one quantity for the eight lanes: the state, the filter delays, the per-instance constants,
scratch, and then the map coefficients (polynomials in u = Ω/Ω_max of the transition and of the
demodulation functionals, :mod:`gyro_sim.core.discretization`). Padding lanes of the last block copy
instance 0 and are never returned.

Parity. For an aligned gyroscope (no coupling between the axes other than through Ω) the equations are
unchanged by Ω → −Ω together with a sign flip of the sense axis, so an entry of order o of the map is zero
unless the parities of its row and column and (−1)^o multiply to +1. :func:`rate_parity_holds` checks that
symmetry on the matrices; the kernel then skips those entries (half of them), exactly.

The kernel itself is generated per layout (:mod:`gyro_sim.core.kernel_source`), written to a cache
directory and compiled by numba once; numba caches the machine code beside it. Instances never
interact and every lane runs the same instructions, so instance i computes bit-identical results
whatever the batch and the block it is in and however many threads run. The white noise is
counter-based (:mod:`gyro_sim.core.random_streams`), so it too is independent of batching and chunking.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import importlib.util
import os
import re
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core import random_streams, simd
from gyro_sim.core.discretization import SHAPE_DEGREES, DiscreteGyro, state_scaling
from gyro_sim.core.kernel_source import FILTER_ACCUMULATORS, LANES, kernel_source
from gyro_sim.core.resonators import GyroStateSpace

__all__ = [
    "KERNEL_CACHE_ENV",
    "LANES",
    "LaneBlocks",
    "MapLayout",
    "compile_kernel",
    "kernel_cache_dir",
    "load_kernel",
    "map_coefficient",
    "rate_parity_holds",
    "skipped_coefficient_size",
]

RENORMALISE_EVERY = 1 << 16
KERNEL_CACHE_ENV = "GYRO_SIM_KERNEL_CACHE"
KERNEL_VERSION = 5  # part of the generated file's name: bump when the template's meaning changes
FILTER_CAPACITY = 24
"""States of the innovations filter a kernel carries (gyro_sim.core.errors.innovations): a flicker band of
up to about eight decades with the Gauss–Markov bias and the random walk. Padded to a multiple of FILTER_CHUNK;
the sizes of kernel_source.UNROLLED_FILTER_STATES run as straight-line SIMD code."""
FILTER_CHUNK = FILTER_ACCUMULATORS  # the multi-group loop takes the partial sums' states four at a time

_FIXED_ROWS = (
    # state: drive and sense positions and velocities, then (sin, cos) of the drive phase
    "x0", "x1", "x2", "x3", "x4", "x5",
    # the drive oscillator's exact step
    "r00", "r01", "r10", "r11",
    # Butterworth delays and outputs for the sense and drive phasors (real and imaginary parts)
    "w1_zs_re", "w2_zs_re", "w1_zs_im", "w2_zs_im", "w1_zd_re", "w2_zd_re", "w1_zd_im", "w2_zd_im",
    "y_zs_re", "y_zs_im", "y_zd_re", "y_zd_im",
    # sums over the current output period (the means at a sample's end)
    "sum_zs_re", "sum_zs_im", "sum_zd_re", "sum_zd_im", "sum_rate",
    # their means at the end of the last output period
    "mean_zs_re", "mean_zs_im", "mean_zd_re", "mean_zd_im", "mean_rate",
    # per-instance constants
    "bias", "noise_scale", "drift_c", "drift_a", "sf_re", "sf_im", "inv_sf_sq", "rest_re", "rest_im", "key",
    # the white noise beyond the filter group's (InnovationsFilter.extra_white), per output sample
    "white_extra",
    # scratch: the held noise normal and its pair, drift, per-instance input rate, saturation count,
    # and the input-referred sensor error and scale of the current output sample (held over its steps),
    # the error's part from the caller when the filter adds its own
    "noise", "spare", "drift", "base", "base_dot", "saturated", "error", "scale", "error_base",
    "out_raw", "out_rate", "out_quad",
    # the states of the stochastic error terms' innovations filter
    *(f"f{j}" for j in range(FILTER_CAPACITY)),
)  # fmt: skip
ROWS = {name: index for index, name in enumerate(_FIXED_ROWS)}
STATE_PARITY = (1, -1, 1, -1, 1, 1)  # drive x, sense y, drive v, sense v, oscillator sin, cos
OUTPUT_PARITY = (1, -1, 1, -1, -1, -1, 1, 1)  # the four new states, then Re/Im of the sense and drive functionals


@dataclass(frozen=True)
class MapLayout:
    """Which map entries a kernel evaluates: (term, power of u, state column j, output row r).

    Term 0 is Φ(Ω) (powers 0..degree); terms 1-3 are the rate's slope, curvature and cubic within the
    step (:mod:`gyro_sim.core.discretization`; powers 0..degree for the slope, up to ``shape_degrees`` for the
    others). Output rows 0-3 are the new state, 4-7 Re/Im of the sense and drive demodulation
    functionals. Under the rate-reversal symmetry the shape coefficients are odd like Ω, so their power o
    has the parity of Φ's power o + 1.
    """

    degree: int
    parity: bool
    shape_degrees: tuple[int, ...] = SHAPE_DEGREES

    @property
    def term_degrees(self) -> tuple[int, ...]:
        return (self.degree, self.degree, *(min(self.degree, d) for d in self.shape_degrees))

    @functools.cached_property
    def entries(self) -> tuple[tuple[int, int, int, int], ...]:
        # Cached: the kernel's row offsets are read at every advance (health checks), and building the
        # list costs milliseconds.
        out = []
        for term, degree in enumerate(self.term_degrees):
            for power in range(degree + 1):
                for j in range(6):
                    for row in range(8):
                        odd = (power % 2 == 1) != (term > 0)
                        if self.parity and STATE_PARITY[j] * OUTPUT_PARITY[row] != (-1 if odd else 1):
                            continue
                        out.append((term, power, j, row))
        return tuple(out)

    @property
    def map_start(self) -> int:
        return len(_FIXED_ROWS)

    @functools.cached_property
    def rows(self) -> int:
        return len(_FIXED_ROWS) + len(self.entries)

    @property
    def name(self) -> str:
        shape = "".join(str(d) for d in self.term_degrees[2:])
        return f"degree{self.degree}_shape{shape}_{'parity' if self.parity else 'dense'}"

    def source(self) -> str:
        return kernel_source(self.name, self.entries, ROWS, self.map_start, self.parity, RENORMALISE_EVERY)

    @classmethod
    def from_name(cls, name: str) -> MapLayout:
        """The layout of a :attr:`name` such as ``degree7_shape10_dense``.

        Raises
        ------
        ValueError
            If ``name`` is not of that form or its shape degrees are not those of the discretization.
        """
        match = re.fullmatch(r"degree(\d+)_shape(\d+)_(parity|dense)", name)
        if match is None:
            raise ValueError(f"layout name {name!r} is not of the form degree<D>_shape<digits>_<parity|dense>")
        layout = cls(int(match.group(1)), match.group(3) == "parity")
        if layout.name != name:
            raise ValueError(f"layout name {name!r} does not name a layout of this version (closest: {layout.name})")
        return layout


def _symmetric_under_rate_reversal(
    a0: NDArray[np.float64],
    a_rate: NDArray[np.float64],
    a_rate_sq: NDArray[np.float64],
    a_rate_dot: NDArray[np.float64],
    force_input: NDArray[np.float64],
) -> bool:
    """True if every instance is symmetric under Ω → −Ω with the sense axis flipped (S = diag(1, −1, 1, −1)).

    Then S·A0·S = A0, S·A_Ω·S = −A_Ω, S·A_Ω²·S = A_Ω², S·A_Ω'·S = −A_Ω' and S·b = b, and the step map's
    entries have the parities of :class:`MapLayout`. Tested to rounding (1e-13 of each matrix's size).
    """
    s = np.array(STATE_PARITY[:4], dtype=np.float64)
    flip = s[:, None] * s[None, :]

    def symmetric(matrix: NDArray[np.float64], sign: float) -> bool:
        scale = float(np.max(np.abs(matrix), initial=0.0))
        return bool(np.all(np.abs(flip * matrix - sign * matrix) <= 1e-13 * scale))

    force_ok = bool(np.all(np.abs(force_input * (1 - s)) <= 1e-13 * float(np.max(np.abs(force_input), initial=0.0))))
    return (
        symmetric(a0, 1.0)
        and symmetric(a_rate, -1.0)
        and symmetric(a_rate_sq, 1.0)
        and symmetric(a_rate_dot, -1.0)
        and force_ok
    )


def rate_parity_holds(ss: GyroStateSpace) -> bool:
    """:func:`_symmetric_under_rate_reversal` for a state space, with its pick-offs (drive even, sense odd)."""
    s = np.array(STATE_PARITY[:4], dtype=np.float64)
    pickoffs_ok = not np.any(ss.drive_pickoff * (1 - s)) and not np.any(ss.sense_pickoff * (1 + s))
    return pickoffs_ok and _symmetric_under_rate_reversal(ss.a0, ss.a_rate, ss.a_rate_sq, ss.a_rate_dot, ss.force_input)


class LaneBlocks:
    """The kernel's working memory for N instances: shape (ceil(N/8), rows·8), 64-byte aligned rows."""

    def __init__(self, count: int, layout: MapLayout) -> None:
        self.count = count
        self.layout = layout
        self.blocks = -(-count // LANES)
        width = layout.rows * LANES
        # Over-allocate and slice so that every row starts on a 64-byte boundary (one zmm load).
        raw = np.zeros(self.blocks * width + LANES)
        offset = (-raw.ctypes.data // 8) % LANES
        self.buffer = raw[offset : offset + self.blocks * width].reshape(self.blocks, width)

    def _rows(self) -> NDArray[np.float64]:
        return self.buffer.reshape(self.blocks, self.layout.rows, LANES)

    def get(self, name: str) -> NDArray[np.float64]:
        """Row ``name`` for the N instances (a copy)."""
        return self._rows()[:, ROWS[name], :].reshape(-1)[: self.count].copy()

    def all_finite(self, names: tuple[str, ...]) -> NDArray[np.bool_]:
        """Whether rows ``names`` are all finite, per instance, shape (N,) (one pass over the fixed rows)."""
        rows = self._rows()[:, [ROWS[name] for name in names], :]  # (blocks, R, lanes)
        return np.isfinite(rows).all(axis=1).reshape(-1)[: self.count]

    def block_rows(self, name: str, count: int) -> NDArray[np.float64]:
        """A writable view of ``count`` consecutive rows from row ``name``, shape (blocks, count, lanes)."""
        start = ROWS[name]
        return self._rows()[:, start : start + count, :]

    def set(self, name: str, values: ArrayLike) -> None:
        """Set row ``name`` to ``values`` (scalar or shape (N,)); padding lanes copy instance 0."""
        self._set_row(ROWS[name], values)

    def _set_row(self, row: int, values: ArrayLike) -> None:
        flat = np.empty(self.blocks * LANES)
        flat[: self.count] = np.broadcast_to(np.asarray(values, dtype=np.float64), (self.count,))
        flat[self.count :] = flat[0]
        self._rows()[:, row, :] = flat.reshape(self.blocks, LANES)

    def set_keys(self, keys: NDArray[np.uint64]) -> None:
        """Store the noise keys' bits in the ``key`` row (the kernel reads them back as uint64)."""
        self.set("key", np.ascontiguousarray(keys, dtype=np.uint64).view(np.float64))

    def set_map(self, discrete: DiscreteGyro) -> None:
        """Write the layout's map coefficients and the drive oscillator's step from ``discrete``."""
        for k, (term, power, j, row) in enumerate(self.layout.entries):
            self._set_row(self.layout.map_start + k, map_coefficient(discrete, term, power, j, row))
        for name, (a, b) in (("r00", (0, 0)), ("r01", (0, 1)), ("r10", (1, 0)), ("r11", (1, 1))):
            self.set(name, discrete.drive_rotation[:, a, b])


def map_coefficient(discrete: DiscreteGyro, term: int, power: int, j: int, row: int) -> NDArray[np.float64]:
    """Coefficient (term, power of u, state column j, output row) of every instance's map, shape (N,).

    Term 0 is Φ, terms 1-3 the rate shape terms; output rows 0-3 are the new state, 4/5 Re/Im of the
    sense functional, 6/7 of the drive functional.
    """
    if term == 0:
        transition, sense, drive = discrete.transition, discrete.sense_row, discrete.drive_row
    else:
        transition = discrete.shape_transition[term - 1]
        sense, drive = discrete.shape_sense_row[term - 1], discrete.shape_drive_row[term - 1]
    if row < 4:
        return transition[:, power, row, j]
    part = (sense if row < 6 else drive)[:, power, j]
    return part.real if row % 2 == 0 else part.imag


def skipped_coefficient_size(layout: MapLayout, discrete: DiscreteGyro, ss: GyroStateSpace) -> float:
    """The largest coefficient that ``layout`` leaves out, in the scaled norm of the expansion's check.

    Rounding-sized when the parity holds; the simulator falls back to the dense map otherwise.
    """
    rows, columns = state_scaling(ss)
    # The functionals are scaled like positions (1/drive amplitude), as in the expansion's check.
    row_scale = np.concatenate([rows, np.repeat(rows[:, :1], 4, axis=1)], axis=1)
    kept = set(layout.entries)
    skipped = [e for e in MapLayout(layout.degree, False, layout.shape_degrees).entries if e not in kept]
    sizes = [
        np.max(np.abs(map_coefficient(discrete, term, power, j, row)) * columns[:, j] * row_scale[:, row])
        for term, power, j, row in skipped
    ]
    return float(max(sizes, default=0.0))


def kernel_cache_dir() -> Path:
    """Where generated kernels (and numba's machine code for them) live.

    ``$GYRO_SIM_KERNEL_CACHE`` if set, else ``$XDG_CACHE_HOME/gyro_sim/kernels`` (default ``~/.cache``),
    else a per-user directory under the system temporary directory if that is not writable.
    """
    configured = os.environ.get(KERNEL_CACHE_ENV)
    if configured:
        candidates = [Path(configured)]
    else:
        home_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        candidates = [home_cache / "gyro_sim" / "kernels"]
    candidates.append(Path(tempfile.gettempdir()) / f"gyro_sim-kernels-{os.getuid()}")
    for candidate in candidates:
        try:
            candidate.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(candidate, os.W_OK):
            return candidate
    raise OSError(f"no writable directory for generated kernels among {[str(c) for c in candidates]}")


_loaded: dict[str, Callable[..., None]] = {}
_load_lock = threading.Lock()


@contextmanager
def _file_lock(path: Path) -> Iterator[None]:
    """An exclusive lock between processes (and threads) on ``path``, held for the block."""
    with open(path, "a") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


class _CompiledOnFirstCall:
    """The kernel's numba dispatcher, its first call (the compile, or the load of the cached machine code)
    under a lock file beside the source: processes that start together (emulator shards, a test session and
    its warm-up) compile a layout once, the others wait and load it."""

    def __init__(self, dispatcher: Callable[..., None], lock_path: Path) -> None:
        self._dispatcher = dispatcher
        self._lock_path = lock_path
        self._ready = False

    @property
    def signatures(self) -> list[tuple[object, ...]]:
        """The argument types compiled so far (numba's)."""
        return list(getattr(self._dispatcher, "signatures", []))

    @property
    def cache_misses(self) -> int:
        """Signatures this process compiled rather than loaded from numba's cache."""
        stats = getattr(self._dispatcher, "stats", None)
        return int(sum(stats.cache_misses.values())) if stats is not None else 0

    def __call__(self, *args: object) -> None:
        if self._ready:
            self._dispatcher(*args)
            return
        with _file_lock(self._lock_path):
            self._dispatcher(*args)
        self._ready = True


def load_kernel(layout: MapLayout) -> Callable[..., None]:
    """The compiled ``advance_blocks`` for ``layout``: generated source, imported from the cache directory.

    The file name carries a digest of the source and of :mod:`~gyro_sim.core.random_streams` and
    :mod:`~gyro_sim.core.simd`, which the kernel inlines, so a changed template or noise generator
    never meets stale machine code. numba compiles at the first call, which holds a lock file so that
    concurrent processes compile a layout once.
    """
    source = layout.source()
    streams = Path(random_streams.__file__).read_bytes() + Path(simd.__file__).read_bytes()
    digest = hashlib.sha256(source.encode() + streams + str(KERNEL_VERSION).encode()).hexdigest()[:20]
    with _load_lock:
        kernel = _loaded.get(digest)
        if kernel is not None:
            return kernel
        directory = kernel_cache_dir()
        path = directory / f"lanes_{layout.name}_{digest}.py"
        if not path.exists() or path.read_text() != source:
            # Write then rename: a concurrent process sees either no file or the whole file.
            handle, temporary = tempfile.mkstemp(dir=directory, suffix=".tmp")
            with os.fdopen(handle, "w") as stream:
                stream.write(source)
            os.replace(temporary, path)
        module = _import_file(f"gyro_sim_lanes_{digest}", path)
        kernel = _CompiledOnFirstCall(module.advance_blocks, path.with_suffix(".lock"))
        _loaded[digest] = kernel
        return kernel


def compile_kernel(layout: MapLayout) -> None:
    """Compile ``layout``'s kernel now (or load its cached machine code): one call with no instances and the
    argument types :class:`~gyro_sim.core.simulator.GyroSimulator` passes, so that a simulator's first
    advance finds the machine code ready (``python -m gyro_sim.core.compile_kernels``)."""
    real, complex_ = np.zeros((0, 0)), np.zeros((0, 0), dtype=np.complex128)
    load_kernel(layout)(
        np.zeros((0, layout.rows * LANES)),  # the lane blocks
        0,  # instances
        np.zeros((1, 0)),  # base rate, its slope, its shape terms
        np.zeros((1, 0)),
        np.zeros((2, 0)),
        0,  # first step index
        1e-3,  # step [s]
        1.0,  # rate range [rad/s]
        1,  # decimation
        np.zeros(6),  # the low-pass section
        1.0,  # nominal scale factor (re, im, 1/|.|)
        0.0,
        1.0,
        real,  # outputs: raw, rate, quadrature, then the phasors, then the felt rate
        real,
        real,
        complex_,
        complex_,
        complex_,
        complex_,
        real,
        np.zeros((0, 2, 0)),  # carrier
        real,  # rate error and scale per sample
        real,
        np.zeros((1, 0)),  # no noise filter: decays, gains, innovation sd, groups
        np.zeros((1, 0, 0)),
        np.zeros((1, 0)),
        np.zeros(0, dtype=np.int64),
    )


def _import_file(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import generated kernel {path}")
    module = importlib.util.module_from_spec(spec)
    # numba's cache re-imports the defining module by name when it loads the machine code.
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
