"""Specs of hands as plain data: the tables in ``hands.py`` fill these, ``urdf.py`` turns them into URDF.

Conventions the rest of the code relies on (the world finds everything by name):

* finger base frame: +z along the straight finger toward its end; flexion is a positive rotation
  about a joint's axis and moves the fingertip toward the palm side;
* joint ``k`` of finger ``f`` is the URDF joint ``f"{f}_{joint.name}"``;
* every finger ends in the fixed link ``f"{f}_tip"`` whose frame is the sensor frame of
  Lin et al. 2013: x along the finger toward its end, the pad facing -z, origin at the
  sensor's centre;
* a joint with ``coupled_to`` set has no drive of its own and follows that joint 1:1 (the world gives
  it a servo on its driver's command).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

Vec3 = tuple[float, float, float]


def rpy_matrix(rpy_rad: Vec3) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles (fixed axes x, then y, then z: R = Rz Ry Rx)."""
    roll, pitch, yaw = rpy_rad
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def matrix_rpy(rotation: np.ndarray) -> Vec3:
    """URDF roll-pitch-yaw angles of a rotation matrix (the inverse of ``rpy_matrix``)."""
    r = np.asarray(rotation, dtype=float)
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    if abs(r[2, 0]) < 1.0 - 1e-12:
        roll = float(np.arctan2(r[2, 1], r[2, 2]))
        yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    else:  # gimbal lock: pitch = +-90 deg, only roll - yaw (or roll + yaw) is defined; put it in roll
        roll = float(np.arctan2(-r[1, 2], r[1, 1]))
        yaw = 0.0
    return (roll, pitch, yaw)


def origin_transform(xyz_m: Vec3, rpy_rad: Vec3) -> np.ndarray:
    """4x4 homogeneous transform of a URDF ``<origin xyz rpy>``."""
    pose = np.eye(4)
    pose[:3, :3] = rpy_matrix(rpy_rad)
    pose[:3, 3] = xyz_m
    return pose


@dataclass(frozen=True)
class JointSpec:
    """A revolute joint and the link it moves (the link reaches to the next joint)."""

    name: str
    origin_xyz_m: Vec3  # from the previous joint (or the finger base) to this joint
    axis: Vec3  # in the joint frame
    lower_rad: float
    upper_rad: float
    max_torque_nm: float
    max_velocity_rad_s: float
    link_mass_kg: float
    link_box_m: Vec3  # collision box (full edge lengths) of the link this joint moves (also its inertia)
    link_box_offset_m: Vec3 = (0.0, 0.0, 0.0)  # box centre in the joint frame
    origin_rpy_rad: Vec3 = (0.0, 0.0, 0.0)
    coupled_to: str | None = None  # name of the driving joint in the same finger, ratio 1:1
    source: str = ""
    # Reflected inertia of the joint's drive (rotor x gear ratio^2), kg m^2. PyBullet has no armature,
    # so the URDF adds it to every principal moment of the moved link (keeps the triangle inequality).
    drive_inertia_kg_m2: float = 0.0

    @property
    def actuated(self) -> bool:
        return self.coupled_to is None

    @property
    def home_rad(self) -> float:
        """Zero clipped into the limits: a safe start angle (the Allegro thumb's zero is outside them)."""
        return min(max(0.0, self.lower_rad), self.upper_rad)


@dataclass(frozen=True)
class TipSpec:
    """A compliant BioTac-shaped fingertip (a capsule along the tip frame's x axis)."""

    sensor: str  # "biotac" or "biotac_sp"
    origin_xyz_m: Vec3  # from the last joint to the tip (sensor) frame
    origin_rpy_rad: Vec3  # rotation from the last joint frame to the tip frame
    mass_kg: float
    capsule_radius_m: float
    capsule_length_m: float  # length of the cylindrical part along tip x
    capsule_offset_x_m: float  # capsule centre along tip x (the sensor origin is not its centre)
    contact_stiffness_n_per_m: float
    contact_damping_n_s_per_m: float
    lateral_friction: float
    spinning_friction_m: float
    source: str = ""


@dataclass(frozen=True)
class FingerSpec:
    name: str
    base_xyz_m: Vec3  # in the palm frame
    base_rpy_rad: Vec3
    joints: tuple[JointSpec, ...]
    tip: TipSpec
    source: str = ""

    @property
    def actuated_joints(self) -> tuple[JointSpec, ...]:
        return tuple(j for j in self.joints if j.actuated)

    @property
    def tip_pose_at_zero(self) -> np.ndarray:
        """4x4 pose of the tip (sensor) frame in the finger base frame with all joints at zero.

        Composes every joint origin (translation, then rotation) and the tip origin, so links
        whose origins carry a rotation (DH chains, the Allegro thumb) are handled exactly.
        """
        pose = np.eye(4)
        for joint in self.joints:
            pose = pose @ origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
        return pose @ origin_transform(self.tip.origin_xyz_m, self.tip.origin_rpy_rad)

    @property
    def reach_at_zero_m(self) -> float:
        """Distance from the finger base to the tip frame with all joints at zero (the link sum)."""
        return float(np.linalg.norm(self.tip_pose_at_zero[:3, 3]))


@dataclass(frozen=True)
class PalmSpec:
    box_m: Vec3
    box_centre_m: Vec3
    mass_kg: float
    source: str = ""


@dataclass(frozen=True)
class HandSpec:
    """A hand (or arm) with fingers; ``fingers`` is in the hand's canonical finger order."""

    name: str
    palm: PalmSpec
    fingers: tuple[FingerSpec, ...]
    description: str = ""
    source: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)
    default_base_xyz_m: Vec3 = (0.0, 0.0, 0.0)  # where a scene puts the palm (base link) unless told
    default_base_rpy_rad: Vec3 = (0.0, 0.0, 0.0)
    #: solver iterations per physics step this hand's grips need (FACTS.md section 5: 100-150 for hands)
    solver_iterations: int = 150

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise FingersMarlError naming the hand, the field and the value for any impossible number.

        Called on construction, so a bad table never reaches the simulator (PyBullet accepts
        negative masses and inverted limits silently and then misbehaves).
        """
        from fingers_marl.errors import FingersMarlError

        def fail(where: str, name: str, value: object, rule: str) -> None:
            raise FingersMarlError(f"hand {self.name!r}: {where}{name}={value!r} is not allowed; {rule}")

        def positive(where: str, name: str, value: float) -> None:
            if not (np.isfinite(value) and value > 0):
                fail(where, name, value, "it must be a finite number > 0")

        def non_negative(where: str, name: str, value: float) -> None:
            if not (np.isfinite(value) and value >= 0):
                fail(where, name, value, "it must be a finite number >= 0")

        if not self.fingers:
            fail("", "fingers", self.fingers, "a hand needs at least one finger")
        if not (isinstance(self.solver_iterations, int) and self.solver_iterations >= 1):
            fail("", "solver_iterations", self.solver_iterations, "it must be an integer >= 1")
        names = self.finger_names
        if len(set(names)) != len(names):
            fail("", "fingers", names, "finger names must be unique")
        positive("palm.", "mass_kg", self.palm.mass_kg)
        for k, size in enumerate(self.palm.box_m):
            positive("palm.", f"box_m[{k}]", size)
        for finger in self.fingers:
            joint_names = [j.name for j in finger.joints]
            where = f"finger {finger.name!r}: "
            if not joint_names:
                fail(where, "joints", finger.joints, "a finger needs at least one joint")
            if len(set(joint_names)) != len(joint_names):
                fail(where, "joints", joint_names, "joint names must be unique")
            for joint in finger.joints:
                where = f"finger {finger.name!r} joint {joint.name!r}: "
                positive(where, "link_mass_kg", joint.link_mass_kg)
                positive(where, "max_torque_nm", joint.max_torque_nm)
                positive(where, "max_velocity_rad_s", joint.max_velocity_rad_s)
                non_negative(where, "drive_inertia_kg_m2", joint.drive_inertia_kg_m2)
                for k, size in enumerate(joint.link_box_m):
                    positive(where, f"link_box_m[{k}]", size)
                if not joint.lower_rad <= joint.upper_rad:
                    fail(where, "lower_rad", joint.lower_rad, f"it must be <= upper_rad={joint.upper_rad!r}")
                if float(np.linalg.norm(joint.axis)) == 0.0:
                    fail(where, "axis", joint.axis, "it must be a non-zero vector")
                if joint.coupled_to is not None:
                    drivers = [j for j in finger.joints if j.name == joint.coupled_to and j.actuated]
                    if not drivers:
                        fail(where, "coupled_to", joint.coupled_to,
                             f"it must name an actuated joint of the same finger, one of {joint_names}")
            tip, where = finger.tip, f"finger {finger.name!r} tip: "
            positive(where, "mass_kg", tip.mass_kg)
            positive(where, "capsule_radius_m", tip.capsule_radius_m)
            non_negative(where, "capsule_length_m", tip.capsule_length_m)
            positive(where, "contact_stiffness_n_per_m", tip.contact_stiffness_n_per_m)
            non_negative(where, "contact_damping_n_s_per_m", tip.contact_damping_n_s_per_m)
            non_negative(where, "lateral_friction", tip.lateral_friction)
            non_negative(where, "spinning_friction_m", tip.spinning_friction_m)

    @property
    def finger_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fingers)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """URDF names of every joint, finger by finger (``f"{finger}_{joint}"``)."""
        return tuple(f"{f.name}_{j.name}" for f in self.fingers for j in f.joints)

    @property
    def actuated_joint_names(self) -> tuple[str, ...]:
        """URDF names of the motor-driven joints (coupled ones excluded), finger by finger."""
        return tuple(f"{f.name}_{j.name}" for f in self.fingers for j in f.actuated_joints)

    @property
    def total_mass_kg(self) -> float:
        """Palm, every link and every tip."""
        links = sum(j.link_mass_kg for f in self.fingers for j in f.joints)
        return self.palm.mass_kg + links + sum(f.tip.mass_kg for f in self.fingers)

    def with_fingers(self, names: Iterable[str]) -> HandSpec:
        """The same hand keeping only the fingers ``names`` (in the hand's canonical order).

        For scenes that use a subset of the fingers; unknown or repeated names raise FingersMarlError.
        """
        from fingers_marl.errors import FingersMarlError, check_choice

        names = tuple(names)
        for name in names:
            check_choice("finger", name, self.finger_names)
        if not names or len(set(names)) != len(names):
            raise FingersMarlError(f"hand {self.name!r}: fingers={list(names)!r} is not allowed; give 1.."
                                   f"{len(self.fingers)} distinct names from {list(self.finger_names)}")
        kept = tuple(f for f in self.fingers if f.name in names)
        return dataclasses.replace(self, fingers=kept)

    def finger(self, name: str) -> FingerSpec:
        from fingers_marl.errors import check_choice

        check_choice("finger", name, self.finger_names)
        return next(f for f in self.fingers if f.name == name)
