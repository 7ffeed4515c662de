# Example parameters for the gyro_sim emulator node: `--ros-args --params-file gyro_sim.yaml`.
/**:
  ros__parameters:
    model: mass_spring
    instances: 1
    seed: 0
    output_rate: 200.0
