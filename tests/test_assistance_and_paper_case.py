import pytest

from tcirl_drake.learning.assistance import Assistance, NoAssistance, generate_assistance
from tcirl_drake.learning.conventional import conventional_irl_sizes
from tcirl_drake.learning.model import extend_task_model, learn_task_model
from tcirl_drake.runs.scripted_run import collaborate, run_scripted
from tcirl_drake.task import AssemblyGrid, PartKind, Stock, StockItem, ToolKind
from tcirl_drake.task.layout import DEFAULT_ARM_HOMES, StackPlacement
from tcirl_drake.task.objects import ObjectInfo

HOMES = {"left": (0.0, 0.2, 0.2), "right": (0.0, -0.2, 0.2)}


@pytest.fixture(scope="module")
def paper_model(paper_logs, catalogue):
    return extend_task_model(learn_task_model(paper_logs, candidate_parts=catalogue.part_kinds),
                             AssemblyGrid(4, 3))


def _stock(*entries):
    return Stock(StockItem(ObjectInfo(i, kind), pos) for i, kind, pos in entries)


def test_nearest_arm_and_part_are_paired(paper_model):
    blue_hex, blue_sq = PartKind.of(shape="hex", colour="blue"), PartKind.of(shape="square", colour="blue")
    stock = _stock(("far_blue", blue_hex, (0.0, 0.6, 0.0)),
                   ("near_blue", blue_sq, (0.0, -0.25, 0.0)),
                   ("red", PartKind.of(shape="hex", colour="red"), (0.0, -0.2, 0.2)),
                   ("hex_tool", ToolKind("hex"), (0.0, 0.25, 0.1)),
                   ("sq_tool_l", ToolKind("square"), (0.0, 0.25, 0.0)),
                   ("sq_tool_r", ToolKind("square"), (0.0, -0.3, 0.0)))
    out = generate_assistance(9, paper_model.c_loc, paper_model.model.c_obj,
                              paper_model.model.c_hand, stock, HOMES)
    assert isinstance(out, Assistance)
    assert (out.part.object_id, out.part.arm, out.part.hand) == ("near_blue", "right", "right")
    assert (out.tool.object_id, out.tool.arm, out.tool.hand) == ("sq_tool_l", "left", "left")
    assert out.part.distance == pytest.approx(((0.05 ** 2) + 0.2 ** 2) ** 0.5)


def test_a_preferred_pair_is_the_nearest_of_those_preferred_and_none_leaves_the_papers_choice(
        paper_model):
    """``prefer`` (the robot's faster pairs) picks among the pairs it accepts, nearest
    first (of several tests, the first that accepts one); when it accepts none, or
    without it, the choice is the paper's."""
    blue_hex, blue_sq = PartKind.of(shape="hex", colour="blue"), PartKind.of(shape="square", colour="blue")
    stock = _stock(("near_blue", blue_sq, (0.0, 0.25, 0.0)),
                   ("far_blue", blue_hex, (0.0, -0.5, 0.0)),
                   ("sq_tool_l", ToolKind("square"), (0.0, 0.3, 0.0)),
                   ("hex_tool_near", ToolKind("hex"), (0.0, 0.3, 0.0)),
                   ("hex_tool_far", ToolKind("hex"), (0.0, 0.45, 0.0)))
    c = (paper_model.c_loc, paper_model.model.c_obj, paper_model.model.c_hand, stock, HOMES)
    asked = []

    def on_two_halves(part, part_hand, tool, tool_hand):
        asked.append((part.id, part_hand, tool.id, tool_hand))
        return part.position[1] * tool.position[1] < 0
    papers = generate_assistance(9, *c)
    assert (papers.part.object_id, papers.tool.object_id) == ("near_blue", "sq_tool_l")
    out = generate_assistance(9, *c, prefer=on_two_halves)
    assert (out.part.object_id, out.part.arm) == ("far_blue", "right")
    assert (out.tool.object_id, out.tool.arm) == ("hex_tool_near", "left")
    assert ("far_blue", "right", "hex_tool_far", "left") in asked   # the hands come with the pair
    assert generate_assistance(9, *c, prefer=lambda *pair: False) == papers
    # several, best first: the first that some pair passes chooses
    assert generate_assistance(9, *c, prefer=(lambda *pair: False, on_two_halves)) == out
    assert generate_assistance(9, *c, prefer=(on_two_halves, lambda *pair: True)) == out
    assert generate_assistance(9, *c, prefer=(lambda *pair: False,) * 2) == papers


def test_exhausted_stock_is_a_typed_outcome(paper_model):
    red = PartKind.of(shape="hex", colour="red")
    blue = PartKind.of(shape="hex", colour="blue")
    c = (paper_model.c_loc, paper_model.model.c_obj, paper_model.model.c_hand)
    out = generate_assistance(9, *c, _stock(("r", red, (0, 0, 0))), HOMES)
    assert isinstance(out, NoAssistance) and "colour blue" in out.reason and "9 (1, 4)" in out.reason
    out = generate_assistance(9, *c, _stock(("b", blue, (0, 0, 0)),
                                            ("t", ToolKind("square"), (0, 0, 0))), HOMES)
    assert isinstance(out, NoAssistance) and "white/hex" in out.reason and "used up" in out.reason


def test_paper_case_reproduces_table_1_and_table_3(paper_person, catalogue):
    run = run_scripted(paper_person, AssemblyGrid(2, 2), AssemblyGrid(4, 3), catalogue,
                       StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES)
    steps = run.record.steps
    assert [s.predicted for s in steps] == [9, 8, 7, 6, 5, 4, 3, 2, 1, 0]
    for s in steps:
        colour = s.outcome.part.kind.get("colour")
        assert colour == ("blue" if s.predicted >= 6 else "red")          # Table I colours
        assert s.outcome.tool.kind.type == s.outcome.part.kind.get("shape")  # fastener = shape
        assert (s.outcome.part.hand, s.outcome.tool.hand) == ("right", "left")
    assert run.record.counts() == {"prediction": (10, 10), "pick": (20, 20), "handover": (20, 20)}
    run = run_scripted(paper_person, AssemblyGrid(2, 2), AssemblyGrid(2, 5), catalogue,
                       StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES)
    assert run.record.counts() == {"prediction": (8, 8), "pick": (16, 16), "handover": (16, 16)}


def test_direction_comes_from_the_first_two_placements(paper_model, paper_person, catalogue):
    """The features are relative to what is filled, so a person who works left to right on
    the big task (having taught right to left) is still predicted from their first two
    placements."""
    from dataclasses import replace
    from tcirl_drake.task import WorkingStyle
    mirrored = replace(paper_person, style=WorkingStyle("rows", "near_to_far", "left_to_right"))
    record = collaborate(paper_model, mirrored, StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES)
    assert record.initial == (9, 10)
    assert record.counts()["prediction"] == (10, 10)


def test_a_person_who_deviates_is_followed_from_the_observed_state(paper_model, paper_person,
                                                                    catalogue):
    from dataclasses import replace
    from tcirl_drake.task import WorkingStyle
    snake = replace(paper_person, style=WorkingStyle("rows", "near_to_far", "right_to_left", True))
    record = collaborate(paper_model, snake, StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES)
    assert record.final_placed == tuple(snake.style.placement_order(AssemblyGrid(4, 3)))
    wrong = [k for k, s in enumerate(record.steps) if s.predicted != s.wanted]
    assert wrong and len(wrong) < len(record.steps)
    for k in wrong[:-1]:   # the next prediction starts from where the person really placed
        assert record.steps[k + 1].placed_before[-1] == record.steps[k].wanted


TABLE_2_IRL = {"2x2": (432, 1.2754e7, 7.0277e16), "2x3": (648, 2.7894e11, 5.0420e25),
               "2x4": (864, 1.1387e16, 1.1204e35), "2x5": (1080, 7.4713e20, 6.0287e44),
               "4x3": (1296, 7.1895e25, 6.6989e54)}


@pytest.mark.parametrize("size", TABLE_2_IRL)
def test_conventional_irl_sizes_equal_table_2(size):
    sizes = conventional_irl_sizes(AssemblyGrid.parse(size))
    actions, states, transitions = TABLE_2_IRL[size]
    assert sizes.actions == actions
    assert sizes.states == pytest.approx(states, rel=5e-5)
    assert sizes.transition_map == pytest.approx(transitions, rel=5e-5)


def test_same_seed_same_logs_and_faults_change_with_the_seed(paper_person, catalogue, tmp_path):
    from dataclasses import replace
    from tcirl_drake.runs.scripted_run import TrackerFaults
    person = replace(paper_person, error_rate=0.3)
    faults = TrackerFaults(100.0, dropout=0.2, misidentification=0.05)

    def logs(seed, folder):
        run_scripted(person, AssemblyGrid(2, 2), AssemblyGrid(4, 3), catalogue,
                     StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES, output_dir=folder,
                     tracker=faults, seed=seed)
        return [p.read_text() for p in sorted(folder.glob("*.jsonl"))]

    assert logs(5, tmp_path / "a") == logs(5, tmp_path / "b")
    assert logs(5, tmp_path / "a") != logs(6, tmp_path / "c")


def test_noisy_tracker_still_gives_the_paper_constraints(paper_person, catalogue):
    from tcirl_drake.runs.scripted_run import TrackerFaults
    for seed in range(5):
        run = run_scripted(paper_person, AssemblyGrid(2, 2), AssemblyGrid(4, 3), catalogue,
                           StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES,
                           tracker=TrackerFaults(100.0, 0.2, 0.05), seed=seed)
        assert run.record.counts() == {"prediction": (10, 10), "pick": (20, 20),
                                       "handover": (20, 20)}
        assert not run.model.c_obj.unknown


@pytest.mark.parametrize("collab, tied", [(AssemblyGrid(4, 3), [1, 4, 7, 10]),
                                          (AssemblyGrid(2, 5), [2, 7])])
def test_a_tied_column_is_offered_only_what_one_of_its_neighbours_showed(catalogue, collab, tied):
    """Taught with yellow parts in the left column and blue in the right, a middle column is
    equally near both: the robot offers it yellow or blue, never red (a colour no
    demonstration showed), and the extension lists it with both."""
    from tcirl_drake.learning.scripted import ScriptedPerson
    from tcirl_drake.task import WorkingStyle
    from tcirl_drake.task.rules import AttributeRule, AttributeRules
    person = ScriptedPerson(WorkingStyle("rows", "near_to_far", "right_to_left"), AttributeRules((
        AttributeRule({"colour": "yellow"}, "left_half"),
        AttributeRule({"colour": "blue"}, "right_half"))), tool_hand="left")
    run = run_scripted(person, AssemblyGrid(2, 2), collab, catalogue,
                       StackPlacement().stock(catalogue), DEFAULT_ARM_HOMES)
    c_loc = run.extended.c_loc
    assert c_loc.ambiguous == tied
    for location in tied:
        assert c_loc.alternatives[location] == [{"colour": "yellow"}, {"colour": "blue"}]
        assert c_loc.describe(location) == "colour yellow or colour blue"
    offered = [s.outcome.part.kind.get("colour") for s in run.record.steps
               if isinstance(s.outcome, Assistance)]
    assert offered and "red" not in offered
    middle = [s.outcome.part.kind.get("colour") for s in run.record.steps
              if isinstance(s.outcome, Assistance) and s.predicted in tied]
    assert middle and set(middle) <= {"yellow", "blue"}


def test_the_persons_part_in_a_tied_column_decides_the_rest_of_that_column(catalogue):
    """4 x 3 worked in columns from the person's right (column 3), near to far: the person
    fills column 3, then places column 2's nearest cell (location 10) with blue themself;
    from then on the robot offers blue for the rest of column 2, and at most that first
    cell of the line (which the robot offered before any evidence) can have been wrong."""
    from tcirl_drake.learning.scripted import ScriptedPerson
    from tcirl_drake.task import WorkingStyle
    from tcirl_drake.task.rules import AttributeRule, AttributeRules
    rules = AttributeRules((AttributeRule({"colour": "yellow"}, "left_half"),
                            AttributeRule({"colour": "blue"}, "right_half")))
    teacher = ScriptedPerson(WorkingStyle("columns", "near_to_far", "right_to_left"), rules,
                             tool_hand="left")
    # collaborating, the person wants blue in the middle column too
    blue_middle = AttributeRules((AttributeRule({"colour": "yellow"}, "all", cols=(1,)),
                                  AttributeRule({"colour": "blue"}, "all", cols=(2, 3))))
    person = ScriptedPerson(teacher.style, blue_middle, tool_hand="left")
    grid = AssemblyGrid(4, 3)
    from tcirl_drake.task import paper_catalogue
    plenty = paper_catalogue(parts_per_kind=3, fasteners_per_type=5)   # 9 blue parts
    run = run_scripted(teacher, AssemblyGrid(2, 2), grid, plenty,
                       StackPlacement(slots_per_row=14).stock(plenty), DEFAULT_ARM_HOMES,
                       human_first=5, collaborator=person)
    assert run.record.initial == (11, 8, 5, 2, 10)      # column 3, then the middle's first
    middle = {s.predicted: s.outcome.part.kind.get("colour") for s in run.record.steps
              if isinstance(s.outcome, Assistance) and s.predicted in (1, 4, 7)}
    assert middle == {7: "blue", 4: "blue", 1: "blue"}
    assert run.record.belief_changes == [
        "column 2: colour blue, from the person's part at 10 (2, 4) (placement 5)"]
    # without the person's part at 10 nothing decides the column: the robot has to guess
    undecided = run.extended.assist(7, StackPlacement(slots_per_row=14).stock(plenty), DEFAULT_ARM_HOMES)
    assert undecided.part.kind.get("colour") in ("yellow", "blue")
    # the report says so, in text and JSON
    from tcirl_drake.runs.main_job import RunResult
    from tcirl_drake.runs.report import run_report_json, run_report_text
    result = RunResult(run.model, run.extended, run.record, [], {})
    text = run_report_text(result, 0.0)
    assert "1 (2, 1): colour yellow or colour blue" in text
    assert "Learned during the collaboration: column 2: colour blue, from the person's part " \
           "at 10 (2, 4) (placement 5)" in text
    data = run_report_json("test", "scripted", result, 0.0)
    assert data["extension"]["ambiguous"]["7"] == [{"colour": "yellow"}, {"colour": "blue"}]
    assert data["collaboration"]["learned"] == run.record.belief_changes
