"""Keys of the error model's random streams, derived from an instance's noise key.

Every stochastic error term of an instance draws from its own counter-based stream
(:func:`gyro_sim.core.random_streams.normal_pair`), keyed by a hash of the instance's noise key (the key
:class:`~gyro_sim.core.population.Population` gives it, which already depends only on the seed and the
instance index), a per-term salt, the pole index and the ``turn_on_seed``. So instance i's errors do not
depend on the batch, and a new ``turn_on_seed`` is a new power-on of the same device: a new turn-on bias
and new realisations of every random process, with the device's fixed draws (its parameter values and its
thermal coefficients, keyed without the turn-on seed) unchanged.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.parameters import check_range
from gyro_sim.core.population import _mix64 as mix64  # the SplitMix64 finaliser the instance keys use

__all__ = ["TERM_SALTS", "device_keys", "start_keys"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)

TERM_SALTS: dict[str, np.uint64] = {
    "flicker": np.uint64(0xE770F11C4E5A0001),
    "gauss_markov": np.uint64(0xE7706A055A4B0002),
    "rate_random_walk": np.uint64(0xE770A4D0AA1B0003),
    "white": np.uint64(0xE770B417E0000004),
    "turn_on": np.uint64(0xE7707D4F0B1A0005),
    "thermal": np.uint64(0xE770DE47A0C00006),
    "misalignment": np.uint64(0xE7703A1C0A550007),
    "innovations": np.uint64(0xE7701440A7100008),
    "conditional_state": np.uint64(0xE770C0D5A7E00009),
}


def _salted(noise_keys: NDArray[np.uint64], term: str, index: int) -> NDArray[np.uint64]:
    if term not in TERM_SALTS:
        raise ValueError(f"term={term!r} has no random stream; allowed: {sorted(TERM_SALTS)}")
    keys = np.asarray(noise_keys, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return mix64(mix64(keys ^ TERM_SALTS[term]) + mix64(np.uint64(index) + np.uint64(1)) * _GOLDEN)


def device_keys(noise_keys: NDArray[np.uint64], term: str, index: int = 0) -> NDArray[np.uint64]:
    """Keys of draws fixed for the life of a device (not redrawn at power-on), shape like ``noise_keys``."""
    return _salted(noise_keys, term, index)


def start_keys(noise_keys: NDArray[np.uint64], term: str, turn_on_seed: int, index: int = 0) -> NDArray[np.uint64]:
    """Keys of one power-on's streams: term ``term``, pole/process ``index``, start ``turn_on_seed``."""
    check_range("turn_on_seed", turn_on_seed, 0, None)
    if int(turn_on_seed) != turn_on_seed:
        raise ValueError(f"turn_on_seed={turn_on_seed!r} is not a whole number; allowed: integers >= 0")
    base = _salted(noise_keys, term, index)
    with np.errstate(over="ignore"):
        return mix64(base + mix64(np.uint64(int(turn_on_seed)) + np.uint64(0x5EED)) * _GOLDEN)
