# The paper's case (Sec. V-B, Table I): three 2 x 2 demonstrations, red parts in the upper
# half and blue in the lower half (any shape), parts in the right hand and fasteners in the
# left, row by row, right to left, near to far. Then a 2 x 5 task with robot assistance
# after the person's first two placements (9 and 8).
name: paper_2x5
random_seed: 7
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
learning:
  p_he: 0.2
  gamma: 0.9
collaboration:
  grid: {rows: 2, cols: 5}
  human_first_placements: 2
sensor:
  rate_hz: 100.0
