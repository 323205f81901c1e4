# docs/robustness.md, table 1: the paper's case under tracker faults (dropped frames,
# frames with a wrong object in a hand), 50 seeds each, scripted.
base: ../paper_4x3.yaml
mode: scripted
axes:
  random_seed: {range: [0, 50]}
variants:
  - {sensor.dropout_rate: 0.0, sensor.misidentification_rate: 0.0}
  - {sensor.dropout_rate: 0.1, sensor.misidentification_rate: 0.02}
  - {sensor.dropout_rate: 0.2, sensor.misidentification_rate: 0.05}
  - {sensor.dropout_rate: 0.3, sensor.misidentification_rate: 0.1}
  - {sensor.dropout_rate: 0.5, sensor.misidentification_rate: 0.2}
  - {sensor.dropout_rate: 0.8, sensor.misidentification_rate: 0.4}
  - {sensor.dropout_rate: 0.9, sensor.misidentification_rate: 0.6}
