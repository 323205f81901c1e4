# A person taught as in the paper (paper_4x3.yaml) who, in the collaboration, works at
# another free location than their style says at three steps in ten (drawn per step from
# random_seed), with a part and fastener of their own from the stack. The robot's
# prediction fails there; what it holds out for the predicted step is left, goes back to
# the stack, and the arms tuck away while the person fetches their own.
name: deviating_4x3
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
  grid: {rows: 4, cols: 3}
  human_first_placements: 2
  human:
    order: rows
    line_order: near_to_far
    direction: right_to_left
    snake: false
    tool_hand: left
    deviation_rate: 0.3
    rules:
      - {region: upper_half, attributes: {colour: red}}
      - {region: lower_half, attributes: {colour: blue}}
sensor:
  rate_hz: 100.0
