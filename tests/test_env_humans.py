"""Scripted human agents: schedules drawn from their generator, recorded, played, bounded; the human
finger's drawn margin and reflex; the disturbances matter to a still hand."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.humans import (
    DISTURBANCE_PROFILES,
    HUMAN_HAND_MAX_FORCE_N,
    HUMAN_HAND_MAX_TORQUE_NM,
    HUMAN_REFLEX_DELAY_RANGE_S,
    HUMAN_SAFETY_MARGIN_RANGE,
    DisturbancePolicy,
    HumanFingerParameters,
    HumanFingerPolicy,
)
from fingers_marl.config import EnvConfig
from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import FingersEnv
from fingers_marl.scenes.builders import grip_axis
from fingers_marl.scenes.grasps import plan_grasp

DT = 0.01
HORIZON_S = 3.0
#: a grip axis that is no world axis, to tell a twist about it from one about x, y or z
AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
DOWN = np.array([0.0, 0.0, -1.0])
PROFILES = sorted(DISTURBANCE_PROFILES)
ACTIVE = [p for p in PROFILES if p != "none"]
LIMITS = np.array([HUMAN_HAND_MAX_FORCE_N] * 3 + [HUMAN_HAND_MAX_TORQUE_NM] * 3)


def _policy(profile: str, seed: int, horizon_s: float = HORIZON_S) -> DisturbancePolicy:
    return DisturbancePolicy(profile, DT, np.random.default_rng(seed), horizon_s=horizon_s, grip_axis=AXIS,
                             gravity_direction=DOWN)


def _play(policy: DisturbancePolicy, steps: int = int(HORIZON_S / DT)) -> tuple[np.ndarray, np.ndarray]:
    """Times and the policy's wrenches, fed its own observation [time_s, last wrench]."""
    wrench = np.zeros(6, np.float32)
    times, out = np.arange(steps) * DT, []
    for t in times:
        wrench = policy(np.concatenate(([t], wrench)))
        out.append(wrench)
    return times, np.array(out)


def _from_records(records: list[dict], t: float) -> np.ndarray:
    """The wrench at ``t`` from the recorded schedule alone (trapezoids summed, clipped)."""
    total = np.zeros(6)
    for e in records:
        if e["start_s"] < t < e["end_s"]:
            rise = (t - e["start_s"]) / e["ramp_s"] if e["ramp_s"] > 0 else 1.0
            fall = (e["end_s"] - t) / e["ramp_s"] if e["ramp_s"] > 0 else 1.0
            total += min(rise, fall, 1.0) * np.array(e["force_n"] + e["torque_nm"])
    return np.clip(total, -LIMITS, LIMITS)


def _records(policy: DisturbancePolicy) -> list[dict]:
    return [e.as_dict() for e in policy.schedule()]


@pytest.mark.parametrize("profile", PROFILES)
def test_each_profile_plays_its_recorded_schedule_within_the_action_bounds(profile):
    policy = _policy(profile, 3)
    records = _records(policy)
    times, wrenches = _play(policy)
    assert wrenches.dtype == np.float32
    expected = np.array([_from_records(records, t) for t in times], dtype=np.float32)
    np.testing.assert_array_equal(wrenches, expected)
    assert np.all(np.abs(wrenches) <= LIMITS.astype(np.float32))
    if profile == "none":
        assert records == [] and not wrenches.any()
    else:
        assert records and wrenches.any()
        assert all(0 < e["start_s"] < e["end_s"] and e["start_s"] < HORIZON_S for e in records)


@pytest.mark.parametrize("profile", ACTIVE)
def test_schedules_are_deterministic_per_seed_and_differ_across_seeds(profile):
    assert _records(_policy(profile, 5)) == _records(_policy(profile, 5))
    assert _records(_policy(profile, 5)) != _records(_policy(profile, 6))
    # drawn in time order: a longer episode extends a shorter one's schedule
    short, long = _records(_policy(profile, 5, 1.5)), _records(_policy(profile, 5, HORIZON_S))
    assert long[:len(short) - 1] == short[:-1]


@pytest.mark.parametrize("profile", ["tap", "push", "pull"])
def test_forces_are_in_newtons_from_the_profile_not_from_the_object(profile):
    pr = DISTURBANCE_PROFILES[profile]
    low, high = pr.magnitude_range
    for seed in range(5):
        for e in _records(_policy(profile, seed)):
            magnitude = np.linalg.norm(e["force_n"])
            assert low * pr.force_n - 1e-9 <= magnitude <= high * pr.force_n + 1e-9
            assert e["torque_nm"] == [0.0, 0.0, 0.0]


def test_pull_adds_load_along_gravity():
    for seed in range(5):
        (event,) = _policy("pull", seed).schedule()
        force = np.array(event.force_n)
        assert force @ DOWN == pytest.approx(np.linalg.norm(force)) and force @ DOWN > 0
        assert event.torque_nm == (0.0, 0.0, 0.0)


def test_twist_is_a_pure_torque_about_the_grip_axis_in_either_sense():
    senses = set()
    for seed in range(8):
        (event,) = _policy("twist", seed).schedule()
        torque = np.array(event.torque_nm)
        assert event.force_n == (0.0, 0.0, 0.0)
        assert abs(torque @ AXIS) == pytest.approx(np.linalg.norm(torque)) and np.linalg.norm(torque) > 0
        senses.add(bool(torque @ AXIS > 0))
    assert senses == {True, False}


@pytest.mark.parametrize("profile", ["push", "pull", "twist"])
def test_sustained_profiles_ramp_hold_and_release(profile):
    pr = DISTURBANCE_PROFILES[profile]
    policy = _policy(profile, 0)
    (event,) = policy.schedule()
    assert event.ramp_s == pr.ramp_s
    assert event.end_s - event.start_s == pytest.approx(2 * pr.ramp_s + pr.hold_s)
    peak = np.linalg.norm(event.wrench())
    size = [np.linalg.norm(policy.wrench_at(t)) for t in (event.start_s - DT, event.start_s + pr.ramp_s / 2,
                                                          event.start_s + pr.ramp_s + pr.hold_s / 2,
                                                          event.end_s + DT)]
    assert size == pytest.approx([0.0, peak / 2, peak, 0.0])


def test_taps_are_short_and_apart():
    pr = DISTURBANCE_PROFILES["tap"]
    events = _policy("tap", 1, 10.0).schedule()
    assert len(events) >= 10  # about rate_hz per second
    assert all(e.end_s - e.start_s == pytest.approx(pr.tap_s) for e in events)
    assert all(b.start_s >= a.end_s for a, b in zip(events, events[1:], strict=False))


def test_random_is_the_linear_interpolation_of_its_knots():
    pr = DISTURBANCE_PROFILES["random"]
    policy = _policy("random", 2)
    events = policy.schedule()
    knots = [(e.start_s + e.end_s) / 2 for e in events]
    np.testing.assert_allclose(np.diff(knots), pr.knot_s)
    for a, b in zip(events[:5], events[1:6], strict=True):
        ta, tb = (a.start_s + a.end_s) / 2, (b.start_s + b.end_s) / 2
        np.testing.assert_allclose(policy.wrench_at(ta), a.wrench(), atol=1e-12)
        np.testing.assert_allclose(policy.wrench_at((ta + tb) / 2), (a.wrench() + b.wrench()) / 2, atol=1e-12)


def test_an_unknown_profile_is_refused_with_the_allowed_names():
    with pytest.raises(FingersMarlError, match="stampede.*tap.*twist"):
        EnvConfig(human="stampede")
    with pytest.raises(FingersMarlError, match="pulse"):
        EnvConfig(human="pulse")  # one name per thing: the taps are "tap"
    with pytest.raises(FingersMarlError, match="shove"):
        DisturbancePolicy("shove", DT, np.random.default_rng(0), horizon_s=1.0)
    with pytest.raises(FingersMarlError, match="grip_axis"):
        DisturbancePolicy("twist", DT, np.random.default_rng(0), horizon_s=1.0, grip_axis=np.zeros(3))


def test_the_grip_axis_is_the_pads_common_normal():
    np.testing.assert_allclose(grip_axis([np.array([0.0, 1.0, 0.0])]), [0.0, 1.0, 0.0])
    plan = plan_grasp("allegro", ("index", "thumb"), "can")
    axis = grip_axis(list(plan.approach_directions.values()))
    points = list(plan.contact_points_m.values())
    through = (points[1] - points[0]) / np.linalg.norm(points[1] - points[0])
    assert abs(axis @ through) > 0.9  # two opposing fingers: the line through their contacts


# -- the human finger ----------------------------------------------------------------------------
def _finger(seed: int = 0, **params) -> HumanFingerPolicy:
    return HumanFingerPolicy(1.0, 0.5, DT, np.random.default_rng(seed),
                             HumanFingerParameters(tremor_std_n=0.0, **params))


def test_the_human_fingers_margin_and_reflex_are_drawn_per_trial_in_range():
    drawn = [_finger(seed).drawn() for seed in range(20)]
    margins = [d["safety_margin"] for d in drawn]
    delays = [d["reflex_delay_s"] for d in drawn]
    assert all(HUMAN_SAFETY_MARGIN_RANGE[0] <= m <= HUMAN_SAFETY_MARGIN_RANGE[1] for m in margins)
    assert all(HUMAN_REFLEX_DELAY_RANGE_S[0] <= d <= HUMAN_REFLEX_DELAY_RANGE_S[1] for d in delays)
    assert len(set(margins)) == len(margins) and len(set(delays)) == len(delays)
    assert all(d["reflex_delay_steps"] == round(d["reflex_delay_s"] / DT) for d in drawn)
    assert _finger(3).drawn() == _finger(3).drawn()


def test_the_human_finger_follows_the_load_with_its_drawn_margin_after_its_delay():
    policy = _finger(1)
    margin, delay = policy.safety_margin, policy.reflex_delay_steps
    forces = [policy(np.array([1.0, 2.0, 0.0]))[0] for _ in range(delay + 2)]
    assert forces[delay - 1] == pytest.approx(1.0)  # the load has not reached the reflex yet
    assert forces[delay] == pytest.approx((1 + margin) * 2.0 / 0.5, rel=1e-6)
    capped = HumanFingerPolicy(1.0, 0.01, DT, np.random.default_rng(0),
                               HumanFingerParameters(tremor_std_n=0.0))
    for _ in range(delay + 2):
        f = capped(np.array([1.0, 5.0, 0.0]))[0]
    assert f == HumanFingerParameters().max_force_n


def test_the_human_finger_presses_harder_after_its_own_slip_with_its_drawn_delay():
    policy = _finger(2)
    params, delay = policy.params, policy.reflex_delay_steps
    still, slipping = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 10 * params.slip_speed_threshold_mps])
    forces = [policy(slipping)[0]] + [policy(still)[0] for _ in range(delay + 5)]
    step = params.slip_force_rate_n_per_s * DT
    assert forces[:delay] == pytest.approx([1.0] * delay)  # the slip has not reached the reflex yet
    assert forces[delay:] == pytest.approx([1.0 + step] * 6)  # then one step's raise, and it stays
    below = _finger(2)
    assert [below(np.array([1.0, 0.0, 0.5 * params.slip_speed_threshold_mps]))[0]
            for _ in range(delay + 3)] == pytest.approx([1.0] * (delay + 3))


def test_human_finger_tremor_is_seeded():
    def run(seed):
        policy = HumanFingerPolicy(1.0, 0.5, DT, np.random.default_rng(seed))
        return [float(policy(np.zeros(3))[0]) for _ in range(50)]

    assert run(2) == run(2) and run(2) != run(3)


def test_bad_policy_arguments_raise():
    with pytest.raises(FingersMarlError, match="horizon_s"):
        DisturbancePolicy("push", DT, np.random.default_rng(0), horizon_s=-1.0)
    with pytest.raises(FingersMarlError, match="base_force_n"):
        HumanFingerPolicy(0.0, 0.5, DT, np.random.default_rng(0))
    with pytest.raises(FingersMarlError, match="safety_margin_range"):
        HumanFingerParameters(safety_margin_range=(0.4, 0.1))


# -- in the env ----------------------------------------------------------------------------------
def _still(env: FingersEnv) -> dict:
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.finger_agents}


def test_the_hands_schedule_and_the_fingers_draws_are_in_the_reset_infos_and_played():
    env = FingersEnv(task="joint_hold", hand="pa10", object="box", human="random", max_cycles=40,
                     humans="agents")
    _, infos = env.reset(seed=4)
    finger, hand = infos["human_0"], infos["human_1"]
    assert HUMAN_SAFETY_MARGIN_RANGE[0] <= finger["safety_margin"] <= HUMAN_SAFETY_MARGIN_RANGE[1]
    assert HUMAN_REFLEX_DELAY_RANGE_S[0] <= finger["reflex_delay_s"] <= HUMAN_REFLEX_DELAY_RANGE_S[1]
    schedule = hand["schedule"]
    assert schedule and schedule == _records(env.task.humans[1].policy)
    assert env.observation_space("human_0").shape == (3,)  # normal, tangential, slip speed
    while env.agents:
        time_s = env.task.time_s
        _, _, _, _, step_infos = env.step(_still(env))
        np.testing.assert_allclose(step_infos["human_1"]["applied_wrench"], _from_records(schedule, time_s),
                                   atol=1e-6)
        assert "schedule" not in step_infos["human_1"]
    _, again = env.reset(seed=4)
    assert again["human_1"]["schedule"] == schedule  # the same seed draws the same episode
    assert again["human_0"]["safety_margin"] == finger["safety_margin"]
    env.close()


#: a fast scene that a still hand holds undisturbed (the Allegro pin of the box) and the seed whose
#: default tap and push drop it (docs/results.md, "Disturbance calibration")
DROP_SCENE = {"task": "pin", "hand": "allegro", "object": "box"}
DROP_SEED = 1


def _still_run(profile: str) -> bool:
    env = FingersEnv(**DROP_SCENE, human=profile, max_cycles=300)
    env.reset(seed=DROP_SEED)
    while env.agents:
        _, _, terminations, _, _ = env.step(_still(env))
    env.close()
    return any(terminations.values())


@pytest.mark.slow
def test_the_default_tap_and_push_drop_what_a_still_hand_holds_undisturbed():
    assert not _still_run("none")
    assert _still_run("tap") and _still_run("push")
