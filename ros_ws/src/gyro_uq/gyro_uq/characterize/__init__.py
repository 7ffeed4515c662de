"""Virtual IEEE 952/1431 test bench: procedures, datasheet, Kalibr file (ROS-free), and its live part.

One module per procedure (``allan_deviation``, ``scale_factor``, ``bias``, ``bandwidth``, ``acceleration``,
``temperature``, ``cross_axis`` on triads), the device under test (``device_under_test``), per-device
least squares (``row_fits``), the figures and their pass/fail rule (``figures``), the writers
(``datasheet``), the record lengths (``settings``), the run over instance ranges in process or on Dask
(``ranges``), the whole run (``runner``) and the command (``cli``). The procedures drive a
``bench_device.BenchDevice``: the offline device, or ``live.LiveDeviceUnderTest``, a running node over DDS
(the one module that imports rclpy; its lockstep arithmetic in ``live_plan``).
See docs/characterize.md.
"""

from gyro_uq.characterize.errors import CharacterizationError, LiveRunError

__all__ = ["CharacterizationError", "LiveRunError"]
