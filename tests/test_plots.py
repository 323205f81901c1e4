"""What the timeline draws for each delivery."""

from tcirl_drake.runs.plots import delivery_bars


def test_a_delivery_put_back_and_made_again_is_two_bars_not_one():
    """part_a is held out at 10 s and left, put back, and delivered again from 20 s, taken
    at 25 s: the first bar must not run on to the second delivery's handover (it drew one
    bar from 10 to 25 s). fastener_b is delivered once and taken; part_c never is."""
    deliveries = [(20.0, "part_a", "right"), (10.0, "part_a", "right"),
                  (12.0, "fastener_b", "left"), (30.0, "part_c", "left")]
    handovers = [(16.0, "fastener_b", "human_left"), (25.0, "part_a", "human_right")]
    assert delivery_bars(deliveries, handovers) == [
        (10.0, None, "part_a", "right"), (12.0, 16.0, "fastener_b", "left"),
        (20.0, 25.0, "part_a", "right"), (30.0, None, "part_c", "left")]
