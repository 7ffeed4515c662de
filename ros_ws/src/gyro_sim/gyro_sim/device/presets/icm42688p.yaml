# Consumer: TDK InvenSense ICM-42688-P.
# The primary datasheet (DS-000347) table was not available in the material searched. The noise density,
# zero-rate-output temperature coefficient and range below are as tabulated for the ICM-42688 in a public
# comparison (https://blog.csdn.net/dongqingyueyue/article/details/103731233) and the part's ±2000 dps
# 16-bit range; the datasheet's table number is NOT verified. Other values are documented choices.
device: {name: ICM-42688-P, model: mass_spring, source: "TDK ICM-42688-P (figures via secondary table, see header)"}
gyroscope:
  rate_noise_density: {value: 0.0028 deg/s/sqrt(Hz), source: "secondary table (header): 0.0028 dps/√Hz"}
  bias_temperature_coefficient: {value: 0.005 deg/s/K, source: "secondary table (header): TCO 0.005 dps/K"}
  range: {value: 2000 deg/s, source: "ICM-42688-P: FSR up to ±2000 dps (secondary source, header)"}
  quantization_step: {value: 0.06103515625 deg/s/LSB, source: "16-bit output at ±2000 dps: 2000/32768 dps/LSB"}
  bias_instability: {value: 5 deg/h, source: "documented choice: typical consumer MEMS, not a datasheet figure"}
  rate_random_walk: {value: 10 deg/h/sqrt(h), source: "documented choice"}
  turn_on_bias_stddev: {value: 0.5 deg/s, source: "secondary table (header): ZRO 0.5 dps typical, used as 1σ"}
  g_sensitivity: {value: 0.1 deg/s/g, source: "documented choice"}
  scale_factor_temperature_coefficient: {value: 200 ppm/K, source: "documented choice"}
  bandwidth: {value: 100 Hz, source: "documented choice"}
  output_rate: {value: 1000 Hz, source: "documented choice"}
triad:
  misalignment_stddev: {value: 5 mrad, source: "documented choice: consumer parts state cross-axis sensitivity of the order of ±1 %"}
