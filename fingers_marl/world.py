"""One PyBullet client: stepping, friction rules, actuation, per-fingertip contact state.

The world owns the only mutable simulator state. Everything else sees contact states
(``fingers_marl.contact.ContactState``) and joint states, so another physics engine could stand
in for this module. Several worlds can live in one process: each has its own client and nothing
is kept at module level.

Actuation follows docs/sources.md section 5: a commanded joint velocity is integrated into a position
set-point held by PyBullet's torque-limited position servo; the compliant BioTac-like fingertip
(contact stiffness about 1e4 N/m) turns the set-point's lead into force gradually, so pushing into
a contact builds force instead of jumping to the torque limit. A coupled joint (a Wessling DIP)
has such a servo too, on its driver's command (``World._coupled_servos`` says why not a gear).

The hand is loaded as one fixed-base body per finger beside a fixed palm body (see
``fingers_marl.urdf``); the hand's bodies do not collide with each other, as the links of one
body do not. Why: Bullet's multibody solver works, for every contact and motor row, on vectors of
6 + the body's joints (10 for a 4-joint finger, 26 for the 20-joint Wessling hand as one body). On
the Wessling five-finger cup grip (dt 1 ms, 150 iterations) a bare physics step split took about
half the time of one with the hand as one body, with the same contacts, normal forces within
0.03 N and the cup within 0.1 mm after 0.5 s (benchmarks/world_speed.py and physics_iterations.py
measure the rates; docs/results.md has the figures). The fingers, like the
paper's, then interact only through the object.

Contact state comes from one ``getContactPoints`` query for the whole scene per physics step. Sign rule
(docs/sources.md section 5): ``contactNormalOnB`` points from B to A, and the reported lateral friction
acts on the body with the lower unique id, whatever the query order.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from dataclasses import dataclass, replace

import numpy as np
import pybullet as p

from fingers_marl.constants import GRAVITY_MPS2, PAD_NORMAL_TIP, SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.spec.hands import FingerSpec, HandSpec, joint_name
from fingers_marl.spec.objects import FixtureSpec, ObjectSpec
from fingers_marl.tip_velocity import JointRange, damped_least_squares
from fingers_marl.urdf import hand_part_urdf_paths

#: a contact-state row of a tip that touches nothing: [N, friction, location, normal, sliding, mu],
#: its normal the pad's
_NO_CONTACT_ROW = (0.0,) * 7 + PAD_NORMAL_TIP + (0.0,) * 4


#: 100-150 for hands; 10-20 drop the object (docs/sources.md section 5)
DEFAULT_SOLVER_ITERATIONS = 150


@dataclass(frozen=True)
class PhysicsSettings:
    """Solver settings; the defaults are the ones docs/sources.md section 5 measured for hands."""

    dt_s: float = 1e-3  # 1 kHz; 240 Hz grasps are unusable (docs/sources.md section 5)
    #: solver iterations per physics step; None: the hand's own count (``HandSpec.solver_iterations``)
    #: once a hand is added, DEFAULT_SOLVER_ITERATIONS before; a number overrides every hand's
    solver_iterations: int | None = None
    gravity_mps2: float = -GRAVITY_MPS2  # along world z
    friction_anchor: bool = True  # removes creep above the Coulomb threshold (docs/sources.md section 5)
    #: a contact point counts when its normal force exceeds this (assumption: far below BioTac's
    #: Pdc resolution of 0.0365 kPa per count, docs/sources.md section 2)
    contact_force_threshold_n: float = 1e-4
    #: the position set-point may lead the measured joint angle by at most this (assumption: keeps a
    #: blocked finger from winding up; with a 1e4 N/m tip on a 0.1 m lever 0.1 rad is 100 N, beyond
    #: every torque limit, so it never limits a real press)
    max_setpoint_lead_rad: float = 0.1
    #: position-servo gain of PyBullet's motor (assumption, tuned with the compliant tips)
    #: damping of the tip-velocity to joint-velocity map (assumption: about a tenth of a finger
    #: link, so joints stay finite at stretched poses)
    tip_velocity_damping_m: float = 0.01
    servo_position_gain: float = 0.3
    servo_velocity_gain: float = 1.0


def _relative_surface_velocity(point_m: tuple, link_state: tuple, other_motion: tuple) -> tuple:
    """At a contact point (world frame), the link's surface velocity v + w x r minus the touched
    body's: ``link_state`` as ``getLinkState`` gives it with velocities, ``other_motion`` as
    ``World._body_motion`` (position, linear and angular velocity)."""
    px, py, pz = point_m
    (tx, ty, tz), (tvx, tvy, tvz), (twx, twy, twz) = link_state[0], link_state[6], link_state[7]
    ox, oy, oz, ovx, ovy, ovz, owx, owy, owz = other_motion
    rx, ry, rz = px - tx, py - ty, pz - tz
    sx, sy, sz = px - ox, py - oy, pz - oz
    return ((tvx + twy * rz - twz * ry) - (ovx + owy * sz - owz * sy),
            (tvy + twz * rx - twx * rz) - (ovy + owz * sx - owx * sz),
            (tvz + twx * ry - twy * rx) - (ovz + owx * sy - owy * sx))


def check_display(argument: str) -> None:
    """PyBullet's GUI on a machine without a display ends the process instead of raising: refuse it
    first (Linux and other X11 systems; macOS and Windows always have a display)."""
    if sys.platform.startswith(("linux", "freebsd")) and not (os.environ.get("DISPLAY")
                                                             or os.environ.get("WAYLAND_DISPLAY")):
        raise FingersMarlError(f"{argument} needs a display, and this machine has none ($DISPLAY is not "
                               "set); use render_mode='rgb_array' (TinyRenderer works headless)")


@dataclass(frozen=True)
class Camera:
    """A camera orbiting a target (assumption for the defaults: a side view, along the wall in
    ``pin``, so neither the wall nor the palm hides the contact)."""

    distance_m: float = 0.35
    yaw_deg: float = 0.0
    pitch_deg: float = -20.0
    fov_deg: float = 50.0
    near_m: float = 0.01
    far_m: float = 3.0


#: the world's own bookkeeping that a snapshot carries beside PyBullet's saveState
_SNAPSHOT_FIELDS = ("_setpoints_rad", "_velocity_command_rad_s", "_joint_forces", "_wrenches", "time_s",
                    "_contact", "_hand_points", "_joint_reads", "_friction", "_mass_kg")


@dataclass(frozen=True)
class WorldSnapshot:
    """A saved moment of one world (:meth:`World.snapshot`)."""

    state_id: int
    fields: dict


def _copy(value: object) -> object:
    return value.copy() if isinstance(value, np.ndarray | dict) else value


@dataclass
class FingerJoints:
    """The PyBullet body of one finger, its actuated joints' indices in it and their limits."""

    name: str
    body: int
    joint_indices: list[int]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_torque_nm: np.ndarray
    max_velocity_rad_s: np.ndarray
    tip_link: int


@dataclass
class HandInWorld:
    """A hand loaded into a world: its palm body, its fingers' bodies, joints and fingertip links."""

    spec: HandSpec
    palm_body: int
    fingers: list[FingerJoints]

    @property
    def bodies(self) -> list[int]:
        """Every PyBullet body of the hand: the palm, then the fingers in the hand's order."""
        return [self.palm_body] + [f.body for f in self.fingers]

    @property
    def actuated_joints(self) -> list[tuple[int, int]]:
        """(body, joint index) of each entry of the hand's actuated-joint vector."""
        return [(f.body, j) for f in self.fingers for j in f.joint_indices]

    @property
    def n_actuated(self) -> int:
        return sum(len(f.joint_indices) for f in self.fingers)

    def finger_slice(self, finger: str) -> slice:
        """Where ``finger``'s joints sit in the hand's actuated-joint vector."""
        start = 0
        for f in self.fingers:
            if f.name == finger:
                return slice(start, start + len(f.joint_indices))
            start += len(f.joint_indices)
        check_choice("finger", finger, [f.name for f in self.fingers])
        raise AssertionError("unreachable")


class World:
    """A PyBullet scene at 1 kHz with one hand, objects and fixtures."""

    def __init__(self, settings: PhysicsSettings | None = None, *, gui: bool = False) -> None:
        self.settings = settings or PhysicsSettings()
        if gui:
            check_display("gui=True")
        self._client = p.connect(p.GUI if gui else p.DIRECT)
        if self._client < 0:
            raise FingersMarlError("could not connect to PyBullet (gui=True needs a display)")
        self.reset()

    # -- life cycle ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Empty the scene and apply the solver settings (deterministic: docs/sources.md section 5)."""
        c = self._client
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.settings.dt_s,
            numSolverIterations=self.settings.solver_iterations or DEFAULT_SOLVER_ITERATIONS,  # no hand yet
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        p.setGravity(0, 0, self.settings.gravity_mps2, physicsClientId=c)
        self.hand: HandInWorld | None = None
        self._setpoints_rad = np.zeros(0)
        self._velocity_command_rad_s = np.zeros(0)
        self._friction: dict[tuple[int, int], float] = {}
        self._mass_kg: dict[int, float] = {}  # objects' masses, kept like friction (see restore)
        self._inertia_per_kg: dict[int, tuple[float, float, float]] = {}
        self._static_bodies: set[int] = set()
        self._contact = ContactState.empty(0)
        self._hand_points: tuple = ()  # every contact point of the hand at the last physics step
        self._joint_reads: tuple | None = None  # see _read_joints
        self._joint_forces: dict[tuple[int, int], float] = {}
        self._wrenches: dict[int, tuple[list[float], list[float]]] = {}
        self.time_s = 0.0

    def close(self) -> None:
        if self.is_connected:
            p.disconnect(self._client)
        self._client = -1

    @property
    def is_connected(self) -> bool:
        """False once closed."""
        return self._client >= 0 and bool(p.isConnected(self._client))

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass

    def __reduce_ex__(self, protocol: object) -> tuple:
        """Refused: a copy would hold the same PyBullet client, so two owners would step one
        simulation (and the first copy collected would disconnect it for the other)."""
        raise FingersMarlError("a World cannot be copied or pickled: it holds a PyBullet client of this "
                               "process; make a new World (a copied env makes its own at reset())")

    def set_solver_iterations(self, iterations: int) -> None:
        """Change the solver's iteration count from the next step on (keeps everything else)."""
        if not isinstance(iterations, numbers.Real) or isinstance(iterations, bool) \
                or int(iterations) != iterations or iterations < 1:
            raise FingersMarlError(f"iterations={iterations!r} is not allowed; it must be an integer >= 1")
        p.setPhysicsEngineParameter(numSolverIterations=int(iterations), physicsClientId=self._client)
        self.settings = replace(self.settings, solver_iterations=int(iterations))

    @property
    def solver_iterations(self) -> int:
        """The solver's iteration count: the settings' if they name one, else the hand's, else the default."""
        if self.settings.solver_iterations is not None:
            return self.settings.solver_iterations
        return self.hand.spec.solver_iterations if self.hand is not None else DEFAULT_SOLVER_ITERATIONS

    @property
    def client_id(self) -> int:
        return self._client

    # -- snapshots ----------------------------------------------------------------------------
    def snapshot(self) -> WorldSnapshot:
        """The simulator's state and the world's own bookkeeping (servo set-points, held forces,
        friction cache, last contact state), for :meth:`restore`: closing a grasp takes simulated
        seconds, restoring it milliseconds, with bitwise the same state (docs/sources.md section 5)."""
        state_id = p.saveState(physicsClientId=self._client)
        return WorldSnapshot(state_id, {name: _copy(getattr(self, name)) for name in _SNAPSHOT_FIELDS})

    def restore(self, snapshot: WorldSnapshot) -> None:
        """Back to the moment of ``snapshot`` (taken from this world since its last :meth:`reset`)."""
        p.restoreState(snapshot.state_id, physicsClientId=self._client)
        c = self._client
        for (body, link), mu in snapshot.fields["_friction"].items():
            if self._friction.get((body, link)) != mu:  # saveState keeps poses, not dynamics
                p.changeDynamics(body, link, lateralFriction=mu, physicsClientId=c)
        for body, mass in snapshot.fields["_mass_kg"].items():
            if self._mass_kg.get(body) != mass:
                self._change_mass(body, mass)
        for name, value in snapshot.fields.items():
            setattr(self, name, _copy(value))
        if self.hand is not None:
            self._send_setpoints()

    # -- rendering ----------------------------------------------------------------------------
    def render_rgb(self, width: int, height: int, camera: Camera, target_m: np.ndarray) -> np.ndarray:
        """An (height, width, 3) uint8 image through TinyRenderer, which works headless."""
        c = self._client
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[float(v) for v in target_m], distance=camera.distance_m,
            yaw=camera.yaw_deg, pitch=camera.pitch_deg, roll=0.0, upAxisIndex=2, physicsClientId=c)
        projection = p.computeProjectionMatrixFOV(camera.fov_deg, width / height, camera.near_m,
                                                  camera.far_m, physicsClientId=c)
        _, _, rgba, _, _ = p.getCameraImage(width, height, view, projection, renderer=p.ER_TINY_RENDERER,
                                            physicsClientId=c)
        return np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[:, :, :3].copy()

    # -- building -----------------------------------------------------------------------------
    def add_hand(
        self,
        spec: HandSpec,
        base_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        base_orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    ) -> HandInWorld:
        """Load ``spec`` (URDFs generated from its tables: the palm and one body per finger, all
        with fixed bases at the palm's pose) and set up its servos."""
        if self.hand is not None:
            raise FingersMarlError("this world has a hand already; one hand per world")
        c = self._client
        palm_path, finger_paths = hand_part_urdf_paths(spec)

        def load(path: object) -> int:
            return p.loadURDF(str(path), base_position_m, base_orientation_xyzw, useFixedBase=True,
                              flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)

        palm = load(palm_path)
        self._joint_index: dict[str, tuple[int, int]] = {}  # URDF joint name -> (body, joint index)
        self._joint_axis: dict[tuple[int, int], tuple[float, ...]] = {}
        fingers = [self._finger_joints(finger, load(finger_paths[finger.name])) for finger in spec.fingers]
        self.hand = HandInWorld(spec=spec, palm_body=palm, fingers=fingers)
        if self.settings.solver_iterations is None:
            p.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, physicsClientId=c)
        self._hand_bodies = self.hand.bodies
        self._hand_body_set = frozenset(self._hand_bodies)
        self._filter_hand_collisions(palm, fingers)
        for body in self._hand_bodies:
            self._cache_friction(body)
        self._finger_names = [f.name for f in fingers]
        self._tip_row = {(f.body, f.tip_link): i for i, f in enumerate(fingers)}
        self._tips = [(f.body, f.tip_link) for f in fingers]
        n = self.hand.n_actuated
        # limits of the actuated-joint vector, fixed once: the per-step set-point update reads them
        self._lower = np.concatenate([f.lower_rad for f in fingers])
        self._upper = np.concatenate([f.upper_rad for f in fingers])
        self._max_torques = np.concatenate([f.max_torque_nm for f in fingers])
        self._speed_limits = np.concatenate([f.max_velocity_rad_s for f in fingers])
        self._set_up_servos(spec, fingers)
        self._setpoints_rad = np.zeros(n)
        self._velocity_command_rad_s = np.zeros(n)
        self._contact = ContactState.empty(len(fingers))
        self.set_joint_positions(np.zeros(n))
        return self.hand

    def _finger_joints(self, finger: FingerSpec, body: int) -> FingerJoints:
        """A loaded finger body: its joints recorded by URDF name and axis, its actuated joints with
        their limits, its tip link (which gets the friction anchor)."""
        c = self._client
        tip_link = -1
        for j in range(p.getNumJoints(body, physicsClientId=c)):
            info = p.getJointInfo(body, j, physicsClientId=c)
            self._joint_index[info[1].decode()] = (body, j)
            self._joint_axis[(body, j)] = info[13]
            if info[12].decode() == f"{finger.name}_tip":
                tip_link = j
        actuated = finger.actuated_joints
        joints = FingerJoints(
            name=finger.name,
            body=body,
            joint_indices=[self._joint_index[joint_name(finger.name, j.name)][1] for j in actuated],
            lower_rad=np.array([j.lower_rad for j in actuated]),
            upper_rad=np.array([j.upper_rad for j in actuated]),
            max_torque_nm=np.array([j.max_torque_nm for j in actuated]),
            max_velocity_rad_s=np.array([j.max_velocity_rad_s for j in actuated]),
            tip_link=tip_link,
        )
        p.changeDynamics(body, tip_link, frictionAnchor=int(self.settings.friction_anchor), physicsClientId=c)
        return joints

    def _filter_hand_collisions(self, palm: int, fingers: list[FingerJoints]) -> None:
        """No link of the hand touches another, as PyBullet collides no two links of one body: a
        pair filter for every pair of shaped links across the hand's bodies (a finger body's base
        has no shape). Collision groups would do it in fewer calls, but PyBullet does not apply
        them to a fixed base: the palm still met the fingers' first links."""
        c = self._client
        shaped = [(palm, -1)] + [(f.body, link) for f in fingers
                                 for link in range(p.getNumJoints(f.body, physicsClientId=c))]
        for i, (body_a, link_a) in enumerate(shaped):
            for body_b, link_b in shaped[i + 1:]:
                if body_a != body_b:
                    p.setCollisionFilterPair(body_a, body_b, link_a, link_b, 0, physicsClientId=c)

    def _set_up_servos(self, spec: HandSpec, fingers: list[FingerJoints]) -> None:
        """The servo calls' fixed arguments per finger body, as the lists PyBullet takes: the actuated
        joints, then the coupled ones, each of which servos to its driver's command (see
        _coupled_servos for why not a gear constraint). _servo_command maps the servo vector (every
        body's servos in turn) to the actuated-joint vector; a group's slice is its part of it."""
        self._servo_groups, commands = [], []
        for f, finger in zip(fingers, spec.fingers, strict=True):
            part = self.hand.finger_slice(f.name)
            passive, drivers, passive_torques = self._coupled_servos(finger)
            joints = f.joint_indices + passive
            start = sum(len(command) for command in commands)
            drivers_in_hand = part.start + np.array(drivers, dtype=int)
            commands.append(np.r_[np.arange(part.start, part.stop), drivers_in_hand])
            k = len(joints)
            self._servo_groups.append((f.body, joints, slice(start, start + k),
                                       self._max_torques[part].tolist() + passive_torques,
                                       [self.settings.servo_position_gain] * k,
                                       [self.settings.servo_velocity_gain] * k))
        self._servo_command = np.concatenate(commands)

    def add_object(
        self,
        spec: ObjectSpec,
        position_m: tuple[float, float, float],
        orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
        *,
        mass_kg: float | None = None,
    ) -> int:
        """Create ``spec`` as a primitive rigid body; ``mass_kg`` overrides the table (randomisation)."""
        c = self._client
        if spec.shape == "sphere":
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=spec.radius_m, physicsClientId=c)
        elif spec.shape == "cylinder":
            shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=spec.radius_m, height=spec.height_m,
                                           physicsClientId=c)
        else:
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.half_extents_m, physicsClientId=c)
        mass = spec.mass_kg if mass_kg is None else mass_kg
        body = p.createMultiBody(mass, shape, -1, position_m, orientation_xyzw, physicsClientId=c)
        dynamics = dict(lateralFriction=spec.lateral_friction, spinningFriction=0.0, rollingFriction=0.0,
                        frictionAnchor=int(self.settings.friction_anchor))
        if spec.contact_stiffness_n_per_m is not None:
            dynamics.update(contactStiffness=spec.contact_stiffness_n_per_m,
                            contactDamping=spec.contact_damping_n_s_per_m)
        if spec.thin_walled and spec.shape == "cylinder":
            r, h = spec.radius_m, spec.height_m
            lateral = mass * (r * r / 2 + h * h / 12)
            dynamics["localInertiaDiagonal"] = (lateral, lateral, mass * r * r)
        p.changeDynamics(body, -1, physicsClientId=c, **dynamics)
        self._cache_friction(body)
        if mass > 0:
            inertia = p.getDynamicsInfo(body, -1, physicsClientId=c)[2]
            self._inertia_per_kg[body] = tuple(float(i) / mass for i in inertia)
            self._mass_kg[body] = float(mass)
        return body

    def add_fixture(
        self,
        spec: FixtureSpec,
        position_m: tuple[float, float, float],
        orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
    ) -> int:
        """A static box (mass 0): table, wall or support plate."""
        c = self._client
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=spec.half_extents_m, physicsClientId=c)
        body = p.createMultiBody(0.0, shape, -1, position_m, orientation_xyzw, physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=spec.lateral_friction,
                         frictionAnchor=int(self.settings.friction_anchor), physicsClientId=c)
        self._static_bodies.add(body)
        self._cache_friction(body)
        return body

    def fix_body(self, body: int) -> int:
        """Hold ``body`` where it is with a fixed constraint (data collection); returns the constraint."""
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=self._client)
        return p.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0), position,
                                  childFrameOrientation=orientation, physicsClientId=self._client)

    def release(self, constraint: int) -> None:
        p.removeConstraint(constraint, physicsClientId=self._client)

    def register_body(self, body: int) -> None:
        """Make a body built elsewhere (a scene's scripted human finger) known to the contact query."""
        self._cache_friction(body)

    def _cache_friction(self, body: int) -> None:
        c = self._client
        for link in range(-1, p.getNumJoints(body, physicsClientId=c)):
            self._friction[(body, link)] = p.getDynamicsInfo(body, link, physicsClientId=c)[1]

    def set_constraint_max_force(self, constraint: int, max_force_n: float) -> None:
        """The most force a constraint may apply (a hold handed over gradually to the fingers)."""
        if not max_force_n >= 0:
            raise FingersMarlError(f"max_force_n={max_force_n!r} is not allowed; it must be >= 0")
        p.changeConstraint(constraint, maxForce=max_force_n, physicsClientId=self._client)

    def set_mass(self, body: int, mass_kg: float) -> None:
        """Change an object's mass on a built scene, its inertia scaled with it (domain randomisation
        without rebuilding); :meth:`restore` puts the snapshot's mass back."""
        if body not in self._mass_kg:
            raise FingersMarlError(f"body={body!r} is not allowed; only objects added with a mass "
                                   f"({sorted(self._mass_kg)}) can change it")
        if not (isinstance(mass_kg, numbers.Real) and math.isfinite(mass_kg) and mass_kg > 0):
            raise FingersMarlError(f"mass_kg={mass_kg!r} is not allowed; it must be a finite number > 0")
        if self._mass_kg[body] != mass_kg:
            self._change_mass(body, float(mass_kg))

    def body_mass_kg(self, body: int) -> float:
        """The body's mass as the simulator has it."""
        return float(p.getDynamicsInfo(body, -1, physicsClientId=self._client)[0])

    def _change_mass(self, body: int, mass_kg: float) -> None:
        inertia = [i * mass_kg for i in self._inertia_per_kg[body]]
        p.changeDynamics(body, -1, mass=mass_kg, localInertiaDiagonal=inertia, physicsClientId=self._client)
        self._mass_kg[body] = mass_kg

    def set_lateral_friction(self, body: int, link: int, mu: float) -> None:
        """Change one link's friction (domain randomisation); keeps the cached value in step."""
        if not mu >= 0:
            raise FingersMarlError(f"lateral friction mu={mu!r} is not allowed; it must be >= 0")
        p.changeDynamics(body, link, lateralFriction=mu, physicsClientId=self._client)
        self._friction[(body, link)] = mu

    # -- actuation ----------------------------------------------------------------------------
    def _require_hand(self) -> HandInWorld:
        if self.hand is None:
            raise FingersMarlError("this world has no hand yet; call add_hand first")
        return self.hand

    def set_joint_positions(self, positions_rad: np.ndarray) -> None:
        """Teleport the actuated joints (and their coupled followers) and hold them there."""
        hand = self._require_hand()
        q = self._check_joint_vector("positions_rad", positions_rad)
        q = np.clip(q, self._lower, self._upper)
        c = self._client
        for (body, index), value in zip(hand.actuated_joints, q, strict=True):
            p.resetJointState(body, index, float(value), physicsClientId=c)
        self._reset_coupled_followers()
        self._joint_reads = None
        self._setpoints_rad = q.copy()
        self._velocity_command_rad_s[:] = 0.0
        self._send_setpoints()

    def command_joint_velocities(self, velocities_rad_s: np.ndarray) -> None:
        """Hold these actuated-joint velocities (clipped to each joint's limit) until the next command.

        A stop is sent to the servos at once: they would keep the last moving step's target velocity,
        whose feed-forward went on pressing a held finger (0.05..0.1 N on the Allegro 4-finger box
        grip after its closing) until the next motion."""
        qdot = self._check_joint_vector("velocities_rad_s", velocities_rad_s)
        was_moving = bool(self._velocity_command_rad_s.any())
        # a maximum/minimum pair: np.clip costs several times more on a few values (per env step)
        self._velocity_command_rad_s = np.minimum(np.maximum(qdot, -self._speed_limits), self._speed_limits)
        if was_moving and not self._velocity_command_rad_s.any():
            self._send_setpoints()

    def _check_joint_vector(self, argument: str, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        self._require_hand()
        n = len(self._lower)  # the hand's property builds its sum anew each call
        if values.shape != (n,):
            raise FingersMarlError(f"{argument} has shape {values.shape}; this hand needs ({n},)")
        if not np.isfinite(values).all():
            raise FingersMarlError(f"{argument}={values.tolist()} contains NaN or infinity")
        return values

    def _coupled_servos(self, finger: FingerSpec) -> tuple[list[int], list[int], list[float]]:
        """The finger's coupled joints, each driver's place in the finger's actuated joints, and the
        coupled joints' torque limits.

        A coupled joint gets a position servo of its own that follows its driver's command, not a
        JOINT_GEAR constraint: Bullet's iterative solver converges slowly on a gear row between two
        joints of one light chain. On held Wessling grips, one step after 150 iterations is 0.10..0.24
        N (normal force) and 0.57..1.61 mm/s (object velocity) from the converged step with gears,
        0.02..0.07 N and 0.07..0.30 mm/s servo-coupled (benchmarks/solver_convergence.py). The servo's
        torque limit is the coupled joint's own, so the driver's motor does not carry its load."""
        names = [j.name for j in finger.actuated_joints]
        passive, drivers, torques = [], [], []
        for joint in finger.joints:
            if joint.coupled_to is not None:
                passive.append(self._joint_index[joint_name(finger.name, joint.name)][1])
                drivers.append(names.index(joint.coupled_to))
                torques.append(joint.max_torque_nm)
        return passive, drivers, torques

    def _reset_coupled_followers(self) -> None:
        hand = self._require_hand()
        c = self._client
        for finger in hand.spec.fingers:
            for joint in finger.joints:
                if joint.coupled_to is not None:
                    body, driver = self._joint_index[joint_name(finger.name, joint.coupled_to)]
                    angle = p.getJointState(body, driver, physicsClientId=c)[0]
                    p.resetJointState(*self._joint_index[joint_name(finger.name, joint.name)], angle,
                                      physicsClientId=c)

    def _send_setpoints(self) -> None:
        self._require_hand()
        setpoints = self._setpoints_rad[self._servo_command].tolist()
        velocities = self._velocity_command_rad_s[self._servo_command].tolist()
        for body, joints, part, torques, position_gains, velocity_gains in self._servo_groups:
            p.setJointMotorControlArray(
                body, joints, p.POSITION_CONTROL, targetPositions=setpoints[part],
                targetVelocities=velocities[part], forces=torques, positionGains=position_gains,
                velocityGains=velocity_gains, physicsClientId=self._client,
            )

    # -- stepping -----------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> ContactState:
        """Advance ``n_steps`` physics steps of dt; returns the contact state after the last one."""
        c = self._client
        moving = self.hand is not None and bool(self._velocity_command_rad_s.any())
        for _ in range(n_steps):
            if moving:
                self._advance_setpoints()
            if self._joint_forces or self._wrenches:
                self._apply_held_forces()
            p.stepSimulation(physicsClientId=c)
            self._joint_reads = None
            self.time_s += self.settings.dt_s
            if self.hand is not None:
                self._contact = self._measure_contacts()
        return self._contact

    def _advance_setpoints(self) -> None:
        # The per-step path: minimum/maximum pairs (np.clip costs several times more on a few values).
        q = np.array([s[0] for s in self._read_joints()])
        lead = self.settings.max_setpoint_lead_rad
        target = self._setpoints_rad + self._velocity_command_rad_s * self.settings.dt_s
        np.minimum(target, q + lead, out=target)
        np.maximum(target, q - lead, out=target)
        np.minimum(target, self._upper, out=target)
        np.maximum(target, self._lower, out=target)
        self._setpoints_rad = target
        self._send_setpoints()

    @property
    def contact_state(self) -> ContactState:
        """The per-fingertip contact state of the last physics step."""
        return self._contact

    def hand_touches(self, body: int) -> bool:
        """Whether any link of the hand pressed on ``body`` (normal force above the contact
        threshold) at the last physics step; read from that step's contact query, no new one."""
        threshold = self.settings.contact_force_threshold_n
        return any(pt[2] == body and pt[9] > threshold for pt in self._hand_points)

    def _read_joints(self) -> tuple:
        """PyBullet's joint states of the actuated joints, queried once per simulator state: a
        physics step or a teleport through the world forgets them. So the env's observation after a
        step and the set-point update before the next step share one query. The env's saved scenes
        restore them with the simulator state; code that moves joints by PyBullet calls of its own
        (the grasp planner) reads them fresh through :meth:`joint_positions`."""
        if self._joint_reads is None:
            self._joint_reads = self._query_joints()
        return self._joint_reads

    def _query_joints(self) -> tuple:
        reads: tuple = ()
        for f in self.hand.fingers:
            reads += p.getJointStates(f.body, f.joint_indices, physicsClientId=self._client)
        return reads

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and velocities (rad/s) of the actuated joints, from the query the next
        step's set-point update uses too (see :meth:`_read_joints`)."""
        self._require_hand()
        reads = self._read_joints()
        return np.array([s[0] for s in reads]), np.array([s[1] for s in reads])

    def joint_positions(self) -> np.ndarray:
        self._require_hand()
        return np.array([s[0] for s in self._query_joints()])

    def servos_at_torque_limit(self, fraction: float = 1.0) -> np.ndarray:
        """Which actuated joints' servos applied at least ``fraction`` of their torque limit in the
        last step (a saturated velocity servo reports its limit)."""
        self._require_hand()
        applied = np.abs(np.array([s[3] for s in self._read_joints()]))
        return applied >= fraction * self._max_torques

    def joint_velocities(self) -> np.ndarray:
        self._require_hand()
        return np.array([s[1] for s in self._query_joints()])

    def joint_setpoints(self) -> np.ndarray:
        return self._setpoints_rad.copy()

    def tip_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n, 3) m and orientations (n, 4) xyzw of every fingertip (sensor) frame."""
        self._require_hand()
        states = [p.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=self._client)
                  for body, link in self._tips]
        return np.array([s[4] for s in states]), np.array([s[5] for s in states])

    def tip_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (n, 3) m and rotation matrices (n, 3, 3) of every fingertip (sensor)
        frame: column 0 is the finger's long axis, -column 2 the outward pad normal."""
        positions, orientations = self.tip_poses()
        rotations = np.array([np.reshape(p.getMatrixFromQuaternion(q), (3, 3)) for q in orientations])
        return positions, rotations

    def tip_jacobian(self, finger: str) -> tuple[np.ndarray, np.ndarray]:
        """Linear and angular Jacobians (3, finger's actuated joints each) of ``finger``'s tip frame,
        world frame, from the joints' world axes: column i is a_i x (tip - p_i) and a_i. A coupled
        joint's column is added to its driver's, since they move together 1:1.
        """
        hand = self._require_hand()
        c = self._client
        check_choice("finger", finger, self._finger_names)
        joints = next(f for f in hand.fingers if f.name == finger)
        spec = hand.spec.finger(finger)
        names = [j.name for j in spec.actuated_joints]
        indices = [self._joint_index[joint_name(finger, j.name)][1] for j in spec.joints]
        states = p.getLinkStates(joints.body, indices + [joints.tip_link], computeForwardKinematics=1,
                                 physicsClientId=c)
        tip = np.asarray(states[-1][4])
        linear = np.zeros((3, len(names)))
        angular = np.zeros((3, len(names)))
        for joint, index, state in zip(spec.joints, indices, states, strict=False):
            # A child link's frame is its joint's frame: the axis turns with it.
            rotation = np.reshape(p.getMatrixFromQuaternion(state[5], physicsClientId=c), (3, 3))
            axis = rotation @ np.asarray(self._joint_axis[(joints.body, index)])
            column = names.index(joint.coupled_to or joint.name)
            linear[:, column] += np.cross(axis, tip - np.asarray(state[4]))
            angular[:, column] += axis
        return linear, angular

    def tip_velocity_to_joints(self, finger: str, tip_velocity_mps: np.ndarray,
                               weight: np.ndarray | None = None) -> np.ndarray:
        """Joint velocities of ``finger`` that move its tip at ``tip_velocity_mps`` (world frame):
        :func:`~fingers_marl.tip_velocity.damped_least_squares` on this world's Jacobian, weighted by
        the 3x3 ``weight``, a joint whose set-point sits on a limit it would be driven past left out."""
        linear, _ = self.tip_jacobian(finger)
        return damped_least_squares(linear, tip_velocity_mps, self.settings.tip_velocity_damping_m,
                                    weight=weight, joints=self.joint_range(finger))

    def joint_range(self, finger: str) -> JointRange:
        """``finger``'s actuated joints: their set-points, limits and speed limits, for the solver."""
        hand = self._require_hand()
        check_choice("finger", finger, self._finger_names)
        joints = hand.fingers[self._finger_names.index(finger)]
        return JointRange(position_rad=self._setpoints_rad[hand.finger_slice(finger)].copy(),
                          lower_rad=joints.lower_rad, upper_rad=joints.upper_rad,
                          max_velocity_rad_s=joints.max_velocity_rad_s)

    def hand_base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position and xyzw orientation of the hand's (fixed) base: the palm body's pose as
        PyBullet reports it (its centre of mass frame)."""
        return self.body_pose(self._require_hand().palm_body)

    def set_hand_base_pose(self, position_m: np.ndarray, orientation_xyzw: tuple[float, ...]) -> None:
        """Move the fixed base, the palm as :meth:`hand_base_pose` gives it, and every finger's body
        with it (scene setup, before anything touches the hand)."""
        position = [float(v) for v in position_m]
        for body in self._require_hand().bodies:  # the finger bodies' bases share the palm's frame
            p.resetBasePositionAndOrientation(body, position, orientation_xyzw, physicsClientId=self._client)

    @property
    def gravity_direction(self) -> np.ndarray:
        """Unit vector along gravity, world frame: gravity acts along world z (down, -z, unless the
        settings' ``gravity_mps2`` is positive; -z in a world without gravity)."""
        return np.array([0.0, 0.0, 1.0 if self.settings.gravity_mps2 > 0 else -1.0])

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        position, orientation = p.getBasePositionAndOrientation(body, physicsClientId=self._client)
        return np.array(position), np.array(orientation)

    def body_velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        linear, angular = p.getBaseVelocity(body, physicsClientId=self._client)
        return np.array(linear), np.array(angular)

    def set_external_wrench(self, body: int, force_n: np.ndarray, torque_nm: np.ndarray) -> None:
        """Push ``body`` with this force at its centre of mass and this torque (world frame), every
        physics step until changed (PyBullet clears external forces after each step)."""
        force, torque = [float(v) for v in force_n], [float(v) for v in torque_nm]
        if not all(np.isfinite(force + torque)):
            raise FingersMarlError(f"external wrench force={force} torque={torque} contains NaN or infinity")
        if any(force + torque):
            self._wrenches[body] = (force, torque)
        else:
            self._wrenches.pop(body, None)

    def set_joint_force(self, body: int, joint: int, force: float) -> None:
        """Drive a force-controlled joint (the scripted human finger's slider), every step until changed."""
        if not np.isfinite(force):
            raise FingersMarlError(f"joint force={force!r} is not finite")
        self._joint_forces[(body, joint)] = float(force)

    def link_contact(self, body: int, link: int) -> tuple[float, float, float]:
        """One link's own contact at the last physics step (the scripted human fingertip's): total
        normal force (N), magnitude of the total friction force (N), and the normal-force-weighted
        tangential sliding speed of the link's surface relative to what it touches (m/s)."""
        c = self._client
        points = p.getContactPoints(bodyA=body, linkIndexA=link, physicsClientId=c)
        normal = fx = fy = fz = weighted_speed = 0.0
        if not points:
            return 0.0, 0.0, 0.0
        state = p.getLinkState(body, link, computeLinkVelocity=1, computeForwardKinematics=1,
                               physicsClientId=c)
        motion = {}
        for pt in points:
            other, (nx, ny, nz), force = pt[2], pt[7], pt[9]
            if other not in motion:
                motion[other] = self._body_motion(other)
            vx, vy, vz = _relative_surface_velocity(pt[5], state, motion[other])
            vn = vx * nx + vy * ny + vz * nz
            tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
            normal += force
            weighted_speed += force * math.sqrt(tx * tx + ty * ty + tz * tz)
            f1, d1, f2, d2 = pt[10], pt[11], pt[12], pt[13]
            fx += f1 * d1[0] + f2 * d2[0]
            fy += f1 * d1[1] + f2 * d2[1]
            fz += f1 * d1[2] + f2 * d2[2]
        speed = weighted_speed / normal if normal > 0.0 else 0.0
        return normal, math.sqrt(fx * fx + fy * fy + fz * fz), speed

    def _apply_held_forces(self) -> None:
        c = self._client
        for (body, joint), force in self._joint_forces.items():
            p.setJointMotorControl2(body, joint, p.TORQUE_CONTROL, force=force, physicsClientId=c)
        for body, (force, torque) in self._wrenches.items():
            position, _ = p.getBasePositionAndOrientation(body, physicsClientId=c)
            p.applyExternalForce(body, -1, force, position, p.WORLD_FRAME, physicsClientId=c)
            p.applyExternalTorque(body, -1, torque, p.WORLD_FRAME, physicsClientId=c)

    # -- contact state ------------------------------------------------------------------------
    def _measure_contacts(self) -> ContactState:
        # Plain Python over the few contact points and touched tips, numpy once at the end: on a
        # handful of values numpy's per-call overhead would cost more than the work itself
        # (benchmarks/world_speed.py measures this function's share of a step).
        c = self._client
        threshold = self.settings.contact_force_threshold_n
        tip_row = self._tip_row
        every = self._hand_contact_points()
        self._hand_points = every
        points = [pt for pt in every if pt[9] > threshold and (pt[1], pt[3]) in tip_row]
        n = len(self.hand.fingers)
        if not points:
            return ContactState.empty(n)
        tips = sorted({(pt[1], pt[3]) for pt in points})
        states = {tip: p.getLinkState(*tip, computeLinkVelocity=1, computeForwardKinematics=1,
                                      physicsClientId=c) for tip in tips}
        return self._tip_contact_state(self._sum_tip_points(points, tips, states), states, n)

    def _sum_tip_points(self, points: list, tips: list, states: dict) -> dict:
        """Per touched tip, world frame: [N, friction xyz, N*location xyz, N*normal xyz, N*sliding
        xyz, N*mu], summed point by point in the order PyBullet reports them (a new list per point:
        cheaper than adding into a list element by element)."""
        motion = {}
        friction_of = self._friction
        sums = dict.fromkeys(tips, (0.0,) * 14)
        for point in points:
            _, body, other, link, other_link, (px, py, pz), _, (bx, by, bz), _, force, f1, d1, f2, d2 = point
            if other not in motion:
                motion[other] = self._body_motion(other)
            tip = (body, link)
            # normalOnB points from the other body into the tip: the tip's outward normal is its negative.
            nx, ny, nz = -bx, -by, -bz
            vx, vy, vz = _relative_surface_velocity((px, py, pz), states[tip], motion[other])
            vn = vx * nx + vy * ny + vz * nz
            # Friction acts on the body with the lower unique id as reported; flip it onto the tip.
            sign = 1.0 if body < other else -1.0
            f1, f2 = sign * f1, sign * f2
            mu = friction_of[tip] * friction_of.get((other, other_link), 0.0)
            terms = (force, f1 * d1[0] + f2 * d2[0], f1 * d1[1] + f2 * d2[1], f1 * d1[2] + f2 * d2[2],
                     force * px, force * py, force * pz, force * nx, force * ny, force * nz,
                     force * (vx - vn * nx), force * (vy - vn * ny), force * (vz - vn * nz), force * mu)
            sums[tip] = [a + b for a, b in zip(sums[tip], terms, strict=True)]
        return sums

    def _tip_contact_state(self, sums: dict, states: dict, n: int) -> ContactState:
        """The touched tips' sums into each tip's sensor frame (v_tip = R^T v_world), one row per
        tip: [N, friction xyz, location xyz, normal xyz, sliding xyz, mu]; untouched tips read
        nothing."""
        tip_row = self._tip_row
        table = [_NO_CONTACT_ROW] * n
        in_contact = [False] * n
        slip = [False] * n
        for tip, s in sums.items():
            total = s[0]
            state = states[tip]
            r = p.getMatrixFromQuaternion(state[5])
            ox, oy, oz = state[4]
            row = [total]
            for x, y, z in ((s[1], s[2], s[3]), (s[4] / total - ox, s[5] / total - oy, s[6] / total - oz),
                            (s[7], s[8], s[9]), (s[10] / total, s[11] / total, s[12] / total)):
                row += (r[0] * x + r[3] * y + r[6] * z, r[1] * x + r[4] * y + r[7] * z,
                        r[2] * x + r[5] * y + r[8] * z)
            length = math.sqrt(row[7] ** 2 + row[8] ** 2 + row[9] ** 2) or 1.0
            row[7:10] = (row[7] / length, row[8] / length, row[9] / length)
            row.append(s[13] / total)
            i = tip_row[tip]
            table[i] = row
            in_contact[i] = True  # total > threshold > 0
            slip[i] = math.sqrt(row[10] ** 2 + row[11] ** 2 + row[12] ** 2) > SLIP_SPEED_THRESHOLD_MPS
        values = np.array(table)
        return ContactState(
            normal_force_n=values[:, 0],
            tangential_force_tip_n=values[:, 1:4],
            location_tip_m=values[:, 4:7],
            normal_tip=values[:, 7:10],
            sliding_velocity_tip_mps=values[:, 10:13],
            friction_coefficient=values[:, 13],
            in_contact=np.array(in_contact),
            slip=np.array(slip),
        )

    def _hand_contact_points(self) -> tuple:
        """Every contact point of the hand, each seen from the hand (its body as A).

        One query for the whole world costs about a third of one per hand body (the Wessling hand has
        six bodies). In every scene here PyBullet lists the hand's body first, even
        beside a plate loaded before the hand; should a point list it second, the per-body queries
        answer, in which PyBullet turns every point to the hand's view.
        """
        c = self._client
        hand = self._hand_body_set
        every = p.getContactPoints(physicsClientId=c)
        if not any(pt[2] in hand and pt[1] not in hand for pt in every):
            return tuple(pt for pt in every if pt[1] in hand)
        points: tuple = ()
        for body in self._hand_bodies:
            points += p.getContactPoints(bodyA=body, physicsClientId=c)
        return points

    def _body_motion(self, body: int) -> tuple[float, ...]:
        """Centre of mass, linear and angular velocity of a touched body's base (zero for fixtures)."""
        if body in self._static_bodies:
            return (0.0,) * 9
        c = self._client
        position, _ = p.getBasePositionAndOrientation(body, physicsClientId=c)
        linear, angular = p.getBaseVelocity(body, physicsClientId=c)
        return (*position, *linear, *angular)
