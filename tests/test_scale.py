"""Planning beyond the paper's sizes: the receding-horizon planner, the automatic choice
between it and exact value iteration, and the dense baseline the benchmarks compare with."""

import numpy as np
import pytest

from tcirl_drake.learning.dense_baseline import (build_dense_mdp, dense_maxent_irl,
                                                 dense_value_iteration)
from tcirl_drake.learning.features import (GridGeometry, MaskTables, StepBatch, occupancy, rewards,
                                          step_rewards)
from tcirl_drake.learning.maxent_irl import maxent_irl
from tcirl_drake.learning.mdp import ConstraintGuidedMDP, MdpTooLarge
from tcirl_drake.learning.model import LearningSettings, extend_task_model, learn_task_model
from tcirl_drake.learning.planning import END, value_iteration
from tcirl_drake.learning.receding_horizon import RecedingHorizonPlanner
from tcirl_drake.task import AssemblyGrid, WorkingStyle
from tcirl_drake.task.style import all_styles

DEMO = AssemblyGrid(2, 2)


def _weights(style):
    return maxent_irl(DEMO, [style.placement_order(DEMO)] * 3).weights


def test_mask_tables_over_chosen_occupancies_equal_the_full_tables():
    grid = AssemblyGrid(3, 3)
    full = MaskTables(grid)
    masks = np.array([0b000010011, 0b110110000, 0b011111110])
    part = MaskTables(grid, occupancy(grid, masks))
    for name in ("row_open", "col_open", "about_a"):
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name)[masks])
    for a, b in zip(part.continue_targets + part.gap_middle_twice,
                    full.continue_targets + full.gap_middle_twice):
        np.testing.assert_array_equal(a, b[masks])


@pytest.mark.parametrize("size", ["2x2", "2x3"])
def test_dense_baseline_finds_the_same_weights_and_policy(size):
    grid = AssemblyGrid.parse(size)
    style = WorkingStyle(order="columns", snake=True)
    demos = [style.placement_order(grid)] * 3
    dense = build_dense_mdp(grid)
    ours = maxent_irl(grid, demos).weights
    np.testing.assert_allclose(dense_maxent_irl(dense, demos), ours, atol=1e-6)
    policy = dense_value_iteration(dense, ours, 0.9)
    vf = value_iteration(ConstraintGuidedMDP(grid), ours, 0.9)
    assert [int(policy[k]) for k in range(len(dense.states))] == \
        [int(vf.policy[m, l]) for m, l in dense.states]


@pytest.mark.parametrize("style", all_styles()[::5], ids=str)
@pytest.mark.parametrize("size", ["6x6", "8x5"])
def test_receding_horizon_plans_the_taught_style_on_large_grids(style, size):
    grid = AssemblyGrid.parse(size)
    order = style.placement_order(grid)
    planner = RecedingHorizonPlanner(grid, _weights(style), 0.9)
    assert planner.rollout(order[:2]) == order[2:]
    assert planner.choose_after(order) == END


def test_rollout_decisions_agree_with_exact_planning_on_the_states_of_the_task():
    grid = AssemblyGrid(4, 3)
    mdp = ConstraintGuidedMDP(grid)
    for style in (all_styles()[0], all_styles()[9]):
        weights = _weights(style)
        exact = value_iteration(mdp, weights, 0.9)
        # Rollouts only: with its default budget the planner solves every 4 x 3 task state
        # exactly (at most 10 free), which the next test covers.
        planner = RecedingHorizonPlanner(grid, weights, 0.9, exact_table_size=0)
        states = exact.plan_states()
        masks = np.array([m for m, _ in states])
        last = np.array([l for _, l in states])
        same = 0
        for level in range(2, grid.n):
            at = np.bitwise_count(masks) == level
            same += int((planner.choose_many(occupancy(grid, masks[at]), last[at])
                         == exact.policy[masks[at], last[at]]).sum())
        # benchmarks/agreement.py --exact-table-size 0: 98.6 % to 100 % per style, 99.5 %
        # over all 16 (95.2 % to 99.2 % when rollouts were cut off without an exact tail)
        assert same >= 0.98 * len(states), (str(style), same, len(states))


@pytest.mark.parametrize("style", all_styles()[1::8], ids=str)
def test_with_few_cells_free_the_planner_chooses_exactly_what_value_iteration_chooses(style):
    grid = AssemblyGrid(4, 4)
    weights = _weights(style)
    exact = value_iteration(ConstraintGuidedMDP(grid), weights, 0.9)
    planner = RecedingHorizonPlanner(grid, weights, 0.9, exact_table_size=16 << 6)
    assert planner.exact_free_cells == 6
    for free in range(1, 7):
        masks = ConstraintGuidedMDP(grid).masks_with(grid.n - free)[::13]
        occupied = occupancy(grid, masks)
        m, last = np.nonzero(occupied)                   # every state: each filled cell as last
        np.testing.assert_array_equal(planner.choose_many(occupied[m], last),
                                      exact.policy[masks[m], last])


def test_a_rollout_that_reaches_its_exact_tail_is_valued_like_value_iteration():
    grid = AssemblyGrid(3, 4)
    weights = _weights(all_styles()[5])
    exact = value_iteration(ConstraintGuidedMDP(grid), weights, 0.9)
    placed = [0, 1, 5]                       # 9 free: after any candidate, 8 are left
    planner = RecedingHorizonPlanner(grid, weights, 0.9, exact_table_size=0,
                                     tail_table_size=grid.n << 8)
    assert planner.tail_free_cells == 8      # so every rollout is its exact tail
    mask, last = ConstraintGuidedMDP(grid).state_of(placed)
    free = np.array([a for a in range(grid.n) if a not in placed])
    q_star = (step_rewards(GridGeometry(grid).tables, np.full(len(free), mask),
                           np.full(len(free), last), free, weights)
              + 0.9 * exact.value[mask | (1 << free), free])
    q = planner.q_values(placed)
    np.testing.assert_allclose([q[int(a)] for a in free], q_star, rtol=1e-12)
    # With no tail the rollouts guess greedily, and the estimates differ.
    cut = RecedingHorizonPlanner(grid, weights, 0.9, exact_table_size=0, tail_table_size=0)
    assert cut.tail_free_cells == 0
    assert not np.allclose([cut.q_values(placed)[int(a)] for a in free], q_star)


def test_rewards_of_the_planner_equal_the_exact_reward_map():
    grid = AssemblyGrid(3, 4)
    weights = _weights(all_styles()[3])
    planner = RecedingHorizonPlanner(grid, weights, 0.9)
    masks = ConstraintGuidedMDP(grid).masks_with(5)[:50]
    batch = StepBatch.of(grid, masks, 5)
    exact = rewards(GridGeometry(grid), [batch], weights)[0]          # [m, i, j]
    for i in range(5):
        ours = planner._rewards(occupancy(grid, masks), batch.last[:, i], batch.free)
        np.testing.assert_allclose(ours, exact[:, i, :])


def test_the_planner_is_chosen_by_size_and_says_which(paper_logs):
    model = learn_task_model(paper_logs)
    small = extend_task_model(model, AssemblyGrid(4, 3))
    assert small.planner_description.startswith("exact value iteration over 24,564 states")
    large = extend_task_model(model, AssemblyGrid(6, 6))
    assert large.planner_description.startswith("receding-horizon")
    order = WorkingStyle("rows", "near_to_far", "right_to_left").placement_order(AssemblyGrid(6, 6))
    assert large.predict(order[:5]) == order[5]


def test_forced_exact_planning_of_a_huge_grid_is_refused_before_any_work(paper_logs):
    exact = learn_task_model(paper_logs, LearningSettings(planner="exact"))
    with pytest.raises(MdpTooLarge, match=r"5x6 grid \(16,106,127,330 states\) needs about"):
        extend_task_model(exact, AssemblyGrid(5, 6))
    approximate = learn_task_model(paper_logs, LearningSettings(planner="approximate"))
    approximate = extend_task_model(approximate, AssemblyGrid(2, 2))
    assert approximate.planner_description.startswith("receding-horizon")
