"""Scripted contact states on a spec's fingertip capsule: presses, load ramps, slides.

For tests, benchmarks and calibration of the sensor model without the physics world. Each
trajectory yields one :class:`~fingers_marl.contact.ContactState` per physics step (1 ms) for
``n`` identical fingertips.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from fingers_marl.constants import SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.contact import ContactState
from fingers_marl.spec.sensors import SensorSpec

STEP_S = 1e-3  # the world's physics step (DESIGN.md: physics at 1 kHz)


def surface_point(spec: SensorSpec, x_m: float, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and outward normal on the capsule at axial ``x_m`` (beyond the cylinder: on a cap) and
    ``angle_rad`` around tip x, 0 being the pad (-z), +pi/2 the +y side."""
    tip = spec.tip
    radial = np.array([0.0, np.sin(angle_rad), -np.cos(angle_rad)])
    x_c = min(max(x_m, tip.x_back_m), tip.x_front_m)
    ax = x_m - x_c
    ax = float(np.clip(ax, -tip.radius_m, tip.radius_m))
    rad = np.sqrt(max(tip.radius_m**2 - ax**2, 0.0))
    normal = np.array([ax, 0.0, 0.0]) / tip.radius_m + radial * rad / tip.radius_m
    normal /= np.linalg.norm(normal)
    return np.array([x_c, 0.0, 0.0]) + normal * tip.radius_m, normal


def random_press_points(spec: SensorSpec, rng: np.random.Generator, count: int,
                        max_angle_rad: float = np.deg2rad(75.0)) -> tuple[np.ndarray, np.ndarray]:
    """``count`` random points on the sensing skin of the capsule (outward normal within
    ``max_angle_rad`` of the pad normal -z; the cylinder and the front cap, not the back cap where
    the sensor meets the finger), area-uniform; returns (points, normals)."""
    from fingers_marl.sensors.normal import capsule_surface_grid

    points, normals = capsule_surface_grid(spec, step_m=0.25e-3)
    ok = (normals[:, 2] <= -np.cos(max_angle_rad)) & (points[:, 0] >= spec.tip.x_back_m)
    idx = rng.choice(np.flatnonzero(ok), size=count)
    return points[idx], normals[idx]


def make_contact(normal_force_n, location_tip_m, normal_tip, tangential_force_tip_n=None,
                 sliding_velocity_tip_mps=None, friction_coefficient=0.5) -> ContactState:
    """A ContactState from per-tip values (scalars or vectors broadcast over tips)."""
    f = np.atleast_1d(np.asarray(normal_force_n, dtype=float))
    n = f.shape[0]
    loc = np.broadcast_to(np.asarray(location_tip_m, dtype=float), (n, 3)).copy()
    nrm = np.broadcast_to(np.asarray(normal_tip, dtype=float), (n, 3)).copy()
    ft = np.zeros((n, 3)) if tangential_force_tip_n is None else \
        np.broadcast_to(np.asarray(tangential_force_tip_n, dtype=float), (n, 3)).copy()
    sv = np.zeros((n, 3)) if sliding_velocity_tip_mps is None else \
        np.broadcast_to(np.asarray(sliding_velocity_tip_mps, dtype=float), (n, 3)).copy()
    mu = np.broadcast_to(np.asarray(friction_coefficient, dtype=float), (n,)).copy()
    touching = f > 0
    slip = touching & (np.linalg.norm(sv, axis=1) > SLIP_SPEED_THRESHOLD_MPS)
    return ContactState(normal_force_n=f, tangential_force_tip_n=ft, location_tip_m=loc, normal_tip=nrm,
                        sliding_velocity_tip_mps=sv, friction_coefficient=mu, in_contact=touching, slip=slip)


def _ramp(t_s: float, ramp_s: float) -> float:
    return min(max(t_s / ramp_s, 0.0), 1.0) if ramp_s > 0 else float(t_s >= 0)


def press(spec: SensorSpec, n: int, force_n: float, hold_s: float, *, approach_s: float = 0.05,
          ramp_s: float = 0.05, x_m: float = -3e-3, angle_rad: float = 0.0) -> Iterator[ContactState]:
    """Free for ``approach_s``, force ramps up over ``ramp_s``, then held still for ``hold_s``."""
    loc, nrm = surface_point(spec, x_m, angle_rad)
    steps = int(round((approach_s + ramp_s + hold_s) / STEP_S))
    for k in range(steps):
        f = force_n * _ramp(k * STEP_S - approach_s, ramp_s) if k * STEP_S >= approach_s else 0.0
        yield make_contact(np.full(n, f), loc, nrm)


def load_ramp(spec: SensorSpec, n: int, force_n: float, duration_s: float, *, mu: float = 0.5,
              slide_after_mps: float = 0.01, settle_s: float = 0.1, x_m: float = -3e-3,
              direction=(1.0, 0.0, 0.0)) -> Iterator[ContactState]:
    """Hold ``force_n``, raise the tangential load linearly from 0 to mu F over ``duration_s``
    (friction utilisation 0 -> 1), then slide at ``slide_after_mps`` (gross slip) for 0.2 s.
    The first ``settle_s`` holds the press with no tangential load."""
    loc, nrm = surface_point(spec, x_m, 0.0)
    d = np.asarray(direction, dtype=float)
    d = d - nrm * (d @ nrm)
    d /= np.linalg.norm(d)
    settle, ramp, slide = (int(round(x / STEP_S)) for x in (settle_s, duration_s, 0.2))
    for k in range(settle + ramp + slide):
        u = min(max(k - settle, 0) / ramp, 1.0)
        v = -slide_after_mps * d if k >= settle + ramp else np.zeros(3)  # the tip slides against Ft
        yield make_contact(np.full(n, force_n), loc, nrm, tangential_force_tip_n=u * mu * force_n * d,
                           sliding_velocity_tip_mps=v, friction_coefficient=mu)


def slide(spec: SensorSpec, n: int, force_n: float, speed_mps: float, duration_s: float, *,
          mu: float = 0.5, x_m: float = -3e-3, direction=(1.0, 0.0, 0.0)) -> Iterator[ContactState]:
    """Steady sliding at ``speed_mps`` under ``force_n`` (kinetic friction mu F opposing the motion
    of the skin relative to the surface)."""
    loc, nrm = surface_point(spec, x_m, 0.0)
    d = np.asarray(direction, dtype=float)
    d = d - nrm * (d @ nrm)
    d /= np.linalg.norm(d)
    for _ in range(int(round(duration_s / STEP_S))):
        yield make_contact(np.full(n, force_n), loc, nrm, tangential_force_tip_n=-mu * force_n * d,
                           sliding_velocity_tip_mps=speed_mps * d, friction_coefficient=mu)


def run(sensor, contacts) -> np.ndarray:
    """Step ``sensor`` (a BioTacArray) through ``contacts``; stack the frames (n_frames, n, len)."""
    frames = [f for c in contacts if (f := sensor.step(c)) is not None]
    return np.stack(frames)
