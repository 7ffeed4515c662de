# Ring resonator: Silicon Sensing CRH/CRS family (cos2θ ring). NO public CRH03/CRS39A figures were found in
# the material searched, so every value below is a documented choice of a tactical-grade ring part, not a
# datasheet figure; replace them from the CRH03 datasheet's specification table when it is at hand.
device: {name: CRH03-like ring, model: ring, source: "documented choices (no datasheet figure found)"}
gyroscope:
  angle_random_walk: {value: 0.01 deg/sqrt(h), source: "documented choice"}
  bias_instability: {value: 0.1 deg/h, source: "documented choice"}
  rate_random_walk: {value: 0.1 deg/h/sqrt(h), source: "documented choice"}
  bias_stddev: {value: 0.001 deg/s, source: "documented choice"}
  bias_correlation_time: {value: 300 s, source: "documented choice"}
  turn_on_bias_stddev: {value: 0.01 deg/s, source: "documented choice"}
  g_sensitivity: {value: 0.0003 deg/s/g, source: "documented choice (ring: balanced, low g-sensitivity)"}
  bias_temperature_coefficient: {value: 0.0003 deg/s/K, source: "documented choice"}
  scale_factor_temperature_coefficient: {value: 20 ppm/K, source: "documented choice"}
  range: {value: 400 deg/s, source: "documented choice"}
  bandwidth: {value: 50 Hz, source: "documented choice"}
  output_rate: {value: 200 Hz, source: "documented choice"}
resonator:
  natural_frequency: {value: 14 kHz, source: "documented choice (ring n=2 mode, order of 10 kHz)"}
triad:
  misalignment_stddev: {value: 1 mrad, source: "documented choice: a single-axis part mounted in a triad; mounting spread"}
