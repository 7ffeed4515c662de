"""`python -m gyro_sim` starts the emulator node (same as `gyro_sim_node`)."""

import sys

from gyro_sim.node import main

sys.exit(main())
