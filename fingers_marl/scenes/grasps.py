"""Grasp configurations: which fingers grip, where the object sits and where each pad meets it.

The paper's grasps (two-finger can, tripod ball, four-finger box, five-finger cup) come from
hand-placed poses on real hands. Here a small planner derives them from each hand's kinematics.

* ``GRASPS`` names, per hand and finger count, the fingers that grip (the first one, the thumb,
  opposes the others) and a pre-grasp pose that seeds the search.
* Each object offers contact *models*: a sphere (every pad normal through the centre), a pair of
  opposite faces (box: its two largest faces; can: its two lids) or a cylinder's side (axis vertical).
* For each model and a few start points the planner solves one bounded least-squares problem over
  the gripping fingers' joint angles, the object centre and its orientation. Its residuals, in metres:
  every pad sits ``gap_m`` off the surface with its normal along the surface normal (pad position and
  normal); force and moment balance -- the thumb pushes against the resultant of the other fingers'
  unit normals along its line of action, so the object is not pushed out on release; gravity in the
  pads' planes; contacts inside their faces; no other finger link within ``clearance_m`` of the
  object; fingertips apart; a weak pull toward the pre-grasp pose (keeps the plan deterministic and
  the pose natural).
* The best candidate (smallest cost) wins; from its contacts the per-finger closing forces that
  balance force and moment (bounded least squares on the unit contact wrenches) are stored with it.

The Wessling hand keeps its real weakness: the thumb's reach opposes the index and middle fingers
far better than the ring and little fingers (paper; docs/sources.md section 1), and the planner does not
hide it -- the little finger's contact normal stays further from anti-parallel to the thumb's.

A plan depends only on (hand, fingers, object), so it is computed once per process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pybullet as p
from scipy.optimize import least_squares, lsq_linear
from scipy.spatial.transform import Rotation

from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.scenes.geometry import frame_with_x_along, quaternion_from_matrix, thinnest_side_along_x
from fingers_marl.spec.hands import get_hand_spec, joint_name
from fingers_marl.spec.objects import ObjectSpec, get_object_spec
from fingers_marl.world import PhysicsSettings, World


@dataclass(frozen=True)
class GraspTemplate:
    """The fingers that grip with a given count (the first opposes the rest) and a pre-grasp pose."""

    fingers: tuple[str, ...]
    pose_rad: dict[str, tuple[float, ...]]
    source: str


_POSE_SOURCE = ("assumption: pre-grasp poses read off PyBullet forward kinematics (thumb pad facing "
                "the finger pads across an object-sized gap, fingers moderately flexed); the planner "
                "refines them per object")
# Allegro: thumb rotated under the palm (j12 1.3) facing the fingers, fingers flexed ~90 deg at the
# knuckles so their pads face the thumb in front of the palm.
_ALLEGRO_POSE = {"thumb": (1.3, 0.5, 0.3, 0.3), "index": (0.0, 0.5, 0.5, 0.5),
                 "middle": (0.0, 0.5, 0.5, 0.5), "ring": (0.0, 0.5, 0.5, 0.5)}
# Wessling (abd, mcp, pip; dip follows pip): thumb nearly straight so its pad faces back toward the
# palm across the object, fingers slightly flexed with their pads facing the thumb.
_WESSLING_POSE = {"thumb": (-0.3, 0.05, 0.35), "index": (0.0, 0.25, 0.1), "middle": (0.0, 0.25, 0.1),
                  "ring": (0.0, 0.25, 0.1), "little": (0.0, 0.25, 0.1)}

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

#: object -> contact models the planner tries ("sphere", "faces", "side")
CONTACT_MODELS = {"sphere": ("sphere",), "box": ("faces",), "cylinder": ("faces", "side")}


@dataclass(frozen=True)
class PlannerSettings:
    """Search and solver settings (assumptions, sized so a plan takes about a second)."""

    gap_m: float = 0.004  # fingertips start this far off the surface, then flex onto it
    clearance_m: float = 0.007  # other links keep this far from the object (gap plus 3 mm)
    face_margin_m: float = 0.008  # contacts stay this far inside a face's edges
    tip_separation_m: float = 0.002  # extra space between neighbouring fingertip capsules
    normal_weight_m_per_rad: float = 0.006  # a 1 rad pad tilt costs like 6 mm of position
    balance_weight_m: float = 0.02  # a unit of net normal direction costs like 20 mm
    gravity_weight_m: float = 0.004  # a vertical pad normal costs like 4 mm: mild, spheres allow it
    posture_weight_m_per_rad: float = 0.002
    start_offsets_m: tuple[float, ...] = (0.0, 0.012, -0.012)  # start centres along the opposition axis
    max_evaluations: int = 40
    seed_samples: int = 5  # joint-grid samples per joint for the thumb-finger seed search
    seeds_per_model: int = 3
    max_force_ratio: float = 4.0  # a finger presses at most this times the lightest one
    max_tilt_rad: float = 0.8  # pads tilted further from the surface normal are refused (~45 deg)
    accept_residual_m: float = 0.006  # plans whose pads miss the surface by more are refused


@dataclass(frozen=True)
class GraspPlan:
    """Where the object goes and where the fingers start, with the hand at the grasp base pose."""

    hand: str
    fingers: tuple[str, ...]
    object_name: str
    joint_positions_rad: np.ndarray  # all actuated joints, fingertips ``gap_m`` off the surface
    object_position_m: np.ndarray
    object_orientation_xyzw: tuple[float, float, float, float]
    approach_directions: dict[str, np.ndarray]  # world unit vectors: the surface normal into the object
    residual_m: float  # root-sum-square of the pad-on-surface and link-clearance residuals at the plan
    contact_points_m: dict[str, np.ndarray] | None = None  # planned pad contact points (world)
    force_weights: dict[str, float] | None = None  # relative normal forces that balance the object
    model: str = ""  # the contact model used ("sphere", "faces", "side")
    imbalance: float = 0.0  # |net force| / sum of forces with the force weights (0 = balanced)
    pad_normals: dict[str, np.ndarray] | None = None  # outward pad normals at the plan (world)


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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (np.cross costs more than the physics query at this size)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class _Problem:
    """One planning problem: a hand in a gravity-free world, a probe object, one contact model."""

    def __init__(self, world: World, fingers: tuple[str, ...], spec: ObjectSpec, settings: PlannerSettings,
                 start_q: np.ndarray, probe: int) -> None:
        self.world, self.fingers, self.spec, self.s = world, fingers, spec, settings
        hand = world.hand
        self.hand = hand
        self.rows = [hand.spec.finger_names.index(f) for f in fingers]
        self.slices = [hand.finger_slice(f) for f in fingers]
        self.start_q = start_q
        self.active = np.concatenate([np.arange(sl.start, sl.stop) for sl in self.slices])
        lower = np.concatenate([f.lower_rad for f in hand.fingers])
        upper = np.concatenate([f.upper_rad for f in hand.fingers])
        self.lower, self.upper = lower[self.active], upper[self.active]
        tips = [hand.spec.finger(f).tip for f in fingers]
        self.radius = np.array([t.capsule_radius_m for t in tips])
        self.pad_offset = np.array([t.capsule_offset_x_m for t in tips])  # pad centre along tip x
        self.probe = probe
        c = world.client_id
        active_tips = {(hand.fingers[r].body, hand.fingers[r].tip_link) for r in self.rows}
        # every (body, link) of the hand with a shape, but the gripping tips: the palm, then each
        # finger's links (a finger body's base has no shape)
        self.links = [(hand.palm_body, -1)] + [
            (f.body, link) for f in hand.fingers for link in range(p.getNumJoints(f.body, physicsClientId=c))
            if (f.body, link) not in active_tips]
        self.model = "sphere"
        self.rotation0 = np.eye(3)
        self.reference_q = start_q[self.active]
        # (PyBullet body, joint, variable), coupled followers (Wessling DIP) included, for fast FK
        self.joint_map: list[tuple[int, int, int]] = []
        variable = 0
        for finger in fingers:
            body = hand.fingers[hand.spec.finger_names.index(finger)].body
            joint_index = {p.getJointInfo(body, j, physicsClientId=c)[1].decode(): j
                           for j in range(p.getNumJoints(body, physicsClientId=c))}
            names = [j.name for j in hand.spec.finger(finger).actuated_joints]
            for joint in hand.spec.finger(finger).joints:
                column = names.index(joint.coupled_to or joint.name)
                self.joint_map.append((body, joint_index[joint_name(finger, joint.name)], variable + column))
            variable += len(names)

    # -- kinematics ---------------------------------------------------------------------------
    def set_q(self, q_active: np.ndarray) -> None:
        """Teleport the gripping fingers (kinematics only: the planner never steps this world)."""
        c = self.world.client_id
        for body, joint, variable in self.joint_map:
            p.resetJointState(body, joint, float(q_active[variable]), physicsClientId=c)

    def pads(self) -> tuple[np.ndarray, np.ndarray]:
        """Pad contact points (n, 3) and outward pad normals (n, 3) of the gripping fingers."""
        positions, rotations = self.world.tip_frames()
        points, normals = [], []
        for k, row in enumerate(self.rows):
            rotation = rotations[row]
            normal = rotation @ PAD_NORMAL_TIP
            points.append(positions[row] + rotation[:, 0] * self.pad_offset[k] + normal * self.radius[k])
            normals.append(normal)
        return np.array(points), np.array(normals)

    def rotation(self, rho: np.ndarray) -> np.ndarray:
        return Rotation.from_rotvec(rho).as_matrix() @ self.rotation0

    # -- residuals ----------------------------------------------------------------------------
    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.active)
        return x[:n], x[n:n + 3], x[n + 3:n + 6] if len(x) > n + 3 else np.zeros(3)

    def surface(self, k: int, centre: np.ndarray, rotation: np.ndarray, point: np.ndarray,
                normal: np.ndarray) -> tuple[list[float], np.ndarray, np.ndarray]:
        """Residuals of finger k's pad against the object surface of the current model, the contact
        point on the object and the direction the finger pushes the object there (the surface
        normal inward). Distances use the capsule's axis point behind the pad, so a tilted pad
        still measures its true clearance; tilt itself is a soft residual."""
        s, spec = self.s, self.spec
        w = s.normal_weight_m_per_rad
        core = point - normal * self.radius[k]  # on the capsule axis
        reach = self.radius[k] + s.gap_m
        if self.model == "sphere":
            self.angular += [False] * 3
            push = normal
            return list(core + normal * (spec.radius_m + reach) - centre), centre - push * spec.radius_m, push
        if self.model == "side":
            axis = rotation[:, 2]
            offset = core - centre
            radial = offset - (offset @ axis) * axis
            distance = float(np.linalg.norm(radial))
            push = -radial / max(distance, 1e-9)
            height = abs(offset @ axis) - (spec.height_m / 2 - s.face_margin_m)
            self.angular += [False, True, True, True, False]
            residual = [distance - (spec.radius_m + reach), *(w * (normal - push)), max(height, 0.0)]
            return residual, core + push * reach, push
        # opposite faces: the thumb (k == 0) on the +axis face, the others on the -axis face
        axis_index, half, lateral = self.face_axis()
        sign = 1.0 if k == 0 else -1.0
        outward = sign * rotation[:, axis_index]
        local = rotation.T @ (core - centre)
        depth = outward @ (core - centre) - (half + reach)
        residual = [*(w * (normal + outward)), depth]
        if spec.shape == "box":
            for axis, limit in lateral:
                residual.append(max(abs(local[axis]) - (limit - s.face_margin_m), 0.0))
        else:
            radial = np.hypot(local[0], local[1])
            residual.append(max(radial - (spec.radius_m - s.face_margin_m), 0.0))
        self.angular += [True] * 3 + [False] * (len(residual) - 3)
        return residual, core - outward * reach, -outward

    def face_axis(self) -> tuple[int, float, list[tuple[int, float]]]:
        """The object axis across the gripped faces, its half extent and the in-face half extents."""
        spec = self.spec
        if spec.shape == "box":
            axis = int(np.argmin(spec.half_extents_m))
            lateral = [(a, spec.half_extents_m[a]) for a in range(3) if a != axis]
            return axis, spec.half_extents_m[axis], lateral
        return 2, spec.height_m / 2, []

    def residuals(self, x: np.ndarray) -> np.ndarray:
        s = self.s
        q, centre, rho = self.split(x)
        self.set_q(q)
        rotation = self.rotation(rho)
        points, normals = self.pads()
        out: list[float] = []
        self.angular: list[bool] = []
        contacts, pushes = [], []
        for k in range(len(self.fingers)):
            residual, contact, push = self.surface(k, centre, rotation, points[k], normals[k])
            out += residual
            contacts.append(contact)
            pushes.append(push)
        self.n_surface = len(out)
        self.contacts, self.pushes = np.array(contacts), np.array(pushes)
        # Balance: the thumb pushes against the others' resultant, along its line of action.
        others = self.pushes[1:].sum(axis=0)
        size = max(float(np.linalg.norm(others)), 1e-6)
        moment = sum(_cross(contacts[k] - centre, pushes[k]) for k in range(1, len(self.fingers)))
        out += list(s.balance_weight_m * (pushes[0] + others / size))
        out += list(_cross(contacts[0] - centre, pushes[0]) + moment / size)
        # Weight: the centre of mass on the contacts' line of action, so gravity turns nothing
        # (point contacts resist turning only through their small spinning friction).
        offset = self.contacts.mean(axis=0) - centre
        if self.model == "faces":
            across = rotation[:, self.face_axis()[0]]
            out += list(offset - (offset @ across) * across)
        elif self.model == "side":
            out.append(float(offset @ rotation[:, 2]))
        # Gravity in the pads' planes; on a sphere only on balance (a tripod's pads tilt up and down).
        vertical = normals[:, 2] if self.model != "sphere" else normals[:, 2].sum(keepdims=True)
        out += list(s.gravity_weight_m * vertical)
        out += list(s.posture_weight_m_per_rad * (q - self.reference_q))
        self.n_before_clearance = len(out)
        out += list(self.clearance(centre, rotation))
        for a in range(len(self.fingers)):
            for b in range(a + 1, len(self.fingers)):
                limit = self.radius[a] + self.radius[b] + s.tip_separation_m
                out.append(max(limit - float(np.linalg.norm(points[a] - points[b])), 0.0))
        return np.array(out)

    def clearance(self, centre: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Per link (other than the gripping tips): how far it intrudes into the clearance zone."""
        c = self.world.client_id
        p.resetBasePositionAndOrientation(self.probe, tuple(centre), quaternion_from_matrix(rotation),
                                          physicsClientId=c)
        limit = self.s.clearance_m
        intrusion = dict.fromkeys(self.links, 0.0)
        for body in self.hand.bodies:
            for pt in p.getClosestPoints(body, self.probe, limit, physicsClientId=c):
                if (body, pt[3]) in intrusion:
                    intrusion[(body, pt[3])] = max(intrusion[(body, pt[3])], limit - pt[8])
        return np.array([intrusion[link] for link in self.links])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        base = self.residuals(x)
        jac = np.zeros((len(base), len(x)))
        for i in range(len(x)):
            step = 1e-6
            shifted = x.copy()
            if i < len(self.active) and shifted[i] + step > self.upper[i]:
                step = -step
            shifted[i] += step
            jac[:, i] = (self.residuals(shifted) - base) / step
        return jac

    # -- solving ------------------------------------------------------------------------------
    def solve(self, model: str, center0: np.ndarray, rotation0: np.ndarray,
              q0: np.ndarray) -> tuple[float, np.ndarray]:
        """Bounded least squares from joint angles ``q0`` (also the posture reference)."""
        self.model = model
        self.rotation0 = rotation0
        q0 = np.clip(q0, self.lower, self.upper)
        self.reference_q = q0
        free = 3 if model == "sphere" else 6  # a sphere's orientation does not matter
        x0 = np.concatenate([q0, center0, np.zeros(free - 3)])
        big = np.full(free, np.inf)
        lower = np.concatenate([self.lower, -big])
        upper = np.concatenate([self.upper, big])
        result = least_squares(self.residuals, x0, jac=self.jacobian, bounds=(lower, upper), method="trf",
                               max_nfev=self.s.max_evaluations, x_scale="jac")
        return float(np.sqrt(2 * result.cost)), result.x

    def hard_residual(self, x: np.ndarray) -> float:
        """Root-sum-square of what must hold (pads at the surface and inside their faces, links
        clear), metres. Pad tilt is left out: a capsule pad tilted by less than the friction angle
        holds as well (``misalignment_rad`` checks it)."""
        r = self.residuals(x)
        clear = r[self.n_before_clearance:self.n_before_clearance + len(self.links)]
        surface = r[:self.n_surface][~np.array(self.angular)]
        return float(np.sqrt(np.sum(surface ** 2) + np.sum(clear ** 2)))


def _finger_samples(problem: _Problem, k: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint-grid samples of gripping finger k: joint angles, pad points and pad normals."""
    sl = problem.slices[k]
    columns = np.arange(len(problem.active))[[problem.active[i] in range(sl.start, sl.stop)
                                              for i in range(len(problem.active))]]
    axes = [np.linspace(problem.lower[c], problem.upper[c], count) for c in columns]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T
    q = problem.reference_q.copy()
    angles, points, normals = [], [], []
    for row in grid:
        q[columns] = row
        problem.set_q(q)
        pts, nrm = problem.pads()
        angles.append(row)
        points.append(pts[k])
        normals.append(nrm[k])
    return np.array(angles), np.array(points), np.array(normals)


def _pair_seeds(problem: _Problem, model: str, samples: list, settings: PlannerSettings) -> list[np.ndarray]:
    """Start poses from a grid search over the thumb and the first finger: pads about one object
    width apart, facing one another along the line between them, normals level. The remaining
    fingers copy the first finger's angles (the fingers of each hand are alike)."""
    spec = problem.spec
    width = {"sphere": 2 * spec.radius_m, "side": 2 * spec.radius_m,
             "faces": 2 * problem.face_axis()[1]}[model] + 2 * settings.gap_m
    (qt, pt, nt), (qo, po, no) = samples
    between = po[None, :, :] - pt[:, None, :]
    length = np.linalg.norm(between, axis=2)
    u = between / length[:, :, None]
    score = ((1 + nt @ no.T) + (1 - np.einsum("ik,ijk->ij", nt, u)) + (1 + np.einsum("jk,ijk->ij", no, u))
             + np.abs(nt[:, 2])[:, None] + np.abs(no[:, 2])[None, :]
             + np.abs(length - width) / 0.01)
    seeds: list[np.ndarray] = []
    used: set[int] = set()
    for flat in np.argsort(score, axis=None, kind="stable"):
        i, j = np.unravel_index(flat, score.shape)
        if i in used:
            continue
        used.add(int(i))
        q = problem.reference_q.copy()
        n_thumb = len(qt[i])
        q[:n_thumb] = qt[i]
        for k in range(1, len(problem.fingers)):
            start = sum(sl.stop - sl.start for sl in problem.slices[:k])
            q[start:start + len(qo[j])] = qo[j]
        seeds.append(q)
        if len(seeds) >= settings.seeds_per_model:
            break
    return seeds


def _plan_frames(model: str, spec: ObjectSpec, opposition: np.ndarray) -> np.ndarray:
    """Start orientation of the object: its gripped axis along the thumb-to-fingers line."""
    horizontal = opposition.copy()
    horizontal[2] = 0.0
    frame = frame_with_x_along(horizontal if np.linalg.norm(horizontal) > 1e-6 else opposition)
    if model == "faces" and spec.shape == "box":
        return thinnest_side_along_x(spec, frame)  # permutes so the thinnest axis is frame x
    if model == "faces":  # cylinder lids: the cylinder axis (object z) along frame x
        return np.column_stack((frame[:, 1], frame[:, 2], frame[:, 0]))
    return frame  # sphere, cylinder side: object z up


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
        start = world.joint_positions()
        probe = world.add_object(object_spec, (0.0, 0.0, -1.0), mass_kg=0.0)
        problem = _Problem(world, fingers, object_spec, settings, start, probe)
        template_q = start[problem.active]
        samples = [_finger_samples(problem, k, settings.seed_samples) for k in range(2)]
        best = None
        for model in CONTACT_MODELS[object_spec.shape]:
            seeds = [template_q] + _pair_seeds(problem, model, samples, settings)
            for q0 in seeds:
                problem.set_q(q0)
                points, _ = problem.pads()
                thumb, others = points[0], points[1:].mean(axis=0)
                opposition = (thumb - others) / np.linalg.norm(thumb - others)  # fingers -> thumb
                rotation0 = _plan_frames(model, object_spec, opposition)
                if model == "faces":
                    axis_index, _, _ = problem.face_axis()
                    if rotation0[:, axis_index] @ opposition < 0:  # the thumb's face is +axis: turn
                        flip = np.ones(3)
                        flip[[axis_index, (axis_index + 1) % 3]] = -1.0
                        rotation0 = rotation0 @ np.diag(flip)
                cost, x = problem.solve(model, (thumb + others) / 2, rotation0, q0)
                hard = problem.hard_residual(x)
                # feasible plans first (pads on the surface, links clear), then the lowest total cost
                key = (hard > settings.accept_residual_m, cost)
                if best is None or key < best[0]:
                    best = (key, x, model, rotation0, hard, q0)
        _, x, model, rotation0, cost, q0 = best
        problem.model, problem.rotation0, problem.reference_q = model, rotation0, q0
        q, centre, rho = problem.split(x)
        problem.set_q(q)
        rotation = problem.rotation(rho)
        problem.residuals(x)
        points, pushes = problem.contacts, problem.pushes
        _, normals = problem.pads()
        joint_positions = world.joint_positions()
        intrusion = float(problem.clearance(centre, rotation).max(initial=0.0))
    weights, imbalance = _force_weights(points, pushes, centre, settings.max_force_ratio)
    tilt = float(np.max(np.arccos(np.clip(np.sum(normals * pushes, axis=1), -1.0, 1.0))))
    if cost > settings.accept_residual_m or tilt > settings.max_tilt_rad:
        raise FingersMarlError(
            f"no collision-free grasp of {object_name!r} with {list(fingers)} of {hand_name!r} was found "
            f"(best residual {cost * 1e3:.1f} mm, link intrusion {intrusion * 1e3:.1f} mm, pad tilt "
            f"{np.degrees(tilt):.0f} deg, model {model!r})")
    return GraspPlan(hand=hand_name, fingers=fingers, object_name=object_name,
                     joint_positions_rad=joint_positions, object_position_m=centre,
                     object_orientation_xyzw=quaternion_from_matrix(rotation),
                     approach_directions={f: pushes[k] for k, f in enumerate(fingers)},
                     residual_m=cost,
                     contact_points_m={f: points[k] for k, f in enumerate(fingers)},
                     force_weights={f: float(weights[k]) for k, f in enumerate(fingers)},
                     model=model, imbalance=imbalance,
                     pad_normals={f: normals[k] for k, f in enumerate(fingers)})


def _force_weights(points: np.ndarray, normals: np.ndarray, centre: np.ndarray,
                   max_ratio: float) -> tuple[np.ndarray, float]:
    """Relative normal forces (lightest 1) that best cancel the net force and moment of the contacts.

    Bounded least squares on the unit contact wrenches: min |sum f_i [n_i, (x_i - c) x n_i / L]|
    with 1 <= f_i <= ``max_ratio`` (L = 50 mm makes moments comparable to forces).
    """
    lever = 0.05
    wrench = np.vstack([normals.T, np.cross(points - centre, normals).T / lever])
    solution = lsq_linear(wrench, np.zeros(6), bounds=(1.0, max_ratio)).x
    weights = solution / solution.min()
    imbalance = float(np.linalg.norm(normals.T @ weights) / weights.sum())
    return weights, imbalance
