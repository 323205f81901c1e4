"""The fluency figures of a short timeline, computed by hand."""

import pytest

from tcirl_drake.runs.fluency import measure_fluency


def test_fluency_of_a_scripted_timeline():
    # 0.5 s samples from t = 10; the step runs 10 -> 14 (placement at 7), then 14 -> 16 (at 6).
    #  t:       10   10.5 11   11.5 12   12.5 13   13.5 | 14   14.5 15   15.5
    person = [1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 0, 1]
    robot = [0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 0, 0]
    times = [10 + 0.5 * k for k in range(12)]
    fluency = measure_fluency(times, person, robot, [(14.0, 7), (16.0, 6), (9.0, 99)], 10.0)
    first, second = fluency.steps
    assert (first.location, first.cycle_s) == (7, 4.0)
    assert first.person_idle_s == pytest.approx(1.5)       # 11, 11.5, 12
    assert first.robot_idle_s == pytest.approx(2.0)        # 10, 12, 12.5, 13
    assert first.concurrent_s == pytest.approx(1.0)        # 10.5, 13.5
    assert first.functional_delay_s == pytest.approx(1.0)  # 11, 11.5: idle while the robot works
    assert (second.location, second.cycle_s) == (6, 2.0)
    assert (second.person_idle_s, second.robot_idle_s, second.concurrent_s,
            second.functional_delay_s) == pytest.approx((1.0, 1.0, 0.5, 0.5))
    total = fluency.total
    assert (total.cycle_s, total.functional_delay_s) == pytest.approx((6.0, 1.5))
    assert total.shares()["person_idle"] == pytest.approx(2.5 / 6.0)
    assert fluency.waiting == ((11.0, 12.0), (14.5, 15.0))
    assert fluency.as_json()["total"]["placements"] == 2
    assert "3.0 s a placement" in fluency.text()[0]


def test_the_lower_bound_of_each_step_and_the_ratio_to_it():
    from tcirl_drake.runs.fluency import lower_bound_s
    assert lower_bound_s(6.1, (4.0, 9.5)) == 9.5      # the slower arm's lane
    assert lower_bound_s(6.1, (4.0, 5.0)) == 6.1      # the person's own time
    assert lower_bound_s(6.1) == 6.1                  # nothing planned: the person's
    # planned 2 s before the step began (fetched ahead): those 2 s were the step before's
    assert lower_bound_s(6.1, (4.0, 9.5), early_s=2.0) == 7.5
    assert lower_bound_s(6.1, (4.0, 9.5), early_s=12.0) == 6.1
    person, robot = [1, 0, 1, 1], [0, 1, 1, 0]
    fluency = measure_fluency([0.0, 1.0, 2.0, 3.0], person, robot, [(2.0, 5), (4.0, 4)], 0.0)
    bounded = fluency.with_bounds([1.5, 1.7])
    assert [k.bound_s for k in bounded.steps] == [1.5, 1.7]
    assert bounded.total.bound_s == pytest.approx(3.2)
    assert "cycle / bound = 1.25" in bounded.text()[-1]        # 4 s against 3.2 s
    assert bounded.as_json()["total"]["bound_s"] == pytest.approx(3.2)
    assert fluency.total.bound_s is None and "bound" not in " ".join(fluency.text())


def test_how_each_step_was_delivered_is_printed_beside_its_figures():
    """Each step carries how the robot brought its objects; the report prints it per
    step, and a step the person fetched for (none planned) is left out."""
    person, robot = [1, 0, 1, 1], [0, 1, 1, 0]
    fluency = measure_fluency([0.0, 1.0, 2.0, 3.0], person, robot, [(2.0, 5), (4.0, 4)], 0.0)
    bounded = fluency.with_bounds([1.5, 1.7], ["both arms at once", None])
    assert bounded.text()[-1] == ("  delivery (per step: how the robot brought the part and "
                                  "fastener): 5: both arms at once")
    assert [k["delivery"] for k in bounded.as_json()["steps"]] == ["both arms at once", None]
    assert not any("delivery" in line for line in fluency.with_bounds([1.5, 1.7]).text())
