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


def _tuple_chain(finger, angles: list[float]):
    """The chain as it was on Python floats: each joint's constants from the spec in numpy,
    its turn A + sin(a) A K + (1 - cos(a)) A K^2 summed entry by entry, composed with :func:`mat_vec`
    and :func:`mat_mat` on tuples. The reference for the compiled chain, sum for sum."""
    actuated = [j.name for j in finger.actuated_joints]
    rotation, position, origins, axes, columns_of = None, None, [], [], []
    for joint in finger.joints:
        o = origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
        x, y, z = np.asarray(joint.axis, dtype=float) / np.linalg.norm(joint.axis)
        a, k = o[:3, :3], np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        offset, a_axis = tuple(o[:3, 3].tolist()), tuple((a @ np.array([x, y, z])).tolist())
        if rotation is None:  # the first joint: in the base frame as it is
            position, axis = offset, a_axis
        else:
            position = tuple(p + d for p, d in zip(position, mat_vec(rotation, offset), strict=True))
            axis = mat_vec(rotation, a_axis)
        origins.append(position)
        axes.append(axis)
        column = actuated.index(joint.coupled_to or joint.name)
        columns_of.append(column)
        s, c = math.sin(angles[column]), 1.0 - math.cos(angles[column])
        a_k, a_k2 = (a @ k).ravel().tolist(), (a @ k @ k).ravel().tolist()
        turn = tuple(e + s * f + c * g for e, f, g in zip(a.ravel().tolist(), a_k, a_k2, strict=True))
        rotation = turn if rotation is None else mat_mat(rotation, turn)
    tip_pose = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
    tip = tuple(p + d for p, d in zip(position, mat_vec(rotation, tip_pose[:3, 3].tolist()), strict=True))
    columns = [[0.0, 0.0, 0.0] for _ in actuated]
    for (ax, ay, az), origin, column in zip(axes, origins, columns_of, strict=True):
        rx, ry, rz = (t - d for t, d in zip(tip, origin, strict=True))
        col = columns[column]
        col[0] += ay * rz - az * ry
        col[1] += az * rx - ax * rz
        col[2] += ax * ry - ay * rx
    return tip, mat_mat(rotation, tuple(tip_pose[:3, :3].ravel().tolist())), columns


@pytest.mark.parametrize("hand", ["allegro", "wessling", "pa10"])
def test_the_compiled_chain_gives_the_tuple_chains_bits(hand):
    """Bit for bit (signed zeros included) on every finger of the hand: numba's sums, sines and
    cosines are those of the chain on Python floats."""
    rng = np.random.default_rng(8)
    for finger in get_hand_spec(hand).fingers:
        kinematics = FingerKinematics(finger)
        special = [0.0, -0.0, np.pi, -np.pi / 2, 1e-300]  # exact zeros and signed zeros in the turns
        for k in range(300):
            angles = rng.uniform(-2.0, 2.0, kinematics.n_joints)
            if k % 3 == 0:
                angles = np.where(rng.random(kinematics.n_joints) < 0.5, rng.choice(special), angles)
            angles = angles.tolist()
            tip, rotation, columns = kinematics.chain(angles)
            ref_tip, ref_rotation, ref_columns = _tuple_chain(finger, angles)
            got = [v.hex() for v in (*tip, *rotation, *(x for c in columns for x in c))]
            assert got == [v.hex() for v in (*ref_tip, *ref_rotation, *(x for c in ref_columns for x in c))]
