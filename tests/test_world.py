"""The world: several clients per process, contact state, friction sign rule, actuation, bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pybullet as p
import pytest

from fingers_marl.cli import main as cli_main
from fingers_marl.constants import GRAVITY_MPS2
from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import build_scene, default_fingers
from fingers_marl.spec.hands import get_hand_spec
from fingers_marl.spec.objects import FIXTURES, FixtureSpec, ObjectSpec, get_object_spec
from fingers_marl.world import Camera, PhysicsSettings, World

#: how far a contact's normal force after one step at a hand's solver iterations is from the
#: converged step's, as a fraction of it: up to 0.054 N on the held Wessling can's 1.5..3 N tips
#: (tests/test_grasps.py), about 4 %
SOLVER_NORMAL_RESIDUAL = 0.05


def pin_world(hand: str = "allegro") -> tuple[World, object]:
    world = World()
    scene = build_scene(world, "pin", hand, default_fingers(hand, 1), "box")
    world.step(200)
    return world, scene


def pad_normal_world(world: World, row: int) -> np.ndarray:
    _, orientations = world.tip_poses()
    return np.reshape(p.getMatrixFromQuaternion(orientations[row]), (3, 3)) @ (0.0, 0.0, -1.0)


def back_off(world: World, scene, speed_mps: float) -> None:
    """Command the pinning fingertip away from the box along its pad normal."""
    finger = scene.active_fingers[0]
    row = scene.finger_rows()[0]
    qdot = np.zeros(scene.hand.n_actuated)
    away = -pad_normal_world(world, row) * speed_mps
    qdot[scene.hand.finger_slice(finger)] = world.tip_velocity_to_joints(finger, away)
    world.command_joint_velocities(qdot)


def test_two_worlds_in_one_process_do_not_share_state():
    first, scene = pin_world()
    second = World()
    box = second.add_object(get_object_spec("ball"), (0.0, 0.0, 1.0))
    before, _ = first.body_pose(scene.object_id)
    second.step(100)
    after, _ = first.body_pose(scene.object_id)
    assert second.body_pose(box)[0][2] < 1.0 - 0.04  # the ball fell in its own world
    np.testing.assert_array_equal(before, after)  # the pinned box did not see those steps
    first.close()
    second.close()


def test_pinned_box_holds_and_tip_friction_points_down_on_the_tip():
    world, scene = pin_world()
    row = scene.finger_rows()[0]
    contact = world.step(100)
    assert contact.in_contact[row] and not contact.slip[row]
    assert contact.normal_force_n[row] > scene.least_holding_force_n
    # Sign rule: the box hangs on the tip, so friction on the tip points down (world -z).
    _, orientations = world.tip_poses()
    rotation = np.reshape(p.getMatrixFromQuaternion(orientations[row]), (3, 3))
    friction_world = rotation @ contact.tangential_force_tip_n[row]
    assert friction_world[2] < 0
    # Coulomb's bound, to within the solver's residual: statics leaves open how tip and wall share
    # the box's weight, and the solver puts the tip's friction on its cone (99.8 % of mu N); it clamps
    # friction with the normal force of its own iteration, not the final one (a 1 % slack sat inside
    # that residual)
    mu_tip = contact.friction_coefficient[row]
    limit = mu_tip * contact.normal_force_n[row] * (1 + SOLVER_NORMAL_RESIDUAL)
    assert np.linalg.norm(friction_world) <= limit
    # Together with the wall the tip carries the weight (vertical balance of the box).
    wall_points = p.getContactPoints(bodyA=scene.object_id, bodyB=scene.fixtures["wall"],
                                     physicsClientId=world.client_id)
    wall_lift = 0.0
    for pt in wall_points:
        sign = 1.0 if scene.object_id < scene.fixtures["wall"] else -1.0
        wall_lift += sign * (pt[10] * pt[11][2] + pt[12] * pt[13][2])
    weight = scene.object_mass_kg * GRAVITY_MPS2
    assert wall_lift - friction_world[2] == pytest.approx(weight, rel=0.05)
    world.close()


def test_contact_sits_on_the_pad_with_the_pad_normal():
    world, scene = pin_world()
    row = scene.finger_rows()[0]
    contact = world.contact_state
    radius = scene.hand.spec.finger(scene.active_fingers[0]).tip.capsule_radius_m
    assert contact.location_tip_m[row][2] == pytest.approx(-radius, abs=1.5e-3)
    assert contact.normal_tip[row] @ np.array([0.0, 0.0, -1.0]) > 0.95
    world.close()


def test_backing_off_makes_the_box_slip_and_the_flag_follow_sliding_speed():
    world, scene = pin_world()
    row = scene.finger_rows()[0]
    back_off(world, scene, 2e-3)
    flags, speeds, touching = [], [], []
    for _ in range(600):
        contact = world.step()
        flags.append(contact.slip[row])
        speeds.append(contact.slip_speed_mps[row])
        touching.append(contact.in_contact[row])
    flags, speeds, touching = map(np.array, (flags, speeds, touching))
    assert flags.any(), "the box never slid on the tip"
    np.testing.assert_array_equal(flags, touching & (speeds > 1e-3))
    world.close()


def test_one_contact_query_gives_what_the_per_body_queries_give(monkeypatch):
    """The world reads the hand's contacts with one query for the whole scene. It gives what the
    per-body queries give, point for point, with a plate loaded after the hand or before it; and
    should PyBullet list a point with the hand second, the per-body queries answer instead."""
    spec = get_hand_spec("allegro")
    row = spec.finger_names.index("index")
    radius = spec.finger("index").tip.capsule_radius_m
    plate = FixtureSpec("plate", (0.005, 0.03, 0.03), 0.5, "wood")
    with World() as probe:
        probe.add_hand(spec)
        tip, _ = probe.tip_poses()
        position = tuple(tip[row] + pad_normal_world(probe, row) * (radius - 0.0005 + 0.005))
    real_query = p.getContactPoints

    def hand_listed_second(*args, **kwargs):  # the whole-scene query with A and B swapped
        points = real_query(*args, **kwargs)
        if args or "bodyA" in kwargs:
            return points
        return tuple((pt[0], pt[2], pt[1], pt[4], pt[3], *pt[5:]) for pt in points)

    for plate_first in (False, True):
        with World() as world:
            if plate_first:
                world.add_fixture(plate, position)
            hand = world.add_hand(spec)
            if not plate_first:
                world.add_fixture(plate, position)
            assert world.step(50).normal_force_n[row] > 0
            c = world.client_id
            per_body = sorted(pt for body in hand.bodies
                              for pt in real_query(bodyA=body, physicsClientId=c))
            assert per_body and sorted(world._hand_contact_points()) == per_body
            with monkeypatch.context() as patch:
                patch.setattr(p, "getContactPoints", hand_listed_second)
                assert sorted(world._hand_contact_points()) == per_body


def test_pressing_at_10_mm_per_s_builds_force_gradually():
    world = World()
    spec = get_hand_spec("allegro")
    hand = world.add_hand(spec)
    row = spec.finger_names.index("index")
    tip, _ = world.tip_poses()
    normal = pad_normal_world(world, row)
    radius = spec.finger("index").tip.capsule_radius_m
    plate = FixtureSpec("plate", (0.005, 0.03, 0.03), 0.5, "wood")
    world.add_fixture(plate, tuple(tip[row] + normal * (radius + 0.001 + 0.005)))
    jacobian, _ = world.tip_jacobian("index")
    qdot = np.zeros(hand.n_actuated)
    qdot[hand.finger_slice("index")] = np.linalg.pinv(jacobian) @ (normal * 0.01)
    world.command_joint_velocities(qdot)
    forces = np.array([world.step().normal_force_n[row] for _ in range(400)])
    first = int(np.argmax(forces > 0))
    assert forces[first] > 0
    limit = np.median(forces[-100:])  # the press the torque limits allow
    # A 1e4 N/m tip moving 10 mm/s gains 0.1 N per 1 ms step and contact point (PyBullet springs each
    # of up to four): 12 steps or more to the 5 N limit, where a rigid contact takes one or two. It
    # takes 23 here (two points); 20 was within a point of that.
    steps_to_limit = int(np.argmax(forces[first:] > 0.9 * limit))
    assert steps_to_limit >= 10
    assert forces[first + 1] < 0.2 * limit
    world.close()


def test_tip_velocity_map_leaves_a_joint_on_its_limit_out_and_stays_finite():
    """The Allegro index with its sideways joint on its upper limit: its other joints all turn in
    one plane, so a plain pseudo-inverse over them asks tens of thousands of rad/s for a tip
    motion with a small part out of that plane (the 2-finger box grip's closing did). The damped
    map leaves the pinned joint still and moves the tip toward the command at joint speeds the
    finger has."""
    world = World()
    spec = get_hand_spec("allegro")
    hand = world.add_hand(spec)
    index = hand.finger_slice("index")
    limits = hand.fingers[spec.finger_names.index("index")]
    q = world.joint_setpoints()
    q[index] = [limits.upper_rad[0], 1.2, 0.3, 0.3]
    world.set_joint_positions(q)
    jacobian, _ = world.tip_jacobian("index")
    in_plane = jacobian[:, 1:] @ np.array([1.0, 0.0, 0.0])
    out_of_plane = np.cross(jacobian[:, 1], jacobian[:, 2])
    velocity = 0.01 * (in_plane / np.linalg.norm(in_plane)
                       + 0.05 * out_of_plane / np.linalg.norm(out_of_plane))
    velocity *= np.sign(jacobian[:, 0] @ velocity)  # so that the sideways joint would push past its limit
    free_pinv = np.linalg.pinv(jacobian[:, 1:]) @ velocity
    assert np.abs(free_pinv).max() > 100 * np.abs(limits.max_velocity_rad_s).max()  # the trap is real

    qdot = world.tip_velocity_to_joints("index", velocity)
    assert qdot[0] == 0.0
    assert np.abs(qdot).max() < np.abs(limits.max_velocity_rad_s).max()
    assert (jacobian @ qdot) @ velocity > 0.5 * velocity @ velocity
    world.close()


def test_a_stop_reaches_the_servos_at_once():
    """After a finger moves and stops, its servos hold with zero target velocity: sending them the
    same set-points again (what any later command does) changes nothing. Before, they kept the last
    moving step's target velocity, and the first later command shifted a held grip's forces."""
    world, scene = pin_world()
    row = scene.finger_rows()[0]
    back_off(world, scene, 1e-3)
    world.step(20)
    world.command_joint_velocities(np.zeros(scene.hand.n_actuated))
    world.step(100)
    held = [world.step().normal_force_n[row] for _ in range(20)]
    world._send_setpoints()  # the servo call every command makes
    again = [world.step().normal_force_n[row] for _ in range(20)]
    assert held[-1] > 0
    np.testing.assert_allclose(again, held[-1], rtol=1e-6)
    world.close()


def test_same_commands_give_bitwise_identical_contact_states():
    runs = []
    for _ in range(2):
        world, scene = pin_world()
        back_off(world, scene, 1e-3)
        states = [world.step() for _ in range(300)]
        runs.append(np.concatenate([np.concatenate([s.normal_force_n, s.tangential_force_tip_n.ravel(),
                                                    s.sliding_velocity_tip_mps.ravel()]) for s in states]))
        world.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_shared_joint_state_follows_steps_and_teleports():
    """joint_state() shares its query with the next step's set-point update, but never serves a
    state the simulator has left (a step or a teleport through the world)."""
    world, scene = pin_world()
    back_off(world, scene, 1e-3)

    def fresh() -> tuple[bytes, bytes]:
        return world.joint_positions().tobytes(), world.joint_velocities().tobytes()

    for _ in range(3):
        q, qd = world.joint_state()
        assert (q.tobytes(), qd.tobytes()) == fresh()
        world.step()
        assert world.joint_state()[0].tobytes() != q.tobytes()  # the finger moved
    world.set_joint_positions(q + 0.01)
    q, qd = world.joint_state()
    assert (q.tobytes(), qd.tobytes()) == fresh()
    world.close()


@pytest.mark.parametrize("hand", ["allegro", "wessling", "pa10"])
def test_every_hand_pins_a_box(hand):
    world, scene = pin_world(hand)
    start = scene.hold_position_m
    world.step(300)
    position, _ = world.body_pose(scene.object_id)
    assert np.linalg.norm(position - start) < 1e-3
    world.close()


def test_a_hand_brings_its_solver_iterations_unless_the_settings_name_them():
    for hand in ("allegro", "wessling", "pa10"):
        spec = get_hand_spec(hand)
        with World() as world:
            world.add_hand(spec)
            engine = p.getPhysicsEngineParameters(physicsClientId=world.client_id)
            assert world.solver_iterations == engine["numSolverIterations"] == spec.solver_iterations
    with World(PhysicsSettings(solver_iterations=150)) as world:
        world.add_hand(get_hand_spec("wessling"))
        engine = p.getPhysicsEngineParameters(physicsClientId=world.client_id)
        assert world.solver_iterations == engine["numSolverIterations"] == 150
    with pytest.raises(FingersMarlError, match="solver_iterations=0"):
        dataclasses.replace(get_hand_spec("wessling"), solver_iterations=0)
    with World() as world:
        for bad in (None, 0, 2.5, True, "100"):
            with pytest.raises(FingersMarlError, match=f"iterations={bad!r} is not allowed"):
                world.set_solver_iterations(bad)
        world.set_solver_iterations(np.int64(80))
        assert world.solver_iterations == 80


def test_bad_names_and_counts_are_refused_with_what_is_allowed():
    with pytest.raises(FingersMarlError, match="hand='shadow'.*allegro"):
        get_hand_spec("shadow")
    with pytest.raises(FingersMarlError, match="object='mug'.*ball"):
        get_object_spec("mug")
    with pytest.raises(FingersMarlError, match="fingers=5 .*allegro"):
        default_fingers("allegro", 5)
    with pytest.raises(FingersMarlError, match="finger='pinky'"):
        build_scene(World(), "grip", "allegro", ("thumb", "pinky"), "ball")
    with pytest.raises(FingersMarlError, match="task='lift'"):
        build_scene(World(), "lift", "allegro", ("index",), "ball")


def test_bad_table_values_are_refused():
    with pytest.raises(FingersMarlError, match="mass_kg=-0.1"):
        ObjectSpec(name="rock", shape="sphere", radius_m=0.02, mass_kg=-0.1, lateral_friction=0.5)
    with pytest.raises(FingersMarlError, match="lateral_friction=-1"):
        ObjectSpec(name="rock", shape="sphere", radius_m=0.02, mass_kg=0.1, lateral_friction=-1)
    with pytest.raises(FingersMarlError, match="shape"):
        ObjectSpec(name="rock", shape="cone", radius_m=0.02, mass_kg=0.1, lateral_friction=0.5)
    assert FIXTURES["wall"].lateral_friction > 0


def test_bad_joint_commands_never_reach_the_simulator():
    world, scene = pin_world()
    n = scene.hand.n_actuated
    with pytest.raises(FingersMarlError, match="shape"):
        world.command_joint_velocities(np.zeros(n + 1))
    bad = np.zeros(n)
    bad[0] = np.nan
    with pytest.raises(FingersMarlError, match="NaN"):
        world.command_joint_velocities(bad)
    assert np.all(np.isfinite(world.joint_setpoints()))
    world.close()


def test_describe_prints_joints_and_reach(capsys):
    assert cli_main(["describe", "wessling", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    joints = [j for f in info["fingers"] for j in f["joints"]]
    assert len(joints) == 20 and sum(j["actuated"] for j in joints) == 15
    assert all(f["reach_at_zero_m"] > 0 for f in info["fingers"])
    assert info["solver_iterations"] == get_hand_spec("wessling").solver_iterations
    assert cli_main(["describe", "allegro"]) == 0
    out = capsys.readouterr().out
    assert "thumb" in out and f"solver_iterations: {get_hand_spec('allegro').solver_iterations}" in out
    assert cli_main(["describe", "shadow"]) == 2


def _contact_bits(contact) -> bytes:
    return b"".join(np.ascontiguousarray(getattr(contact, f.name)).tobytes()
                    for f in dataclasses.fields(contact))


def test_a_snapshot_restores_the_simulator_and_the_worlds_own_bookkeeping_bit_for_bit():
    world, scene = pin_world()
    finger = scene.hand.fingers[scene.finger_rows()[0]]
    mu = world.contact_state.friction_coefficient.copy()
    snapshot = world.snapshot()
    reference = [_contact_bits(world.step(1)) for _ in range(30)]
    after_reference = world.joint_state()[0].copy(), world.time_s
    world.restore(snapshot)
    world.set_lateral_friction(finger.body, finger.tip_link, 0.1)  # changed after the snapshot...
    world.set_external_wrench(scene.object_id, np.array([0.0, 0.0, 1.0]), np.zeros(3))
    world.step(5)
    world.restore(snapshot)  # ...and undone by the restore, as are the steps, forces and set-points
    replay = [_contact_bits(world.step(1)) for _ in range(30)]
    assert replay == reference
    np.testing.assert_array_equal(world.joint_state()[0], after_reference[0])
    assert world.time_s == after_reference[1]
    np.testing.assert_array_equal(world.contact_state.friction_coefficient, mu)
    world.close()


def test_render_rgb_gives_an_image_of_the_scene_headless():
    world, scene = pin_world()
    image = world.render_rgb(64, 48, Camera(), scene.hold_position_m)
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.std() > 1.0  # not a blank frame: the hand, the box and the wall show
    world.close()
