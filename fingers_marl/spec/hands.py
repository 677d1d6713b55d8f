"""Hands as plain data: the spec dataclasses and the tables of Allegro, Wessling and the PA-10 arm.

The tables (Allegro: 4 fingers, BioTac; Wessling: 5 fingers, BioTac SP; PA-10 arm: one BioTac
finger) fill the dataclasses below; ``fingers_marl.urdf`` turns a spec into URDF at run time.
Every number carries its source (``/work/shared/reference/docs/sources.md`` section 1); a number we had to
choose says "assumption" in its source string.

Conventions the rest of the code relies on (the world finds everything by name):

* finger base frame: +z along the straight finger toward its end; flexion is a positive rotation
  about a joint's axis and moves the fingertip toward the palm side (+x of the link frames);
* joint ``k`` of finger ``f`` is the URDF joint ``f"{f}_{joint.name}"``;
* every finger ends in the fixed link ``f"{f}_tip"`` whose frame is the sensor frame of
  Lin et al. 2013: x along the finger toward its end, the pad facing -z, origin at the
  sensor's centre; it is the last link frame turned by -90 deg about y (``TIP_RPY_RAD``):
  tip x = link z, tip -z = link +x (the palm side);
* a joint with ``coupled_to`` set has no drive of its own and follows that joint 1:1 (the world gives
  it a servo on its driver's command).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.spec.sensors import get_sensor_spec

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



def joint_name(finger: str, joint: str) -> str:
    """The URDF name of joint ``joint`` of ``finger``: every table, URDF and world map uses this one."""
    return f"{finger}_{joint}"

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
    box_center_m: Vec3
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
    #: solver iterations per physics step this hand's grips need (docs/sources.md section 5: 100-150)
    solver_iterations: int = 150

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise FingersMarlError naming the hand, the field and the value for any impossible number.

        Called on construction, so a bad table never reaches the simulator (PyBullet accepts
        negative masses and inverted limits silently and then misbehaves).
        """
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
        return tuple(joint_name(f.name, j.name) for f in self.fingers for j in f.joints)

    @property
    def actuated_joint_names(self) -> tuple[str, ...]:
        """URDF names of the motor-driven joints (coupled ones excluded), finger by finger."""
        return tuple(joint_name(f.name, j.name) for f in self.fingers for j in f.actuated_joints)

    @property
    def total_mass_kg(self) -> float:
        """Palm, every link and every tip."""
        links = sum(j.link_mass_kg for f in self.fingers for j in f.joints)
        return self.palm.mass_kg + links + sum(f.tip.mass_kg for f in self.fingers)

    def with_fingers(self, names: Iterable[str]) -> HandSpec:
        """The same hand keeping only the fingers ``names`` (in the hand's canonical order).

        For scenes that use a subset of the fingers; unknown or repeated names raise FingersMarlError.
        """
        names = tuple(names)
        for name in names:
            check_choice("finger", name, self.finger_names)
        if not names or len(set(names)) != len(names):
            raise FingersMarlError(f"hand {self.name!r}: fingers={list(names)!r} is not allowed; give 1.."
                                   f"{len(self.fingers)} distinct names from {list(self.finger_names)}")
        kept = tuple(f for f in self.fingers if f.name in names)
        return dataclasses.replace(self, fingers=kept)

    def finger(self, name: str) -> FingerSpec:
        check_choice("finger", name, self.finger_names)
        return next(f for f in self.fingers if f.name == name)


# =================================================================================================
# The tables
# =================================================================================================
X_AXIS: Vec3 = (1.0, 0.0, 0.0)
Y_AXIS: Vec3 = (0.0, 1.0, 0.0)
Z_AXIS: Vec3 = (0.0, 0.0, 1.0)
ZERO: Vec3 = (0.0, 0.0, 0.0)
MM = 1e-3  # the tables are written in mm as their sources are
TIP_RPY_RAD: Vec3 = (0.0, -math.pi / 2, 0.0)  # last link frame -> sensor frame (see module docstring)

# --- sources -------------------------------------------------------------------------------------
SRC_ALLEGRO = ("allegro_hand_description URDF (simlabrobotics/allegro_hand_ros) = MuJoCo Menagerie "
               "wonik_allegro right_hand.xml (BSD-2-Clause); docs/sources.md 1")
SRC_ALLEGRO_TORQUE = "Wonik allegro_hand_ros2 (v4) joint torque limits; docs/sources.md 1"
SRC_ALLEGRO_VELOCITY = "Allegro max joint velocity 7 rad/s; docs/sources.md 1"
SRC_DLR = "DLR/HIT hand II description eaa3/dlr_hit_hand_ii hit2_defs.urdf.xacro; docs/sources.md 1"
SRC_DLR_PAPER = "DLR/HIT II paper: 5 identical fingers, ~1.5 kg, ~10 N fingertip force; docs/sources.md 1"
SRC_PA10 = "PA-10 standard DH table, all a = 0 (docs/sources.md 1)"
SRC_PYBULLET = "PyBullet behaviour as measured; docs/sources.md 5"

# --- fingertip skins (shared) --------------------------------------------------------------------
#: docs/sources.md 5: compliant tips make tangential forces solver-independent
TIP_CONTACT_STIFFNESS_N_PER_M = 1.0e4
TIP_CONTACT_DAMPING_N_S_PER_M = 50.0  # docs/sources.md 5
# Assumption: silicone elastomer skin on rigid surfaces has mu ~0.8..1.5. PyBullet multiplies the two
# bodies' values (docs/sources.md 5), so 1.0 on the skin makes an object's table value the pair's coefficient.
SKIN_LATERAL_FRICTION = 1.0
TIP_CONTACT_RADIUS_M = 0.004  # docs/sources.md 5: torsional friction ~ mu x contact radius, radius 3-5 mm
SKIN_SPINNING_FRICTION_M = SKIN_LATERAL_FRICTION * TIP_CONTACT_RADIUS_M
SRC_SKIN = (f"contact stiffness/damping, spinning friction = mu x {TIP_CONTACT_RADIUS_M} m: {SRC_PYBULLET}; "
            "lateral friction 1.0: assumption (silicone skin mu ~0.8..1.5; PyBullet multiplies both values)")

BIOTAC_MASS_KG = 0.021  # docs/sources.md 1: "A BioTac weighs about 0.021 kg"
# The capsule of each fingertip is the sensor's own surface model (fingers_marl.sensors TipGeometry),
# so that contact locations the world reports lie on the surface the sensor model assumes.
BIOTAC_SP_MASS_KG = BIOTAC_MASS_KG  # assumption: no published SP mass; taken equal to the BioTac's


def _tip(sensor: str, origin_xyz_m: Vec3, origin_rpy_rad: Vec3, source: str) -> TipSpec:
    """A BioTac ("biotac") or BioTac SP ("biotac_sp") capsule tip with the shared skin numbers."""
    surface = get_sensor_spec(sensor).tip
    mass = BIOTAC_MASS_KG if sensor == "biotac" else BIOTAC_SP_MASS_KG
    length = surface.x_front_m - surface.x_back_m
    geometry = (f"capsule r {surface.radius_m} m, cylinder x {surface.x_back_m}..{surface.x_front_m} m: "
                f"{surface.source}; mass {mass} kg, docs/sources.md 1 (SP: assumed equal to the BioTac's)")
    return TipSpec(
        sensor=sensor,
        origin_xyz_m=origin_xyz_m,
        origin_rpy_rad=origin_rpy_rad,
        mass_kg=mass,
        capsule_radius_m=surface.radius_m,
        capsule_length_m=length,
        capsule_offset_x_m=(surface.x_front_m + surface.x_back_m) / 2,
        contact_stiffness_n_per_m=TIP_CONTACT_STIFFNESS_N_PER_M,
        contact_damping_n_s_per_m=TIP_CONTACT_DAMPING_N_S_PER_M,
        lateral_friction=SKIN_LATERAL_FRICTION,
        spinning_friction_m=SKIN_SPINNING_FRICTION_M,
        source=f"{source}; {geometry}; {SRC_SKIN}",
    )


# =================================================================================================
# Allegro hand, right, v4 (SRC_ALLEGRO). Palm frame: origin at the finger-base plane, +z toward the
# fingertips, +y toward the index, +x the palm side.
# =================================================================================================
ALLEGRO_MAX_VELOCITY_RAD_S = 7.0
ALLEGRO_LINK_SECTION_M = (19.6 * MM, 27.5 * MM)  # link collision box cross-section (x, y)
ALLEGRO_PALM = PalmSpec(
    box_m=(40.8 * MM, 113.0 * MM, 95.0 * MM),
    box_center_m=(-9.3 * MM, 0.0, -47.5 * MM),
    mass_kg=0.4154,
    source=SRC_ALLEGRO,
)

# (name, offset from previous joint mm, axis, lower, upper, link mass kg, torque N m,
#  link box length along z mm) -- boxes: ALLEGRO_LINK_SECTION_M x length, from the joint forward.
ALLEGRO_FINGER_TABLE = (
    ("j0", (0.0, 0.0, 0.0), Z_AXIS, -0.47, 0.47, 0.0119, 0.312, 16.4),
    ("j1", (0.0, 0.0, 16.4), Y_AXIS, -0.196, 1.61, 0.065, 0.562, 54.0),
    ("j2", (0.0, 0.0, 54.0), Y_AXIS, -0.174, 1.709, 0.0355, 0.375, 38.4),
    ("j3", (0.0, 0.0, 38.4), Y_AXIS, -0.227, 1.618, 0.0096, 0.237, 16.0),
)
# Thumb joints 12..15. Link boxes of j13..j15 use the finger cross-section; the j12 block is the
# Menagerie thumb_base_collision box (size mm, centre mm).
ALLEGRO_THUMB_TABLE = (
    ("j0", (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), 0.263, 1.396, 0.0176, 0.438, 45.5),
    ("j1", (-27.0, 5.0, 39.9), Z_AXIS, -0.105, 1.163, 0.0119, 0.338, 17.7),
    ("j2", (0.0, 0.0, 17.7), Y_AXIS, -0.189, 1.644, 0.038, 0.225, 51.4),
    ("j3", (0.0, 0.0, 51.4), Y_AXIS, -0.162, 1.719, 0.0388, 0.225, 31.4),
)
ALLEGRO_THUMB_BASE_BOX_MM = ((35.8, 34.0, 45.5), (-17.9, 9.0, 14.5))

# The BioTac replaces the 12 mm sphere tip whose centre is 26.7 mm (fingers) / 42.3 mm (thumb) beyond
# the last joint. docs/sources.md 1: the BioTac frame sits about (8, 0, 40) mm from link 3, i.e. 13.3 mm past
# the sphere centre along the finger and 8 mm toward the palm side (+x), where its pad bulges out.
# Its capsule then starts 16.5 mm past joint 3, just clear of the 16 mm distal link box.
ALLEGRO_SPHERE_TIP_MM = 26.7
ALLEGRO_THUMB_SPHERE_TIP_MM = 42.3
ALLEGRO_BIOTAC_FROM_LINK3_MM = (8.0, 0.0, 40.0)
# Assumption: on the thumb the BioTac sits the same way relative to the sphere-tip centre, so it moves
# out by the thumb's longer tip offset (42.3 - 26.7 = 15.6 mm).
ALLEGRO_BIOTAC_FROM_THUMB_LINK3_MM = (
    ALLEGRO_BIOTAC_FROM_LINK3_MM[0],
    ALLEGRO_BIOTAC_FROM_LINK3_MM[1],
    ALLEGRO_BIOTAC_FROM_LINK3_MM[2] + ALLEGRO_THUMB_SPHERE_TIP_MM - ALLEGRO_SPHERE_TIP_MM,
)

# finger -> (base xyz mm, base rpy deg, joint table, sensor offset mm)
ALLEGRO_FINGER_BASES = {
    "thumb": ((-18.2, 19.333, -45.987), (0.0, -95.0, -90.0), ALLEGRO_THUMB_TABLE,
              ALLEGRO_BIOTAC_FROM_THUMB_LINK3_MM),
    "index": ((0.0, 43.5, -1.542), (-5.0, 0.0, 0.0), ALLEGRO_FINGER_TABLE, ALLEGRO_BIOTAC_FROM_LINK3_MM),
    "middle": ((0.0, 0.0, 0.7), (0.0, 0.0, 0.0), ALLEGRO_FINGER_TABLE, ALLEGRO_BIOTAC_FROM_LINK3_MM),
    "ring": ((0.0, -43.5, -1.542), (5.0, 0.0, 0.0), ALLEGRO_FINGER_TABLE, ALLEGRO_BIOTAC_FROM_LINK3_MM),
}


def _mm(v: tuple[float, float, float]) -> Vec3:
    return (v[0] * MM, v[1] * MM, v[2] * MM)


def _deg(v: tuple[float, float, float]) -> Vec3:
    return (math.radians(v[0]), math.radians(v[1]), math.radians(v[2]))


def _allegro_finger(name: str) -> FingerSpec:
    base_mm, base_deg, table, sensor_mm = ALLEGRO_FINGER_BASES[name]
    joints = []
    for k, (jname, offset_mm, axis, lower, upper, mass, torque, length_mm) in enumerate(table):
        if name == "thumb" and k == 0:
            box, centre = _mm(ALLEGRO_THUMB_BASE_BOX_MM[0]), _mm(ALLEGRO_THUMB_BASE_BOX_MM[1])
        else:
            box = (*ALLEGRO_LINK_SECTION_M, length_mm * MM)
            centre = (0.0, 0.0, length_mm * MM / 2)
        joints.append(JointSpec(
            name=jname, origin_xyz_m=_mm(offset_mm), axis=axis, lower_rad=lower, upper_rad=upper,
            max_torque_nm=torque, max_velocity_rad_s=ALLEGRO_MAX_VELOCITY_RAD_S, link_mass_kg=mass,
            link_box_m=box, link_box_offset_m=centre,
            source=f"{SRC_ALLEGRO}; torque {SRC_ALLEGRO_TORQUE}; {SRC_ALLEGRO_VELOCITY}",
        ))
    tip = _tip("biotac", _mm(sensor_mm), TIP_RPY_RAD,
               f"BioTac replaces the Allegro sphere tip, frame {sensor_mm} mm from link 3 (sources.md 1)")
    return FingerSpec(name=name, base_xyz_m=_mm(base_mm), base_rpy_rad=_deg(base_deg),
                      joints=tuple(joints), tip=tip, source=SRC_ALLEGRO)


ALLEGRO = HandSpec(
    name="allegro",
    palm=ALLEGRO_PALM,
    fingers=tuple(_allegro_finger(f) for f in ("thumb", "index", "middle", "ring")),
    description="Right Allegro hand v4, 4 fingers x 4 joints (16 actuated), a BioTac on every finger",
    source=SRC_ALLEGRO,
    notes=("Inertias are computed from the collision boxes: the published ones break the triangle "
           "inequality (docs/sources.md 1).",
           "Thumb j0 (Allegro joint 12) has limits 0.263..1.396 rad: zero angles lie outside them."),
)


# =================================================================================================
# Wessling five-finger hand, proxied by the DLR/HIT II finger (SRC_DLR, SRC_DLR_PAPER).
# =================================================================================================
# The DLR xacro gives each finger's abduction frame: the finger along its x, abduction about its z,
# flexion (about -y, rotated to z by the "inner" joint) moving the tip toward its +z. Our finger base
# frame takes z = DLR x (along the finger), x = DLR z (abduction axis and palm side), y = -DLR y.
DLR_TO_FINGER_FRAME = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
# finger -> (position m, DLR orientation rpy rad), verbatim from hit2_defs.urdf.xacro
DLR_FINGER_BASES = {
    "thumb": ((0.062569057, 0.044544548, 0.080044647), (0.41136, -1.08366, 0.225804)),
    "index": ((-0.002529881, 0.036800135, 0.108743545), (3.05433, -math.pi / 2, 0.0)),
    "middle": ((-0.0037, 0.01, 0.119043545), (math.pi, -math.pi / 2, 0.0)),
    "ring": ((-0.002529881, -0.016800135, 0.114043545), (-3.05433, -math.pi / 2, 0.0)),
    "little": ((0.000971571, -0.043396306, 0.095043545), (-2.96706, -math.pi / 2, 0.0)),
}
DLR_ABD_LIMIT_RAD = math.radians(20.0)  # xacro abd_lb/abd_ub = -+20 deg
DLR_FLEX_LIMITS_RAD = (0.0, math.radians(75.0))  # xacro inner/outer 0..75 deg
DLR_PROXIMAL_M = 0.055  # xacro outer1 origin
DLR_MEDIAL_M = 0.025  # xacro outer2 origin
DLR_DISTAL_M = 0.025  # docs/sources.md 1: tip +25 mm
DLR_MAX_VELOCITY_RAD_S = 5.0  # xacro "velocity" property (a placeholder of the description)
DLR_PROXIMAL_MASS_KG = 0.044370598  # xacro proximal_link inertial (commented out there)
DLR_MEDIAL_MASS_KG = 0.027110192  # xacro medial_link inertial (commented out there)
DLR_HAND_MASS_KG = 1.5  # DLR/HIT II paper
DLR_FINGERTIP_FORCE_N = 10.0  # DLR/HIT II paper
DLR_LINK_SECTION_M = (0.020, 0.020)  # assumption: ~20 mm phalanx cross-section (no collision mesh size)
DLR_ABD_BLOCK_M = (0.015, 0.015, 0.015)  # assumption: the universal-joint block, centred on the joint
DLR_ABD_MASS_KG = 0.005  # assumption: the xacro abd_link is massless; PyBullet needs mass on moving links
DLR_SP_MOUNT_BOX_M = (0.016, 0.016, 0.008)  # assumption: what is left of the distal phalanx: the SP mount
DLR_SP_MOUNT_MASS_KG = 0.005  # assumption
# Torque limits: ~10 N fingertip force times the lever arm from the joint to the sensor origin with the
# finger straight (stated derivation). The DIP is driven through the steel coupling by the PIP motor,
# so it can carry at most the PIP torque.
DLR_MCP_LEVER_M = DLR_PROXIMAL_M + DLR_MEDIAL_M + DLR_DISTAL_M
DLR_PIP_LEVER_M = DLR_MEDIAL_M + DLR_DISTAL_M
DLR_MCP_TORQUE_NM = DLR_FINGERTIP_FORCE_N * DLR_MCP_LEVER_M  # 1.05 N m
DLR_PIP_TORQUE_NM = DLR_FINGERTIP_FORCE_N * DLR_PIP_LEVER_M  # 0.5 N m
SRC_DLR_TORQUE = f"~{DLR_FINGERTIP_FORCE_N} N fingertip force (DLR/HIT II paper) x lever arm (derived)"
# Assumption: reflected inertia of each actuated drive (a ~1e-8 kg m^2 rotor through a ~50:1 gear gives
# ~2.5e-5; real geared drives reflect at least this much). Without it PyBullet's solver lets the 1:1
# DIP gear lag its PIP by 0.011 rad at 5 N and 150 iterations; with it the lag is ~2e-4 rad (measured
# with the JOINT_GEAR coupling the world used before its servo coupling).
DLR_DRIVE_INERTIA_KG_M2 = 2.0e-5
SRC_DLR_DRIVE = "drive inertia: assumption (reflected rotor inertia; keeps the DIP coupling converged)"
# Solver iterations: with the DIPs servo-coupled (fingers_marl.world), one step of a held grip after 100
# iterations is about as close to the converged step as it was after 150 with JOINT_GEAR couplings
# (benchmarks/solver_convergence.py, grips with 1, 2, 3 and 5 fingers: the largest normal
# force 0.04..0.20 N off against 0.10..0.24 N, the five-finger cup's 0.20 against 0.17; the object's
# velocity 0.22..0.45 against 0.57..1.61 mm/s off), so 100 keep the accuracy the 150 gave.
WESSLING_SOLVER_ITERATIONS = 100
# Assumption: palm box spanning the finger bases below the MCP joints, 30 mm thick behind the palm face.
WESSLING_PALM_BOX_M = (0.030, 0.100, 0.090)
WESSLING_PALM_CENTER_M = (-0.005, 0.0, 0.045)


def _wessling_finger(name: str) -> FingerSpec:
    position, dlr_rpy = DLR_FINGER_BASES[name]
    base_rpy = matrix_rpy(rpy_matrix(dlr_rpy) @ DLR_TO_FINGER_FRAME)
    src = f"{SRC_DLR}; {SRC_DLR_PAPER}"
    actuated_src = f"{src}; torque {SRC_DLR_TORQUE}; {SRC_DLR_DRIVE}"
    section = DLR_LINK_SECTION_M
    flex_lo, flex_hi = DLR_FLEX_LIMITS_RAD
    driven = dict(max_velocity_rad_s=DLR_MAX_VELOCITY_RAD_S, drive_inertia_kg_m2=DLR_DRIVE_INERTIA_KG_M2)
    joints = (
        JointSpec("abd", ZERO, X_AXIS, -DLR_ABD_LIMIT_RAD, DLR_ABD_LIMIT_RAD, DLR_MCP_TORQUE_NM,
                  link_mass_kg=DLR_ABD_MASS_KG, link_box_m=DLR_ABD_BLOCK_M,
                  source=f"{actuated_src}; mass and block: assumption", **driven),
        JointSpec("mcp", ZERO, Y_AXIS, flex_lo, flex_hi, DLR_MCP_TORQUE_NM,
                  link_mass_kg=DLR_PROXIMAL_MASS_KG, link_box_m=(*section, DLR_PROXIMAL_M),
                  link_box_offset_m=(0.0, 0.0, DLR_PROXIMAL_M / 2),
                  source=f"{actuated_src}; box section: assumption", **driven),
        JointSpec("pip", (0.0, 0.0, DLR_PROXIMAL_M), Y_AXIS, flex_lo, flex_hi, DLR_PIP_TORQUE_NM,
                  link_mass_kg=DLR_MEDIAL_MASS_KG, link_box_m=(*section, DLR_MEDIAL_M),
                  link_box_offset_m=(0.0, 0.0, DLR_MEDIAL_M / 2),
                  source=f"{actuated_src}; box section: assumption", **driven),
        JointSpec("dip", (0.0, 0.0, DLR_MEDIAL_M), Y_AXIS, flex_lo, flex_hi, DLR_PIP_TORQUE_NM,
                  link_mass_kg=DLR_SP_MOUNT_MASS_KG, link_box_m=DLR_SP_MOUNT_BOX_M,
                  link_box_offset_m=(0.0, 0.0, DLR_SP_MOUNT_BOX_M[2] / 2), coupled_to="pip",
                  source=(f"{src}; coupled 1:1 to pip by a steel coupling; torque = pip's (it drives it); "
                          "the BioTac SP replaces the distal phalanx: mount box and mass are assumptions"),
                  max_velocity_rad_s=DLR_MAX_VELOCITY_RAD_S),
    )
    tip = _tip("biotac_sp", (0.0, 0.0, DLR_DISTAL_M), TIP_RPY_RAD,
               "BioTac SP replaces the distal phalanx, sensor frame at the 25 mm tip (docs/sources.md 1)")
    return FingerSpec(name=name, base_xyz_m=position, base_rpy_rad=base_rpy, joints=joints, tip=tip,
                      source=f"{SRC_DLR} (base pose converted to the finger-frame convention)")


WESSLING_FINGERS = tuple(_wessling_finger(f) for f in ("thumb", "index", "middle", "ring", "little"))
# Assumption: the palm carries what the ~1.5 kg hand weighs beyond the finger links and sensors.
WESSLING_PALM_MASS_KG = DLR_HAND_MASS_KG - sum(
    sum(j.link_mass_kg for j in f.joints) + f.tip.mass_kg for f in WESSLING_FINGERS)
WESSLING = HandSpec(
    name="wessling",
    palm=PalmSpec(box_m=WESSLING_PALM_BOX_M, box_center_m=WESSLING_PALM_CENTER_M,
                  mass_kg=WESSLING_PALM_MASS_KG,
                  source=(f"box: assumption spanning the finger bases of {SRC_DLR}; mass: "
                          f"{DLR_HAND_MASS_KG} kg ({SRC_DLR_PAPER}) minus the fingers")),
    fingers=WESSLING_FINGERS,
    description=("Wessling five-finger hand (DLR/HIT II finger as proxy): abduction + MCP + PIP actuated, "
                 "DIP coupled 1:1 to PIP; 20 joints, 15 actuated; BioTac SP tips"),
    source=f"{SRC_DLR}; {SRC_DLR_PAPER}",
    notes=("The DLR palm layout gives the thumb little opposition to the ring and little fingers "
           "(paper): kept as is.",
           "The DIP joints have no drive of their own: the world servos each to its PIP's command."),
    solver_iterations=WESSLING_SOLVER_ITERATIONS,
)


# =================================================================================================
# PA-10 arm with one BioTac finger (the human-robot joint holding experiment).
# =================================================================================================
# (name, alpha deg, d m, limit deg) standard DH, all a = 0 (SRC_PA10). Joint names S1..W2 of the PA-10.
PA10_DH = (
    ("s1", -90.0, 0.315, 177.0),
    ("s2", 90.0, 0.0, 91.0),
    ("s3", -90.0, 0.45, 174.0),
    ("e1", 90.0, 0.0, 137.0),
    ("e2", -90.0, 0.50, 255.0),
    ("w1", 90.0, 0.0, 165.0),
    ("w2", 0.0, 0.08, 255.0),
)
# Assumptions (no source at hand): link masses (the PA-10 weighs about 35 kg), rated torques and speeds
# of the order quoted for the PA-10's servos, box cross-sections of the arm's housings, and the
# knuckle length of links with d = 0.
PA10_LINK_MASS_KG = (8.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0)
PA10_TORQUE_NM = (158.0, 158.0, 63.7, 63.7, 14.7, 14.7, 14.7)
PA10_VELOCITY_RAD_S = (1.0, 1.0, 2.0, 2.0, 2.0 * math.pi, 2.0 * math.pi, 2.0 * math.pi)
PA10_SECTION_M = (0.14, 0.14, 0.12, 0.12, 0.10, 0.08, 0.06)
PA10_KNUCKLE_M = 0.10
PA10_BASE_BOX_M = (0.16, 0.16, 0.05)
PA10_BASE_MASS_KG = 5.0
# Assumption: the finger is an Allegro-style distal link on the flange, the BioTac frame where
# docs/sources.md 1 puts it on the Allegro link 3: (8, 0, 40) mm beyond the flange, pad toward the
# flange's +x.
PA10_BIOTAC_FROM_FLANGE_MM = ALLEGRO_BIOTAC_FROM_LINK3_MM
SRC_PA10_ASSUMED = "assumption (no public source at hand): masses, torques, speeds, boxes"


def _pa10_finger() -> FingerSpec:
    joints = []
    previous_alpha_deg, previous_d_m = 0.0, 0.0  # joint 1 sits at the base frame
    for k, (jname, alpha_deg, d_m, limit_deg) in enumerate(PA10_DH):
        section = PA10_SECTION_M[k]
        length = d_m if d_m > 0 else PA10_KNUCKLE_M
        joints.append(JointSpec(
            name=jname,
            origin_xyz_m=(0.0, 0.0, previous_d_m),
            origin_rpy_rad=(math.radians(previous_alpha_deg), 0.0, 0.0),
            axis=Z_AXIS,
            lower_rad=-math.radians(limit_deg),
            upper_rad=math.radians(limit_deg),
            max_torque_nm=PA10_TORQUE_NM[k],
            max_velocity_rad_s=PA10_VELOCITY_RAD_S[k],
            link_mass_kg=PA10_LINK_MASS_KG[k],
            link_box_m=(section, section, length),
            link_box_offset_m=(0.0, 0.0, d_m / 2),
            source=f"{SRC_PA10}; {SRC_PA10_ASSUMED}",
        ))
        previous_alpha_deg, previous_d_m = alpha_deg, d_m
    # Tip: the last DH row's Tz(d7) Rx(alpha7), then the BioTac mount on the flange.
    flange = np.eye(4)
    flange[:3, :3] = rpy_matrix((math.radians(previous_alpha_deg), 0.0, 0.0))
    flange[:3, 3] = (0.0, 0.0, previous_d_m)
    mount = np.eye(4)
    mount[:3, :3] = rpy_matrix(TIP_RPY_RAD)
    mount[:3, 3] = _mm(PA10_BIOTAC_FROM_FLANGE_MM)
    tip_pose = flange @ mount
    tip = _tip("biotac", tuple(float(v) for v in tip_pose[:3, 3]), matrix_rpy(tip_pose[:3, :3]),
               f"BioTac on the flange, {PA10_BIOTAC_FROM_FLANGE_MM} mm: assumption (as on Allegro link 3)")
    return FingerSpec(name="finger", base_xyz_m=ZERO, base_rpy_rad=ZERO, joints=tuple(joints), tip=tip,
                      source=SRC_PA10)


PA10 = HandSpec(
    name="pa10",
    palm=PalmSpec(box_m=PA10_BASE_BOX_M, box_center_m=(0.0, 0.0, PA10_BASE_BOX_M[2] / 2),
                  mass_kg=PA10_BASE_MASS_KG, source=SRC_PA10_ASSUMED),
    fingers=(_pa10_finger(),),
    description="PA-10 7-joint arm carrying one BioTac finger; all 7 joints belong to the one finger agent",
    source=f"{SRC_PA10}; {SRC_PA10_ASSUMED}",
    notes=("Standard DH with all a = 0; another source gives the forearm as 0.48 m (unresolved), "
           "0.50 m is used.",),
    default_base_xyz_m=ZERO,
    default_base_rpy_rad=ZERO,
)

HANDS: dict[str, HandSpec] = {spec.name: spec for spec in (ALLEGRO, WESSLING, PA10)}


def get_hand_spec(name: str) -> HandSpec:
    """The hand spec called ``name``; FingersMarlError naming the allowed hands otherwise."""
    check_choice("hand", name, HANDS)
    return HANDS[name]
