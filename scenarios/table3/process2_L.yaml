# Table III, assembly process 2, hand preference L (parts in the left hand,
# fasteners in the right): column by column from the left, each column from the nearest row; yellow parts in the upper half, red in the lower.
# Taught on 2 x 2; `tcirl-drake table3` evaluates it on 2 x 5 and 4 x 3.
name: table3_process2_L
random_seed: 21
teaching:
  grid: {rows: 2, cols: 2}
  demonstrations: 3
  human:
    order: columns
    line_order: near_to_far
    direction: left_to_right
    snake: false
    tool_hand: right
    rules:
      - {region: upper_half, attributes: {colour: yellow}}
      - {region: lower_half, attributes: {colour: red}}
collaboration:
  grid: {rows: 4, cols: 3}
  human_first_placements: 2
