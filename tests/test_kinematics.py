"""A finger's own kinematics agree with the simulator's, coupled joints included."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from fingers_marl.agents.kinematics import FingerKinematics, mat_mat, mat_vec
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


def _tuple_chain(kinematics: FingerKinematics, angles: list[float]):
    """The chain composed of :func:`mat_vec` and :func:`mat_mat` on tuples (the form before it was
    written out on locals): the reference for the written-out one, sum for sum."""
    rotation, position, origins, axes = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), None, [], []
    for offset, a, ak, ak2, a_axis, column in kinematics._joints:
        if position is None:  # the first joint: in the base frame as it is
            position, axis = offset, a_axis
        else:
            position = tuple(p + o for p, o in zip(position, mat_vec(rotation, offset), strict=True))
            axis = mat_vec(rotation, a_axis)
        origins.append(position)
        axes.append(axis)
        s, c = math.sin(angles[column]), 1.0 - math.cos(angles[column])
        turn = tuple(x + s * k + c * m for x, k, m in zip(a, ak, ak2, strict=True))
        rotation = turn if len(origins) == 1 else mat_mat(rotation, turn)
    tip = tuple(p + o for p, o in zip(position, mat_vec(rotation, kinematics._tip_offset), strict=True))
    columns = [[0.0, 0.0, 0.0] for _ in range(kinematics.n_joints)]
    for (ax, ay, az), origin, joint in zip(axes, origins, kinematics._joints, strict=True):
        rx, ry, rz = (t - o for t, o in zip(tip, origin, strict=True))
        col = columns[joint[5]]
        col[0] += ay * rz - az * ry
        col[1] += az * rx - ax * rz
        col[2] += ax * ry - ay * rx
    return tip, mat_mat(rotation, kinematics._tip_rotation), columns


@pytest.mark.parametrize("hand", ["allegro", "wessling", "pa10"])
def test_the_written_out_chain_gives_the_tuple_chains_bits(hand):
    rng = np.random.default_rng(8)
    for finger in get_hand_spec(hand).fingers:
        kinematics = FingerKinematics(finger)
        for _ in range(200):
            angles = rng.uniform(-2.0, 2.0, kinematics.n_joints).tolist()
            tip, rotation, columns = kinematics.chain(angles)
            ref_tip, ref_rotation, ref_columns = _tuple_chain(kinematics, angles)
            got = [v.hex() for v in (*tip, *rotation, *(x for c in columns for x in c))]
            assert got == [v.hex() for v in (*ref_tip, *ref_rotation, *(x for c in ref_columns for x in c))]
