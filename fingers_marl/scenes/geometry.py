"""Small geometry helpers for placing objects and fixtures (pure functions, no simulator)."""

from __future__ import annotations

import numpy as np

from fingers_marl.spec.objects import ObjectSpec


def quaternion_from_matrix(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """xyzw quaternion of a rotation matrix (Shepperd's method: the largest pivot)."""
    m = rotation
    trace = np.trace(m)
    if trace > 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    return tuple(float(v) for v in q)


def matrix_from_quaternion(quaternion_xyzw: tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of an xyzw quaternion, computed as Bullet's ``btMatrix3x3::setRotation`` does
    (the quaternion scaled by 2 / |q|^2, term by term), so it equals PyBullet's
    ``getMatrixFromQuaternion`` to the last bit without a simulator."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    s = 2.0 / (x * x + y * y + z * z + w * w)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    return np.array([[1.0 - (yy + zz), xy - wz, xz + wy],
                     [xy + wz, 1.0 - (xx + zz), yz - wx],
                     [xz - wy, yz + wx, 1.0 - (xx + yy)]])


def frame_with_x_along(x_direction: np.ndarray) -> np.ndarray:
    """Rotation whose x axis is ``x_direction`` and whose z axis is as close to world up as allowed."""
    x_axis = np.asarray(x_direction, dtype=float)
    x_axis = x_axis / np.linalg.norm(x_axis)
    up = np.array([0.0, 0.0, 1.0])
    z_axis = up - (up @ x_axis) * x_axis
    if np.linalg.norm(z_axis) < 1e-6:  # x is vertical: any horizontal z will do
        z_axis = np.array([1.0, 0.0, 0.0]) - x_axis[0] * x_axis
    z_axis /= np.linalg.norm(z_axis)
    return np.column_stack((x_axis, np.cross(z_axis, x_axis), z_axis))


def thinnest_side_along_x(spec: ObjectSpec, rotation: np.ndarray) -> np.ndarray:
    """Permute a box's axes so its thinnest side lies along the frame's x (other shapes unchanged)."""
    if spec.shape != "box":
        return rotation
    order = np.argsort(spec.half_extents_m)  # object axis of rank 0 (thinnest) goes to frame x
    permuted = np.zeros((3, 3))
    for rank, axis in enumerate(order):
        permuted[:, axis] = rotation[:, rank]
    if np.linalg.det(permuted) < 0:
        permuted[:, order[2]] *= -1.0
    return permuted


def extent_toward(spec: ObjectSpec, rotation: np.ndarray, direction: np.ndarray) -> float:
    """Distance from the object's centre to its surface along a world direction (convex shapes)."""
    local = rotation.T @ (np.asarray(direction) / np.linalg.norm(direction))
    if spec.shape == "sphere":
        return spec.radius_m
    if spec.shape == "box":
        return float(1.0 / np.max(np.abs(local) / np.asarray(spec.half_extents_m)))
    radial, along = np.hypot(local[0], local[1]), abs(local[2])
    return float(min(spec.radius_m / radial if radial > 0 else np.inf,
                     spec.height_m / 2 / along if along > 0 else np.inf))
