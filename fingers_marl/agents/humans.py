"""Scripted human agents: the human finger of ``joint_hold`` and the human hand that disturbs the object.

Both are PettingZoo agents of :mod:`fingers_marl.fingers_env` (named ``human_0``, ``human_1``, ...). When a
step's action dict leaves a human agent out, the env asks the policy built here (seeded from the
env's own generator at ``reset``); a user may instead pass the human's action like any other agent's.
A policy sees only its agent's observation, as finger agents do.

* :class:`HumanFingerPolicy`: the human fingertip presses against the object across from the robot
  finger. Observation ``[normal_force_n, tangential_force_n]`` of its own contact; action
  ``[fingertip_force_n]`` along its slider toward the object. Human grip-load coupling (Johansson &
  Westling 1984; docs/sources.md section 4): press at least a base force, and, after the reflex delay of
  60..80 ms, ``(1 + safety_margin) * load / friction`` with a safety margin of 10..40 % set per digit;
  slow physiological tremor on top.
* :class:`DisturbancePolicy`: a human hand pushing the object. Observation
  ``[time_s, force xyz, torque xyz]`` (time since reset, the wrench it applied last); action
  ``[force xyz (N), torque xyz (N m)]`` in the world frame on the object's centre of mass. Profiles
  (:data:`DISTURBANCE_PROFILES`): ``none`` (no hand), ``push`` (one ramped push held, then let go),
  ``pulse`` (short taps at random times), ``random`` (a band-limited random wrench, an
  Ornstein-Uhlenbeck process). Magnitudes scale with the object's weight.

Every number below is an assumption unless its comment names a source.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from fingers_marl.errors import FingersMarlError, check_choice, check_positive

#: action bounds of the human hand (assumptions: a fingertip poke on a hand-held object stays
#: below 10 N and 0.3 N m)
HUMAN_HAND_MAX_FORCE_N = 10.0
HUMAN_HAND_MAX_TORQUE_NM = 0.3
#: the human finger's observation is clipped to this (four times its 20 N pinch limit)
HUMAN_FINGER_MAX_OBSERVED_FORCE_N = 80.0


@dataclass(frozen=True)
class HumanFingerParameters:
    """How the scripted human fingertip grips (docs/sources.md section 4: Johansson & Westling, Edin)."""

    safety_margin: float = 0.25  # human safety margin 10..40 % above the slip force: mid-range
    reflex_delay_s: float = 0.07  # slip/load reflex 60..80 ms
    tremor_std_n: float = 0.02  # assumption: physiological tremor, a few hundredths of a newton
    tremor_time_constant_s: float = 0.1  # assumption: tremor band around 8-12 Hz smoothed to ~1.6 Hz
    max_force_n: float = 20.0  # the scene's HUMAN_FINGER.max_force_n (a comfortable pinch)


class HumanFingerPolicy:
    """The human fingertip's grip-load coupling, from its own contact force only.

    Args:
        base_force_n: the least it presses (the force it held the object with at reset).
        friction: the friction coefficient it assumes between skin and object.
        dt_s: time between calls (one env step).
        rng: the only source of randomness (tremor).
    """

    def __init__(self, base_force_n: float, friction: float, dt_s: float, rng: np.random.Generator,
                 params: HumanFingerParameters = HumanFingerParameters()) -> None:
        check_positive("base_force_n", base_force_n)
        check_positive("friction", friction)
        check_positive("dt_s", dt_s)
        self.base_force_n, self.friction, self.dt_s, self.params = base_force_n, friction, dt_s, params
        self._rng = rng
        delay = max(1, int(round(params.reflex_delay_s / dt_s)))
        self._loads: deque[float] = deque([0.0] * delay, maxlen=delay)
        self._tremor = 0.0
        self._decay = float(np.exp(-dt_s / params.tremor_time_constant_s))
        self._kick = params.tremor_std_n * float(np.sqrt(1.0 - self._decay**2))

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        load = float(observation[1])
        delayed = self._loads[0]
        self._loads.append(load)
        self._tremor = self._decay * self._tremor + self._kick * float(self._rng.standard_normal())
        grip = max(self.base_force_n, (1.0 + self.params.safety_margin) * delayed / self.friction)
        force = min(max(grip + self._tremor, 0.0), self.params.max_force_n)
        return np.array([force], dtype=np.float32)


@dataclass(frozen=True)
class DisturbanceProfile:
    """A scripted human-hand disturbance; force magnitudes are fractions of the object's weight."""

    name: str
    force_ratio: float = 0.0  # peak (push, pulse) or standard deviation (random) over m g
    torque_lever_m: float = 0.01  # torque magnitude = force magnitude x this lever
    onset_s: tuple[float, float] = (0.1, 0.3)  # push: start drawn uniformly in this range
    ramp_s: float = 0.1  # push: rise (and fall) time
    hold_s: float = 0.3  # push: how long the push is held
    rate_hz: float = 2.0  # pulse: mean taps per second (a Poisson process)
    pulse_s: float = 0.05  # pulse: duration of one tap
    time_constant_s: float = 0.2  # random: correlation time of the Ornstein-Uhlenbeck wrench
    source: str = "assumptions: a human poking or pushing a held object, gentle to firm"


#: name -> profile; ``none`` means no human hand agent
DISTURBANCE_PROFILES: dict[str, DisturbanceProfile] = {
    "none": DisturbanceProfile("none"),
    "push": DisturbanceProfile("push", force_ratio=0.5),
    "pulse": DisturbanceProfile("pulse", force_ratio=1.0),
    "random": DisturbanceProfile("random", force_ratio=0.25),
}


def get_disturbance_profile(name: str) -> DisturbanceProfile:
    check_choice("human", name, DISTURBANCE_PROFILES)
    return DISTURBANCE_PROFILES[name]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


class DisturbancePolicy:
    """A human hand's wrench on the object, from its own observation ``[time_s, wrench]``.

    Args:
        profile: a :class:`DisturbanceProfile` or its name.
        weight_n: the object's weight m g (magnitudes scale with it).
        dt_s: time between calls (one env step).
        rng: the only source of randomness (directions, magnitudes, times).
    """

    def __init__(self, profile: DisturbanceProfile | str, weight_n: float, dt_s: float,
                 rng: np.random.Generator, max_force_n: float = HUMAN_HAND_MAX_FORCE_N,
                 max_torque_nm: float = HUMAN_HAND_MAX_TORQUE_NM) -> None:
        self.profile = get_disturbance_profile(profile) if isinstance(profile, str) else profile
        check_positive("weight_n", weight_n)
        check_positive("dt_s", dt_s)
        self.dt_s, self._rng = dt_s, rng
        self._limit = np.array([max_force_n] * 3 + [max_torque_nm] * 3)
        pr = self.profile
        self._scale = pr.force_ratio * weight_n
        if pr.name == "push":
            self._onset = float(rng.uniform(*pr.onset_s))
            self._peak = self._wrench(float(rng.uniform(0.5, 1.0)) * self._scale)
        elif pr.name == "pulse":
            self._next_tap = float(rng.exponential(1.0 / pr.rate_hz))
            self._tap_end = -1.0
            self._tap = np.zeros(6)
        elif pr.name == "random":
            self._state = np.zeros(6)
            self._decay = float(np.exp(-dt_s / pr.time_constant_s))
            self._kick = float(np.sqrt(1.0 - self._decay**2))
        elif pr.name != "none":
            raise FingersMarlError(f"profile {pr.name!r} has no scripted policy; use one of "
                                   f"{list(DISTURBANCE_PROFILES)}")

    def _wrench(self, magnitude_n: float) -> np.ndarray:
        force = _unit(self._rng) * magnitude_n
        torque = _unit(self._rng) * magnitude_n * self.profile.torque_lever_m
        return np.concatenate((force, torque))

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        t = float(observation[0])
        pr = self.profile
        if pr.name == "push":
            rise = (t - self._onset) / pr.ramp_s
            fall = (self._onset + pr.ramp_s + pr.hold_s + pr.ramp_s - t) / pr.ramp_s
            wrench = self._peak * min(max(min(rise, fall), 0.0), 1.0)
        elif pr.name == "pulse":
            if t >= self._next_tap:
                self._tap = self._wrench(float(self._rng.uniform(0.5, 1.0)) * self._scale)
                self._tap_end = t + pr.pulse_s
                self._next_tap = t + pr.pulse_s + float(self._rng.exponential(1.0 / pr.rate_hz))
            wrench = self._tap if t < self._tap_end else np.zeros(6)
        elif pr.name == "random":
            self._state = self._decay * self._state + self._kick * self._rng.standard_normal(6)
            wrench = self._state * self._scale * np.repeat([1.0, pr.torque_lever_m], 3)
        else:
            wrench = np.zeros(6)
        return np.clip(wrench, -self._limit, self._limit).astype(np.float32)
