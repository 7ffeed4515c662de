"""`python -m gyro_uq.study` runs the study (same as `gyro_study`)."""

import sys

from gyro_uq.study.cli import main

sys.exit(main())
