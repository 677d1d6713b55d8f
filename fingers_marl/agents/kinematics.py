"""A finger's own forward kinematics, from its spec and its own joint angles only.

A finger agent may know its own finger (a robot knows its links), but nothing of the object or the
other fingers: so the control law maps a tip-frame direction (the contact normal it estimates from
its sensor) to its own joint velocities with this module, never with the simulator.
"""

from __future__ import annotations

import math

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import FingerSpec, origin_transform
from fingers_marl.tip_velocity import damped_least_squares


def _cross_matrix(axis: np.ndarray) -> np.ndarray:
    """K with K v = axis x v, so a turn by a about the unit axis is I + sin(a) K + (1 - cos(a)) K^2."""
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


class FingerKinematics:
    """Tip pose and Jacobian of one finger in its base frame, as functions of its actuated joints.

    Runs every frame of every finger's law (1 kHz on the BioTac SP), so each joint's constant parts
    are computed once here and a pose is a few 3x3 products per joint.
    """

    def __init__(self, finger: FingerSpec) -> None:
        self.finger = finger
        origins = [origin_transform(j.origin_xyz_m, j.origin_rpy_rad) for j in finger.joints]
        axes = [np.asarray(j.axis, dtype=float) / np.linalg.norm(j.axis) for j in finger.joints]
        tip = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
        actuated = [j.name for j in finger.actuated_joints]
        self.n_joints = len(actuated)
        # per joint: its offset, and with A its origin rotation and K its axis' cross matrix, A, A K, A K^2
        # (the joint's frame then turns by A (I + sin(a) K + (1 - cos(a)) K^2)), its axis in the frame
        # before the turn (A axis), and the actuated joint whose angle it takes (a coupled joint its
        # driver's, 1:1)
        self._joints = []
        for o, axis, joint in zip(origins, axes, finger.joints, strict=True):
            a, k = o[:3, :3], _cross_matrix(axis)
            self._joints.append((o[:3, 3].copy(), a.copy(), a @ k, a @ k @ k, a @ axis,
                                 actuated.index(joint.coupled_to or joint.name)))
        self._tip_rotation, self._tip_offset = tip[:3, :3].copy(), tip[:3, 3].copy()
        # column k of the Jacobian sums the columns of the joints that take actuated joint k's angle
        self._to_actuated = np.zeros((len(finger.joints), self.n_joints))
        for row, joint in enumerate(self._joints):
            self._to_actuated[row, joint[5]] = 1.0

    def _chain(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tip position and rotation, and every joint's axis and origin, finger base frame."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.n_joints,):
            raise FingersMarlError(f"q_rad has shape {q.shape}; finger {self.finger.name!r} has "
                                   f"{self.n_joints} actuated joints")
        angles = q.tolist()
        rotation, position = np.eye(3), np.zeros(3)
        axes, origins = [], []
        for offset, a, ak, ak2, a_axis, column in self._joints:
            position = position + rotation @ offset
            origins.append(position)
            axes.append(rotation @ a_axis)
            angle = angles[column]
            rotation = rotation @ (a + math.sin(angle) * ak + (1.0 - math.cos(angle)) * ak2)
        position = position + rotation @ self._tip_offset
        return position, rotation @ self._tip_rotation, np.array(axes), np.array(origins)

    def tip_pose(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) and tip rotation (3, 3), finger base frame."""
        position, rotation, _, _ = self._chain(q_rad)
        return position, rotation

    def jacobian(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear Jacobian (3, n_joints) of the tip and the tip rotation, finger base frame."""
        tip, rotation, axes, origins = self._chain(q_rad)
        r = tip - origins  # (n, 3): from each joint to the tip
        # axis x r, row by row (np.cross costs several times this on a few rows)
        columns = axes[:, [1, 2, 0]] * r[:, [2, 0, 1]] - axes[:, [2, 0, 1]] * r[:, [1, 2, 0]]
        return columns.T @ self._to_actuated, rotation

    def joint_velocities_for(self, q_rad: np.ndarray, tip_direction_tip: np.ndarray, speed_mps: float,
                             damping_m: float) -> np.ndarray:
        """Joint velocities moving the tip at ``speed_mps`` along a direction given in the tip frame:
        the shared :func:`~fingers_marl.tip_velocity.damped_least_squares` on this model's Jacobian,
        so a stretched finger slows down rather than racing its joints."""
        linear, rotation = self.jacobian(q_rad)
        velocity = rotation @ (np.asarray(tip_direction_tip, dtype=float) * speed_mps)
        return damped_least_squares(linear, velocity, damping_m)
