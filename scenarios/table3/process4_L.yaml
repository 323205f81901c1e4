# Table III, assembly process 4, hand preference L (parts in the left hand,
# fasteners in the right): column by column from the right, snake-wise starting at the far row; red parts in the upper half, yellow in the lower.
# Taught on 2 x 2; `tcirl-drake table3` evaluates it on 2 x 5 and 4 x 3.
name: table3_process4_L
random_seed: 41
teaching:
  grid: {rows: 2, cols: 2}
  demonstrations: 3
  human:
    order: columns
    line_order: far_to_near
    direction: right_to_left
    snake: true
    tool_hand: right
    rules:
      - {region: upper_half, attributes: {colour: red}}
      - {region: lower_half, attributes: {colour: yellow}}
collaboration:
  grid: {rows: 4, cols: 3}
  human_first_placements: 2
