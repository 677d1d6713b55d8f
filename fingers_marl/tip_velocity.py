"""Tip velocity to joint velocities: the one solver over a finger's linear tip Jacobian.

The world (PyBullet's Jacobian), the scene builders' closing, the data collection and the finger
agents (each its own kinematic model, :mod:`fingers_marl.agents.kinematics`) bring their own Jacobian
and share this solve, so they map a tip motion to the joints alike. Pure numpy: no simulator.

Damped least squares because a plain pseudo-inverse asks for racing joints near a singular pose or
once a joint is left out: a planar finger whose sideways joint sits on its limit asks tens of
thousands of rad/s for a 10 mm/s tip motion; the damping turns that into a slower motion the joints
can follow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class JointRange:
    """Where a finger's actuated joints stand (their set-points) and how far and fast they may move."""

    position_rad: np.ndarray
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_velocity_rad_s: np.ndarray

    def driven_past_limits(self, qdot_rad_s: np.ndarray, margin_rad: float = 0.0) -> np.ndarray:
        """Which joints ``qdot_rad_s`` would drive past a limit they sit on (or within ``margin_rad`` of)."""
        q = self.position_rad
        return (((q <= self.lower_rad + margin_rad) & (qdot_rad_s < 0))
                | ((q >= self.upper_rad - margin_rad) & (qdot_rad_s > 0)))


def damped_least_squares(jacobian_m: np.ndarray, tip_velocity_mps: np.ndarray, damping_m: float, *,
                         weight: np.ndarray | None = None, joints: JointRange | None = None) -> np.ndarray:
    """Joint velocities (rad/s) minimising |J qdot - v|^2_W + damping^2 |qdot|^2.

    ``weight`` (3x3, default identity) says which tip directions matter most; with ``joints`` a joint
    the solution would drive past a limit it sits on is left out and the rest solved again, so a
    finger on a limit moves the joints that can move instead of pressing that one on.
    """
    n = jacobian_m.shape[1]
    damping = damping_m ** 2 * np.eye(n)
    weight = np.eye(3) if weight is None else weight
    free = np.ones(n, dtype=bool)
    while True:
        jacobian = jacobian_m * free
        qdot = np.linalg.solve(jacobian.T @ weight @ jacobian + damping,
                               jacobian.T @ weight @ tip_velocity_mps)
        if joints is None:
            return qdot
        blocked = free & joints.driven_past_limits(qdot)
        if not blocked.any():
            return qdot
        free &= ~blocked


def damped_least_squares_columns(columns_m: Sequence[Sequence[float]], tip_velocity_mps: Sequence[float],
                                 damping_m: float) -> list[float]:
    """:func:`damped_least_squares` unweighted and with every joint free, in plain floats: the
    Jacobian as its columns (one (x, y, z) per joint), the joint velocities as a list.

    The finger agents' per-frame solve (1 kHz on the BioTac SP), where numpy's per-call cost on a
    3 x n system is most of the time. It solves the same minimiser through the 3 x 3 system
    ``qdot = J^T (J J^T + damping^2 I)^-1 v`` (the push-through identity; ``J J^T + damping^2 I`` is
    symmetric positive definite for any damping > 0, so a Cholesky factorisation solves it stably);
    the result equals :func:`damped_least_squares`'s up to floating-point rounding.
    """
    d2 = damping_m * damping_m
    xx = xy = xz = yy = yz = zz = 0.0
    for cx, cy, cz in columns_m:
        xx += cx * cx
        xy += cx * cy
        xz += cx * cz
        yy += cy * cy
        yz += cy * cz
        zz += cz * cz
    # Cholesky L L^T of [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]] + d2 I, then two triangular solves
    l11 = math.sqrt(xx + d2)
    l21, l31 = xy / l11, xz / l11
    l22 = math.sqrt(yy + d2 - l21 * l21)
    l32 = (yz - l31 * l21) / l22
    l33 = math.sqrt(zz + d2 - l31 * l31 - l32 * l32)
    vx, vy, vz = tip_velocity_mps
    w1 = vx / l11
    w2 = (vy - l21 * w1) / l22
    w3 = (vz - l31 * w1 - l32 * w2) / l33
    y3 = w3 / l33
    y2 = (w2 - l32 * y3) / l22
    y1 = (w1 - l21 * y2 - l31 * y3) / l11
    return [cx * y1 + cy * y2 + cz * y3 for cx, cy, cz in columns_m]


def exact_or_damped(jacobian_m: np.ndarray, tip_velocity_mps: np.ndarray, damping_m: float,
                    joints: JointRange, margin_rad: float) -> np.ndarray:
    """The exact pseudo-inverse while the joints can follow it (none driven past a limit it sits on,
    within ``margin_rad``, none above its speed limit), else :func:`damped_least_squares` over the
    joints left free: exact where it is harmless, damped where it would race."""
    qdot = np.linalg.pinv(jacobian_m) @ tip_velocity_mps
    if joints.driven_past_limits(qdot, margin_rad).any() or np.any(np.abs(qdot) > joints.max_velocity_rad_s):
        return damped_least_squares(jacobian_m, tip_velocity_mps, damping_m, joints=joints)
    return qdot
