"""The node's step grid (shell.step_clock), without rclpy: steps fall on the grid, overruns are
dropped and counted, the grid starts at the first clock."""
import pytest

from terrain_deform.shell.step_clock import StepClock

DT = 0.01


def _run(clock, now):
    due = clock.due(now)
    for _ in due:
        clock.taken()
    return due


def test_no_grid_before_the_first_clock_then_one_step_at_a_time():
    clock = StepClock(DT, max_catch_up=15, rtf_window_steps=10)
    assert clock.due(0.0) == []  # use_sim_time before the first /clock
    assert _run(clock, 5.0) == [pytest.approx(5.0)]  # the grid starts here: one step, not 500
    assert _run(clock, 5.004) == []
    assert _run(clock, 5.0101) == [pytest.approx(5.01)]
    assert _run(clock, 5.035) == [pytest.approx(5.02), pytest.approx(5.03)]
    assert clock.overruns == 0


def test_a_stall_is_caught_up_to_the_limit_and_the_rest_dropped():
    clock = StepClock(DT, max_catch_up=15, rtf_window_steps=10)
    _run(clock, 1.0)
    due = _run(clock, 1.5)  # 50 steps due
    assert len(due) == 15 and clock.overruns == 35
    assert due[-1] == pytest.approx(1.5) and due[0] == pytest.approx(1.36)
    assert _run(clock, 1.5) == []  # dropped, never queued


def test_a_step_left_untaken_stays_due_and_a_clock_jumping_back_restarts_the_grid():
    clock = StepClock(DT, max_catch_up=15, rtf_window_steps=10)
    _run(clock, 2.0)
    assert clock.due(2.02) == [pytest.approx(2.01), pytest.approx(2.02)]
    clock.taken()  # lockstep took one and waits for a pose
    assert clock.due(2.02) == [pytest.approx(2.02)]
    assert _run(clock, 0.5) == [pytest.approx(0.5)]  # /clock went back (a bag restarted)


def test_the_real_time_factor_is_simulated_over_clock_time():
    clock = StepClock(DT, max_catch_up=15, rtf_window_steps=3)
    assert clock.real_time_factor == 0.0
    for k in range(5):
        clock.sample(10.0 + k, 0.5 * k)
    assert clock.real_time_factor == pytest.approx(0.5)
    clock.restart()
    assert clock.real_time_factor == 0.0
