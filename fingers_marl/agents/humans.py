"""Scripted human agents: the human finger of ``joint_hold`` and the human hand that disturbs the object.

Both are PettingZoo agents of :mod:`fingers_marl.fingers_env` (named ``human_0``, ``human_1``, ...). When a
step's action dict leaves a human agent out, the env asks the policy built here (seeded from the
env's own generator at ``reset``); a user may instead pass the human's action like any other agent's.
A policy sees only its agent's observation, as finger agents do.

* :class:`HumanFingerPolicy`: the human fingertip presses against the object across from the robot
  finger. Observation ``[normal_force_n, tangential_force_n, slip_speed_mps]`` of its own contact;
  action ``[fingertip_force_n]`` along its slider toward the object. Human grip-load coupling
  (Johansson & Westling 1984, Edin et al. 1992; docs/sources.md section 4): press at least a base
  force, and, after the reflex delay, ``(1 + safety_margin) * load / friction``; on its own slip,
  after the same delay, press harder and keep the raise; slow physiological tremor on top. The
  safety margin (10..40 %) and the reflex delay (60..80 ms) are drawn per trial
  (:meth:`HumanFingerPolicy.drawn`).
* :class:`DisturbancePolicy`: a human hand pushing the object. Observation
  ``[time_s, force xyz, torque xyz]`` (time since reset, the wrench it applied last); action
  ``[force xyz (N), torque xyz (N m)]`` in the world frame on the object's centre of mass. It plays a
  schedule of :class:`DisturbanceEvent` s drawn at construction (:meth:`DisturbancePolicy.schedule`).
  Profiles (:data:`DISTURBANCE_PROFILES`), magnitudes in newtons and newton metres:

  - ``none``: no hand;
  - ``tap``: short taps (50 ms) at random times (a Poisson process), each in a random direction;
  - ``push``: one sustained push in a random direction: ramp, hold, release;
  - ``pull``: one sustained pull along gravity, adding to the load: ramp, hold, release;
  - ``twist``: one sustained pure torque about the grip axis (the pads' common normal), either sense;
  - ``random``: a band-limited random wrench: Gaussian knots every ``knot_s``, linearly interpolated
    (every knot is an event rising over one knot interval and falling over the next).

Every number below is an assumption unless its comment names a source; the default magnitudes were
chosen with ``benchmarks/disturbance_calibration.py`` (docs/results.md, "Disturbance calibration").
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from fingers_marl.constants import SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.errors import FingersMarlError, check_choice, check_positive

#: action bounds of the human hand (assumptions: a fingertip poke on a hand-held object stays
#: below 10 N and 0.3 N m)
HUMAN_HAND_MAX_FORCE_N = 10.0
HUMAN_HAND_MAX_TORQUE_NM = 0.3
#: the human finger's observation is clipped to this (four times its 20 N pinch limit)
HUMAN_FINGER_MAX_OBSERVED_FORCE_N = 80.0
#: ...and its slip speed to this (assumption: far above the sliding of any held object)
HUMAN_FINGER_MAX_OBSERVED_SLIP_MPS = 1.0
#: human grip safety margin above the slip force and slip/load reflex delay (Johansson & Westling
#: 1984; Edin et al. 1992; docs/sources.md section 4: 10-40 %, set per digit; 60-80 ms)
HUMAN_SAFETY_MARGIN_RANGE = (0.10, 0.40)
HUMAN_REFLEX_DELAY_RANGE_S = (0.06, 0.08)


@dataclass(frozen=True)
class HumanFingerParameters:
    """How the scripted human fingertip grips (docs/sources.md section 4: Johansson & Westling, Edin).

    The margin and the delay are drawn per trial, uniformly in their ranges (a range (x, x) fixes them).
    """

    safety_margin_range: tuple[float, float] = HUMAN_SAFETY_MARGIN_RANGE
    reflex_delay_range_s: tuple[float, float] = HUMAN_REFLEX_DELAY_RANGE_S
    #: its own contact slides faster than this: a slip (the world's slip threshold, docs/sources.md 5)
    slip_speed_threshold_mps: float = SLIP_SPEED_THRESHOLD_MPS
    #: after the reflex delay, each step of slip raises the grip at this rate, and the raise stays
    #: (assumption: a catch-up response of 10 N/s, well below the tens of N/s of a human's fastest
    #: grip-force rates; Johansson & Westling 1984 saw the raised grip kept after a slip)
    slip_force_rate_n_per_s: float = 10.0
    tremor_std_n: float = 0.02  # assumption: physiological tremor, a few hundredths of a newton
    tremor_time_constant_s: float = 0.1  # assumption: tremor band around 8-12 Hz smoothed to ~1.6 Hz
    max_force_n: float = 20.0  # the scene's HUMAN_FINGER.max_force_n (a comfortable pinch)

    def __post_init__(self) -> None:
        for name in ("safety_margin_range", "reflex_delay_range_s"):
            low, high = getattr(self, name)
            if not 0.0 <= low <= high:
                raise FingersMarlError(f"{name}={(low, high)!r} is not allowed; it must be (low, high) "
                                       "with 0 <= low <= high")


class HumanFingerPolicy:
    """The human fingertip's grip-load coupling and slip reflex, from its own contact only.

    Args:
        base_force_n: the least it presses (the force it held the object with at reset).
        friction: the friction coefficient it assumes between skin and object.
        dt_s: time between calls (one env step).
        rng: the only source of randomness (the margin and delay, then the tremor).
    """

    def __init__(self, base_force_n: float, friction: float, dt_s: float, rng: np.random.Generator,
                 params: HumanFingerParameters = HumanFingerParameters()) -> None:
        check_positive("base_force_n", base_force_n)
        check_positive("friction", friction)
        check_positive("dt_s", dt_s)
        self.base_force_n, self.friction, self.dt_s, self.params = base_force_n, friction, dt_s, params
        self._rng = rng
        self.safety_margin = float(rng.uniform(*params.safety_margin_range))
        self.reflex_delay_s = float(rng.uniform(*params.reflex_delay_range_s))
        #: the delay in whole calls (the policy acts once per env step)
        self.reflex_delay_steps = max(1, int(round(self.reflex_delay_s / dt_s)))
        delay = self.reflex_delay_steps
        self._seen: deque[tuple[float, bool]] = deque([(0.0, False)] * delay, maxlen=delay)
        self._slip_raise_n = 0.0
        self._tremor = 0.0
        self._decay = float(np.exp(-dt_s / params.tremor_time_constant_s))
        self._kick = params.tremor_std_n * float(np.sqrt(1.0 - self._decay**2))

    def drawn(self) -> dict[str, float]:
        """The trial's drawn parameters (for the reset info)."""
        return {"safety_margin": self.safety_margin, "reflex_delay_s": self.reflex_delay_s,
                "reflex_delay_steps": self.reflex_delay_steps}

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        p = self.params
        load, slip_speed = float(observation[1]), float(observation[2])
        delayed_load, delayed_slip = self._seen[0]
        self._seen.append((load, slip_speed > p.slip_speed_threshold_mps))
        if delayed_slip:
            self._slip_raise_n += p.slip_force_rate_n_per_s * self.dt_s
        self._tremor = self._decay * self._tremor + self._kick * float(self._rng.standard_normal())
        grip = max(self.base_force_n, (1.0 + self.safety_margin) * delayed_load / self.friction)
        force = min(max(grip + self._slip_raise_n + self._tremor, 0.0), p.max_force_n)
        return np.array([force], dtype=np.float32)


# -- the human hand's disturbances ----------------------------------------------------------------
@dataclass(frozen=True)
class DisturbanceEvent:
    """One disturbance: a wrench (world frame, at the object's centre of mass) that rises linearly
    over ``ramp_s`` from ``start_s``, holds, and falls linearly over ``ramp_s`` to zero at ``end_s``."""

    start_s: float
    end_s: float
    ramp_s: float
    force_n: tuple[float, float, float]
    torque_nm: tuple[float, float, float]

    def envelope(self, time_s: float) -> float:
        """0 outside [start, end], 1 on the hold, linear on the ramps."""
        if not self.start_s < time_s < self.end_s:
            return 0.0
        if self.ramp_s <= 0.0:
            return 1.0
        return min((time_s - self.start_s) / self.ramp_s, (self.end_s - time_s) / self.ramp_s, 1.0)

    def wrench(self) -> np.ndarray:
        return np.array(self.force_n + self.torque_nm)

    def as_dict(self) -> dict[str, Any]:
        return {"start_s": self.start_s, "end_s": self.end_s, "ramp_s": self.ramp_s,
                "force_n": list(self.force_n), "torque_nm": list(self.torque_nm)}


@dataclass(frozen=True)
class DisturbanceProfile:
    """A scripted human-hand disturbance; magnitudes in N and N m (docs/results.md, "Disturbance
    calibration", for how the defaults were chosen)."""

    name: str
    #: peak force (tap, push, pull) or per-axis standard deviation (random), N
    force_n: float = 0.0
    #: peak torque (twist) or per-axis standard deviation (random), N m
    torque_nm: float = 0.0
    #: each event's magnitude is the peak times a draw from this range
    magnitude_range: tuple[float, float] = (0.5, 1.0)
    #: nothing starts before this (the episode's first steps belong to the grip alone)
    start_after_s: float = 0.2
    onset_s: tuple[float, float] = (0.3, 1.0)  # push, pull, twist: start drawn uniformly in this range
    ramp_s: float = 0.2  # push, pull, twist: rise (and fall) time
    hold_s: float = 1.0  # push, pull, twist: how long the peak is held
    rate_hz: float = 2.0  # tap: mean taps per second (a Poisson process)
    tap_s: float = 0.05  # tap: duration of one tap...
    tap_ramp_s: float = 0.01  # ...rising and falling this fast
    knot_s: float = 0.1  # random: time between knots (the wrench's band ends near 1 / knot_s)
    source: str = "assumptions: a human poking, pushing, pulling or twisting a held object"

    def __post_init__(self) -> None:
        low, high = self.magnitude_range
        if not 0.0 <= low <= high:
            raise FingersMarlError(f"magnitude_range={self.magnitude_range!r} is not allowed; it must be "
                                   "(low, high) with 0 <= low <= high")
        for name in ("force_n", "torque_nm", "start_after_s"):
            check_positive(name, getattr(self, name), allow_zero=True)
        for name in ("ramp_s", "hold_s", "rate_hz", "tap_s", "knot_s"):
            check_positive(name, getattr(self, name))


#: name -> profile; ``none`` means no human hand agent
DISTURBANCE_PROFILES: dict[str, DisturbanceProfile] = {
    "none": DisturbanceProfile("none"),
    "tap": DisturbanceProfile("tap", force_n=2.0),
    "push": DisturbanceProfile("push", force_n=5.0),
    "pull": DisturbanceProfile("pull", force_n=3.0),
    "twist": DisturbanceProfile("twist", torque_nm=0.04),
    "random": DisturbanceProfile("random", force_n=0.6, torque_nm=0.008),
}


def get_disturbance_profile(name: str) -> DisturbanceProfile:
    check_choice("human", name, DISTURBANCE_PROFILES)
    return DISTURBANCE_PROFILES[name]


#: a twist turns either way, with even odds
TWIST_SENSE_ODDS = 0.5


def _unit(rng: np.random.Generator) -> np.ndarray:
    """A direction drawn uniformly on the sphere."""
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def _event(start_s: float, end_s: float, ramp_s: float, force: np.ndarray, torque: np.ndarray,
           limits: np.ndarray) -> DisturbanceEvent:
    wrench = np.clip(np.concatenate((force, torque)), -limits, limits).tolist()
    return DisturbanceEvent(float(start_s), float(end_s), float(ramp_s), tuple(wrench[:3]), tuple(wrench[3:]))


def draw_schedule(profile: DisturbanceProfile, rng: np.random.Generator, horizon_s: float,
                  grip_axis: np.ndarray, gravity_direction: np.ndarray,
                  limits: np.ndarray) -> tuple[DisturbanceEvent, ...]:
    """The events of one episode of ``horizon_s``, drawn in time order from ``rng`` (so a longer
    horizon extends a shorter one's schedule), each wrench clipped to ``limits`` (6 values)."""
    pr, zero = profile, np.zeros(3)
    if pr.name == "none":
        return ()
    if pr.name == "tap":
        events, t = [], pr.start_after_s
        while True:
            t += float(rng.exponential(1.0 / pr.rate_hz))
            if t >= horizon_s:
                return tuple(events)
            force = _unit(rng) * pr.force_n * float(rng.uniform(*pr.magnitude_range))
            events.append(_event(t, t + pr.tap_s, pr.tap_ramp_s, force, zero, limits))
            t += pr.tap_s
    if pr.name == "random":
        sigma = np.repeat([pr.force_n, pr.torque_nm], 3)
        # knot k peaks at start_after + k knot_s; every event that starts before the horizon
        count = max(0, math.ceil((horizon_s - pr.start_after_s) / pr.knot_s))
        knots = [pr.start_after_s + k * pr.knot_s for k in range(1, count + 1)]
        wrenches = [rng.standard_normal(6) * sigma for _ in knots]
        return tuple(_event(t - pr.knot_s, t + pr.knot_s, pr.knot_s, w[:3], w[3:], limits)
                     for t, w in zip(knots, wrenches, strict=True))
    start = max(float(rng.uniform(*pr.onset_s)), pr.start_after_s)
    scale = float(rng.uniform(*pr.magnitude_range))
    end = start + 2 * pr.ramp_s + pr.hold_s
    if pr.name == "push":
        return (_event(start, end, pr.ramp_s, _unit(rng) * pr.force_n * scale, zero, limits),)
    if pr.name == "pull":
        return (_event(start, end, pr.ramp_s, gravity_direction * pr.force_n * scale, zero, limits),)
    if pr.name == "twist":
        sense = 1.0 if rng.random() < TWIST_SENSE_ODDS else -1.0
        return (_event(start, end, pr.ramp_s, zero, grip_axis * pr.torque_nm * scale * sense, limits),)
    raise FingersMarlError(f"profile {pr.name!r} has no scripted policy; use one of "
                           f"{list(DISTURBANCE_PROFILES)}")


#: straight down, world frame (the world's gravity is along -z)
DOWN = np.array([0.0, 0.0, -1.0])


class DisturbancePolicy:
    """A human hand's wrench on the object, from its own observation ``[time_s, wrench]``: the sum of
    its schedule's events at that time.

    Args:
        profile: a :class:`DisturbanceProfile` or its name.
        dt_s: time between calls (one env step).
        rng: the only source of randomness (directions, magnitudes, times), all drawn here.
        horizon_s: how long the episode runs (events are drawn up to it).
        grip_axis: unit vector (world frame) that ``twist`` turns about: the pads' common normal.
        gravity_direction: unit vector (world frame) that ``pull`` pulls along.
    """

    def __init__(self, profile: DisturbanceProfile | str, dt_s: float, rng: np.random.Generator, *,
                 horizon_s: float, grip_axis: np.ndarray = DOWN, gravity_direction: np.ndarray = DOWN,
                 max_force_n: float = HUMAN_HAND_MAX_FORCE_N,
                 max_torque_nm: float = HUMAN_HAND_MAX_TORQUE_NM) -> None:
        self.profile = get_disturbance_profile(profile) if isinstance(profile, str) else profile
        check_positive("dt_s", dt_s)
        check_positive("horizon_s", horizon_s)
        self.dt_s = dt_s
        self._limit = np.array([max_force_n] * 3 + [max_torque_nm] * 3)
        axes = {}
        for name, axis in (("grip_axis", grip_axis), ("gravity_direction", gravity_direction)):
            a = np.asarray(axis, dtype=float)
            if a.shape != (3,) or not np.isfinite(a).all() or not np.linalg.norm(a) > 0:
                raise FingersMarlError(f"{name}={axis!r} is not allowed; it must be a nonzero 3-vector")
            axes[name] = a / np.linalg.norm(a)
        self._events = draw_schedule(self.profile, rng, horizon_s, axes["grip_axis"],
                                     axes["gravity_direction"], self._limit)
        self._wrenches = [e.wrench() for e in self._events]
        # every profile's events end in the order they start, so the live ones are one run of them
        self._starts = [e.start_s for e in self._events]
        self._ends = [e.end_s for e in self._events]

    def schedule(self) -> tuple[DisturbanceEvent, ...]:
        """The episode's events, in time order."""
        return self._events

    def wrench_at(self, time_s: float) -> np.ndarray:
        """The scheduled wrench at ``time_s`` (6 values, float64), clipped to the action bounds."""
        wrench = np.zeros(6)
        for k in range(bisect.bisect_right(self._ends, time_s), bisect.bisect_left(self._starts, time_s)):
            wrench += self._events[k].envelope(time_s) * self._wrenches[k]
        return np.clip(wrench, -self._limit, self._limit)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        return self.wrench_at(float(observation[0])).astype(np.float32)
