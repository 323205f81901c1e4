# The smallest end-to-end run (about 2 minutes): the paper's person teaches three 2 x 2
# demonstrations, then works a 2 x 2 task again and the robot assists the last two
# placements. The end-to-end test runs this file.
name: small_2x2
random_seed: 7
teaching:
  grid: {rows: 2, cols: 2}
  demonstrations: 3
  human:
    order: rows
    line_order: near_to_far
    direction: right_to_left
    tool_hand: left
    rules:
      - {region: upper_half, attributes: {colour: red}}
      - {region: lower_half, attributes: {colour: blue}}
collaboration:
  grid: {rows: 2, cols: 2}
  human_first_placements: 2
