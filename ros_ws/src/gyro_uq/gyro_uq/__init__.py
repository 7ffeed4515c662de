"""gyro_uq: Monte Carlo uncertainty quantification for the gyro_sim emulator."""

__version__ = "0.1.0"
