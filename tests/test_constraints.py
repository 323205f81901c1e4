import pytest

from tcirl_drake.learning.constraints import (ConstraintError, learn_hand_constraints, learn_location_constraints,
                                              learn_object_constraints)
from tcirl_drake.learning.demo_log import DemonstrationLog, DemoLogError, HandSample, Placement
from tcirl_drake.learning.extension import extend_location_constraints, scaled_cluster_centres
from tcirl_drake.task import AssemblyGrid, PartKind, ToolKind
from tcirl_drake.task.objects import ObjectCatalogue, ObjectInfo

RED_HEX, BLUE_SQ = PartKind.of(shape="hex", colour="red"), PartKind.of(shape="square", colour="blue")
HEX, SQ = ToolKind("hex"), ToolKind("square")


def _catalogue():
    c = ObjectCatalogue()
    for info in (ObjectInfo("rh", RED_HEX), ObjectInfo("bs", BLUE_SQ), ObjectInfo("th", HEX),
                 ObjectInfo("ts", SQ)):
        c.add(info)
    return c


def _log(frames, placements=((0, "rh"),), grid=AssemblyGrid(1, 2)):
    samples = [HandSample(0.01 * k, left, right) for k, (left, right) in enumerate(frames)]
    return DemonstrationLog(grid, 100.0, _catalogue(), samples,
                            [Placement(1.0 + k, loc, part, None) for k, (loc, part) in
                             enumerate(placements)])


def test_eq10_probabilities_by_hand():
    # Demo 1: 10 frames, 4 with (L=hex tool, R=red hex part), 1 with (L=sq, R=red hex).
    # Demo 2: 5 frames, 2 with (L=red hex part, R=hex tool).
    d1 = _log([("th", "rh")] * 4 + [("ts", "rh")] + [(None, None)] * 5)
    d2 = _log([("rh", "th")] * 2 + [(None, None)] * 3)
    c = learn_object_constraints([d1, d2])
    j = c.part_kinds.index(RED_HEX)
    assert c.probability[c.tool_kinds.index(HEX), j] == pytest.approx((0.4 + 0.4) / 2)
    assert c.probability[c.tool_kinds.index(SQ), j] == pytest.approx(0.1 / 2)
    assert c.tool_for(RED_HEX) == HEX
    hands = learn_hand_constraints([d1, d2], c)
    # eq. 15: P(L = tool, R = part) = (0.4 + 0) / 2 and P(L = part, R = tool) = (0 + 0.4) / 2
    assert hands.p_tool_left[c.tool_kinds.index(HEX), j] == pytest.approx(0.2)
    assert hands.p_part_left[c.tool_kinds.index(HEX), j] == pytest.approx(0.2)
    assert hands.hands_for(RED_HEX, HEX) is None         # a tie decides nothing


def test_eq15_hand_preference_sign():
    d = _log([("th", "rh")] * 6 + [("rh", "th")] * 2)
    c = learn_object_constraints([d])
    hands = learn_hand_constraints([d], c)
    assert hands.hands_for(RED_HEX, HEX) == ("right", "left")     # h = +1
    d = _log([("rh", "th")] * 6 + [("th", "rh")] * 2)
    hands = learn_hand_constraints([d], learn_object_constraints([d]))
    assert hands.hands_for(RED_HEX, HEX) == ("left", "right")     # h = -1


def test_never_held_kind_gets_its_tool_from_the_deciding_attribute(paper_logs, catalogue):
    c = learn_object_constraints(paper_logs, candidate_parts=catalogue.part_kinds)
    yellow_hex = PartKind.of(shape="hex", colour="yellow")
    assert c.tool_for(yellow_hex) == ToolKind("hex")
    assert c.inferred[yellow_hex][1] == "shape"
    hands = learn_hand_constraints(paper_logs, c)
    assert hands.hands_for(yellow_hex, ToolKind("hex")) == ("right", "left")


def test_conflicting_attributes_leave_the_kind_unknown():
    # red hex -> hex and blue square -> square: colour and shape both decide; a red
    # square part gets "square" by shape but "hex" by colour, so it stays unknown.
    d = _log([("th", "rh")] * 5 + [("ts", "bs")] * 5, placements=((0, "rh"), (1, "bs")))
    red_square = PartKind.of(shape="square", colour="red")
    c = learn_object_constraints([d], candidate_parts=[red_square])
    assert c.tool_for(red_square) is None and red_square in c.unknown


def test_a_kind_held_but_never_placed_is_not_a_demonstrated_pair():
    """What a tracker misidentifies as a blue square part, held for a while with a
    square fastener, was never placed: only the placed red hex counts as demonstrated."""
    d = _log([("th", "rh")] * 50 + [("ts", "bs")] * 20)
    c = learn_object_constraints([d])
    assert c.tool_for(RED_HEX) == HEX
    assert c.matrix[:, c.part_kinds.index(BLUE_SQ)].sum() == 0


def test_no_part_tool_pair_is_a_clear_error():
    with pytest.raises(ConstraintError, match="no demonstration ever shows a part and a tool"):
        learn_object_constraints([_log([(None, "rh")] * 5)])


def test_a_stray_misidentified_frame_is_not_a_pair():
    d = _log([("th", "rh")] * 400 + [("ts", "bs")] + [(None, None)] * 599)
    c = learn_object_constraints([d])
    assert c.tool_for(BLUE_SQ) is None


def _placements_log(parts_at):
    return _log([("th", "rh")], placements=list(enumerate(parts_at)))


def test_eq12_13_location_constraints_and_uncertainty():
    logs = [_placements_log(["rh", "bs"]), _placements_log(["rh", "bs"]),
            _placements_log(["bs", "bs"])]
    c = learn_location_constraints(logs, p_he=0.2)
    assert c.probability[0]["colour"] == {"blue": pytest.approx(1 / 3), "red": pytest.approx(2 / 3)}
    assert c.required[0] == {}          # 2/3 is not > 1 - 0.2
    assert c.required[1] == {"colour": "blue", "shape": "square"}
    assert [(u.location, u.attribute, u.value) for u in c.uncertain] == \
        [(0, "colour", "red"), (0, "shape", "hex")]
    c = learn_location_constraints(logs, p_he=0.4)   # one mistake in three is absorbed
    assert c.required[0] == {"colour": "red", "shape": "hex"}


def test_demonstrations_on_different_grids_are_refused():
    other = _log([("th", "rh")], grid=AssemblyGrid(2, 2))
    with pytest.raises(DemoLogError, match="different grids"):
        learn_location_constraints([_placements_log(["rh", "bs"]), other], p_he=0.2)


def test_paper_location_constraints(paper_logs):
    c = learn_location_constraints(paper_logs, p_he=0.2)
    assert c.required == [{"colour": "red"}, {"colour": "red"},
                          {"colour": "blue"}, {"colour": "blue"}]
    assert c.uncertain == []   # shapes vary, so no shape constraint and no doubt


def test_extension_scales_cell_centres_without_ties_for_table_1(paper_logs):
    c = learn_location_constraints(paper_logs, p_he=0.2)
    centres = scaled_cluster_centres(AssemblyGrid(2, 2), AssemblyGrid(4, 3))
    assert centres[:, 1].tolist() == [1.0, 1.0, 3.0, 3.0]          # rows 1, 2 -> 1.0, 3.0
    ex = extend_location_constraints(c, AssemblyGrid(4, 3))
    colours = [ex.required[k]["colour"] for k in range(12)]
    assert colours == ["red"] * 6 + ["blue"] * 6                   # rows 1-2 red, 3-4 blue
    assert ex.ambiguous == []


def test_extension_tie_keeps_only_what_the_tied_clusters_share():
    logs = [_log([("th", "rh")], placements=[(0, "rh"), (1, "bs")])] * 3
    c = learn_location_constraints(logs, p_he=0.2)       # left red hex, right blue square
    ex = extend_location_constraints(c, AssemblyGrid(1, 3))
    assert ex.required[0] == {"colour": "red", "shape": "hex"}
    assert ex.required[1] == {}                           # equally near both: nothing shared
    assert ex.ambiguous == [1]


# Thresholds with kinds that were placed, so that nothing but the threshold decides.
BOTH_PLACED = ((0, "rh"), (1, "bs"))


@pytest.mark.parametrize("frames, is_pair", [(30, False), (50, True)])
def test_a_placed_pair_below_a_tenth_of_the_strongest_is_not_evidence(frames, is_pair):
    # strongest pair 400/1000 = 0.4; the threshold is 0.1 x 0.4 = 0.04 (eq. 10 share)
    d = _log([("th", "rh")] * 400 + [("ts", "bs")] * frames + [(None, None)] * (600 - frames),
             placements=BOTH_PLACED)
    c = learn_object_constraints([d])
    assert (c.tool_for(BLUE_SQ) == SQ) is is_pair
    assert c.tool_for(RED_HEX) == HEX


@pytest.mark.parametrize("frames, is_pair", [(4, False), (6, True)])
def test_a_placed_pair_below_half_a_percent_of_the_frames_is_not_evidence(frames, is_pair):
    # strongest 20/1000 = 0.02 (a tenth of it, 0.002, is below 0.5 %): the share decides
    d = _log([("th", "rh")] * 20 + [("ts", "bs")] * frames + [(None, None)] * (980 - frames),
             placements=BOTH_PLACED)
    c = learn_object_constraints([d])
    assert (c.tool_for(BLUE_SQ) == SQ) is is_pair


@pytest.mark.parametrize("with_square, decided", [(60, False), (100, True)])
def test_a_kind_held_with_two_tools_is_decided_only_by_twice_the_next(with_square, decided):
    # the blue square part held 40 frames with the hex tool and 60 or 100 with the square,
    # both well above the evidence threshold (0.1 x 300/1000)
    d = _log([("th", "rh")] * 300 + [("ts", "bs")] * with_square + [("th", "bs")] * 40
             + [(None, None)] * (660 - with_square), placements=BOTH_PLACED)
    c = learn_object_constraints([d])
    assert c.tool_for(BLUE_SQ) == (SQ if decided else None)


def test_eq13_is_strict_at_one_minus_p_he():
    # 3 of 4 demonstrations put red at location 0: P = 0.75, exactly 1 - p_he for 0.25
    logs = [_placements_log(["rh", "bs"])] * 3 + [_placements_log(["bs", "bs"])]
    at_boundary = learn_location_constraints(logs, p_he=0.25)
    assert at_boundary.probability[0]["colour"]["red"] == 0.75 == 1.0 - 0.25
    assert at_boundary.required[0] == {}                            # 0.75 is not > 0.75
    assert (0, "colour", "red") in [(u.location, u.attribute, u.value) for u in at_boundary.uncertain]
    above = learn_location_constraints(logs, p_he=0.2500001)
    assert above.required[0] == {"colour": "red", "shape": "hex"}
