"""Record lengths and table sizes of the bench's procedures: the full bench and the ``--quick`` one."""

from __future__ import annotations

import dataclasses

__all__ = ["FULL", "QUICK", "Settings"]


@dataclasses.dataclass(frozen=True)
class Settings:
    """Record lengths and table sizes of the procedures (seconds, counts)."""

    allan_duration: float
    tau_max: float | None
    table_points: int
    table_dwell: float
    sweep_points: int
    bias_duration: float
    turn_on_starts: int
    turn_on_duration: float
    tumble_dwell: float
    temperature_steps: tuple[float, ...]
    temperature_dwell: float
    cross_axis_dwell: float

    def samples(self, output_rate: float, settle: float) -> int:
        """Rough count of output samples all procedures run (for the progress bar)."""
        seconds = (
            self.allan_duration
            + self.table_points * (settle + self.table_dwell)
            + (self.sweep_points + 5) * (settle + 10.0)
            + self.bias_duration
            + self.turn_on_starts * self.turn_on_duration
            + 6 * self.tumble_dwell
            + 3 * len(self.temperature_steps) * (settle + self.temperature_dwell)
            # rest and ± about x, y, z, on triads: three resonators per device, counted as three samples
            + 3 * 7 * (settle + self.cross_axis_dwell)
        )
        return round(seconds * output_rate)


FULL = Settings(7200.0, None, 21, 10.0, 12, 600.0, 10, 30.0, 30.0, (-30.0, -15.0, 0.0, 15.0, 30.0), 10.0, 30.0)
QUICK = Settings(1200.0, None, 11, 5.0, 8, 60.0, 5, 10.0, 10.0, (-20.0, 0.0, 20.0), 5.0, 10.0)
