"""Scripted human policies: deterministic from their generator, bounded, shaped as documented."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.humans import (
    DISTURBANCE_PROFILES,
    HUMAN_HAND_MAX_FORCE_N,
    HUMAN_HAND_MAX_TORQUE_NM,
    DisturbancePolicy,
    HumanFingerParameters,
    HumanFingerPolicy,
)
from fingers_marl.errors import FingersMarlError

DT = 0.01


def _run(policy, steps: int) -> np.ndarray:
    wrench = np.zeros(6)
    out = []
    for k in range(steps):
        wrench = policy(np.concatenate(([k * DT], wrench)))
        out.append(wrench)
    return np.array(out)


@pytest.mark.parametrize("profile", sorted(DISTURBANCE_PROFILES))
def test_disturbances_are_reproducible_bounded_and_float32(profile):
    a = _run(DisturbancePolicy(profile, 1.0, DT, np.random.default_rng(3)), 300)
    b = _run(DisturbancePolicy(profile, 1.0, DT, np.random.default_rng(3)), 300)
    assert a.dtype == np.float32 and a.tobytes() == b.tobytes()
    assert np.all(np.abs(a[:, :3]) <= HUMAN_HAND_MAX_FORCE_N)
    assert np.all(np.abs(a[:, 3:]) <= HUMAN_HAND_MAX_TORQUE_NM)
    if profile == "none":
        assert not a.any()
    else:
        assert a.any()
        c = _run(DisturbancePolicy(profile, 1.0, DT, np.random.default_rng(4)), 300)
        assert a.tobytes() != c.tobytes()


def test_push_ramps_up_holds_and_lets_go():
    policy = DisturbancePolicy("push", 2.0, DT, np.random.default_rng(0))
    force = np.linalg.norm(_run(policy, 150)[:, :3], axis=1)
    profile = DISTURBANCE_PROFILES["push"]
    onset = policy._onset
    assert force[int(onset / DT) - 1] == 0.0
    peak = force.max()
    assert 0.5 * profile.force_ratio * 2.0 <= peak <= profile.force_ratio * 2.0 + 1e-6
    held = force[int((onset + profile.ramp_s) / DT) + 1:int((onset + profile.ramp_s + profile.hold_s) / DT)]
    np.testing.assert_allclose(held, peak, rtol=1e-5)
    assert force[-1] == 0.0


def test_pulses_are_short_taps():
    wrenches = _run(DisturbancePolicy("pulse", 1.0, DT, np.random.default_rng(1)), 500)
    force = np.linalg.norm(wrenches[:, :3], axis=1)
    on = force > 0
    starts = np.flatnonzero(on[1:] & ~on[:-1]) + 1
    assert len(starts) >= 3  # about 2 taps per second over 5 s
    lengths = [np.argmin(on[s:]) for s in starts if not on[s:].all()]
    assert max(lengths) <= round(DISTURBANCE_PROFILES["pulse"].pulse_s / DT) + 1


def test_human_finger_presses_its_base_force_and_follows_the_load_after_its_reflex_delay():
    params = HumanFingerParameters(tremor_std_n=0.0)
    policy = HumanFingerPolicy(1.0, 0.5, DT, np.random.default_rng(0), params)
    assert policy(np.array([1.0, 0.0]))[0] == pytest.approx(1.0)
    delay = round(params.reflex_delay_s / DT)
    forces = [policy(np.array([1.0, 2.0]))[0] for _ in range(delay + 2)]
    assert forces[delay - 2] == pytest.approx(1.0)  # the load has not reached the reflex yet
    assert forces[-1] == pytest.approx((1 + params.safety_margin) * 2.0 / 0.5)  # 1.25 x 4 N
    capped = HumanFingerPolicy(1.0, 0.01, DT, np.random.default_rng(0), params)
    for _ in range(delay + 2):
        f = capped(np.array([1.0, 5.0]))[0]
    assert f == params.max_force_n


def test_human_finger_tremor_is_seeded():
    def run(seed):
        policy = HumanFingerPolicy(1.0, 0.5, DT, np.random.default_rng(seed))
        return [float(policy(np.zeros(2))[0]) for _ in range(50)]

    assert run(2) == run(2) and run(2) != run(3)


def test_bad_policy_arguments_raise():
    with pytest.raises(FingersMarlError, match="shove"):
        DisturbancePolicy("shove", 1.0, DT, np.random.default_rng(0))
    with pytest.raises(FingersMarlError, match="weight_n"):
        DisturbancePolicy("push", -1.0, DT, np.random.default_rng(0))
    with pytest.raises(FingersMarlError, match="base_force_n"):
        HumanFingerPolicy(0.0, 0.5, DT, np.random.default_rng(0))
