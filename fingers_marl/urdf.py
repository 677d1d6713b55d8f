"""Turn a ``HandSpec`` into the URDFs the world loads, generated at run time from the tables.

Generated files live in a cache directory (``FINGERS_MARL_CACHE``, else ``$XDG_CACHE_HOME/fingers_marl``,
else ``~/.cache/fingers_marl``) under a name holding a hash of the text, so a changed table gives a new
file and concurrent processes never see a half-written one (temp file + ``os.replace``).

Model layout: the palm box is the one link ``palm`` of the palm's body; each finger's body has the
massless base link ``f"{finger}_mount"`` in the palm's place; each joint ``f"{finger}_{joint}"`` moves
the link ``f"{finger}_{joint}_link"`` (a box; inertia from the box plus the joint's drive inertia); each
finger ends in the fixed link ``f"{finger}_tip"``, a capsule along the tip x axis with the skin's contact
parameters in its URDF ``<contact>`` block (PyBullet reads lateral_friction,
spinning_friction, stiffness, damping there).

The world loads ``palm_urdf_text`` and one ``finger_urdf_text`` per finger as separate fixed-base
bodies. Bullet's multibody solver works on vectors the length of the whole body's degrees of freedom
for every contact and motor row, so one 20-joint body costs far more per solver iteration than five
4-joint ones; with the palm fixed the fingers share no dynamics, so splitting them changes no physics
(the numbers are in ``fingers_marl.world``).

It sits between the spec tables and the world, which loads what it writes, and outside ``scenes``,
whose builders use the world: so the world imports nothing of ``scenes``.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.spec.hands import (
    FingerSpec,
    HandSpec,
    JointSpec,
    Vec3,
    joint_name,
    matrix_rpy,
    origin_transform,
)

CACHE_ENV = "FINGERS_MARL_CACHE"
HASH_CHARS = 16
PALM_LINK = "palm"
COLORS = {"palm": "0.35 0.35 0.38 1", "link": "0.2 0.2 0.22 1", "tip": "0.93 0.85 0.62 1"}


def link_name(finger: str, joint: str) -> str:
    """Name of the link that joint ``joint`` of ``finger`` moves."""
    return f"{finger}_{joint}_link"


def finger_mount_link_name(finger: str) -> str:
    """The base link of a finger loaded as its own body (see :func:`finger_urdf_text`)."""
    return f"{finger}_mount"


def tip_link_name(finger: str) -> str:
    """The fixed fingertip link, whose frame is the sensor frame."""
    return f"{finger}_tip"


# --- inertia -------------------------------------------------------------------------------------
def box_inertia(mass_kg: float, size_m: Vec3) -> Vec3:
    """Principal moments (kg m^2) of a solid box about its centre, axes along its edges."""
    x, y, z = size_m
    return (mass_kg * (y * y + z * z) / 12, mass_kg * (x * x + z * z) / 12, mass_kg * (x * x + y * y) / 12)


def capsule_inertia_x(mass_kg: float, radius_m: float, cylinder_length_m: float) -> Vec3:
    """Principal moments of a solid capsule about its centre, its axis along x.

    Mass is split between the cylinder and the two hemispheres by volume; each hemisphere's moment
    about the centre uses its own centroid (3r/8 from its flat face) and the parallel-axis theorem.
    """
    r, h = radius_m, cylinder_length_m
    v_cyl, v_sph = math.pi * r * r * h, 4.0 / 3.0 * math.pi * r**3
    m_cyl, m_sph = mass_kg * v_cyl / (v_cyl + v_sph), mass_kg * v_sph / (v_cyl + v_sph)
    axial = m_cyl * r * r / 2 + m_sph * 2 * r * r / 5
    transverse = m_cyl * (r * r / 4 + h * h / 12) + m_sph * (2 * r * r / 5 + h * h / 4 + 3 * h * r / 8)
    return (axial, transverse, transverse)


# --- URDF text -----------------------------------------------------------------------------------
def _f(value: float) -> str:
    return format(float(value), ".12g")


def _v(values: Vec3 | np.ndarray) -> str:
    return " ".join(_f(v) for v in values)


def _inertial(mass_kg: float, center_m: Vec3, moments: Vec3) -> str:
    ixx, iyy, izz = moments
    return (f'    <inertial><origin xyz="{_v(center_m)}" rpy="0 0 0"/><mass value="{_f(mass_kg)}"/>'
            f'<inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>'
            "</inertial>\n")


def _box_link(name: str, mass_kg: float, size_m: Vec3, center_m: Vec3, color: str,
              extra_inertia_kg_m2: float = 0.0) -> str:
    geometry = f'<origin xyz="{_v(center_m)}" rpy="0 0 0"/><geometry><box size="{_v(size_m)}"/></geometry>'
    moments = tuple(m + extra_inertia_kg_m2 for m in box_inertia(mass_kg, size_m))
    return (f'  <link name="{name}">\n'
            + _inertial(mass_kg, center_m, moments)
            + f'    <visual>{geometry}<material name="{name}_m"><color rgba="{color}"/></material>'
            "</visual>\n"
            f"    <collision>{geometry}</collision>\n"
            "  </link>\n")


def _tip_link(finger: FingerSpec) -> str:
    tip = finger.tip
    centre = (tip.capsule_offset_x_m, 0.0, 0.0)
    along_x = f'<origin xyz="{_v(centre)}" rpy="0 {_f(math.pi / 2)} 0"/>'  # URDF capsules lie along z
    geometry = (f'{along_x}<geometry><capsule radius="{_f(tip.capsule_radius_m)}" '
                f'length="{_f(tip.capsule_length_m)}"/></geometry>')
    moments = capsule_inertia_x(tip.mass_kg, tip.capsule_radius_m, tip.capsule_length_m)
    name = tip_link_name(finger.name)
    return (f'  <link name="{name}">\n'
            "    <contact>"
            f'<lateral_friction value="{_f(tip.lateral_friction)}"/>'
            f'<spinning_friction value="{_f(tip.spinning_friction_m)}"/>'
            f'<stiffness value="{_f(tip.contact_stiffness_n_per_m)}"/>'
            f'<damping value="{_f(tip.contact_damping_n_s_per_m)}"/>'
            "</contact>\n"
            + _inertial(tip.mass_kg, centre, moments)
            + f'    <visual>{geometry}<material name="{name}_m"><color rgba="{COLORS["tip"]}"/></material>'
            "</visual>\n"
            f"    <collision>{geometry}</collision>\n"
            "  </link>\n")


def _joint(finger: FingerSpec, k: int, joint: JointSpec, parent: str) -> str:
    pose = origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
    if k == 0:  # the first joint hangs off the palm: compose the finger base pose in
        pose = origin_transform(finger.base_xyz_m, finger.base_rpy_rad) @ pose
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return (f'  <joint name="{joint_name(finger.name, joint.name)}" type="revolute">'
            f'<parent link="{parent}"/><child link="{link_name(finger.name, joint.name)}"/>'
            f'<origin xyz="{_v(pose[:3, 3])}" rpy="{_v(matrix_rpy(pose[:3, :3]))}"/><axis xyz="{_v(axis)}"/>'
            f'<limit lower="{_f(joint.lower_rad)}" upper="{_f(joint.upper_rad)}" '
            f'effort="{_f(joint.max_torque_nm)}" velocity="{_f(joint.max_velocity_rad_s)}"/>'
            '<dynamics damping="0" friction="0"/></joint>\n')


def _finger_chain(finger: FingerSpec, base: str) -> list[str]:
    """The links and joints of ``finger`` hanging off the link ``base`` (the palm frame)."""
    parts, parent = [], base
    for k, joint in enumerate(finger.joints):
        child = link_name(finger.name, joint.name)
        parts.append(_box_link(child, joint.link_mass_kg, joint.link_box_m, joint.link_box_offset_m,
                               COLORS["link"], joint.drive_inertia_kg_m2))
        parts.append(_joint(finger, k, joint, parent))
        parent = child
    tip = finger.tip
    parts.append(_tip_link(finger))
    parts.append(f'  <joint name="{finger.name}_tip_fixed" type="fixed"><parent link="{parent}"/>'
                 f'<child link="{tip_link_name(finger.name)}"/>'
                 f'<origin xyz="{_v(tip.origin_xyz_m)}" rpy="{_v(tip.origin_rpy_rad)}"/></joint>\n')
    return parts


def _robot(name: str, table: str, parts: list[str]) -> str:
    return "".join([f'<?xml version="1.0"?>\n<!-- generated by fingers_marl.urdf from the "{table}" '
                    f'table; do not edit -->\n<robot name="{name}">\n', *parts, "</robot>\n"])


def _palm_link(spec: HandSpec) -> str:
    palm = spec.palm
    return _box_link(PALM_LINK, palm.mass_kg, palm.box_m, palm.box_center_m, COLORS["palm"])


def palm_urdf_text(spec: HandSpec) -> str:
    """The palm alone: the body the world loads beside one body per finger."""
    return _robot(f"{spec.name}_{PALM_LINK}", spec.name, [_palm_link(spec)])


def finger_urdf_text(spec: HandSpec, finger: str) -> str:
    """One finger as its own body: a massless base link without geometry in the palm's place, then
    the finger's chain hanging off it. The base's inertial origin is the palm's, so PyBullet's base
    pose (the centre of mass frame) is the palm's and the fingers' bases sit where the palm's
    frame puts them (deterministic: same spec, same text, same cache file)."""
    mount = finger_mount_link_name(finger)
    base = (f'  <link name="{mount}">\n' + _inertial(0.0, spec.palm.box_center_m, (0.0, 0.0, 0.0))
            + "  </link>\n")
    return _robot(f"{spec.name}_{finger}", spec.name, [base, *_finger_chain(spec.finger(finger), mount)])


def cache_dir() -> Path:
    """Where generated URDFs go: $FINGERS_MARL_CACHE, else $XDG_CACHE_HOME/fingers_marl, else ~/.cache."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fingers_marl"


def _cached_urdf(name: str, text: str) -> Path:
    """Path of a cache file holding ``text``, writing it (atomically) unless the cache has it."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:HASH_CHARS]
    directory = cache_dir()
    path = directory / f"{name}-{digest}.urdf"
    if path.exists():
        return path
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def hand_part_urdf_paths(spec: HandSpec) -> tuple[Path, dict[str, Path]]:
    """Paths of the palm's URDF and of each finger's, as the world loads them."""
    fingers = {f.name: _cached_urdf(f"{spec.name}_{f.name}", finger_urdf_text(spec, f.name))
               for f in spec.fingers}
    return _cached_urdf(f"{spec.name}_{PALM_LINK}", palm_urdf_text(spec)), fingers


# --- description ---------------------------------------------------------------------------------
def coupled_joint_pairs(spec: HandSpec) -> tuple[tuple[str, str], ...]:
    """(driving joint, passive joint) URDF names for every coupled joint of the hand."""
    return tuple((joint_name(f.name, j.coupled_to), joint_name(f.name, j.name))
                 for f in spec.fingers for j in f.joints if j.coupled_to is not None)


def describe_hand(spec: HandSpec) -> dict[str, Any]:
    """Plain-data summary for ``fingers-marl describe HAND [--json]`` (JSON-serialisable)."""
    fingers = []
    for finger in spec.fingers:
        joints = [{
            "name": joint_name(finger.name, j.name),
            "actuated": j.actuated,
            "coupled_to": None if j.coupled_to is None else joint_name(finger.name, j.coupled_to),
            "axis": list(j.axis),
            "lower_rad": j.lower_rad,
            "upper_rad": j.upper_rad,
            "max_torque_nm": j.max_torque_nm,
            "max_velocity_rad_s": j.max_velocity_rad_s,
            "link_mass_kg": j.link_mass_kg,
        } for j in finger.joints]
        fingers.append({
            "name": finger.name,
            "joints": joints,
            "n_actuated": len(finger.actuated_joints),
            "tip_link": tip_link_name(finger.name),
            "sensor": finger.tip.sensor,
            "tip_mass_kg": finger.tip.mass_kg,
            "reach_at_zero_m": finger.reach_at_zero_m,
            "mass_kg": sum(j.link_mass_kg for j in finger.joints) + finger.tip.mass_kg,
        })
    return {
        "name": spec.name,
        "description": spec.description,
        "fingers": fingers,
        "n_fingers": len(spec.fingers),
        "n_joints": len(spec.joint_names),
        "n_actuated": len(spec.actuated_joint_names),
        "coupled_pairs": [list(pair) for pair in coupled_joint_pairs(spec)],
        "solver_iterations": spec.solver_iterations,
        "palm_mass_kg": spec.palm.mass_kg,
        "total_mass_kg": spec.total_mass_kg,
        "source": spec.source,
        "notes": list(spec.notes),
    }
