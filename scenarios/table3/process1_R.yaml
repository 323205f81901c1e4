# Table III, assembly process 1, hand preference R (parts in the right hand,
# fasteners in the left): row by row from the nearest row, right to left; red parts in the upper half, blue in the lower (the paper's case).
# Taught on 2 x 2; `tcirl-drake table3` evaluates it on 2 x 5 and 4 x 3.
name: table3_process1_R
random_seed: 12
teaching:
  grid: {rows: 2, cols: 2}
  demonstrations: 3
  human:
    order: rows
    line_order: near_to_far
    direction: right_to_left
    snake: false
    tool_hand: left
    rules:
      - {region: upper_half, attributes: {colour: red}}
      - {region: lower_half, attributes: {colour: blue}}
collaboration:
  grid: {rows: 4, cols: 3}
  human_first_placements: 2
