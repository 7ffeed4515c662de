# Tactical grade: Analog Devices ADIS16495-1 (±125 °/s model).
# Source seen: ADIS16495 data sheet Rev. C, page 1 (Features). Only the figures quoted there are cited;
# every other value is a documented choice (marked so), not a datasheet figure.
device: {name: ADIS16495-1, model: mass_spring, source: "Analog Devices ADIS16495 data sheet Rev. C"}
gyroscope:
  angle_random_walk: {value: 0.09 deg/sqrt(h), source: "ADIS16495 Rev. C, p. 1 Features: 0.09 °/√hr ARW (-1)"}
  bias_instability: {value: 0.8 deg/h, source: "ADIS16495 Rev. C, p. 1 Features: 0.8 °/hr in-run bias stability (-1)"}
  range: {value: 125 deg/s, source: "ADIS16495 Rev. C, p. 1 Features: ±125 °/s range option (-1)"}
  rate_random_walk: {value: 0.5 deg/h/sqrt(h), source: "documented choice: no RRW figure in the material seen"}
  turn_on_bias_stddev: {value: 0.05 deg/s, source: "documented choice: bias repeatability not seen"}
  g_sensitivity: {value: 0.001 deg/s/g, source: "documented choice: linear-g figure not seen (factory-compensated)"}
  bias_temperature_coefficient: {value: 0.0005 deg/s/K, source: "documented choice"}
  scale_factor_temperature_coefficient: {value: 10 ppm/K, source: "documented choice"}
  quantization_step: {value: 0.00000010 deg/s, source: "documented choice: 32-bit output, LSB negligible"}
  bandwidth: {value: 100 Hz, source: "documented choice"}
  output_rate: {value: 2000 Hz, source: "documented choice"}
triad:
  misalignment_stddev: {value: 0.5 mrad, source: "documented choice: axis-to-axis misalignment figure not seen (factory-aligned tactical IMU)"}
