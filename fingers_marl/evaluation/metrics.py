"""What a stabilisation trial measured, finger by finger, from its recorded ground truth.

Success alone says little (docs/sources.md section 4), so beside held-or-dropped a trial reports,
per finger: how far its contact slid, its settled safety margin, how long its force took to settle
after each disturbance and how far it overshot, how soon it pressed after a true slip began, and,
on a compliant object, how deep it pressed the object in. Every function takes plain arrays (one
row per env step, one column per finger), so the figures can be recomputed from a stored trace.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fingers_marl.errors import FingersMarlError


@dataclass(frozen=True)
class MetricSettings:
    """Thresholds of the metrics (assumptions, each stated with its reason)."""

    #: a force has settled once it stays within this fraction of its settled value (the 5 % band of
    #: control engineering's settling time)
    settle_band: float = 0.05
    #: a finger has reacted to a slip once its force rose this far above its force at the slip's
    #: onset: 5 % of a 1..3 N grip, well above the 1e-3 N jitter of a held contact
    reaction_rise_fraction: float = 0.05
    #: a true slip begins after at least this long without slip (a slip within it continues the
    #: last one): one BioTac frame
    slip_quiet_s: float = 0.01


def _forces(normal_force_n: np.ndarray) -> np.ndarray:
    forces = np.asarray(normal_force_n, dtype=float)
    if forces.ndim != 2 or not len(forces):
        raise FingersMarlError(f"normal_force_n has shape {forces.shape}; it needs (steps, fingers) "
                               "with steps >= 1")
    return forces


def slip_distance_m(slip_speed_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """Per finger, how far its contact slid: the sliding speed integrated over the trial."""
    return np.asarray(slip_speed_mps, dtype=float).sum(axis=0) * dt_s


@dataclass(frozen=True)
class HoldingCapacity:
    """What friction can hold per newton every contact presses, all pressing equally, and how a
    balanced grip shares that force among the fingers.

    A force in the contacts' planes (across the grip axis) is held by the contacts' friction cones,
    whose limits add (each contact its own coefficient: Coulomb, docs/sources.md section 5); a torque
    about the grip axis by their torsional friction (PyBullet's spinning friction, a length times the
    normal force, section 5). The load along the grip axis is the squeeze's, not friction's, and
    torques across the axis are left out (the pads' opposing friction forces take them): the least
    holding force is a lower bound there.
    """

    weight_n: np.ndarray  # the object's weight, world frame (3,)
    grip_axis: np.ndarray | None  # unit vector (3,); None: every load counts as across
    friction_sum: float  # sum over the contacts of their friction coefficients
    spinning_sum_m: float  # sum over the contacts of their torsional friction lengths
    #: per finger, its force in the balanced grip that just holds over the equal share
    #: (``scenes.builders.balanced_force_shares``); None: every finger the equal share
    force_shares: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not self.friction_sum > 0 or not self.spinning_sum_m > 0:
            raise FingersMarlError(f"friction_sum={self.friction_sum!r} and spinning_sum_m="
                                   f"{self.spinning_sum_m!r} must both be > 0")
        if self.force_shares is not None and not np.all(np.asarray(self.force_shares) > 0):
            raise FingersMarlError(f"force_shares={self.force_shares!r} must all be > 0")


def least_holding_force_n(applied_wrench: np.ndarray, capacity: HoldingCapacity) -> np.ndarray:
    """Per step, the normal force per contact that just holds the weight plus the disturbance's
    wrench at that step (``applied_wrench``: (steps, 6), force N and torque N m, world frame)."""
    wrench = np.asarray(applied_wrench, dtype=float).reshape(-1, 6)
    load = wrench[:, :3] + np.asarray(capacity.weight_n, dtype=float)
    if capacity.grip_axis is None:
        across, twist = load, np.linalg.norm(wrench[:, 3:], axis=1)
    else:
        axis = np.asarray(capacity.grip_axis, dtype=float)
        across, twist = load - np.outer(load @ axis, axis), np.abs(wrench[:, 3:] @ axis)
    return np.maximum(np.linalg.norm(across, axis=1) / capacity.friction_sum,
                      twist / capacity.spinning_sum_m)


def finger_least_holding_force_n(applied_wrench: np.ndarray, capacity: HoldingCapacity,
                                 n_fingers: int) -> np.ndarray:
    """Per step and finger (steps, n_fingers), the finger's normal force in the balanced grip that
    just holds the weight plus the disturbance's wrench: the equal share
    (:func:`least_holding_force_n`) times the finger's share. A finger's margin against it is above
    1 in a grip that holds with every finger pressing its part."""
    equal = least_holding_force_n(applied_wrench, capacity)
    shares = np.ones(n_fingers) if capacity.force_shares is None else np.asarray(capacity.force_shares, float)
    if shares.shape != (n_fingers,):
        raise FingersMarlError(f"force_shares has {shares.size} entries for {n_fingers} fingers")
    return np.outer(equal, shares)


def failure_mode(displacement_m: np.ndarray, turn_rad: float, turning_radius_m: float,
                 gravity_direction: np.ndarray, drop_distance_m: float) -> str:
    """How a dropped object was lost, from its motion up to the drop: ``"let_go"`` (it left no
    farther than the drop distance: the fingers lost contact), ``"pivot"`` (its surface turned
    farther, turn times ``turning_radius_m``, than its centre moved), ``"slide"`` (it moved more along
    gravity than across it) or ``"pushed_out"`` (more across gravity: a disturbance took it)."""
    moved = np.asarray(displacement_m, dtype=float)
    distance = float(np.linalg.norm(moved))
    if distance <= drop_distance_m:
        return "let_go"
    if turn_rad * turning_radius_m > distance:
        return "pivot"
    down = float(moved @ np.asarray(gravity_direction, dtype=float))
    return "slide" if abs(down) >= np.sqrt(max(distance**2 - down**2, 0.0)) else "pushed_out"


def settled_margin(normal_force_n: np.ndarray, least_holding_force_n: np.ndarray,
                   window_steps: int) -> np.ndarray:
    """Per finger, its mean normal force over the last ``window_steps`` over the mean of the least
    force that holds the object at those steps (with the disturbance's load): above 1 the grip
    holds. A ratio of means, so that the steps before a load arrives, when the least force is the
    weight's alone, do not swamp the window."""
    forces = _forces(normal_force_n)
    least = np.broadcast_to(np.asarray(least_holding_force_n, dtype=float).reshape(len(forces), -1),
                            forces.shape)
    window = slice(max(0, len(forces) - window_steps), len(forces))
    return forces[window].mean(axis=0) / least[window].mean(axis=0)


def settling_after(normal_force_n: np.ndarray, time_s: np.ndarray, events: Sequence[tuple[float, float]],
                   settings: MetricSettings = MetricSettings()) -> list[dict[str, list[float | None]]]:
    """For each disturbance event (start, end) in seconds, per finger: the time after the event's end
    until the force stays within the settle band of its value at the next event (or the trial's end),
    and the overshoot, the peak force from the event's start over that value, minus 1. None where the
    force never settles before the next event."""
    forces, time_s = _forces(normal_force_n), np.asarray(time_s, dtype=float)
    out = []
    ends = [start for start, _ in events[1:]] + [float("inf")] * bool(events)
    for (start, end), next_start in zip(events, ends, strict=True):
        during = (time_s >= start) & (time_s < next_start)
        after = during & (time_s >= end)
        if not after.any():
            out.append({"settling_s": [None] * forces.shape[1], "overshoot": [None] * forces.shape[1]})
            continue
        final = forces[after][-1]
        outside = np.abs(forces[after] - final) > settings.settle_band * np.abs(final)
        times = time_s[after]
        settling = [float(times[np.flatnonzero(col)[-1]] - end) if col.any() else 0.0 for col in outside.T]
        peak = forces[during].max(axis=0)
        overshoot = np.where(final > 0, peak / np.where(final > 0, final, 1.0) - 1.0, np.nan)
        out.append({"settling_s": settling,
                    "overshoot": [None if np.isnan(v) else float(v) for v in overshoot]})
    return out


def slip_onsets(true_slip: np.ndarray, dt_s: float,
                settings: MetricSettings = MetricSettings()) -> list[list[int]]:
    """Per finger, the steps at which a true slip began (after at least ``slip_quiet_s`` without)."""
    slip = np.asarray(true_slip, dtype=bool)
    quiet = max(1, round(settings.slip_quiet_s / dt_s))
    onsets = []
    for column in slip.T:
        steps, last = [], -quiet - 1
        for k in np.flatnonzero(column):
            if k - last > quiet:
                steps.append(int(k))
            last = k
        onsets.append(steps)
    return onsets


def reaction_latency_s(true_slip: np.ndarray, normal_force_n: np.ndarray, dt_s: float,
                       settings: MetricSettings = MetricSettings()) -> list[list[float]]:
    """Per finger, for each true slip's onset, the time until its force first rose
    ``reaction_rise_fraction`` above its force at the onset (slips it never reacted to are left out)."""
    forces = _forces(normal_force_n)
    latencies = []
    for finger, onsets in enumerate(slip_onsets(true_slip, dt_s, settings)):
        mine = []
        for k in onsets:
            base = forces[max(0, k - 1), finger]
            rose = np.flatnonzero(forces[k:, finger] > base * (1.0 + settings.reaction_rise_fraction))
            if rose.size:
                mine.append(float(rose[0] * dt_s))
        latencies.append(mine)
    return latencies


def indentation_m(normal_force_n: np.ndarray, contact_stiffness_n_per_m: float | None) -> np.ndarray | None:
    """Per finger, the deepest a compliant object was pressed in (force over its contact stiffness);
    None for a rigid object."""
    if contact_stiffness_n_per_m is None:
        return None
    return _forces(normal_force_n).max(axis=0) / contact_stiffness_n_per_m
