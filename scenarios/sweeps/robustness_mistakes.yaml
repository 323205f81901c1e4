# docs/robustness.md, table 2: mistaken demonstrations (the teacher's error rate per step:
# half wrong-coloured parts, half swapped hands) with eq. 13's p_he = 0.2 and 0.4.
base: ../paper_4x3.yaml
mode: scripted
axes:
  learning.p_he: [0.2, 0.4]
  teaching.human.error_rate: [0.0, 0.05, 0.1, 0.2, 0.3, 0.5]
  random_seed: {range: [0, 50]}
