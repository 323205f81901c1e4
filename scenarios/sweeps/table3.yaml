# Table III (the paper's evaluation): the four assembly processes x two hand preferences,
# each taught on 2 x 2 and assisted on 2 x 5 and 4 x 3, in simulation.
#   tcirl-drake sweep scenarios/sweeps/table3.yaml            (the same runs as tcirl-drake table3)
#   tcirl-drake sweep scenarios/sweeps/table3.yaml --set mode=scripted
mode: simulated
axes:
  scenario: [../table3/process1_L.yaml, ../table3/process1_R.yaml,
             ../table3/process2_L.yaml, ../table3/process2_R.yaml,
             ../table3/process3_L.yaml, ../table3/process3_R.yaml,
             ../table3/process4_L.yaml, ../table3/process4_R.yaml]
  collaboration.grid: [{rows: 2, cols: 5}, {rows: 4, cols: 3}]
report: table3
