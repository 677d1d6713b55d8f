"""A finger's own forward kinematics, from its spec and its own joint angles only.

A finger agent may know its own finger (a robot knows its links), but nothing of the object or the
other fingers: so the control law maps a tip-frame direction (the contact normal it estimates from
its sensor) to its own joint velocities with this module, never with the simulator.

The chain runs every frame of every finger's law (1 kHz on the BioTac SP) on 3 x 3 rotations and
3-vectors, where numpy spends far more on each call than on its arithmetic: so it runs on plain
floats (a rotation a row-major 9-tuple), each joint's constant parts computed once here. The
results equal a numpy chain's up to floating-point rounding (numpy's BLAS sums a product in its own
order, with fused multiply-adds where the CPU has them; here every sum runs left to right).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import FingerSpec, origin_transform
from fingers_marl.tip_velocity import damped_least_squares_columns

Matrix = tuple[float, float, float, float, float, float, float, float, float]  # row-major 3 x 3
Vector = tuple[float, float, float]


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    """K with K v = axis x v, so a turn by a about the unit axis is I + sin(a) K + (1 - cos(a)) K^2."""
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _floats(array: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in np.ravel(array))


def mat_vec(m: Matrix, v: Sequence[float]) -> Vector:
    """m v."""
    x, y, z = v
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z, m[6] * x + m[7] * y + m[8] * z)


def mat_mat(a: Matrix, b: Matrix) -> Matrix:
    """a b."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


Turn = Callable[[float, float], Matrix]  # (sin a, 1 - cos a) -> a joint's rotation at angle a


def _dense_turn(a: Matrix, ak: Matrix, ak2: Matrix) -> Turn:
    """A joint's rotation A + sin(a) A K + (1 - cos(a)) A K^2, entry by entry."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    k0, k1, k2, k3, k4, k5, k6, k7, k8 = ak
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = ak2

    def turn(s: float, c: float) -> Matrix:
        return (a0 + s * k0 + c * m0, a1 + s * k1 + c * m1, a2 + s * k2 + c * m2,
                a3 + s * k3 + c * m3, a4 + s * k4 + c * m4, a5 + s * k5 + c * m5,
                a6 + s * k6 + c * m6, a7 + s * k7 + c * m7, a8 + s * k8 + c * m8)
    return turn


def _turn_x(s: float, c: float) -> Matrix:
    if s != s:  # a NaN angle: every entry NaN, as the dense sums give
        return (s,) * 9
    d = 1.0 - c
    return (1.0, 0.0, 0.0, 0.0, d, 0.0 - s, 0.0, 0.0 + s, d)


def _turn_y(s: float, c: float) -> Matrix:
    if s != s:
        return (s,) * 9
    d = 1.0 - c
    return (d, 0.0, 0.0 + s, 0.0, 1.0, 0.0, 0.0 - s, 0.0, d)


def _turn_z(s: float, c: float) -> Matrix:
    if s != s:
        return (s,) * 9
    d = 1.0 - c
    return (d, 0.0 - s, 0.0, 0.0 + s, d, 0.0, 0.0, 0.0, 1.0)


_AXIS_TURNS = {(1.0, 0.0, 0.0): _turn_x, (0.0, 1.0, 0.0): _turn_y, (0.0, 0.0, 1.0): _turn_z}
_IDENTITY: Matrix = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _joint_turn(a: Matrix, ak: Matrix, ak2: Matrix, axis: Vector) -> tuple[Turn, float]:
    """The joint's turn and the factor its sine takes (-1 about a negative axis).

    A joint about a coordinate axis from an unrotated origin (A exactly the identity, its zeros
    positive: every Allegro and Wessling joint) turns by the identity plus sin(a) K plus
    (1 - cos(a)) K^2 with K's entries 0 and +-1 and K^2's 0 and -1, whose dense sums are exactly
    1.0, 0.0, 1.0 - c, 0.0 + s or 0.0 - s (x + +-0.0 is x, and +0.0 where x is a zero; x * 1.0 is x):
    those few operations give the dense sums' bits (36 operations each turn otherwise)."""
    positive_identity = all(x == y and math.copysign(1.0, x) > 0 for x, y in zip(a, _IDENTITY, strict=True))
    for unit, turn in _AXIS_TURNS.items():
        for sign in (1.0, -1.0):
            if positive_identity and axis == tuple(sign * u for u in unit):
                return turn, sign
    return _dense_turn(a, ak, ak2), 1.0


class FingerKinematics:
    """Tip pose and Jacobian of one finger in its base frame, as functions of its actuated joints."""

    def __init__(self, finger: FingerSpec) -> None:
        self.finger = finger
        actuated = [j.name for j in finger.actuated_joints]
        self.n_joints = len(actuated)
        # per joint: its offset; with A its origin rotation and K its axis' cross matrix, its turn
        # A (I + sin(a) K + (1 - cos(a)) K^2) as a function of sin(a) (times sine_sign) and 1 - cos(a)
        # (:func:`_joint_turn`); its axis in the frame before the turn (A axis); and the actuated joint
        # whose angle it takes (a coupled joint its driver's, 1:1)
        self._joints = []
        for joint in finger.joints:
            o = origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
            axis = np.asarray(joint.axis, dtype=float) / np.linalg.norm(joint.axis)
            a, k = o[:3, :3], _cross_matrix(axis)
            turn, sine_sign = _joint_turn(_floats(a), _floats(a @ k), _floats(a @ k @ k), _floats(axis))
            self._joints.append((_floats(o[:3, 3]), turn, sine_sign, _floats(a @ axis),
                                 actuated.index(joint.coupled_to or joint.name)))
        tip = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
        self._tip_rotation, self._tip_offset = _floats(tip[:3, :3]), _floats(tip[:3, 3])

    def check(self, q_rad: np.ndarray) -> np.ndarray:
        """``q_rad`` as a float array of this finger's actuated joints, else an error naming both."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.n_joints,):
            raise FingersMarlError(f"q_rad has shape {q.shape}; finger {self.finger.name!r} has "
                                   f"{self.n_joints} actuated joints")
        return q

    def chain(self, angles_rad: Sequence[float]) -> tuple[Vector, Matrix, list[Vector]]:
        """Tip position, tip rotation and the linear Jacobian's columns (one per actuated joint), finger
        base frame, from the actuated joints' angles as floats (unchecked: :meth:`check` first).

        Written out entry by entry on locals (r0..r8 the rotation so far, row-major; b0..b8 a joint's
        turn): the same sums in the same order as :func:`mat_vec` and :func:`mat_mat` on tuples,
        without a tuple per product."""
        # the first joint sits in the base frame: its offset and axis as they are, its turn the rotation
        offset, turn, sine_sign, a_axis, column = self._joints[0]
        angle = angles_rad[column]
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = turn(math.sin(angle) * sine_sign, 1.0 - math.cos(angle))
        px, py, pz = offset
        origins, axes = [offset], [a_axis]
        for (x, y, z), turn, sine_sign, (ux, uy, uz), column in self._joints[1:]:
            px, py, pz = (px + (r0 * x + r1 * y + r2 * z), py + (r3 * x + r4 * y + r5 * z),
                          pz + (r6 * x + r7 * y + r8 * z))
            origins.append((px, py, pz))
            axes.append((r0 * ux + r1 * uy + r2 * uz, r3 * ux + r4 * uy + r5 * uz,
                         r6 * ux + r7 * uy + r8 * uz))
            angle = angles_rad[column]
            b0, b1, b2, b3, b4, b5, b6, b7, b8 = turn(math.sin(angle) * sine_sign, 1.0 - math.cos(angle))
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = (
                r0 * b0 + r1 * b3 + r2 * b6, r0 * b1 + r1 * b4 + r2 * b7, r0 * b2 + r1 * b5 + r2 * b8,
                r3 * b0 + r4 * b3 + r5 * b6, r3 * b1 + r4 * b4 + r5 * b7, r3 * b2 + r4 * b5 + r5 * b8,
                r6 * b0 + r7 * b3 + r8 * b6, r6 * b1 + r7 * b4 + r8 * b7, r6 * b2 + r7 * b5 + r8 * b8)
        x, y, z = self._tip_offset
        tx, ty, tz = tip = (px + (r0 * x + r1 * y + r2 * z), py + (r3 * x + r4 * y + r5 * z),
                            pz + (r6 * x + r7 * y + r8 * z))
        columns = [[0.0, 0.0, 0.0] for _ in range(self.n_joints)]
        for (ax, ay, az), (qx, qy, qz), joint in zip(axes, origins, self._joints, strict=True):
            rx, ry, rz = tx - qx, ty - qy, tz - qz  # from the joint to the tip; its column is axis x r
            col = columns[joint[4]]  # joints coupled to one actuated joint add up
            col[0] += ay * rz - az * ry
            col[1] += az * rx - ax * rz
            col[2] += ax * ry - ay * rx
        return tip, mat_mat((r0, r1, r2, r3, r4, r5, r6, r7, r8), self._tip_rotation), columns

    def tip_pose(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) and tip rotation (3, 3), finger base frame."""
        position, rotation, _ = self.chain(self.check(q_rad).tolist())
        return np.array(position), np.reshape(rotation, (3, 3))

    def jacobian(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear Jacobian (3, n_joints) of the tip and the tip rotation, finger base frame."""
        _, rotation, columns = self.chain(self.check(q_rad).tolist())
        return np.array(columns).T, np.reshape(rotation, (3, 3))

    def joint_velocities_for(self, q_rad: np.ndarray, tip_direction_tip: np.ndarray, speed_mps: float,
                             damping_m: float) -> np.ndarray:
        """Joint velocities moving the tip at ``speed_mps`` along a direction given in the tip frame."""
        direction = np.asarray(tip_direction_tip, dtype=float).tolist()
        return np.array(self.velocities(self.check(q_rad).tolist(), direction, speed_mps, damping_m))

    def velocities(self, angles_rad: Sequence[float], tip_direction_tip: Sequence[float], speed_mps: float,
                   damping_m: float) -> list[float]:
        """:meth:`joint_velocities_for` on floats (unchecked; the control law's per-frame call): the
        shared damped least squares (:func:`~fingers_marl.tip_velocity.damped_least_squares_columns`)
        on this model's Jacobian, so a stretched finger slows down rather than racing its joints."""
        _, rotation, columns = self.chain(angles_rad)
        dx, dy, dz = tip_direction_tip
        velocity = mat_vec(rotation, (dx * speed_mps, dy * speed_mps, dz * speed_mps))
        return damped_least_squares_columns(columns, velocity, damping_m)
