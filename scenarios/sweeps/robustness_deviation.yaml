# docs/robustness.md, table 3: a person who, during the collaboration, works at another
# free location than their style says (per-step chance), with their own part and fastener.
base: ../paper_4x3.yaml
mode: scripted
axes:
  collaboration.human.deviation_rate: [0.0, 0.1, 0.2, 0.3, 0.5, 1.0]
  random_seed: {range: [0, 50]}
