"""The one tip-velocity solver: damped where a pseudo-inverse would race, joints on a limit left out."""

from __future__ import annotations

import numpy as np

from fingers_marl.tip_velocity import (
    JointRange,
    damped_least_squares,
    damped_least_squares_columns,
    exact_or_damped,
)

#: a planar three-joint finger's Jacobian (m per rad) at a bent pose: rows x, y, z of the tip
JACOBIAN_M = np.array([[0.08, 0.05, 0.02], [0.00, 0.00, 0.00], [-0.03, -0.04, -0.02]])
DAMPING_M = 0.01
TIP_VELOCITY_MPS = np.array([0.01, 0.0, -0.005])


def free_joints(**changes: np.ndarray) -> JointRange:
    fields = {"position_rad": np.zeros(3), "lower_rad": -np.ones(3), "upper_rad": np.ones(3),
              "max_velocity_rad_s": np.full(3, 7.0)}
    return JointRange(**{**fields, **changes})


def test_damped_solution_moves_the_tip_nearly_as_asked() -> None:
    qdot = damped_least_squares(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M)
    np.testing.assert_allclose(JACOBIAN_M @ qdot, TIP_VELOCITY_MPS, atol=2e-3)


def test_a_joint_on_its_limit_is_not_driven_past_it() -> None:
    free = damped_least_squares(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M, joints=free_joints())
    at_limit = np.where(free[0] > 0, 1.0, -1.0)  # put joint 0 on the limit it would be driven past
    joints = free_joints(position_rad=np.array([at_limit, 0.0, 0.0]))
    qdot = damped_least_squares(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M, joints=joints)
    assert qdot[0] == 0.0 and np.any(qdot[1:] != 0.0)
    assert not joints.driven_past_limits(qdot).any()


def test_exact_where_the_joints_can_follow_damped_where_they_would_race() -> None:
    qdot = exact_or_damped(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M, free_joints(), margin_rad=1e-3)
    np.testing.assert_array_equal(qdot, np.linalg.pinv(JACOBIAN_M) @ TIP_VELOCITY_MPS)
    slow = free_joints(max_velocity_rad_s=np.full(3, 1e-3))
    np.testing.assert_array_equal(
        exact_or_damped(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M, slow, margin_rad=1e-3),
        damped_least_squares(JACOBIAN_M, TIP_VELOCITY_MPS, DAMPING_M, joints=slow))


def test_the_plain_float_solve_is_the_same_minimiser() -> None:
    """The agents' per-frame solve (3 x 3 through the push-through identity) equals the numpy one up to
    rounding, for fingers of one to seven joints and a Jacobian with a zero row."""
    rng = np.random.default_rng(0)
    for n_joints in (1, 3, 4, 7):
        for _ in range(20):
            jacobian = rng.normal(scale=0.08, size=(3, n_joints))
            jacobian[1] *= rng.integers(0, 2)
            velocity = rng.normal(scale=0.01, size=3)
            np.testing.assert_allclose(
                damped_least_squares_columns(jacobian.T.tolist(), velocity.tolist(), DAMPING_M),
                damped_least_squares(jacobian, velocity, DAMPING_M), rtol=1e-9, atol=1e-15)
