"""Grasp configurations: which fingers grip, where the object sits and where each pad meets it.

The paper's grasps (two-finger can, tripod ball, four-finger box, five-finger cup) come from
hand-placed poses on real hands. Here a small planner derives them from each hand's kinematics: start
from a pre-grasp pose whose pads face one another (``GRASPS``), search object centres on a grid
around the point between the thumb and the other fingers, and for each put every fingertip just off
the object's surface with its pad facing the centre (damped least-squares IK on position and pad
normal). The best candidate has the smallest IK residual and no finger link other than the tips
inside the object. A plan depends only on (hand, fingers, object), so it is computed once per process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pybullet as p

from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.scenes.geometry import (
    extent_toward,
    frame_with_x_along,
    quaternion_from_matrix,
    thinnest_side_along_x,
)
from fingers_marl.scenes.hands import get_hand_spec
from fingers_marl.scenes.objects import get_object_spec
from fingers_marl.world import PhysicsSettings, World


@dataclass(frozen=True)
class GraspTemplate:
    """The fingers that grip with a given count, and a pre-grasp pose whose pads face one another."""

    fingers: tuple[str, ...]
    pose_rad: dict[str, tuple[float, ...]]
    source: str


_POSE_SOURCE = ("assumption: pre-grasp poses read off PyBullet forward kinematics so that the thumb pad "
                "faces the other pads; the planner refines them per object")
_ALLEGRO_POSE = {"thumb": (1.3, 0.5, 0.3, 0.3), "index": (0.0, 0.5, 0.5, 0.5),
                 "middle": (0.0, 0.5, 0.5, 0.5), "ring": (0.0, 0.5, 0.5, 0.5)}
_WESSLING_POSE = {"thumb": (0.0, 0.5, 0.3), "index": (0.0, 0.3, 0.5), "middle": (0.0, 0.3, 0.5),
                  "ring": (0.0, 0.3, 0.5), "little": (0.0, 0.3, 0.5)}

#: hand -> finger count -> template: the thumb and its neighbours, as in the paper's figure of grips
GRASPS: dict[str, dict[int, GraspTemplate]] = {
    "allegro": {n: GraspTemplate(("thumb", "index", "middle", "ring")[:n], _ALLEGRO_POSE, _POSE_SOURCE)
                for n in (2, 3, 4)},
    "wessling": {n: GraspTemplate(("thumb", "index", "middle", "ring", "little")[:n], _WESSLING_POSE,
                                  _POSE_SOURCE) for n in (2, 3, 4, 5)},
}

#: hand base pose for grasps: palm +y (the index side) up, so gravity lies in the pads' planes
#: (+90 deg about world x)
GRASP_BASE_ORIENTATION = (float(np.sin(np.pi / 4)), 0.0, 0.0, float(np.cos(np.pi / 4)))
GRASP_BASE_POSITION_M = (0.0, 0.0, 0.3)


@dataclass(frozen=True)
class PlannerSettings:
    """Search and IK settings (assumptions, sized so a plan takes about a second)."""

    gap_m: float = 0.004  # fingertips start this far off the surface, then flex onto it
    coarse_spacing_m: float = 0.015
    fine_spacing_m: float = 0.005
    ik_iterations: int = 40
    ik_damping: float = 1e-4
    normal_weight_m_per_rad: float = 0.02  # a 1 rad pad misalignment costs like 20 mm of position
    collision_penalty_m: float = 1.0  # a finger link inside the object rules the candidate out


@dataclass(frozen=True)
class GraspPlan:
    """Where the object goes and where the fingers start, with the hand at the grasp base pose."""

    hand: str
    fingers: tuple[str, ...]
    object_name: str
    joint_positions_rad: np.ndarray  # all actuated joints, fingertips ``gap_m`` off the surface
    object_position_m: np.ndarray
    object_orientation_xyzw: tuple[float, float, float, float]
    approach_directions: dict[str, np.ndarray]  # world unit vectors, tip toward the object
    residual_m: float


def plan_grasp(hand: str, fingers: tuple[str, ...], object_name: str) -> GraspPlan:
    """The grasp of ``object_name`` by ``fingers`` of ``hand`` (cached: same inputs, same plan)."""
    spec = get_hand_spec(hand)
    for finger in fingers:
        check_choice("finger", finger, spec.finger_names)
    if hand not in GRASPS or len(fingers) not in GRASPS[hand]:
        counts = sorted(GRASPS.get(hand, {}))
        raise FingersMarlError(f"hand {hand!r} has no grasp for {len(fingers)} fingers; "
                               f"grasp counts are {counts} (one finger: the pin task)")
    get_object_spec(object_name)
    return _plan(hand, tuple(fingers), object_name)


@functools.lru_cache(maxsize=64)
def _plan(hand_name: str, fingers: tuple[str, ...], object_name: str) -> GraspPlan:
    settings = PlannerSettings()
    spec = get_hand_spec(hand_name)
    object_spec = get_object_spec(object_name)
    pose_table = GRASPS[hand_name][len(fingers)].pose_rad
    with World(PhysicsSettings(gravity_mps2=0.0)) as world:
        hand = world.add_hand(spec, GRASP_BASE_POSITION_M, GRASP_BASE_ORIENTATION)
        start = np.concatenate([f.lower_rad.clip(max=0.0) for f in hand.fingers])
        for finger in fingers:
            start[hand.finger_slice(finger)] = pose_table[finger]
        world.set_joint_positions(start)
        rows = [spec.finger_names.index(f) for f in fingers]
        tips = world.tip_poses()[0][rows]
        thumb = tips[0]
        others = tips[1:].mean(axis=0)
        rotation = thinnest_side_along_x(object_spec, frame_with_x_along(others - thumb))
        orientation = quaternion_from_matrix(rotation)
        probe = world.add_object(object_spec, tuple((thumb + others) / 2), orientation, mass_kg=0.0)
        tip_links = {f.tip_link for f in hand.fingers}

        opposition = (others - thumb) / np.linalg.norm(others - thumb)
        spread = tips[1:] - others
        spread -= np.outer(spread @ opposition, opposition)

        def contact_directions(scale_m: float) -> list[np.ndarray]:
            """Outward directions of the contacts: the thumb on the far side of the opposition axis,
            the other fingers on the near side, fanned out as their pre-grasp tips are."""
            directions = [-opposition]
            for lateral in spread:
                direction = opposition + lateral / scale_m
                directions.append(direction / np.linalg.norm(direction))
            return directions

        def evaluate(centre: np.ndarray) -> tuple[float, np.ndarray, dict[str, np.ndarray]]:
            world.set_joint_positions(start)
            approach = {}
            residual = 0.0
            size = extent_toward(object_spec, rotation, opposition)
            for finger, outward in zip(fingers, contact_directions(size + settings.gap_m), strict=True):
                surface = extent_toward(object_spec, rotation, outward)
                reach = surface + spec.finger(finger).tip.capsule_radius_m + settings.gap_m
                residual += _solve_tip(world, finger, centre + outward * reach, -outward, settings)
                approach[finger] = -outward
            client = world.client_id
            p.resetBasePositionAndOrientation(probe, tuple(centre), orientation, physicsClientId=client)
            touching = p.getClosestPoints(hand.body_id, probe, settings.gap_m / 2, physicsClientId=client)
            if any(pt[3] not in tip_links for pt in touching):
                residual += settings.collision_penalty_m
            return residual, world.joint_positions(), approach

        best = (np.inf, None, None, None)
        centre = (thumb + others) / 2
        for spacing in (settings.coarse_spacing_m, settings.fine_spacing_m):
            grid = spacing * np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
            for offset in grid:
                residual, q, approach = evaluate(centre + offset)
                if residual < best[0]:
                    best = (residual, q, approach, centre + offset)
            centre = best[3]
    residual, q, approach, centre = best
    if residual >= settings.collision_penalty_m:
        raise FingersMarlError(f"no collision-free grasp of {object_name!r} with {list(fingers)} of "
                               f"{hand_name!r} was found")
    return GraspPlan(hand=hand_name, fingers=fingers, object_name=object_name, joint_positions_rad=q,
                     object_position_m=centre, object_orientation_xyzw=orientation,
                     approach_directions=approach, residual_m=float(residual))


def _solve_tip(world: World, finger: str, target_m: np.ndarray, target_normal: np.ndarray,
               settings: PlannerSettings) -> float:
    """Damped least-squares IK of one tip's position and pad normal; returns the weighted residual (m)."""
    hand = world.hand
    row = hand.spec.finger_names.index(finger)
    joints = hand.finger_slice(finger)
    lower, upper = hand.fingers[row].lower_rad, hand.fingers[row].upper_rad
    weight = settings.normal_weight_m_per_rad
    residual = np.inf
    for _ in range(settings.ik_iterations):
        positions, orientations = world.tip_poses()
        normal = np.reshape(p.getMatrixFromQuaternion(orientations[row]), (3, 3)) @ (0.0, 0.0, -1.0)
        error = np.concatenate((target_m - positions[row], weight * (target_normal - normal)))
        residual = float(np.linalg.norm(error))
        if residual < 1e-4:
            break
        linear, angular = world.tip_jacobian(finger)
        # d(normal) = (angular velocity) x normal = -[normal]x angular
        skew = np.array([[0.0, -normal[2], normal[1]], [normal[2], 0.0, -normal[0]],
                         [-normal[1], normal[0], 0.0]])
        jacobian = np.vstack((linear, -weight * skew @ angular))
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + settings.ik_damping * np.eye(6), error)
        q = world.joint_positions()
        q[joints] = np.clip(q[joints] + step, lower, upper)
        world.set_joint_positions(q)
    return residual
