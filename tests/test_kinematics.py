"""A finger's own kinematics agree with the simulator's, coupled joints included."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from fingers_marl.agents.kinematics import FingerKinematics
from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import get_hand_spec, origin_transform
from fingers_marl.world import World


@pytest.mark.parametrize(("hand", "finger"), [("allegro", "thumb"), ("allegro", "index"),
                                              ("wessling", "little"), ("pa10", "finger")])
def test_own_kinematics_match_the_world(hand, finger):
    spec = get_hand_spec(hand)
    finger_spec = spec.finger(finger)
    rng = np.random.default_rng(5)
    kinematics = FingerKinematics(finger_spec)
    # the hand base sits at the world origin, so the finger base frame is the table's base pose
    base = origin_transform(finger_spec.base_xyz_m, finger_spec.base_rpy_rad)
    with World() as world:
        loaded = world.add_hand(spec)
        row = spec.finger_names.index(finger)
        joints = loaded.fingers[row]
        for _ in range(3):
            q = np.zeros(loaded.n_actuated)
            q_finger = rng.uniform(joints.lower_rad, joints.upper_rad)
            q[loaded.finger_slice(finger)] = q_finger
            world.set_joint_positions(q)
            positions, orientations = world.tip_poses()
            world_rotation = np.reshape(p.getMatrixFromQuaternion(orientations[row]), (3, 3))
            position, rotation = kinematics.tip_pose(q_finger)
            linear, _ = kinematics.jacobian(q_finger)
            world_linear, _ = world.tip_jacobian(finger)
            np.testing.assert_allclose(base[:3, :3] @ position + base[:3, 3], positions[row], atol=1e-6)
            np.testing.assert_allclose(base[:3, :3] @ rotation, world_rotation, atol=1e-6)
            np.testing.assert_allclose(base[:3, :3] @ linear, world_linear, atol=1e-6)


def test_pressing_along_the_pad_normal_moves_the_tip_that_way():
    finger = get_hand_spec("wessling").finger("index")
    kinematics = FingerKinematics(finger)
    q = np.array([0.0, 0.4, 0.4])
    qdot = kinematics.joint_velocities_for(q, np.array([0.0, 0.0, -1.0]), 0.01, damping_m=0.01)
    linear, rotation = kinematics.jacobian(q)
    moved_tip = rotation.T @ (linear @ qdot)
    assert moved_tip[2] < 0 and abs(moved_tip[2]) > 5 * np.hypot(moved_tip[0], moved_tip[1])


def test_wrong_joint_count_is_refused():
    kinematics = FingerKinematics(get_hand_spec("allegro").finger("index"))
    with pytest.raises(FingersMarlError, match="4 actuated joints"):
        kinematics.tip_pose(np.zeros(3))
