"""What defines a fingers-marl environment: the configuration the env, its tasks and its users share.

Everything is checked on construction, so a bad value fails before a scene is built, with a message
that names the field, the value and what is allowed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fingers_marl.agents.humans import DISTURBANCE_PROFILES, HUMAN_SAFETY_MARGIN_RANGE
from fingers_marl.constants import TASKS
from fingers_marl.errors import FingersMarlError, check_choice, check_positive
from fingers_marl.scenes.builders import GraspSettings, default_fingers
from fingers_marl.scenes.grasps import GRASPS
from fingers_marl.spec.hands import HANDS, get_hand_spec
from fingers_marl.spec.objects import OBJECTS
from fingers_marl.world import Camera, PhysicsSettings, check_display

RENDER_MODES = ("human", "rgb_array")
#: how a scene's humans take part: run by their scripted policies as part of the environment, or as
#: PettingZoo agents a user trains or controls
HUMAN_MODES = ("scripted", "agents")
#: the drop rule: the object moved more than 20 mm from where it was held (assumption: beyond any
#: creep of a held grasp, well short of a fall)
DROP_DISTANCE_M = 0.02
#: dropped when no link of the hand touched the object for longer than this: shorter than the 64 ms
#: a free object takes to fall 20 mm, so a bounce or a regrasp does not end the episode
RELEASE_GRACE_S = 0.05
#: default episode length when ``max_cycles`` is None (assumption: long enough for a push
#: disturbance and the grip's reaction, short enough for sweeps)
DEFAULT_EPISODE_S = 5.0


#: the human safety margin, the normal force over the least that holds: 10..40 % above it
#: (Johansson & Westling; docs/sources.md section 4)
HUMAN_MARGIN_BAND = (1.0 + HUMAN_SAFETY_MARGIN_RANGE[0], 1.0 + HUMAN_SAFETY_MARGIN_RANGE[1])


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the local reward terms (:mod:`fingers_marl.tasks.base`).

    Why these terms: holding is the task, so every step the object is still held pays ``hold``, and
    a finger whose force sits in the human margin band pays ``margin`` more; slip and needless force
    cost. ``hold`` is at least the most a step's penalties can take (``slip + excess_force *
    excess_cap``), so a held step never pays less than 0 while the drop step pays ``-drop``: ending an
    episode early is never better than holding on (a reward of penalties only taught learners to
    drop the object sooner, issue 21).
    """

    slip: float = 1.0  # times the fraction of the step's physics steps the finger slipped
    excess_force: float = 0.1  # times the excess normal force in units of the least holding force
    excess_cap: float = 10.0  # the excess is counted up to this many least holding forces
    drop: float = 10.0  # once, to every finger, when the object drops
    hold: float = 2.0  # every step the object is still held, to every finger
    margin: float = 0.5  # a finger whose mean normal force over the least holding force is in the band
    margin_band: tuple[float, float] = HUMAN_MARGIN_BAND

    def __post_init__(self) -> None:
        for name in ("slip", "excess_force", "drop", "margin"):
            check_positive(f"reward.{name}", getattr(self, name), allow_zero=True)
        check_positive("reward.excess_cap", self.excess_cap)
        worst = self.slip + self.excess_force * self.excess_cap
        if not self.hold >= worst:
            raise FingersMarlError(f"reward.hold={self.hold!r} is not allowed; it must be at least slip + "
                                   f"excess_force * excess_cap = {worst!r}, so a held step never pays "
                                   "less than 0 and dropping early never pays")
        low, high = self.margin_band
        if not 1.0 <= low < high:
            raise FingersMarlError(f"reward.margin_band={self.margin_band!r} is not allowed; it must be "
                                   "(low, high) with 1 <= low < high")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines a fingers-marl environment (also accepted as keywords).

    ``fingers`` is normalised on construction to the tuple of finger names, in the hand's order.
    """

    task: str = "pin"
    hand: str = "allegro"
    fingers: int | tuple[str, ...] = 1
    object: str = "box"
    human: str = "none"  # the human hand's disturbance profile (fingers_marl.agents.humans)
    humans: str = "scripted"  # "scripted": part of the environment; "agents": PettingZoo agents
    max_cycles: int | None = None  # None: DEFAULT_EPISODE_S of env steps
    render_mode: str | None = None
    physics_steps_per_step: int | None = None  # None: one sensor frame (BioTac 10, BioTac SP 1)
    #: env steps (decisions) per simulated second, the same on every hand; a whole number of physics
    #: steps each; None: ``physics_steps_per_step``
    control_rate_hz: float | None = None
    ground_observations: bool = False  # subtract each sensor's rest baseline from its counts
    #: observations and actions in [-1, 1] of each finger's own bounds (for learning; raw joint values
    #: in the infos); False: raw units, the controllers' form
    normalize: bool = False
    object_mass_kg: float | None = None  # None: the object table's mass
    randomize_object_mass: float = 0.0  # relative half-range: mass x U(1 - r, 1 + r)
    randomize_friction: float = 0.0  # relative half-range, per active fingertip's skin friction
    randomize_sensor_baselines: bool = True  # False: the same sensor instances every episode
    drop_distance_m: float = DROP_DISTANCE_M
    release_grace_s: float = RELEASE_GRACE_S
    reward: RewardWeights = field(default_factory=RewardWeights)
    render_width: int = 320
    render_height: int = 240
    camera: Camera = field(default_factory=Camera)
    reuse_scenes: bool = True  # restore a saved simulator state instead of re-closing the grasp
    #: how the grasp is established: how hard each finger presses when the episode starts
    #: (``initial_force_ratio`` x the least holding force, at least ``min_initial_force_n``)
    grasp: GraspSettings = field(default_factory=GraspSettings)

    def __post_init__(self) -> None:
        check_choice("task", self.task, TASKS)
        check_choice("hand", self.hand, HANDS)
        check_choice("object", self.object, OBJECTS)
        check_choice("human", self.human, DISTURBANCE_PROFILES)
        check_choice("humans", self.humans, HUMAN_MODES)
        check_choice("render_mode", self.render_mode, (None, *RENDER_MODES))
        if self.render_mode == "human":
            check_display("render_mode='human'")
        if self.task == "joint_hold":
            check_choice("hand (task 'joint_hold' needs the PA-10 arm)", self.hand, ("pa10",))
        object.__setattr__(self, "fingers", _normalize_fingers(self.task, self.hand, self.fingers))
        for name in ("max_cycles", "physics_steps_per_step"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int | np.integer) or isinstance(value, bool)
                                      or value < 1):
                raise FingersMarlError(f"{name}={value!r} is not allowed; it must be None or an integer >= 1")
        self.control_physics_steps()
        if self.object_mass_kg is not None:
            check_positive("object_mass_kg", self.object_mass_kg)
        for name in ("randomize_object_mass", "randomize_friction"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value < 1.0):
                raise FingersMarlError(f"{name}={value!r} is not allowed; it must be a number in [0, 1)")
        check_positive("drop_distance_m", self.drop_distance_m)
        check_positive("release_grace_s", self.release_grace_s, allow_zero=True)
        for name in ("render_width", "render_height"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 16 <= value <= 4096:
                raise FingersMarlError(f"{name}={value!r} is not allowed; it must be an integer in 16..4096")
        for name, kind in (("reward", RewardWeights), ("camera", Camera), ("grasp", GraspSettings)):
            if not isinstance(getattr(self, name), kind):
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; "
                                       f"pass a {kind.__name__}")
        for name in ("ground_observations", "normalize", "randomize_sensor_baselines", "reuse_scenes"):
            if not isinstance(getattr(self, name), bool):
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; "
                                       "it must be True or False")

    def control_physics_steps(self) -> int | None:
        """Physics steps per env step that ``control_rate_hz`` asks for (None without one); checked."""
        rate = self.control_rate_hz
        if rate is None:
            return None
        if self.physics_steps_per_step is not None:
            raise FingersMarlError(f"control_rate_hz={rate!r} and physics_steps_per_step="
                                   f"{self.physics_steps_per_step!r} are not allowed together; give one")
        check_positive("control_rate_hz", rate)
        steps = 1.0 / (rate * PhysicsSettings().dt_s)
        if steps < 1.0 - 1e-9 or abs(steps - round(steps)) > 1e-9:
            raise FingersMarlError(f"control_rate_hz={rate!r} is not allowed; it must divide the "
                                   f"{1.0 / PhysicsSettings().dt_s:g} Hz physics rate into whole steps "
                                   "(e.g. 100, 200, 500)")
        return int(round(steps))

    @property
    def sensor(self) -> str:
        """The sensor on this hand's fingertips ("biotac" or "biotac_sp")."""
        return get_hand_spec(self.hand).finger(self.fingers[0]).tip.sensor


def _normalize_fingers(task: str, hand: str, fingers: Any) -> tuple[str, ...]:
    """A count or finger names -> finger names in the hand's order, checked against the task."""
    spec = get_hand_spec(hand)
    if isinstance(fingers, int | np.integer) and not isinstance(fingers, bool):
        count = int(fingers)
        if task in ("pin", "joint_hold") and count != 1:
            raise FingersMarlError(f"fingers={count!r} is not allowed for task {task!r}: it uses one finger")
        return default_fingers(hand, count)
    if isinstance(fingers, str) or not isinstance(fingers, Sequence) or not fingers:
        raise FingersMarlError(f"fingers={fingers!r} is not allowed; give a count 1..{len(spec.fingers)} "
                               f"or a list of finger names from {list(spec.finger_names)}")
    names = tuple(fingers)
    for name in names:
        check_choice(f"finger of hand {hand!r}", name, spec.finger_names)
    if len(set(names)) != len(names):
        raise FingersMarlError(f"fingers={list(names)!r} is not allowed; the names must be distinct")
    if task in ("pin", "joint_hold") and len(names) != 1:
        raise FingersMarlError(f"fingers={list(names)!r} is not allowed for task {task!r}: "
                               "it uses one finger")
    if len(names) > 1 and len(names) not in GRASPS.get(hand, {}):
        raise FingersMarlError(f"fingers={list(names)!r} is not allowed for hand {hand!r}: it has grasps for "
                               f"{sorted(GRASPS.get(hand, {}))} fingers (one finger: the pin)")
    return tuple(f for f in spec.finger_names if f in names)
