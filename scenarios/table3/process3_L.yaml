# Table III, assembly process 3, hand preference L (parts in the left hand,
# fasteners in the right): row by row from the farthest row, snake-wise starting left; blue parts in the upper half, yellow in the lower.
# Taught on 2 x 2; `tcirl-drake table3` evaluates it on 2 x 5 and 4 x 3.
name: table3_process3_L
random_seed: 31
teaching:
  grid: {rows: 2, cols: 2}
  demonstrations: 3
  human:
    order: rows
    line_order: far_to_near
    direction: left_to_right
    snake: true
    tool_hand: right
    rules:
      - {region: upper_half, attributes: {colour: blue}}
      - {region: lower_half, attributes: {colour: yellow}}
collaboration:
  grid: {rows: 4, cols: 3}
  human_first_placements: 2
