"""Specs of hands as plain data: the tables in ``hands.py`` fill these, ``urdf.py`` turns them into URDF.

Conventions the rest of the code relies on (the world finds everything by name):

* finger base frame: +z along the straight finger toward its end; flexion is a positive rotation
  about a joint's axis and moves the fingertip toward the palm side;
* joint ``k`` of finger ``f`` is the URDF joint ``f"{f}_{joint.name}"``;
* every finger ends in the fixed link ``f"{f}_tip"`` whose frame is the sensor frame of
  Lin et al. 2013: x along the finger toward its end, the pad facing -z, origin at the
  sensor's centre;
* a joint with ``coupled_to`` set is passive and follows that joint 1:1 (a JOINT_GEAR constraint).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Vec3 = tuple[float, float, float]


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
    link_box_m: Vec3  # collision box of the link this joint moves (also its inertia)
    link_box_offset_m: Vec3 = (0.0, 0.0, 0.0)  # box centre in the joint frame
    origin_rpy_rad: Vec3 = (0.0, 0.0, 0.0)
    coupled_to: str | None = None  # name of the driving joint in the same finger, ratio 1:1
    source: str = ""

    @property
    def actuated(self) -> bool:
        return self.coupled_to is None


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
    def reach_at_zero_m(self) -> float:
        """Distance from the finger base to the tip frame with all joints at zero (the link sum)."""
        offsets = [np.asarray(j.origin_xyz_m) for j in self.joints[1:]] + [np.asarray(self.tip.origin_xyz_m)]
        return float(np.linalg.norm(np.sum(offsets, axis=0)))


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

    @property
    def finger_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fingers)

    def finger(self, name: str) -> FingerSpec:
        from fingers_marl.errors import check_choice

        check_choice("finger", name, self.finger_names)
        return next(f for f in self.fingers if f.name == name)
