"""GROUND TRUTH: one controller for the whole hand (``centralised``), an upper bound for coordination.

The monolithic approach the paper argues against: a single controller sees every finger's
observation and the simulator's global state (each contact's true normal force, the object's
velocity, the human hand's wrench, the least holding force) and commands every finger. It is not a
:class:`~fingers_marl.agents.baselines.FingerAgent` and cannot drive a real hand (the bridge refuses
it): it is what the independent fingers are measured against.

Design (each number in :class:`CentralisedParameters`):

1. The load: the object's weight plus the human hand's force, ``|m g + F_h|``, plus its torque over
   the object's smallest half-size ``|tau_h| / r`` (friction at the surface resists a torque with a
   lever of at least ``r``). The least force that holds scales with it: ``F_min x load / (m g)``,
   ``F_min`` the env's least holding force per contact under the weight alone.
2. The target for the weakest finger: ``(1 + margin)`` times that, plus ``slip_gain_s_per_m`` times
   the object's speed (``|v| + |omega| r``) times ``F_min``, so a slipping object is squeezed
   harder until it stops; at most ``max_force_ratio x F_min``; and (``keep_start_grip``) never less
   than the weakest finger's force at the episode's start, so it squeezes harder than ``hold``
   where the load asks for it and never lets a grip go slacker than ``hold`` keeps it. A tap comes
   faster than any squeeze: relaxed to 1.3 times the least force, the Allegro tripod lost the ball
   to a 50 ms tap of 4 m g within 20 ms, which ``hold``, at its start grip of 4.7 times, kept.
3. Every finger moves its tip along its own estimated contact normal at one common speed,
   ``(target - weakest force) / (k tau)`` (``k`` the contact's stiffness, the fingertip's in series
   with a compliant object's; ``tau`` the loop's time constant), pressing or backing off. One
   common squeeze leaves the object where it is, where per-finger force targets would fight each
   other wherever the geometry shares the load unequally (the Allegro thumb against two fingers
   carries about twice their normal force) and push the object along; and the weakest finger at
   its target is enough, since the friction limits add (``sum mu_i N_i >= m g``).

It is meant to hold wherever squeezing harder can (a grip that pivots about the line through two
tips is not fixed by squeezing), and is bounded by how fast a finger can squeeze: measured
(docs/results.md, "Controllers"), it is never below ``hold`` in a cell but loses a pin to a 50 ms
tap of 4 m g that asks for nearly the finger's torque limit at once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from fingers_marl.agents.tip_control import TipSpeedFinger
from fingers_marl.constants import CONTACT_THRESHOLD_COUNTS, GRAVITY_MPS2
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.layout import ObservationLayout
from fingers_marl.spec.hands import FingerSpec
from fingers_marl.spec.objects import ObjectSpec

#: the global state's fields the controller reads (fingers_marl.fingers_env: env.state_layout)
STATE_FIELDS = ("normal_force_n", "least_holding_force_n", "object_linear_velocity_mps",
                "object_angular_velocity_rad_s")
#: the human hand's wrench in the state, when the trial has one ([force xyz (N), torque xyz (N m)])
HUMAN_WRENCH_FIELD = "human_wrench"


@dataclass(frozen=True)
class CentralisedParameters:
    """The centralised controller's targets and loop (assumptions unless a comment names a source)."""

    #: the weakest finger's force above the least that holds: human margins are 10..40 %
    #: (docs/sources.md section 4); 30 %, the trials' start margin (evaluation.stabilize.TrialSpec)
    margin: float = 0.3
    #: the target rises by this x the object's speed (m/s) x F_min: 10 mm/s of slip doubles it
    slip_gain_s_per_m: float = 100.0
    #: the force loop's time constant: 50 ms, inside the human slip reflex (60..80 ms, section 4)
    time_constant_s: float = 0.05
    #: the common tip speed's bound (2.5 x the law's cap: the truth needs no caution against noise)
    max_speed_mps: float = 5e-3
    #: the target never exceeds this x F_min (the env's excess-force penalty caps there, RewardWeights)
    max_force_ratio: float = 10.0
    #: never relax the weakest finger below its force at the episode's start (the grasp ``hold`` keeps)
    keep_start_grip: bool = True
    #: a finger with less true normal force than this is out of contact and not the weakest
    contact_force_n: float = 0.05
    damping_m: float = 0.01  # damped least squares from tip to joint velocities (as ControlLaw's)
    #: a grounded frame is a contact, for the normal estimate, above this Pdc (docs/sources.md 3)
    contact_pdc_counts: float = CONTACT_THRESHOLD_COUNTS

    def __post_init__(self) -> None:
        check_positive("margin", self.margin, allow_zero=True)
        check_positive("slip_gain_s_per_m", self.slip_gain_s_per_m, allow_zero=True)
        for name in ("time_constant_s", "max_speed_mps", "contact_force_n", "damping_m"):
            check_positive(name, getattr(self, name))
        if not self.max_force_ratio > 1.0 + self.margin:
            raise FingersMarlError(f"max_force_ratio={self.max_force_ratio!r} is not allowed; it must "
                                   f"exceed 1 + margin = {1.0 + self.margin!r}")


class _CommandedFinger(TipSpeedFinger):
    """A finger that moves its tip along its own estimated normal at the speed it is told."""

    commanded_mps = 0.0

    def tip_speed_mps(self, frame_counts: np.ndarray, grounded_counts: np.ndarray) -> float:
        return self.commanded_mps


def object_lever_m(spec: ObjectSpec) -> float:
    """The object's smallest half-size: the least lever of friction at its surface about its centre."""
    return min(spec.half_extents_m) if spec.shape == "box" else spec.radius_m


class CentralisedController:
    """One controller for every finger of a hand (see the module docstring). GROUND TRUTH.

    Args:
        fingers: agent name -> its finger's spec, in the env's agent order.
        object_spec: the held object (its size for torques, its contact stiffness).
        object_mass_kg: the episode's true mass.
        state_layout: ``env.state_layout`` (where each quantity sits in ``env.state()``).
        layout: the fingers' observation layout (the env's; default ungrounded).
    """

    uses_ground_truth = True

    def __init__(self, fingers: Mapping[str, FingerSpec], object_spec: ObjectSpec, object_mass_kg: float,
                 state_layout: Mapping[str, slice], params: CentralisedParameters | None = None, *,
                 layout: ObservationLayout | None = None) -> None:
        if not fingers:
            raise FingersMarlError("fingers is empty; pass agent -> FingerSpec for every finger agent")
        missing = [name for name in STATE_FIELDS if name not in state_layout]
        if missing:
            raise FingersMarlError(f"state_layout lacks {missing}; pass the env's state_layout")
        self.params = params or CentralisedParameters()
        self.weight_n = check_positive("object_mass_kg", object_mass_kg) * GRAVITY_MPS2
        self.lever_m = object_lever_m(object_spec)
        self.state_layout = dict(state_layout)
        p = self.params
        self.fingers = {agent: _CommandedFinger(spec, damping_m=p.damping_m,
                                                contact_pdc_counts=p.contact_pdc_counts, layout=layout)
                        for agent, spec in fingers.items()}
        tips = {spec.tip.contact_stiffness_n_per_m for spec in fingers.values()}
        k = min(tips)
        if object_spec.contact_stiffness_n_per_m is not None:  # springs in series
            k = k * object_spec.contact_stiffness_n_per_m / (k + object_spec.contact_stiffness_n_per_m)
        self.contact_stiffness_n_per_m = k
        #: the last step's target for the weakest finger, and that finger's force (N)
        self.target_n = 0.0
        self.weakest_n = 0.0
        self.start_weakest_n: float | None = None  # the weakest finger's force at the first step

    def reset(self, baselines: Mapping[str, np.ndarray]) -> None:
        """A new episode: every finger's rest baseline (the env's reset infos' ``baseline_counts``)."""
        if set(baselines) != set(self.fingers):
            raise FingersMarlError(f"baselines are for {sorted(baselines)}; the controller drives "
                                   f"{sorted(self.fingers)}")
        for agent, finger in self.fingers.items():
            finger.reset(baselines[agent])
        self.target_n = self.weakest_n = 0.0
        self.start_weakest_n = None

    def load_ratio(self, state: np.ndarray) -> float:
        """The present load over the weight alone (1 with no human hand)."""
        if HUMAN_WRENCH_FIELD not in self.state_layout:
            return 1.0
        wrench = np.asarray(state[self.state_layout[HUMAN_WRENCH_FIELD]], dtype=float)
        force = wrench[:3] + np.array([0.0, 0.0, -self.weight_n])
        torque = float(np.linalg.norm(wrench[3:]))
        return (float(np.linalg.norm(force)) + torque / self.lever_m) / self.weight_n

    def target_force_n(self, state: np.ndarray) -> float:
        """The weakest finger's target normal force (N) in this state."""
        lay, p = self.state_layout, self.params
        least = float(state[lay["least_holding_force_n"]][0])
        speed = (float(np.linalg.norm(state[lay["object_linear_velocity_mps"]]))
                 + float(np.linalg.norm(state[lay["object_angular_velocity_rad_s"]])) * self.lever_m)
        ratio = (1.0 + p.margin) * self.load_ratio(state) + p.slip_gain_s_per_m * speed
        return least * min(ratio, p.max_force_ratio)

    def act(self, observations: Mapping[str, np.ndarray], state: np.ndarray) -> dict[str, np.ndarray]:
        """Every finger's joint velocities (rad/s) from every observation and the global state
        (``env.state()``, ground truth)."""
        p = self.params
        forces = np.asarray(state[self.state_layout["normal_force_n"]], dtype=float)
        touching = forces[forces > p.contact_force_n]
        self.weakest_n = float(touching.min()) if touching.size else 0.0
        if self.start_weakest_n is None:
            self.start_weakest_n = self.weakest_n
        self.target_n = self.target_force_n(state)
        if p.keep_start_grip:
            self.target_n = max(self.target_n, self.start_weakest_n)
        speed = (self.target_n - self.weakest_n) / (self.contact_stiffness_n_per_m * p.time_constant_s)
        speed = math.copysign(min(abs(speed), p.max_speed_mps), speed)
        actions = {}
        for agent, finger in self.fingers.items():
            finger.commanded_mps = speed
            actions[agent] = finger.act(observations[agent])
        return actions
