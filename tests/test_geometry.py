"""The pure geometry helpers agree with the simulator they stand in for."""

from __future__ import annotations

import numpy as np
import pybullet as p

from fingers_marl.scenes.geometry import matrix_from_quaternion, quaternion_from_matrix


def test_matrix_from_quaternion_equals_pybullets_to_the_last_bit() -> None:
    """The data collection places its support plates with it: the plates (and so the recorded trials)
    stay where PyBullet's own conversion put them."""
    rng = np.random.default_rng(0)
    for k in range(2000):
        q = rng.standard_normal(4)
        if k % 2:  # unit quaternions, as poses carry them, and unnormalised ones
            q /= np.linalg.norm(q)
        expected = np.reshape(p.getMatrixFromQuaternion(q.tolist()), (3, 3))
        np.testing.assert_array_equal(matrix_from_quaternion(tuple(q)), expected)


def test_matrix_and_quaternion_are_inverse() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        back = np.array(quaternion_from_matrix(matrix_from_quaternion(tuple(q))))
        np.testing.assert_allclose(back * np.sign(back @ q), q, atol=1e-12)
