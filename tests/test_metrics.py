"""The trial metrics on traces whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.metrics import (
    HoldingCapacity,
    MetricSettings,
    failure_mode,
    finger_least_holding_force_n,
    indentation_m,
    least_holding_force_n,
    reaction_latency_s,
    settled_margin,
    settling_after,
    slip_distance_m,
    slip_onsets,
)

DT_S = 0.01


def test_slip_distance_integrates_the_sliding_speed():
    speed = np.zeros((100, 2))
    speed[10:20, 0] = 0.002  # 2 mm/s for 0.1 s: 0.2 mm
    np.testing.assert_allclose(slip_distance_m(speed, DT_S), [2e-4, 0.0])


def test_the_settled_margin_uses_the_load_at_each_step():
    forces = np.full((50, 2), 2.0)
    least = np.full(50, 1.0)
    least[-10:] = 2.0  # a pull doubles the least holding force at the end
    np.testing.assert_allclose(settled_margin(forces, least, 10), [1.0, 1.0])
    np.testing.assert_allclose(settled_margin(forces, least, 50), [2.0 / 1.2] * 2)  # 40 steps at 1, 10 at 2


def test_settling_time_and_overshoot_after_a_disturbance():
    time_s = np.arange(200) * DT_S
    forces = np.ones((200, 1))
    forces[50:60, 0] = 3.0  # pressed during the event (0.5 .. 0.6 s): overshoot 2
    forces[60:80, 0] = 1.5  # then back down; settles to 1.2 from 0.8 s on
    forces[80:, 0] = 1.2
    (event,) = settling_after(forces, time_s, [(0.5, 0.6)])
    assert event["settling_s"][0] == pytest.approx(0.79 - 0.6)
    assert event["overshoot"][0] == pytest.approx(3.0 / 1.2 - 1.0)


def test_no_disturbance_has_no_settling():
    assert settling_after(np.ones((10, 2)), np.arange(10) * DT_S, []) == []


def test_slip_onsets_merge_a_slip_that_resumes_within_the_quiet_time():
    slip = np.zeros((30, 1), dtype=bool)
    slip[[3, 4, 6, 20], 0] = True  # 6 resumes 2 steps after 4 (quiet 1 step at 10 ms frames: new)
    assert slip_onsets(slip, DT_S) == [[3, 6, 20]]
    assert slip_onsets(slip, DT_S, MetricSettings(slip_quiet_s=0.05)) == [[3, 20]]


def test_reaction_latency_is_from_the_slips_onset_to_the_first_force_rise():
    slip = np.zeros((60, 2), dtype=bool)
    slip[10, :] = True
    forces = np.ones((60, 2))
    forces[17:, 0] = 1.2  # the first finger presses 70 ms after the onset
    latency = reaction_latency_s(slip, forces, DT_S)
    assert latency[0] == [pytest.approx(0.07)] and latency[1] == []  # the second never reacted


def test_indentation_is_force_over_stiffness_and_none_on_rigid_objects():
    forces = np.array([[0.3, 1.5], [0.6, 0.9]])
    np.testing.assert_allclose(indentation_m(forces, 300.0), [0.002, 0.005])
    assert indentation_m(forces, None) is None


def test_a_trace_of_the_wrong_shape_is_refused_by_name():
    with pytest.raises(FingersMarlError, match="normal_force_n has shape"):
        settled_margin(np.ones(5), np.ones(5), 2)


def test_the_least_holding_force_counts_the_load_across_the_grip_and_the_twist():
    capacity = HoldingCapacity(weight_n=np.array([0.0, 0.0, -1.0]), grip_axis=np.array([1.0, 0.0, 0.0]),
                               friction_sum=2.0, spinning_sum_m=0.01)
    wrench = np.array([[0.0] * 6,                              # the weight alone: 1 N / 2
                       [5.0, 0.0, 0.0, 0.0, 0.0, 0.0],         # a squeeze along the axis: no friction
                       [0.0, 3.0, -3.0, 0.0, 0.0, 0.0],        # across: |(0, 3, -4)| = 5 N
                       [0.0, 0.0, 0.0, 0.03, 1.0, 0.0]])       # a twist of 0.03 N m about the axis
    np.testing.assert_allclose(least_holding_force_n(wrench, capacity), [0.5, 0.5, 2.5, 3.0])
    with pytest.raises(FingersMarlError, match="friction_sum=0.0"):
        HoldingCapacity(np.zeros(3), None, 0.0, 0.01)


def test_each_finger_is_held_to_its_part_of_the_balanced_grip():
    """A thumb against two fingers presses twice as hard as either in any grip that balances: its
    least force is twice theirs, and the three together carry the equal shares' friction."""
    shares = np.array([1.5, 0.75, 0.75])  # weights 2, 1, 1 at equal friction: sum 3, as equal shares
    capacity = HoldingCapacity(weight_n=np.array([0.0, 0.0, -3.0]), grip_axis=np.array([1.0, 0.0, 0.0]),
                               friction_sum=1.5, spinning_sum_m=0.01, force_shares=shares)
    least = finger_least_holding_force_n(np.zeros((2, 6)), capacity, 3)
    np.testing.assert_allclose(least, [[3.0, 1.5, 1.5]] * 2)
    equal = HoldingCapacity(np.array([0.0, 0.0, -3.0]), None, 1.5, 0.01)
    np.testing.assert_allclose(finger_least_holding_force_n(np.zeros((1, 6)), equal, 3), [[2.0] * 3])
    with pytest.raises(FingersMarlError, match="3 entries for 2 fingers"):
        finger_least_holding_force_n(np.zeros((1, 6)), capacity, 2)
    with pytest.raises(FingersMarlError, match="force_shares"):
        HoldingCapacity(np.zeros(3), None, 1.0, 0.01, force_shares=np.array([1.0, 0.0]))


@pytest.mark.parametrize(("moved_m", "turn_rad", "mode"), [
    ((0.0, 0.0, -0.01), 0.0, "let_go"),         # within the drop distance: the fingers let go
    ((0.0, 0.0, -0.05), 0.1, "slide"),          # down along gravity
    ((0.05, 0.0, -0.02), 0.1, "pushed_out"),    # mostly across gravity
    ((0.03, 0.0, 0.0), 1.0, "pivot"),           # the surface turned 4 cm, the centre moved 3
])
def test_a_lost_object_is_told_apart_by_how_it_moved(moved_m, turn_rad, mode):
    assert failure_mode(np.array(moved_m), turn_rad, turning_radius_m=0.04,
                        gravity_direction=np.array([0.0, 0.0, -1.0]), drop_distance_m=0.02) == mode
