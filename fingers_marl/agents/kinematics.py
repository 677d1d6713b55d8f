"""A finger's own forward kinematics, from its spec and its own joint angles only.

A finger agent may know its own finger (a robot knows its links), but nothing of the object or the
other fingers: so the control law maps a tip-frame direction (the contact normal it estimates from
its sensor) to its own joint velocities with this module, never with the simulator.
"""

from __future__ import annotations

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.spec import FingerSpec, origin_transform


def _rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit ``axis``."""
    x, y, z = axis
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


class FingerKinematics:
    """Tip pose and Jacobian of one finger in its base frame, as functions of its actuated joints."""

    def __init__(self, finger: FingerSpec) -> None:
        self.finger = finger
        self._origins = [origin_transform(j.origin_xyz_m, j.origin_rpy_rad) for j in finger.joints]
        self._axes = [np.asarray(j.axis, dtype=float) / np.linalg.norm(j.axis) for j in finger.joints]
        self._tip = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
        actuated = [j.name for j in finger.actuated_joints]
        # joint k takes the angle of actuated joint column[k] (a coupled joint its driver's, 1:1)
        self._column = [actuated.index(j.coupled_to or j.name) for j in finger.joints]
        self.n_joints = len(actuated)

    def tip_pose(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Tip position (3,), tip rotation (3, 3) and every joint's frame (4x4), finger base frame."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.n_joints,):
            raise FingersMarlError(f"q_rad has shape {q.shape}; finger {self.finger.name!r} has "
                                   f"{self.n_joints} actuated joints")
        pose = np.eye(4)
        frames = []
        for origin, axis, column in zip(self._origins, self._axes, self._column, strict=True):
            pose = pose @ origin
            frames.append(pose.copy())
            turn = np.eye(4)
            turn[:3, :3] = _rotation_about(axis, q[column])
            pose = pose @ turn
        tip = pose @ self._tip
        return tip[:3, 3], tip[:3, :3], frames

    def jacobian(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear Jacobian (3, n_joints) of the tip and the tip rotation, finger base frame."""
        tip, rotation, frames = self.tip_pose(q_rad)
        linear = np.zeros((3, self.n_joints))
        for frame, axis, column in zip(frames, self._axes, self._column, strict=True):
            world_axis = frame[:3, :3] @ axis
            linear[:, column] += np.cross(world_axis, tip - frame[:3, 3])
        return linear, rotation

    def joint_velocities_for(self, q_rad: np.ndarray, tip_direction_tip: np.ndarray, speed_mps: float,
                             damping_m: float) -> np.ndarray:
        """Joint velocities moving the tip at ``speed_mps`` along a direction given in the tip frame
        (damped least squares, so a stretched finger slows down rather than racing its joints)."""
        linear, rotation = self.jacobian(q_rad)
        velocity = rotation @ (np.asarray(tip_direction_tip, dtype=float) * speed_mps)
        return linear.T @ np.linalg.solve(linear @ linear.T + damping_m**2 * np.eye(3), velocity)
