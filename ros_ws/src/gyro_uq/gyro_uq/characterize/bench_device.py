"""What a procedure drives: the device-under-test interface and the record it returns (ROS-free).

Two devices implement :class:`BenchDevice`: :class:`~gyro_uq.characterize.device_under_test.DeviceUnderTest`
(N devices composed from the physics core, offline) and
:class:`~gyro_uq.characterize.live.LiveDeviceUnderTest` (a running ``gyro_sim`` node driven over DDS). The
procedures (``allan_deviation``, ``scale_factor``, ``bias``, ``bandwidth``, ``acceleration``,
``temperature``) use only this interface, so the same analysis runs on both.

A device may be unable to apply a stimulus (a node without a ``turn_on_seed`` parameter cannot be powered on
anew): :attr:`BenchDevice.unavailable` names each such stimulus (:data:`STIMULI`) with the reason, and the
runner marks the procedure's figures "not measured" instead of running it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Final, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.core.resonators import GyroStateSpace
from gyro_sim.device import Device

__all__ = ["STIMULI", "BenchDevice", "BenchRecord"]

STIMULI: Final = ("turn_on_seed", "acceleration", "temperature", "triad")
"""Stimuli beyond the input rate: a new power-on, a linear acceleration, a temperature, rates about x, y, z."""


@dataclasses.dataclass(frozen=True)
class BenchRecord:
    """One record of N devices at the output rate (or block means of it).

    Attributes
    ----------
    time : ndarray, shape (T,)
        End of each sample [s], from the start of the record.
    true_rate : ndarray, shape (T,)
        Mean input rate over each sample [rad/s].
    rate : ndarray, shape (N, T)
        Calibrated rate output [rad/s] (the device's ``imu/data``).
    raw_rate : ndarray, shape (N, T) or None
        Raw (uncalibrated) channel [rad/s], if asked for.
    sample_rate : float
        Samples per second of this record [Hz].
    """

    time: NDArray[np.float64]
    true_rate: NDArray[np.float64]
    rate: NDArray[np.float64]
    raw_rate: NDArray[np.float64] | None
    sample_rate: float


class BenchDevice(Protocol):
    """N devices of one part on the bench: driven by a rate profile, they return a :class:`BenchRecord`.

    Attributes
    ----------
    device : Device
        The part's specification (the datasheet compares against it; the rate table and the sweep are
        scaled to its full-scale range).
    """

    device: Device

    @property
    def output_rate(self) -> float:
        """Output samples per second [Hz]."""
        ...

    @property
    def settling_time(self) -> float:
        """Time after a start or a rate step before the output is read [s]."""
        ...

    @property
    def state_space(self) -> GyroStateSpace:
        """The specified resonator of each device: the model whose ``rate_response`` the sweep compares with."""
        ...

    @property
    def step(self) -> float:
        """Integration step of the physics [s] (the response model depends on it)."""
        ...

    @property
    def reference_temperature(self) -> float:
        """T₀ of the temperature coefficients [K]."""
        ...

    @property
    def unavailable(self) -> Mapping[str, str]:
        """Stimuli of :data:`STIMULI` this device cannot be given, each with the reason (empty: all can)."""
        ...

    def settle(self) -> None:
        """Run the devices at rest until the drive and the filters have settled (once)."""
        ...

    def power_on(self, turn_on_seed: int) -> None:
        """A new power-on of the same devices (new turn-on bias and error processes)."""
        ...

    def run(
        self,
        rate: RateProfile,
        duration: float,
        *,
        raw: bool = False,
        block: int = 1,
        acceleration: ArrayLike | None = None,
        temperature: float | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> BenchRecord:
        """Drive the devices with ``rate`` [rad/s] for ``duration`` [s] and return their outputs.

        ``block`` > 1 returns means of that many consecutive samples; ``acceleration`` is a constant linear
        acceleration (x, y, z) [m/s²], ``temperature`` a constant temperature [K]; ``progress`` is called
        with the number of output samples done.
        """
        ...
