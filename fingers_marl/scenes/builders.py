"""Scene builders: place the hand, the object and the fixtures, then establish the pin or the grasp.

The episode logic of a task (its start, rewards, termination) is not here; these build the scene a
task's episodes start from. Scenes (the paper's experiments):

* ``pin``: one finger pins the object against a wall placed across from its pad (the single-finger
  stabilisation the paper builds on);
* ``grip``: the chosen fingers close on the object, flexing until each touches it and presses a
  set force (the paper: "fingers are flexed until each becomes in contact with the object"); with one
  finger it is ``pin``, so agent-count sweeps run 1..5 on one hand;
* ``joint_hold``: the PA-10 finger and a scripted human fingertip hold the object between them.

The hand is oriented so that gravity is tangential to the pads: friction, and so slip, decides
whether the object stays. Scene building may use ground truth (poses, Jacobians); the agents never do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from fingers_marl.constants import GRAVITY_MPS2, PAD_NORMAL_TIP, SLIP_SPEED_THRESHOLD_MPS, TASKS
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.scenes.geometry import quaternion_from_matrix
from fingers_marl.scenes.grasps import GRASP_BASE_ORIENTATION, GRASP_BASE_POSITION_M, GRASPS, plan_grasp
from fingers_marl.scenes.scene import Scene
from fingers_marl.spec.hands import HandSpec, get_hand_spec
from fingers_marl.spec.objects import FIXTURES, ObjectSpec, get_object_spec
from fingers_marl.tip_velocity import exact_or_damped
from fingers_marl.world import World

#: a set-point this close to a joint limit counts as on it while closing (assumption: a thousandth
#: of a joint's range, far below one control period's motion)
LIMIT_MARGIN_RAD = 1e-3


@dataclass(frozen=True)
class GraspSettings:
    """How a grasp is established (assumptions, chosen so a 1 kHz closing stays quasi-static)."""

    close_speed_mps: float = 0.01  # fingertip speed while flexing toward the object: 10 mm/s
    initial_force_ratio: float = 1.5  # each finger presses this times the least holding force
    min_initial_force_n: float = 1.0  # but at least this, a light precision grip
    #: the closing gives up after this (and then still counts if every finger presses
    #: min_close_fraction of its target). A closing takes the approach (up to 0.4 s at the closing
    #: speed) plus the press, on a compliant object F / (k v): the Wessling thumb's 4 N on the 300 N/m
    #: cup rises at 2.8 N/s at the full 10 mm/s, and its 5-finger closing takes 1.7 s. 5 s leaves
    #: every closing of the grasp tables three times the time it takes (tests/test_grasps.py)
    close_timeout_s: float = 5.0
    control_period_steps: int = 5  # the scripted closing re-plans every 5 ms
    force_tolerance: float = 0.15  # closing is done when every force is within 15 % of the target...
    #: a finger's closing speed is the full speed from a third of its target's force error down, and
    #: proportional below (assumption: with a unit gain the Wessling thumb approached its 4 N on the
    #: compliant cup with a time constant of about 2 s and reached it only at the timeout)
    force_error_gain: float = 3.0
    overshoot_speed_factor: float = 0.5  # each time a finger's force crosses its target, its speed halves
    min_speed_gain: float = 0.1  # ...down to this fraction of the closing speed
    #: ...and doubles back (up to the full speed) each time the force stays this long outside the
    #: tolerance without crossing: the cycle the halving ends crosses every period or two (10 ms),
    #: a finger that stays on one side for 20 periods creeps instead. (Without it, a compliant
    #: contact's jump, a third manifold point on the cup's wall raising the Allegro thumb from 1.92 to
    #: 2.55 N, was worked off at an eighth of the closing speed: 1.5 s, and the closing ran to its
    #: 3 s timeout)
    gain_recovery_s: float = 0.1
    settle_time_s: float = 0.05  # ...for 50 ms
    gap_m: float = 0.002  # clearance between the pinning fingertip and the object at placement
    min_close_fraction: float = 0.5  # on timeout, closing still counts if every finger presses this
    #: ...and a finger below its target that presses this fraction of it with a joint's servo at its
    #: torque limit counts as closed: it cannot press harder (assumption: at 99 % of the limit)
    torque_saturation_fraction: float = 0.99
    release_time_s: float = 0.2  # the holding constraint's force limit ramps to zero over this
    release_start_force_n: float = 5.0  # ...starting from this (well above any closing force)
    post_release_settle_s: float = 0.1  # let the contacts take the weight before recording...
    #: ...and then until the object is at rest: slower than this (a tenth of the slip threshold)
    #: for rest_time_s, or at most settle_timeout_s in all
    #: (assumption: the Wessling five-finger cup still crept at 1.3 mm/s after 0.1 s, and its little
    #: finger's contact gained a second point 3 ms into the episode, its force 1.05 -> 1.71 N)
    rest_speed_mps: float = SLIP_SPEED_THRESHOLD_MPS / 10
    rest_time_s: float = 0.02
    settle_timeout_s: float = 1.0
    #: pin and joint hold: presses on the released object until its force at rest is within
    #: tolerance, at most this many times. On the compliant cup each settle after a press moves the
    #: force at rest by a contact point gained or lost (PyBullet springs every manifold point: 1.02 ->
    #: 1.27 N, 0.87 -> 0.53 N on the Wessling pin), so each press is a fresh draw at the tolerance
    #: band; with 3 presses the Wessling and Allegro cup pins ended outside it in 3 of 5 runs whose
    #: cup started 1e-9 m apart, with 8 in none of 10 (they needed up to 5)
    pin_press_rounds: int = 8


@dataclass(frozen=True)
class Closing:
    """How one closing of the fingers ended: its simulated duration, and whether every finger
    settled at its target (else the timeout ended it, every finger pressing at least
    ``min_close_fraction`` of its target)."""

    duration_s: float
    settled: bool


#: the finger each hand pins with when a task uses one finger (the index, as the paper's PA-10 did)
PIN_FINGER = {"allegro": "index", "wessling": "index", "pa10": "finger"}


def default_fingers(hand: str, count: int) -> tuple[str, ...]:
    """The fingers that grip with ``count`` fingers on ``hand`` (one finger: the pin finger)."""
    spec = get_hand_spec(hand)
    allowed = range(1, len(spec.fingers) + 1) if hand != "pa10" else range(1, 2)
    if count not in allowed:
        raise FingersMarlError(f"fingers={count!r} is not allowed for hand {hand!r}; "
                               f"choose a count in {list(allowed)}")
    if count == 1:
        return (PIN_FINGER[hand],)
    return GRASPS[hand][count].fingers


def scene_task(task: str, n_fingers: int) -> str:
    """The scene ``task`` builds with ``n_fingers``: a one-finger grip is the pin, so that an
    agent-count sweep runs 1..5 fingers on one hand."""
    return "pin" if task == "grip" and n_fingers == 1 else task


def sweep_task(hand: str, n_fingers: int) -> str | None:
    """The task a sweep runs on ``hand`` with ``n_fingers``: the PA-10's one finger holds jointly with
    a human, one finger of a hand pins, more grip where the grasp table has a grasp; else None."""
    if hand == "pa10":
        return "joint_hold" if n_fingers == 1 else None
    if n_fingers != 1 and n_fingers not in GRASPS.get(hand, {}):
        return None
    return scene_task("grip", n_fingers)


def least_holding_force_n(mass_kg: float, friction_coefficients: np.ndarray) -> float:
    """Normal force per contact that just holds the weight when every contact presses equally.

    Gravity lies in the contact planes, so the friction limits add: N_min = m g / sum(mu_i)
    (for the pin: m g / (mu_wall + mu_tip), docs/sources.md section 5).
    """
    return float(mass_kg * GRAVITY_MPS2 / np.sum(friction_coefficients))


def build_scene(
    world: World,
    task: str,
    hand: str,
    fingers: tuple[str, ...],
    object_name: str,
    *,
    object_mass_kg: float | None = None,
    settings: GraspSettings | None = None,
) -> Scene:
    """Build ``task`` in an empty ``world`` and establish the hold; the object is then free."""
    check_choice("task", task, TASKS)
    settings = settings or GraspSettings()
    hand_spec = get_hand_spec(hand)
    for finger in fingers:
        check_choice("finger", finger, hand_spec.finger_names)
    object_spec = get_object_spec(object_name)
    if task == "joint_hold":
        check_choice("hand (joint_hold needs the PA-10 arm)", hand, ("pa10",))
        return _build_pin_like(world, hand_spec, fingers, object_spec, object_mass_kg, settings,
                               human=True)
    if scene_task(task, len(fingers)) == "pin":
        if len(fingers) != 1:
            raise FingersMarlError(f"task 'pin' uses one finger; fingers={fingers!r} has {len(fingers)}")
        return _build_pin_like(world, hand_spec, fingers, object_spec, object_mass_kg, settings,
                               human=False)
    return _build_grip(world, hand_spec, fingers, object_spec, object_mass_kg, settings)


# -- pin and joint hold -------------------------------------------------------------------------
def _pad_frame(world: World, row: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World position, pad normal (outward) and long axis of fingertip ``row``."""
    positions, rotations = world.tip_frames()
    rotation = rotations[row]
    return positions[row], rotation @ np.array(PAD_NORMAL_TIP), rotation @ np.array([1.0, 0.0, 0.0])


#: pose of the fingers that do not pin, out of the object's way (assumption, checked by
#: tests/test_world.py): Allegro fingers bend back to their lower limits; Wessling fingers cannot
#: bend back (lower limits 0), so they curl into the palm below the object
PIN_OTHERS_AT_UPPER_LIMIT = {"allegro": False, "wessling": True, "pa10": False}
#: the pinning tip touches the object this far above its lower edge (assumption: the BioTac capsule's
#: cylinder reaches 13-16 mm behind its origin, the links beyond that must not touch)
PIN_CONTACT_ABOVE_EDGE_M = 0.012
#: the pin wall reaches this far below the object's lower edge (assumption)
PIN_WALL_MARGIN_M = 0.01
#: where the pinning fingertip is put, world frame (assumption: clear of the ground, in front of nothing)
PIN_TIP_POSITION_M = (0.0, 0.0, 0.3)


def _turn_pad_sideways(world: World, row: int) -> None:
    """Turn the hand's base so fingertip ``row`` has its pad facing world +x, its long axis up, and its
    tip at PIN_TIP_POSITION_M: gravity then pulls the object along the pad (docs/sources.md section 5)."""
    base_position, base_orientation = world.hand_base_pose()
    base = np.reshape(p.getMatrixFromQuaternion(base_orientation), (3, 3))
    tip, normal, long_axis = _pad_frame(world, row)
    # The pad frame in base coordinates, and where it should point in the world.
    normal_b, long_b = base.T @ normal, base.T @ long_axis
    up_b = long_b - (long_b @ normal_b) * normal_b
    up_b /= np.linalg.norm(up_b)
    in_hand = np.column_stack((normal_b, up_b, np.cross(normal_b, up_b)))
    in_world = np.column_stack(((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)))
    rotation = in_world @ in_hand.T
    tip_b = base.T @ (tip - base_position)
    position = np.asarray(PIN_TIP_POSITION_M) - rotation @ tip_b
    world.set_hand_base_pose(position, quaternion_from_matrix(rotation))


def _extent_along(spec: ObjectSpec, axis_in_object: int) -> float:
    """Half extent of the object along one of its own axes (0 x, 1 y, 2 z)."""
    if spec.shape == "sphere":
        return spec.radius_m
    if spec.shape == "cylinder":
        return spec.height_m / 2 if axis_in_object == 2 else spec.radius_m
    return spec.half_extents_m[axis_in_object]


def _build_pin_like(world: World, hand_spec: HandSpec, fingers: tuple[str, ...], object_spec: ObjectSpec,
                    object_mass_kg: float | None, settings: GraspSettings, *, human: bool) -> Scene:
    """One finger presses the object against a wall (pin) or against a scripted human fingertip."""
    (finger,) = fingers
    hand = world.add_hand(hand_spec)
    row = hand.spec.finger_names.index(finger)
    # The pinning finger stands straight; the others get out of the object's way.
    upper = PIN_OTHERS_AT_UPPER_LIMIT[hand_spec.name]
    q = np.concatenate([f.upper_rad if upper else f.lower_rad.clip(max=0.0) for f in hand.fingers])
    q[hand.finger_slice(finger)] = 0.0
    world.set_joint_positions(q)
    _turn_pad_sideways(world, row)
    tip, normal, _ = _pad_frame(world, row)
    # Object axes: x along the pad normal (its thinnest side for a box), z up.
    up = np.array([0.0, 0.0, 1.0])
    x_axis = normal - normal @ up * up
    x_axis /= np.linalg.norm(x_axis)
    z_axis = up
    y_axis = np.cross(z_axis, x_axis)
    rotation = np.column_stack((x_axis, y_axis, z_axis))
    orientation = quaternion_from_matrix(rotation)
    thickness = _extent_along(object_spec, 0)
    tip_radius = hand_spec.finger(finger).tip.capsule_radius_m
    # The tip touches the object just above its lower edge, so the finger's links below stay clear.
    height = object_spec.half_height_m - PIN_CONTACT_ABOVE_EDGE_M
    centre = tip + x_axis * (tip_radius + settings.gap_m + thickness) + up * max(height, 0.0)
    mass = object_spec.mass_kg if object_mass_kg is None else object_mass_kg
    object_id = world.add_object(object_spec, tuple(centre), orientation, mass_kg=mass)
    fixtures: dict[str, int] = {}
    human_id = human_joint = None
    if human:
        # Opposite the robot's contact, so the two normal forces share one line: pressing at the
        # object's mid-height above it, their couple turned the box 23 degrees in 2 s.
        opposite = centre + x_axis * thickness - up * max(height, 0.0)
        human_id, human_joint = _add_human_finger(world, opposite, x_axis)
        counter_mu = HUMAN_FINGER.lateral_friction
    else:
        wall = FIXTURES["wall"]
        # The wall's lower edge just below the object, so it stays clear of the hand beneath.
        lift = wall.half_extents_m[2] - object_spec.half_height_m - PIN_WALL_MARGIN_M
        wall_center = centre + x_axis * (thickness + wall.half_extents_m[0]) + up * lift
        fixtures["wall"] = world.add_fixture(wall, tuple(wall_center), orientation)
        counter_mu = wall.lateral_friction
    tip_mu = hand_spec.finger(finger).tip.lateral_friction
    mu = np.array([counter_mu, tip_mu]) * object_spec.lateral_friction
    least = least_holding_force_n(mass, mu)
    hold = world.fix_body(object_id)
    target = max(settings.initial_force_ratio * least, settings.min_initial_force_n)
    if human_id is not None:
        world.set_joint_force(human_id, human_joint, target)
    closings = [_close_fingers(world, (finger,), target, settings)]
    # The hold carried the counter-force while the finger closed; a compliant object (the cup,
    # 300 N/m) must first press into the wall or the human fingertip before either pushes back, so
    # a sudden release dropped it (the Allegro cup in 0.11 s). Hand the load over gradually, then
    # press again on the free object, which the counter-surface alone now holds, until the force at
    # rest is the target (the Allegro cup fell to 0.25 N on the release and relaxed from 0.89 to
    # 0.72 N after the first press).
    _release_gradually(world, hold, settings)
    _settle(world, object_id, settings)
    for _ in range(settings.pin_press_rounds):
        force = world.contact_state.normal_force_n[row]
        if abs(force - target) < settings.force_tolerance * target:
            break
        closings.append(_close_fingers(world, (finger,), target, settings))
        _settle(world, object_id, settings)
    position, _ = world.body_pose(object_id)
    return Scene(task="joint_hold" if human else "pin", world=world, hand=hand, active_fingers=(finger,),
                 object_spec=object_spec, object_id=object_id, object_mass_kg=mass,
                 hold_position_m=position, least_holding_force_n=least, fixtures=fixtures,
                 human_finger_id=human_id, human_finger_joint=human_joint, closings=tuple(closings),
                 grip_axis=x_axis.copy())


@dataclass(frozen=True)
class HumanFingerSpec:
    """The scripted human fingertip of joint holding: a sphere on a force-driven slider."""

    radius_m: float = 0.008  # assumption: a fingertip pad about 16 mm wide
    mass_kg: float = 0.01  # assumption: the moving fingertip segment
    lateral_friction: float = 1.0  # assumption: skin on most objects, mu about 1 (Johansson & Westling)
    travel_m: float = 0.05
    max_force_n: float = 20.0  # assumption: a comfortable pinch stays well below 20 N
    source: str = "assumptions, see each field"


HUMAN_FINGER = HumanFingerSpec()


def _add_human_finger(world: World, surface_m: np.ndarray, axis: np.ndarray) -> tuple[int, int]:
    """A fingertip sphere on a prismatic joint along -axis, touching the object's far side."""
    c = world.client_id
    spec = HUMAN_FINGER
    # The slider's zero touches ``surface_m`` (on a flat side the surface; on the ball, pressed below
    # its equator, the surface lies some 8 mm further in), half its travel either way. (With the base
    # half a travel further out the sphere reached the surface only at its joint limit and could not
    # press: the joint hold of the box, can and cup dropped within 0.1 s of the reset.)
    base_position = surface_m + axis * spec.radius_m
    # The slider's axis is the base's x axis, pointing at the object.
    x_axis = -axis
    z_axis = np.array([0.0, 0.0, 1.0])
    y_axis = np.cross(z_axis, x_axis)
    orientation = quaternion_from_matrix(np.column_stack((x_axis, y_axis, z_axis)))
    sphere = p.createCollisionShape(p.GEOM_SPHERE, radius=spec.radius_m, physicsClientId=c)
    body = p.createMultiBody(
        0.0, -1, -1, tuple(base_position), orientation,
        linkMasses=[spec.mass_kg], linkCollisionShapeIndices=[sphere], linkVisualShapeIndices=[-1],
        linkPositions=[(0.0, 0.0, 0.0)], linkOrientations=[(0.0, 0.0, 0.0, 1.0)],
        linkInertialFramePositions=[(0.0, 0.0, 0.0)], linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)],
        linkParentIndices=[0], linkJointTypes=[p.JOINT_PRISMATIC], linkJointAxis=[(1.0, 0.0, 0.0)],
        physicsClientId=c)
    p.changeDynamics(body, 0, lateralFriction=spec.lateral_friction, jointLowerLimit=-spec.travel_m / 2,
                     jointUpperLimit=spec.travel_m / 2, physicsClientId=c)
    p.setJointMotorControl2(body, 0, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
    world.register_body(body)
    return body, 0


# -- grip ---------------------------------------------------------------------------------------
def _build_grip(world: World, hand_spec: HandSpec, fingers: tuple[str, ...], object_spec: ObjectSpec,
                object_mass_kg: float | None, settings: GraspSettings) -> Scene:
    """Place the hand and object as planned, hold the object, close every finger to its own force
    (the plan's force weights balance the object), then hand the weight over gradually."""
    plan = plan_grasp(hand_spec.name, fingers, object_spec.name)
    hand = world.add_hand(hand_spec, GRASP_BASE_POSITION_M, GRASP_BASE_ORIENTATION)
    world.set_joint_positions(plan.joint_positions_rad)
    mass = object_spec.mass_kg if object_mass_kg is None else object_mass_kg
    object_id = world.add_object(object_spec, tuple(plan.object_position_m), plan.object_orientation_xyzw,
                                 mass_kg=mass)
    mu = np.array([hand_spec.finger(f).tip.lateral_friction for f in fingers]) * object_spec.lateral_friction
    least = least_holding_force_n(mass, mu)
    hold = world.fix_body(object_id)
    targets = grip_forces_n(plan, mass, mu, settings)
    closing = _close_fingers(world, fingers, targets, settings, plan.approach_directions)
    _release_gradually(world, hold, settings)
    _settle(world, object_id, settings)
    position, _ = world.body_pose(object_id)
    return Scene(task="grip", world=world, hand=hand, active_fingers=fingers, object_spec=object_spec,
                 object_id=object_id, object_mass_kg=mass, hold_position_m=position,
                 least_holding_force_n=least, closings=(closing,),
                 grip_axis=grip_axis(list(plan.approach_directions.values())),
                 force_shares=dict(zip(plan.fingers, balanced_force_shares(plan, mu).tolist(), strict=True)))


def grip_axis(directions: list[np.ndarray]) -> np.ndarray:
    """The pads' common normal: the unit axis ``a`` that maximises ``sum (d_i . a)^2`` over the
    approach directions ``d_i`` (the principal eigenvector of ``sum d_i d_i^T``; for opposing fingers
    the line through them), its sense along the first direction."""
    d = np.asarray(directions, dtype=float)
    _, vectors = np.linalg.eigh(d.T @ d)
    axis = vectors[:, -1]
    return axis if axis @ d[0] >= 0 else -axis


def _balancing_weights(plan) -> np.ndarray:
    """The plan's relative normal forces that balance the object, per finger (equal without them)."""
    return (np.array([plan.force_weights[f] for f in plan.fingers]) if plan.force_weights
            else np.ones(len(plan.fingers)))


def balanced_force_shares(plan, friction_coefficients: np.ndarray) -> np.ndarray:
    """Each finger's normal force in the balanced grip that just holds, over the equal share
    (:func:`least_holding_force_n`): the plan's weights w_i scaled so that sum mu_i w_i = sum mu_i,
    the friction the equal shares give. A thumb that opposes two fingers presses twice as hard as
    either in any grip that balances, so equal shares cannot balance it (docs/sources.md section 4)."""
    weights = _balancing_weights(plan)
    mu = np.asarray(friction_coefficients, dtype=float)
    return weights * float(mu.sum()) / float(mu @ weights)


def grip_forces_n(plan, mass_kg: float, friction_coefficients: np.ndarray,
                  settings: GraspSettings) -> np.ndarray:
    """Closing force per gripping finger: the plan's balancing weights w_i scaled so the friction
    limits carry ``initial_force_ratio`` times the weight (sum mu_i f_i = ratio m g) and the lightest
    finger presses at least ``min_initial_force_n`` (lighter targets close unreliably)."""
    weights = _balancing_weights(plan)
    scale = settings.initial_force_ratio * mass_kg * GRAVITY_MPS2 / float(friction_coefficients @ weights)
    scale = max(scale, settings.min_initial_force_n / float(weights.min()))
    return weights * scale


def _tip_velocity_to_joints(world: World, finger: str, velocity_mps: np.ndarray) -> np.ndarray:
    """Joint velocities that move ``finger``'s tip at ``velocity_mps``: exact while the joints can
    follow (:func:`~fingers_marl.tip_velocity.exact_or_damped`, limits within ``LIMIT_MARGIN_RAD``),
    damped where a pseudo-inverse races: with a joint left out, a finger's remaining joints may all
    turn in one plane and a pseudo-inverse asks tens of thousands of rad/s for the tip's small motion
    out of it (the Allegro index on the box, its sideways joint on its limit), and near a singular
    pose tens of rad/s (the Allegro thumb on the ball), which the servos clip into a wandering
    approach; the damping turns either into a slower one the joints can follow."""
    jacobian, _ = world.tip_jacobian(finger)
    return exact_or_damped(jacobian, velocity_mps, world.settings.tip_velocity_damping_m,
                           world.joint_range(finger), LIMIT_MARGIN_RAD)


def _release_gradually(world: World, hold: int, settings: GraspSettings) -> None:
    """Ramp the holding constraint's force limit to zero, then remove it: the fingers take the
    weight and any residual imbalance without a jolt."""
    steps = max(1, int(round(settings.release_time_s / world.settings.dt_s)))
    for k in range(steps):
        force = settings.release_start_force_n * (1.0 - (k + 1) / steps)
        world.set_constraint_max_force(hold, force)
        world.step()
    world.release(hold)


def _settle(world: World, object_id: int, settings: GraspSettings) -> None:
    """Step the released grasp for post_release_settle_s, then on until the object is at rest (or the
    settle timeout), so an episode starts from a still hold instead of the release's last creep."""
    dt = world.settings.dt_s
    world.step(max(1, int(round(settings.post_release_settle_s / dt))))
    still_needed = max(1, int(round(settings.rest_time_s / dt)))
    still = 0
    for _ in range(int(round((settings.settle_timeout_s - settings.post_release_settle_s) / dt))):
        if still >= still_needed:
            return
        world.step()
        speed = float(np.linalg.norm(world.body_velocity(object_id)[0]))
        still = still + 1 if speed < settings.rest_speed_mps else 0


def _torque_saturated(world: World, fingers: tuple[str, ...], settings: GraspSettings) -> np.ndarray:
    """Per finger: does one of its servos apply its torque limit? (The Allegro thumb on the 4-finger
    box presses 2.24 N of its 3.1 N target with its third joint at 0.225 N m.)"""
    saturated = world.servos_at_torque_limit(settings.torque_saturation_fraction)
    return np.array([saturated[world.hand.finger_slice(f)].any() for f in fingers])


def _close_fingers(world: World, fingers: tuple[str, ...], target_force_n: float | np.ndarray,
                   settings: GraspSettings, approach: dict[str, np.ndarray] | None = None) -> Closing:
    """Force-servo every fingertip along its approach direction (default: its pad normal) until each
    presses its target (one value, or one per finger) within the tolerance, or presses what its
    torque limits allow, for the settle time; then hold the set-points."""
    hand = world.hand
    rows = [hand.spec.finger_names.index(f) for f in fingers]
    targets = np.broadcast_to(np.asarray(target_force_n, dtype=float), (len(fingers),))
    n_joints = hand.n_actuated
    period = settings.control_period_steps
    settle_periods = int(round(settings.settle_time_s / (period * world.settings.dt_s)))
    settled = 0
    forces = world.contact_state.normal_force_n[rows]
    # A unilateral contact reads 0 N at any distance, so a stiff one can trap a fixed-gain servo in a
    # cycle of full-speed approach and overshoot (the Wessling index on the cup: 0 / 1.74 N from one
    # period to the next around 1 N); halving a finger's gain at each crossing of its target ends it.
    # A force that stays on one side of its target, outside the tolerance, for gain_recovery_s is
    # creeping, not cycling: its gain doubles back.
    speed_gain = np.ones(len(fingers))
    previous_sign = np.zeros(len(fingers))
    recovery_periods = max(1, int(round(settings.gain_recovery_s / (period * world.settings.dt_s))))
    creeping = np.zeros(len(fingers), dtype=int)
    start_s = world.time_s
    for _ in range(int(settings.close_timeout_s / (period * world.settings.dt_s))):
        error = (targets - forces) / targets
        pressing_its_utmost = ((error > 0) & (forces >= settings.min_close_fraction * targets)
                               & _torque_saturated(world, fingers, settings))
        closed = (np.abs(error) < settings.force_tolerance) | pressing_its_utmost
        settled = settled + 1 if np.all(closed) else 0
        if settled >= settle_periods:
            world.command_joint_velocities(np.zeros(n_joints))
            return Closing(world.time_s - start_s, settled=True)
        sign = np.sign(error)
        crossed = sign * previous_sign < 0
        speed_gain[crossed] = np.maximum(speed_gain[crossed] * settings.overshoot_speed_factor,
                                         settings.min_speed_gain)
        previous_sign = np.where(sign != 0, sign, previous_sign)
        creeping = np.where(crossed | closed, 0, creeping + 1)
        recover = creeping >= recovery_periods
        speed_gain[recover] = np.minimum(speed_gain[recover] / settings.overshoot_speed_factor, 1.0)
        creeping[recover] = 0
        qdot = np.zeros(n_joints)
        for finger, row, e, gain in zip(fingers, rows, error, speed_gain, strict=True):
            direction = approach[finger] if approach else _pad_frame(world, row)[1]
            speed = settings.close_speed_mps * gain * float(np.clip(settings.force_error_gain * e, -1.0, 1.0))
            qdot[hand.finger_slice(finger)] = _tip_velocity_to_joints(world, finger, direction * speed)
        world.command_joint_velocities(qdot)
        forces = np.zeros(len(rows))
        for _ in range(period):  # the period's mean: a tip's contact can chatter from step to step
            forces += world.step().normal_force_n[rows] / period
    world.command_joint_velocities(np.zeros(n_joints))
    if np.all(forces >= settings.min_close_fraction * targets):
        # every finger presses firmly, if not exactly its target (a torque limit, say)
        return Closing(world.time_s - start_s, settled=False)
    raise FingersMarlError(
        f"closing on the object: forces {dict(zip(fingers, forces.round(2).tolist(), strict=True))} N did "
        f"not settle at {dict(zip(fingers, targets.round(2).tolist(), strict=True))} N within "
        f"{settings.close_timeout_s} s")
