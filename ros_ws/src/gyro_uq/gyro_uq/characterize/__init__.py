"""Virtual IEEE 952/1431 test bench (offline, ROS-free): procedures, datasheet, Kalibr file.

One module per procedure (``allan_deviation``, ``scale_factor``, ``bias``, ``bandwidth``, ``acceleration``,
``temperature``, ``cross_axis`` on triads), the device under test (``device_under_test``), per-device
least squares (``row_fits``), the figures and their pass/fail rule (``figures``), the writers
(``datasheet``), the record lengths (``settings``), the run over instance ranges in process or on Dask
(``ranges``), the whole run (``runner``) and the command (``cli``).
See docs/characterize.md.
"""

from gyro_uq.characterize.errors import CharacterizationError

__all__ = ["CharacterizationError"]
