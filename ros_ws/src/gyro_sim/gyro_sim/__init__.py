"""gyro_sim: carrier-level MEMS gyroscope emulator.

The physics lives in :mod:`gyro_sim.core`, which never imports ROS. :mod:`gyro_sim.node` is the thin
ROS 2 shell around it.
"""

__version__ = "0.1.0"
