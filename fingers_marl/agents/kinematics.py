"""A finger's own forward kinematics, from its spec and its own joint angles only.

A finger agent may know its own finger (a robot knows its links), but nothing of the object or the
other fingers: so the control law maps a tip-frame direction (the contact normal it estimates from
its sensor) to its own joint velocities with this module, never with the simulator.

The chain runs every frame of every finger's law (1 kHz on the BioTac SP) on 3 x 3 rotations and
3-vectors, where numpy spends far more on each call than on its arithmetic: so it runs in compiled
code (numba, :func:`_compiled_chain`), each joint's constant parts computed once here, every sum
left to right as on Python floats (:func:`mat_vec`, :func:`mat_mat`). The results equal a numpy
chain's up to floating-point rounding (numpy's BLAS sums a product in its own order, with fused
multiply-adds where the CPU has them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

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


_COMPILED_CHAIN: Any = None  # compiled on first use, once per process


def _compiled_chain() -> Any:
    """The chain in compiled code (numba), on the constants :class:`FingerKinematics` lays out.

    Every sum as :func:`mat_vec` and :func:`mat_mat` write it, left to right, and each joint's turn
    A + sin(a) A K + (1 - cos(a)) A K^2 entry by entry: numba keeps IEEE order (no fast-math, so no
    fused multiply-adds) and calls the C library's sin and cos as Python does, so the results are
    those of the chain on Python floats bit for bit (tested). No on-disk cache: compiled code is
    never loaded from a file."""
    global _COMPILED_CHAIN
    if _COMPILED_CHAIN is None:
        import numba

        @numba.njit(cache=False, nogil=True)
        def chain(angles, offsets, a, ak, ak2, a_axes, driver, tip_rotation, tip_offset, tip, rot, cols):
            n = offsets.shape[0]
            r, b, turned = np.empty(9), np.empty(9), np.empty(9)
            origins, axes = np.empty((n, 3)), np.empty((n, 3))
            for j in range(n):
                if j == 0:  # the first joint sits in the base frame: its offset and axis as they are
                    px, py, pz = offsets[0, 0], offsets[0, 1], offsets[0, 2]
                    axes[0, 0], axes[0, 1], axes[0, 2] = a_axes[0, 0], a_axes[0, 1], a_axes[0, 2]
                else:
                    x, y, z = offsets[j, 0], offsets[j, 1], offsets[j, 2]
                    px = px + (r[0] * x + r[1] * y + r[2] * z)
                    py = py + (r[3] * x + r[4] * y + r[5] * z)
                    pz = pz + (r[6] * x + r[7] * y + r[8] * z)
                    x, y, z = a_axes[j, 0], a_axes[j, 1], a_axes[j, 2]
                    axes[j, 0] = r[0] * x + r[1] * y + r[2] * z
                    axes[j, 1] = r[3] * x + r[4] * y + r[5] * z
                    axes[j, 2] = r[6] * x + r[7] * y + r[8] * z
                origins[j, 0], origins[j, 1], origins[j, 2] = px, py, pz
                angle = np.float64(angles[driver[j]])
                s, c = math.sin(angle), 1.0 - math.cos(angle)
                for i in range(9):
                    b[i] = a[j, i] + s * ak[j, i] + c * ak2[j, i]
                if j > 0:  # else its turn is the rotation
                    for row in range(3):
                        for col in range(3):
                            turned[3 * row + col] = (r[3 * row] * b[col] + r[3 * row + 1] * b[3 + col]
                                                     + r[3 * row + 2] * b[6 + col])
                for i in range(9):  # element by element: numba compiles a slice copy for seconds
                    r[i] = b[i] if j == 0 else turned[i]
            x, y, z = tip_offset[0], tip_offset[1], tip_offset[2]
            tip[0] = tx = px + (r[0] * x + r[1] * y + r[2] * z)
            tip[1] = ty = py + (r[3] * x + r[4] * y + r[5] * z)
            tip[2] = tz = pz + (r[6] * x + r[7] * y + r[8] * z)
            for k in range(cols.shape[0]):
                cols[k, 0], cols[k, 1], cols[k, 2] = 0.0, 0.0, 0.0
            for j in range(n):  # axis x (tip - joint); joints coupled to one actuated joint add up
                ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
                rx, ry, rz = tx - origins[j, 0], ty - origins[j, 1], tz - origins[j, 2]
                k = driver[j]
                cols[k, 0] += ay * rz - az * ry
                cols[k, 1] += az * rx - ax * rz
                cols[k, 2] += ax * ry - ay * rx
            for row in range(3):
                for col in range(3):
                    t = tip_rotation
                    rot[3 * row + col] = (r[3 * row] * t[col] + r[3 * row + 1] * t[3 + col]
                                          + r[3 * row + 2] * t[6 + col])

        _COMPILED_CHAIN = chain
    return _COMPILED_CHAIN


class FingerKinematics:
    """Tip pose and Jacobian of one finger in its base frame, as functions of its actuated joints."""

    def __init__(self, finger: FingerSpec) -> None:
        self.finger = finger
        actuated = [j.name for j in finger.actuated_joints]
        self.n_joints = len(actuated)
        # per joint (rows): its offset; with A its origin rotation and K its axis' cross matrix, A,
        # A K, A K^2 row-major (the joint's frame then turns by A (I + sin(a) K + (1 - cos(a)) K^2));
        # its axis in the frame before the turn (A axis); and the actuated joint whose angle it takes
        # (a coupled joint its driver's, 1:1). Then the tip's rotation and offset, and the outputs.
        rows = []
        for joint in finger.joints:
            o = origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
            axis = np.asarray(joint.axis, dtype=float) / np.linalg.norm(joint.axis)
            a, k = o[:3, :3], _cross_matrix(axis)
            rows.append((o[:3, 3], a.ravel(), (a @ k).ravel(), (a @ k @ k).ravel(), a @ axis))
        tip = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
        driver = [actuated.index(joint.coupled_to or joint.name) for joint in finger.joints]
        self._constants = (*(np.ascontiguousarray([row[i] for row in rows], dtype=float) for i in range(5)),
                           np.array(driver, dtype=np.int64), np.ascontiguousarray(tip[:3, :3].ravel()),
                           np.ascontiguousarray(tip[:3, 3]))
        self._tip, self._rotation, self._columns = np.zeros(3), np.zeros(9), np.zeros((self.n_joints, 3))
        self._chain = _compiled_chain()
        self.chain([0.0] * self.n_joints)  # numba compiles on the first call: here, not on a live frame

    def check(self, q_rad: np.ndarray) -> np.ndarray:
        """``q_rad`` as a float array of this finger's actuated joints, else an error naming both."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.n_joints,):
            raise FingersMarlError(f"q_rad has shape {q.shape}; finger {self.finger.name!r} has "
                                   f"{self.n_joints} actuated joints")
        return q

    def chain(self, angles_rad: Sequence[float]) -> tuple[Vector, Matrix, list[list[float]]]:
        """Tip position, tip rotation and the linear Jacobian's columns (one per actuated joint), finger
        base frame, from the actuated joints' angles (unchecked: :meth:`check` first)."""
        angles = np.ascontiguousarray(angles_rad, dtype=np.float64)
        self._chain(angles, *self._constants, self._tip, self._rotation, self._columns)
        return tuple(self._tip.tolist()), tuple(self._rotation.tolist()), self._columns.tolist()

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
        self._chain(np.ascontiguousarray(angles_rad, dtype=np.float64), *self._constants, self._tip,
                    self._rotation, self._columns)
        rotation, columns = self._rotation.tolist(), self._columns.tolist()
        dx, dy, dz = tip_direction_tip
        velocity = mat_vec(rotation, (dx * speed_mps, dy * speed_mps, dz * speed_mps))
        return damped_least_squares_columns(columns, velocity, damping_m)
