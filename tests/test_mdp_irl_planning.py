import itertools

import numpy as np
import pytest

from tcirl_drake.learning.features import (FEATURE_NAMES, N_FEATURES, GridGeometry, StepBatch,
                                           feature_tensor, rewards)
from tcirl_drake.learning.maxent_irl import IrlError, IrlSettings, _TrainingProblem, maxent_irl
from tcirl_drake.learning.mdp import ConstraintGuidedMDP, MdpTooLarge
from tcirl_drake.learning.planning import END, value_iteration
from tcirl_drake.task import AssemblyGrid, WorkingStyle
from tcirl_drake.task.style import all_styles

TABLE_2 = {  # task size: (|A|, |S|, |transition map|)
    "2x2": (4, 28, 3136), "2x3": (6, 186, 207576), "2x4": (8, 1016, 8258048),
    "2x5": (10, 5110, 261121000), "4x3": (12, 24564, 7240681152)}


@pytest.mark.parametrize("size", TABLE_2)
def test_mdp_sizes_equal_table_2(size):
    mdp = ConstraintGuidedMDP(AssemblyGrid.parse(size))
    assert (mdp.n_actions, mdp.n_states, mdp.transition_map_size) == TABLE_2[size]
    # The states are exactly the (mask, l) with l filled and the mask not full.
    n = mdp.n
    assert sum(len(mdp.masks_with(k)) * k for k in range(1, n)) == mdp.n_states


def test_successor_and_state_errors():
    mdp = ConstraintGuidedMDP(AssemblyGrid(2, 2))
    assert mdp.state_of([3, 2]) == (0b1100, 2)
    assert mdp.successor(0b1100, 2, 1) == (0b1110, 1)
    with pytest.raises(ValueError, match="already filled"):
        mdp.successor(0b1100, 2, 3)
    with pytest.raises(ValueError, match="placed twice"):
        mdp.state_of([3, 3])


def test_exact_mdp_too_large_is_refused_up_front():
    with pytest.raises(MdpTooLarge, match=r"6x6 grid .* needs about .* GiB"):
        ConstraintGuidedMDP(AssemblyGrid(6, 6)).check_memory()


def _features_of(grid, placed, action):
    mdp = ConstraintGuidedMDP(grid)
    mask, last = mdp.state_of(placed)
    batch = StepBatch.of(grid, np.array([mask]), len(placed))
    f = feature_tensor(GridGeometry(grid), batch)[0]
    i, j = list(batch.last[0]).index(last), list(batch.free[0]).index(action)
    return {name for name, on in zip(FEATURE_NAMES, f[i, j]) if on}


def test_features_of_hand_checked_steps():
    g22, g43 = AssemblyGrid(2, 2), AssemblyGrid(4, 3)
    assert _features_of(g22, [3], 2) == {"continues_row", "leaves_open_col", "touches_filled"}
    assert _features_of(g22, [3], 0) == {"leaves_open_row", "leaves_open_col"}
    # 2 x 2 after 3, 2: the diagonal to 1 *is* the start of the next row at its far end.
    assert _features_of(g22, [3, 2], 1) >= {"row_done_far_end", "row_done_nearest_row"}
    # 4 x 3 after 11, 10, 9: the far end of row 3 is 8, not the diagonal 7.
    assert "row_done_far_end" in _features_of(g43, [11, 10, 9], 8)
    assert "row_done_far_end" not in _features_of(g43, [11, 10, 9], 7)
    assert "row_done_near_end" in _features_of(g43, [11, 10, 9], 6)
    assert "touches_filled" not in _features_of(g43, [11, 10, 9], 5)  # skips a row
    assert "continues_row" in _features_of(g43, [11, 10], 9)


def test_reward_is_the_weighted_feature_sum():
    grid = AssemblyGrid(2, 3)
    mdp, geometry = ConstraintGuidedMDP(grid), GridGeometry(grid)
    w = np.random.default_rng(1).normal(size=N_FEATURES)
    batch = StepBatch.of(grid, mdp.masks_with(3), 3)
    np.testing.assert_allclose(rewards(geometry, [batch], w)[0],
                               feature_tensor(geometry, batch).astype(float) @ w)


def test_irl_gradient_matches_finite_differences():
    grid = AssemblyGrid(2, 3)
    trajectories = [WorkingStyle().placement_order(grid), [5, 2, 4, 1, 3, 0]]
    problem = _TrainingProblem(grid, trajectories)
    w = np.random.default_rng(0).normal(scale=0.5, size=N_FEATURES)
    log_z, expected = problem.sweep(w)
    gradient = problem.empirical - expected
    for k in range(N_FEATURES):
        e = np.zeros(N_FEATURES)
        e[k] = 1e-6
        numeric = (problem.log_likelihood(w + e, problem.sweep(w + e)[0])
                   - problem.log_likelihood(w - e, problem.sweep(w - e)[0])) / 2e-6
        assert numeric == pytest.approx(gradient[k], abs=1e-5)


def test_partition_function_equals_brute_force_enumeration():
    grid = AssemblyGrid(2, 2)
    problem = _TrainingProblem(grid, [[3, 2, 1, 0]])
    w = np.random.default_rng(2).normal(size=N_FEATURES)
    log_z, _ = problem.sweep(w)
    total = 0.0
    for rest in itertools.permutations([0, 1, 2]):
        path, r = [3], 0.0
        for a in rest:
            r += problem._features_of(sum(1 << k for k in path), path[-1], a) @ w
            path.append(a)
        total += np.exp(r)
    assert log_z[0b1000, 3] == pytest.approx(np.log(total))


def test_irl_converges_and_reports_likelihood(paper_logs):
    result = maxent_irl(AssemblyGrid(2, 2), [log.placement_sequence for log in paper_logs])
    assert result.converged and result.gradient_norm < 1e-5
    assert result.n_decisions == 9 and result.log_likelihood < 0
    assert result.mean_step_likelihood > 0.9     # the demonstrated order is by far the likeliest


def test_irl_refuses_demonstrations_without_a_decision():
    with pytest.raises(IrlError, match="no decision"):
        maxent_irl(AssemblyGrid(2, 2), [[3], [2]])


def test_value_iteration_is_the_exact_optimum():
    grid, gamma = AssemblyGrid(2, 3), 0.8
    w = np.random.default_rng(3).normal(size=N_FEATURES)
    vf = value_iteration(ConstraintGuidedMDP(grid), w, gamma)
    problem = _TrainingProblem(grid, [[0, 1]])
    start = [4, 1]
    best = -np.inf
    for rest in itertools.permutations(set(range(6)) - set(start)):
        path, total = list(start), 0.0
        for t, a in enumerate(rest):
            total += gamma ** t * (problem._features_of(sum(1 << k for k in path), path[-1], a) @ w)
            path.append(a)
        best = max(best, total)
    mask, last = ConstraintGuidedMDP(grid).state_of(start)
    assert vf.value[mask, last] == pytest.approx(best)


def test_table_1_prediction_column(paper_logs):
    w = maxent_irl(AssemblyGrid(2, 2), [log.placement_sequence for log in paper_logs]).weights
    vf = value_iteration(ConstraintGuidedMDP(AssemblyGrid(4, 3)), w, 0.9)
    assert vf.rollout([11, 10]) == [9, 8, 7, 6, 5, 4, 3, 2, 1, 0]
    full = list(range(11, -1, -1))
    assert vf.choose_after(full) == END


@pytest.mark.parametrize("style", all_styles(), ids=str)
def test_every_style_taught_on_2x2_carries_to_larger_grids(style):
    demo = AssemblyGrid(2, 2)
    w = maxent_irl(demo, [style.placement_order(demo)] * 3, IrlSettings()).weights
    for size in ("2x3", "2x5", "4x3", "3x3", "4x4", "5x2"):
        grid = AssemblyGrid.parse(size)
        vf = value_iteration(ConstraintGuidedMDP(grid), w, 0.9)
        order = style.placement_order(grid)
        for k in range(2, grid.n):
            assert vf.choose_after(order[:k]) == order[k], (size, order[:k])
