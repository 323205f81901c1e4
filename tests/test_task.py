import pytest

from tcirl_drake.task import AssemblyGrid, GridError, PartKind, StockError, WorkingStyle
from tcirl_drake.task.layout import GridPlacement, StackPlacement
from tcirl_drake.task.rules import AttributeRule, AttributeRules, RuleError, paper_rules
from tcirl_drake.task.style import StyleError, all_styles


def test_location_numbering_matches_table_1():
    grid = AssemblyGrid(4, 3)
    assert grid.index(3, 4) == 11 and grid.index(2, 4) == 10 and grid.index(1, 1) == 0
    assert grid.col_row(9) == (1, 4) and grid.col_row(8) == (3, 3)
    assert grid.label(5) == "5 (3, 2)"
    assert grid.occupancy_string([10, 11]) == "000000000011"


@pytest.mark.parametrize("text", ["4x", "0x3", "axb", "4 by 3", "-1x2"])
def test_bad_grid_sizes_are_rejected(text):
    with pytest.raises(GridError):
        AssemblyGrid.parse(text)


def test_locations_outside_the_grid_are_rejected():
    with pytest.raises(GridError, match="outside the 2x2 grid"):
        AssemblyGrid(2, 2).col_row(4)


def test_paper_catalogue_has_18_parts_and_15_fasteners(catalogue):
    assert len(catalogue.parts) == 18 and len(catalogue.tools) == 15
    assert len(catalogue.part_kinds) == 9 and len(catalogue.tool_kinds) == 3
    assert PartKind.of(shape="hex", colour="blue").short == "B/H"


def test_stock_reports_used_objects(catalogue):
    stock = StackPlacement().stock(catalogue)
    stock.take("part_red_hex_1")
    with pytest.raises(StockError, match="already used"):
        stock.take("part_red_hex_1")
    assert len(stock) == 32 and stock.used == ("part_red_hex_1",)


def test_paper_style_orders():
    assert WorkingStyle().placement_order(AssemblyGrid(2, 2)) == [3, 2, 1, 0]
    assert WorkingStyle().placement_order(AssemblyGrid(4, 3)) == list(range(11, -1, -1))
    snake = WorkingStyle("rows", "near_to_far", "right_to_left", snake=True)
    assert snake.placement_order(AssemblyGrid(2, 3)) == [5, 4, 3, 0, 1, 2]
    columns = WorkingStyle("columns", "far_to_near", "left_to_right")
    assert columns.placement_order(AssemblyGrid(2, 2)) == [0, 2, 1, 3]
    orders = {tuple(s.placement_order(AssemblyGrid(2, 2))) for s in all_styles()}
    assert len(orders) == 16  # every style is distinguishable on 2 x 2


def test_style_moves_on_when_its_cell_is_taken():
    assert WorkingStyle().next_location(AssemblyGrid(2, 2), [3, 2, 1]) == 0
    assert WorkingStyle().next_location(AssemblyGrid(2, 2), [2]) == 3
    assert WorkingStyle().next_location(AssemblyGrid(2, 2), [0, 1, 2, 3]) is None


def test_bad_style_values_are_named():
    with pytest.raises(StyleError, match="order must be one of rows, columns"):
        WorkingStyle(order="diagonal")


def test_paper_rules_by_half():
    rules, grid = paper_rules(), AssemblyGrid(4, 3)
    assert rules.required(grid, 0) == {"colour": "red"}
    assert rules.required(grid, 5) == {"colour": "red"}
    assert rules.required(grid, 6) == {"colour": "blue"}
    contradicting = AttributeRules((AttributeRule({"colour": "red"}),
                                    AttributeRule({"colour": "blue"}, rows=(1,))))
    with pytest.raises(RuleError, match="both colour red and blue"):
        contradicting.required(grid, 0)


def test_grid_placement_puts_row_h_nearest_the_human_and_column_w_on_the_right():
    grid, placement = AssemblyGrid(4, 3), GridPlacement((0.3, 0.0, 0.0), 0.07)
    near, far = placement.cell_centre(grid, 10), placement.cell_centre(grid, 1)
    assert near[0] > far[0]                        # the human is at +x
    assert placement.cell_centre(grid, 11)[1] > placement.cell_centre(grid, 9)[1]  # right = +y


def test_task_and_learning_layers_do_not_import_drake():
    import subprocess
    import sys
    code = ("import sys, pkgutil, importlib, tcirl_drake.learning, tcirl_drake.task\n"
            "for pkg in (tcirl_drake.task, tcirl_drake.learning):\n"
            "    for m in pkgutil.iter_modules(pkg.__path__):\n"
            "        importlib.import_module(pkg.__name__ + '.' + m.name)\n"
            "print('pydrake' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
