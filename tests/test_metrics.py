"""The trial metrics on traces whose answers are known by construction."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.metrics import (
    MetricSettings,
    indentation_m,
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
    np.testing.assert_allclose(settled_margin(forces, least, 50), [1.8, 1.8])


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
