r"""# The fingers-marl environment

Every finger of a robot hand is a PettingZoo agent that sees only its own BioTac sensor and its own
joints; the fingers "talk" only through the object they hold (Veiga, Edin & Peters 2020).

| Creation           | `fingers_marl.parallel_env(task="grip", hand="allegro", fingers=3)`  |
|--------------------|----------------------------------------------------------------------|
| Registry           | `pettingzoo.make("parallel", "fingers_marl/grip-v0", ...)`           |
| AEC form           | `fingers_marl.env(...)`, `fingers_marl.raw_env(...)`                 |
| Actions            | Continuous: velocities (rad/s) of the agent's own actuated joints    |
| Parallel API       | Yes (native)                                                         |
| Agents             | `thumb_0`, `index_1`, ... (PA-10: `finger_0`), then `human_0`, ...   |
| Agents (count)     | 1..5 fingers, plus 0..2 humans                                       |
| Action shape       | (4,) Allegro, (3,) Wessling, (7,) PA-10; humans (1,) or (6,)         |
| Observation shape  | (52,) Allegro, (38,) Wessling, (58,) PA-10; humans (2,) or (7,)      |
| Observation values | counts [0, 4095], joint limits, joint speed limits                   |
| State shape        | `env.state_space` (layout: `env.state_layout`)                       |

Registry ids (registered by `import fingers_marl`): `fingers_marl/pin-v0`, `fingers_marl/grip-v0`,
`fingers_marl/joint_hold-v0` and `fingers_marl/fingers-v0` (every keyword), for `"parallel"` and
`"aec"`. The AEC form is `parallel_to_aec` plus PettingZoo's order enforcing (`raw_env`: without
it). A finger agent is named `f"{finger}_{its index in the hand}"`.

## Tasks

* `pin`: one finger pins the object against a wooden wall placed across from its pad: the
  single-finger stabilisation the paper builds on.
* `grip`: the chosen fingers hold the object in a grasp planned for that finger count and object
  (fingers flex until each touches it and presses its share); the object is then free, gravity in
  the pads' planes, so friction, and slip, decide whether it stays. With one finger it is `pin`, so
  an agent-count sweep runs 1..5 on one hand.
* `joint_hold`: the PA-10 arm's BioTac finger and a scripted human fingertip (agent `human_0`)
  hold the object between them (the paper's human-robot joint stabilisation).

Scenes come from `fingers_marl.scenes.builders.build_scene`. A multi-finger grip the planner finds no
grasp for (the Wessling 4- and 5-finger ball) raises `FingersMarlError` when the env is made; one whose
fingers fail to close on the object raises it at `reset()`; both with the builder's reason.

## Agents and observations

A finger agent observes its own sensor frame (raw 12-bit counts, as the real sensor reports them)
and its own joint positions and velocities; nothing of the object, of the other fingers or of
ground truth. Joint values are clipped into the space (PyBullet's joint limits are soft by a few
mrad; velocities are clipped to the joint's speed limit). Observations are float32 (counts are
exact). With `ground_observations=True` the frame part is `counts - baseline`, the baseline being
each sensor's mean over rest frames taken before it touched the object
(`env.sensor_grounding`, a `fingers_marl.sensors.Grounding`).

Allegro hand, BioTac (100 Hz frames), 4 actuated joints per finger, length 52:

| Index [start, end) | Description                                         | Values          |
|:------------------:|-----------------------------------------------------|:---------------:|
| [0, 1)             | Pdc, fluid pressure                                 | [0, 4095] counts |
| [1, 23)            | Pac, 22 samples at 2.2 kHz, oldest first            | [0, 4095] counts |
| [23, 42)           | electrodes E1..E19 (Lin et al. 2013 layout)         | [0, 4095] counts |
| [42, 43)           | Tdc, temperature                                    | [0, 4095] counts |
| [43, 44)           | Tac, temperature flow                               | [0, 4095] counts |
| [44, 48)           | joint positions j0..j3                              | joint limits, rad |
| [48, 52)           | joint velocities j0..j3                             | [-7, 7] rad/s    |

Wessling hand, BioTac SP (1 kHz frames), 3 actuated joints per finger (abd, mcp, pip; the dip
joint is coupled 1:1 to pip and not an action), length 38:

| Index [start, end) | Description                                         | Values          |
|:------------------:|-----------------------------------------------------|:---------------:|
| [0, 1)             | Pdc                                                 | [0, 4095] counts |
| [1, 6)             | Pac, the 5 newest samples at 4.545 kHz, oldest first | [0, 4095] counts |
| [6, 30)            | electrodes E1..E24                                  | [0, 4095] counts |
| [30, 31)           | Tdc                                                 | [0, 4095] counts |
| [31, 32)           | Tac                                                 | [0, 4095] counts |
| [32, 35)           | joint positions abd, mcp, pip                       | joint limits, rad |
| [35, 38)           | joint velocities abd, mcp, pip                      | [-5, 5] rad/s    |

PA-10 arm, BioTac (100 Hz), 7 joints s1, s2, s3, e1, e2, w1, w2, length 58: the BioTac frame as
for the Allegro hand at [0, 44), joint positions at [44, 51), joint velocities at [51, 58)
(limits 1, 1, 2, 2, 2 pi, 2 pi, 2 pi rad/s).

Sensor channels are sampled at their own rates and hold their last sample in between
(`fingers_marl.spec.sensors`). Before an episode each sensor is tared on 0.1 s of rest frames,
then runs 0.1 s on the held contact so its lags and Pac high-pass have settled (the world is not
stepped meanwhile).

## Actions

A finger agent's action is the velocity (rad/s) of each of its own actuated joints, within the
hand's speed limits (out-of-range values are clipped to them); the world integrates it into a
torque-limited servo set-point. Every live finger agent needs an action each step. Fingers that are
not agents hold still.

## Human agents

Present when the task has them, after the finger agents (policies: `fingers_marl.agents.humans`):

* the human finger of `joint_hold`: observation `[normal_force_n, tangential_force_n]` of its own
  contact (each in [0, 80] N); action `[fingertip_force_n]` in [0, 20] N along its slider toward
  the object;
* the human hand (`human` set to a disturbance profile): observation `[time_s, force xyz, torque
  xyz]` (time since reset in [0, 3600] s, the wrench it applied last); action `[force xyz (N),
  torque xyz (N m)]` in [-10, 10] N and [-0.3, 0.3] N m, world frame, at the object's centre of mass.
  Profiles: `none` (no hand agent), `push`, `pulse`, `random`.

A human agent left out of the action dict is driven by its scripted policy, seeded from the env's
generator; pass its action to drive it yourself. Human agents' rewards are always 0.

## Rewards

Local to each finger: `r = r_slip + r_excess + r_drop` (every term <= 0; weights in
`RewardWeights`, defaults in brackets):

* `r_slip = -slip [1.0] * s`, `s` the fraction of the step's physics steps in which the finger's
  contact slid faster than 1 mm/s (ground truth): range [-1, 0];
* `r_excess = -excess_force [0.1] * min(max(F - F_min, 0) / F_min, excess_cap [10])`, `F` the
  finger's mean normal force over the step, `F_min` the least normal force per contact that holds
  the object: range [-1, 0];
* `r_drop = -drop [10.0]` on the step the object drops, to every finger: range [-10, 0];

so a step's reward lies in [-12, 0] with the defaults. `F_min = m g / sum(mu_i)` over the
contacts (fingers, and the wall or the human finger), with the episode's mass and frictions.
Every term is also in the finger's `infos` (`reward_slip`, `reward_excess_force`, `reward_drop`).

## Termination and truncation

The object drops, ending every agent (`terminations` all True), when it moved more than
`drop_distance_m` (20 mm) from where it was held, or when no link of the hand touched it for longer
than `release_grace_s` (50 ms, checked at the end of each step: shorter than the 64 ms a free object
takes to fall 20 mm, so a bounce or a regrasp does not end the episode). After `max_cycles` steps
every agent is truncated. Ended agents appear in that step's dicts and then leave `agents`, which
is empty at the end of an episode; `step()` after that raises.

## Infos and state (ground truth)

`infos[finger agent]`: `time_s`, `finger`, `in_contact`, `slip` (any slip in the step),
`slip_fraction`, `slip_speed_mps`, `normal_force_n`, `tangential_force_n` (last physics step),
`mean_normal_force_n`, `least_holding_force_n`, `object_position_m`, `object_orientation_xyzw`,
`object_displacement_m`, `dropped`, and the reward terms. Human agents' infos carry the same object
fields plus `applied_force_n` (finger) or `applied_wrench` (hand). `state()` (float32) concatenates
every finger agent's observation, the object's displacement from its hold position, orientation,
linear and angular velocity, each finger's normal and tangential force, slip speed and slip
fraction, the least holding force and the humans' applied forces; `env.state_layout` names the
slices. None of this reaches an observation.

## Rates

Physics runs at 1 kHz with the hand's solver iterations (`HandSpec.solver_iterations`: 150 for the
Allegro and PA-10, 100 for the Wessling, whose coupled DIPs the world servos). An env step is one
sensor frame by default: 10 physics steps with the BioTac (Allegro, PA-10), 1 with the BioTac SP
(Wessling); `physics_steps_per_step` overrides it (frames then hold or are skipped as the sensor
delivers them). `env.dt_s` is the step's simulated duration.

## Reset and determinism

`reset(seed=...)` seeds the env's own `numpy.random.Generator`; `reset()` without a seed carries it
on. Every random draw (sensor baselines and noise, domain randomisation, scripted humans) comes
from children spawned from it per episode; global generators play no part. Same seed and actions
give bitwise identical observations, rewards and infos.

A reset builds the scene in a fresh world state (`World.reset()` then `build_scene`). Closing a
grasp takes simulated seconds, and a build draws nothing at random, so a built scene is saved
(PyBullet `saveState`, plus the world's servo set-points) and later resets of the same scene
restore it, bitwise identical to a fresh build; closed envs leave their world for the next env of
the same scene (`clear_scene_cache()` frees them; `reuse_scenes=False` always rebuilds). Reset
times measured on the shared 2-core machine: a build takes 0.1-0.7 s for `pin` and `joint_hold`,
0.6-2 s for Allegro grips and about 6-8 s for the Wessling five-finger cup (the first one per process
also plans the grasp); a restored reset takes 10-25 ms, most of it the sensors' tare and settling.

## Rendering

`render_mode="rgb_array"`: `render()` returns an (H, W, 3) uint8 frame through PyBullet's
TinyRenderer (headless), `render_width` x `render_height` pixels, from `camera` orbiting the hold
position. `render_mode="human"` opens the PyBullet GUI (needs a display). `render(mode)` also
accepts a mode argument (RLlib passes one).

## Arguments

```python
fingers_marl.parallel_env(task="pin", hand="allegro", fingers=1, object="box", human="none",
    max_cycles=None, render_mode=None, physics_steps_per_step=None, ground_observations=False,
    object_mass_kg=None, randomize_object_mass=0.0, randomize_friction=0.0,
    randomize_sensor_baselines=True, drop_distance_m=0.02, release_grace_s=0.05,
    reward=RewardWeights(), render_width=320, render_height=240, camera=Camera(), reuse_scenes=True)
```

or `parallel_env(EnvConfig(...), **overrides)`.

`task`: `pin`, `grip` or `joint_hold`.

`hand`: `allegro` (4 fingers, BioTac), `wessling` (5 fingers, BioTac SP) or `pa10` (one BioTac
finger; the only hand for `joint_hold`).

`fingers`: a count (1..5, up to what the hand has and its grasp table covers; `pin` and
`joint_hold` take 1) or a list of finger names; stored as names in the hand's order.

`object`: `ball`, `box`, `can` or `cup` (`fingers_marl.spec.objects`).

`human`: the human hand's disturbance profile, `none`, `push`, `pulse` or `random`.

`max_cycles`: env steps per episode; None: 5 s of simulated time. The env's `max_cycles` attribute
may be changed between episodes.

`render_mode`: None, `rgb_array` or `human`.

`physics_steps_per_step`: physics steps per env step; None: one sensor frame.

`ground_observations`: subtract each sensor's rest baseline from its counts.

`object_mass_kg`: the object's mass; None: the object table's.

`randomize_object_mass`, `randomize_friction`: relative half-ranges r of domain randomisation,
mass x U(1 - r, 1 + r) and each active fingertip's skin friction x U(1 - r, 1 + r), per episode.

`randomize_sensor_baselines`: True draws each sensor's rest values per episode; False uses the
same sensor instances every episode (their noise sequence then repeats too).

`drop_distance_m`, `release_grace_s`: the drop rule above.

`reward`: `RewardWeights(slip, excess_force, excess_cap, drop)`.

`render_width`, `render_height`, `camera`: the rgb_array image.

`reuse_scenes`: restore saved scenes instead of rebuilding them.
`grasp`: a `fingers_marl.scenes.builders.GraspSettings`: how hard each finger presses when the
episode starts (`initial_force_ratio` times the least holding force, at least `min_initial_force_n`;
defaults 1.5 and 1 N). A light start (ratio below 1) makes the object slip until the fingers react.

## Version history

* v0: initial release (fingers-marl 0.1.0).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
import types
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pybullet as p
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv

from fingers_marl.agents.humans import (
    DISTURBANCE_PROFILES,
    HUMAN_FINGER_MAX_OBSERVED_FORCE_N,
    HUMAN_HAND_MAX_FORCE_N,
    HUMAN_HAND_MAX_TORQUE_NM,
    DisturbancePolicy,
    HumanFingerParameters,
    HumanFingerPolicy,
)
from fingers_marl.constants import GRAVITY_MPS2, TASKS
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError, check_choice, check_positive
from fingers_marl.scenes.builders import (
    HUMAN_FINGER,
    GraspSettings,
    build_scene,
    default_fingers,
    least_holding_force_n,
)
from fingers_marl.scenes.grasps import GRASPS, plan_grasp
from fingers_marl.scenes.scene import Scene
from fingers_marl.sensors import COUNT_MAX, COUNT_MIN, BioTacArray, Grounding, get_sensor_spec
from fingers_marl.spec.hands import HANDS, get_hand_spec
from fingers_marl.spec.objects import FIXTURES, OBJECTS, get_object_spec
from fingers_marl.world import FingerJoints, PhysicsSettings, World

ENV_NAME = "fingers_marl_v0"
RENDER_MODES = ("human", "rgb_array")
#: the issue's drop rule: the object moved more than 20 mm from where it was held
DROP_DISTANCE_M = 0.02
#: default episode length when ``max_cycles`` is None: 5 s of simulated time (assumption: long
#: enough for a push disturbance and the grip's reaction, short enough for sweeps)
DEFAULT_EPISODE_S = 5.0
#: before an episode the sensors are tared on rest frames (no contact) for this long, then they run
#: on the held contact for SENSOR_SETTLE_S so that their lags and the Pac high-pass have settled, as
#: on a real hand whose sensors touched the object while the grasp closed (assumptions; the world
#: is not stepped meanwhile). A press from rest leaves a Pac offset that falls with about 30 ms
#: (1994 counts at the first BioTac frame, 14 after 0.1 s, within the 10-count noise after 0.2 s);
#: after 0.1 s the first frames of a held pin read as slip to the predictors.
SENSOR_REST_S = 0.1
SENSOR_SETTLE_S = 0.3
#: the human hand observes the time since reset clipped to this (an hour)
MAX_OBSERVED_TIME_S = 3600.0


# -- configuration --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RewardWeights:
    """Weights of the local reward terms (every term is <= 0; see the module docstring)."""

    slip: float = 1.0  # times the fraction of the step's physics steps the finger slipped
    excess_force: float = 0.1  # times the excess normal force in units of the least holding force
    excess_cap: float = 10.0  # the excess is counted up to this many least holding forces
    drop: float = 10.0  # once, to every finger, when the object drops

    def __post_init__(self) -> None:
        for name in ("slip", "excess_force", "drop"):
            check_positive(f"reward.{name}", getattr(self, name), allow_zero=True)
        check_positive("reward.excess_cap", self.excess_cap)


@dataclass(frozen=True)
class Camera:
    """The rgb_array camera, orbiting the object's hold position (assumption: a side view, along the
    wall in ``pin``, so neither the wall nor the palm hides the contact)."""

    distance_m: float = 0.35
    yaw_deg: float = 0.0
    pitch_deg: float = -20.0
    fov_deg: float = 50.0
    near_m: float = 0.01
    far_m: float = 3.0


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
    max_cycles: int | None = None  # None: DEFAULT_EPISODE_S of env steps
    render_mode: str | None = None
    physics_steps_per_step: int | None = None  # None: one sensor frame (BioTac 10, BioTac SP 1)
    ground_observations: bool = False  # subtract each sensor's rest baseline from its counts
    object_mass_kg: float | None = None  # None: the object table's mass
    randomize_object_mass: float = 0.0  # relative half-range: mass x U(1 - r, 1 + r)
    randomize_friction: float = 0.0  # relative half-range, per active fingertip's skin friction
    randomize_sensor_baselines: bool = True  # False: the same sensor instances every episode
    drop_distance_m: float = DROP_DISTANCE_M
    release_grace_s: float = 0.05  # dropped when no finger touched the object for longer than this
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
        check_choice("render_mode", self.render_mode, (None, *RENDER_MODES))
        if self.task == "joint_hold":
            check_choice("hand (task 'joint_hold' needs the PA-10 arm)", self.hand, ("pa10",))
        object.__setattr__(self, "fingers", _normalise_fingers(self.task, self.hand, self.fingers))
        for name in ("max_cycles", "physics_steps_per_step"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int | np.integer) or isinstance(value, bool)
                                      or value < 1):
                raise FingersMarlError(f"{name}={value!r} is not allowed; it must be None or an integer >= 1")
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
        for name, kind in (("reward", RewardWeights), ("camera", Camera)):
            if not isinstance(getattr(self, name), kind):
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; "
                                       f"pass a {kind.__name__}")
        for name in ("ground_observations", "randomize_sensor_baselines", "reuse_scenes"):
            if not isinstance(getattr(self, name), bool):
                raise FingersMarlError(f"{name}={getattr(self, name)!r} is not allowed; "
                                       "it must be True or False")

    @property
    def sensor(self) -> str:
        """The sensor on this hand's fingertips ("biotac" or "biotac_sp")."""
        return get_hand_spec(self.hand).finger(self.fingers[0]).tip.sensor


def _normalise_fingers(task: str, hand: str, fingers: Any) -> tuple[str, ...]:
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


def agent_name(hand: str, finger: str) -> str:
    """The agent of ``finger``: its name and its index in the hand, e.g. ``index_1``."""
    return f"{finger}_{get_hand_spec(hand).finger_names.index(finger)}"


# -- small adapters over PyBullet (ask the world's owner to take them over) ------------------------
def render_rgb(client_id: int, width: int, height: int, camera: Camera,
               target_m: Sequence[float]) -> np.ndarray:
    """An (height, width, 3) uint8 image of the scene through TinyRenderer (works headless)."""
    view = p.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=[float(v) for v in target_m], distance=camera.distance_m, yaw=camera.yaw_deg,
        pitch=camera.pitch_deg, roll=0.0, upAxisIndex=2, physicsClientId=client_id)
    projection = p.computeProjectionMatrixFOV(camera.fov_deg, width / height, camera.near_m, camera.far_m,
                                              physicsClientId=client_id)
    _, _, rgba, _, _ = p.getCameraImage(width, height, view, projection, renderer=p.ER_TINY_RENDERER,
                                        physicsClientId=client_id)
    return np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[:, :, :3].copy()


def _link_contact_forces(client_id: int, body: int, link: int) -> tuple[float, float]:
    """Total normal force and the magnitude of the total friction force on one link (N)."""
    normal = fx = fy = fz = 0.0
    for pt in p.getContactPoints(bodyA=body, linkIndexA=link, physicsClientId=client_id):
        normal += pt[9]
        f1, d1, f2, d2 = pt[10], pt[11], pt[12], pt[13]
        fx += f1 * d1[0] + f2 * d2[0]
        fy += f1 * d1[1] + f2 * d2[1]
        fz += f1 * d1[2] + f2 * d2[2]
    return normal, math.sqrt(fx * fx + fy * fy + fz * fz)


def _joint_states(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the hand's actuated joints (the observation's joint part)."""
    return world.joint_state()


class _SavedScene:
    """A built scene and a PyBullet saveState of it, plus the world's own bookkeeping at that moment.

    restoreState is bitwise deterministic (FACTS.md section 5); the world keeps servo set-points and
    held forces in Python, which the snapshot restores. (Adapter over World's private fields: a
    ``World.snapshot()/restore()`` pair would be the proper home.)
    """

    _FIELDS = ("_setpoints_rad", "_velocity_command_rad_s", "_joint_forces", "_wrenches", "time_s",
               "_contact", "_hand_points", "_joint_reads")

    def __init__(self, key: tuple, world: World, scene: Scene) -> None:
        self.key, self.world, self.scene = key, world, scene
        self.parked_at = 0
        self.state_id = p.saveState(physicsClientId=world.client_id)
        self._python = {name: _copy(getattr(world, name)) for name in self._FIELDS}

    def restore(self) -> None:
        p.restoreState(self.state_id, physicsClientId=self.world.client_id)
        for name, value in self._python.items():
            setattr(self.world, name, _copy(value))
        self.world._send_setpoints()


def _copy(value: Any) -> Any:
    if isinstance(value, np.ndarray | dict):
        return value.copy()
    return value


#: idle worlds of closed envs, by scene key, so that a new env with the same scene restores instead of
#: building (process-wide; each world is used by one env at a time)
_IDLE_SCENES: dict[tuple, list[_SavedScene]] = {}
_MAX_IDLE_WORLDS = 8
_PARK_COUNTER = itertools.count()


def _park(saved: _SavedScene) -> None:
    saved.parked_at = next(_PARK_COUNTER)
    queue = _IDLE_SCENES.setdefault(saved.key, [])
    queue.append(saved)
    if sum(len(q) for q in _IDLE_SCENES.values()) > _MAX_IDLE_WORLDS:  # close the longest idle
        oldest = min((q for q in _IDLE_SCENES.values() if q), key=lambda q: q[0].parked_at)
        oldest.pop(0).world.close()


def _unpark(key: tuple) -> _SavedScene | None:
    queue = _IDLE_SCENES.get(key)
    return queue.pop() if queue else None


def clear_scene_cache() -> None:
    """Close every idle world kept for reuse (they hold PyBullet clients)."""
    for queue in _IDLE_SCENES.values():
        for saved in queue:
            saved.world.close()
    _IDLE_SCENES.clear()


def _norms(contact: ContactState) -> tuple[list[float], list[float]]:
    """|tangential force| (N) and slip speed (m/s) per tip, as lists: Python floats on a few rows
    cost less than numpy's row reductions, and give the same bits (numpy sums a row of three in
    this order too, (x x + y y) + z z, and both square roots are IEEE's)."""
    return ([math.sqrt(x * x + y * y + z * z) for x, y, z in contact.tangential_force_tip_n.tolist()],
            [math.sqrt(x * x + y * y + z * z) for x, y, z in contact.sliding_velocity_tip_mps.tolist()])


def _contact_rows(contact: ContactState, rows: np.ndarray) -> ContactState:
    return ContactState(
        normal_force_n=contact.normal_force_n[rows],
        tangential_force_tip_n=contact.tangential_force_tip_n[rows],
        location_tip_m=contact.location_tip_m[rows], normal_tip=contact.normal_tip[rows],
        sliding_velocity_tip_mps=contact.sliding_velocity_tip_mps[rows],
        friction_coefficient=contact.friction_coefficient[rows], in_contact=contact.in_contact[rows],
        slip=contact.slip[rows])


# -- the environment ----------------------------------------------------------------------------
class FingersEnv(ParallelEnv):
    """One agent per active finger (its own sensor and joints), plus scripted human agents.

    Build it with ``FingersEnv(config)``, ``FingersEnv(**keywords)`` or both (keywords override
    the config's fields). See the module docstring for spaces, rewards and termination.
    """

    metadata = {"name": ENV_NAME, "render_modes": list(RENDER_MODES), "is_parallelizable": True,
                "render_fps": 30}

    def __init__(self, config: EnvConfig | None = None, **overrides: Any) -> None:
        names = {f.name for f in dataclasses.fields(EnvConfig)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise FingersMarlError(f"unknown configuration {unknown}; the fields are {sorted(names)}")
        if config is not None and not isinstance(config, EnvConfig):
            raise FingersMarlError(f"config={config!r} is not allowed; pass an EnvConfig or keywords")
        cfg = dataclasses.replace(config, **overrides) if config is not None else EnvConfig(**overrides)
        self.config = cfg
        self.render_mode = cfg.render_mode
        self.hand_spec = get_hand_spec(cfg.hand)
        self.object_spec = get_object_spec(cfg.object)
        self.sensor_spec = get_sensor_spec(cfg.sensor)
        dt = PhysicsSettings().dt_s
        self.physics_dt_s = dt
        period_steps = max(1, int(round(self.sensor_spec.frame_period_us * 1e-6 / dt)))
        self.physics_steps_per_step = cfg.physics_steps_per_step or period_steps
        self.dt_s = self.physics_steps_per_step * dt
        self.max_cycles = cfg.max_cycles or int(round(DEFAULT_EPISODE_S / self.dt_s))
        self.metadata = {**type(self).metadata, "render_fps": max(1, int(round(1.0 / self.dt_s)))}

        self.fingers: tuple[str, ...] = cfg.fingers
        if cfg.task == "grip" and len(self.fingers) > 1:
            plan_grasp(cfg.hand, self.fingers, cfg.object)  # cached; fails early where no grasp exists
        self.finger_agents = [agent_name(cfg.hand, f) for f in self.fingers]
        self.agent_finger = dict(zip(self.finger_agents, self.fingers, strict=True))
        humans = []
        if cfg.task == "joint_hold":
            humans.append("finger")
        if cfg.human != "none":
            humans.append("hand")
        self.human_agents = [f"human_{i}" for i in range(len(humans))]
        self.human_role = dict(zip(self.human_agents, humans, strict=True))
        self._human_finger_agent = next((a for a, r in self.human_role.items() if r == "finger"), None)
        self._human_hand_agent = next((a for a, r in self.human_role.items() if r == "hand"), None)
        self.possible_agents = self.finger_agents + self.human_agents
        self.agents: list[str] = []
        self._build_spaces()

        self._world: World | None = None
        self._saved: _SavedScene | None = None
        self._scene: Scene | None = None
        self._np_random: np.random.Generator | None = None
        self._obs = None

    # -- spaces -------------------------------------------------------------------------------
    def _build_spaces(self) -> None:
        frame_len = self.sensor_spec.frame_len
        self.frame_len = frame_len
        first = self.hand_spec.finger(self.fingers[0])
        self.n_joints = len(first.actuated_joints)
        self.obs_len = frame_len + 2 * self.n_joints
        count_low = -COUNT_MAX if self.config.ground_observations else COUNT_MIN
        self._obs_spaces: dict[str, spaces.Box] = {}
        self._act_spaces: dict[str, spaces.Box] = {}
        lows, highs = [], []
        for agent, finger in self.agent_finger.items():
            joints = self.hand_spec.finger(finger).actuated_joints
            lower = np.array([j.lower_rad for j in joints])
            upper = np.array([j.upper_rad for j in joints])
            vmax = np.array([j.max_velocity_rad_s for j in joints])
            low = np.concatenate((np.full(frame_len, count_low), lower, -vmax)).astype(np.float32)
            high = np.concatenate((np.full(frame_len, COUNT_MAX), upper, vmax)).astype(np.float32)
            self._obs_spaces[agent] = spaces.Box(low, high, dtype=np.float32)
            self._act_spaces[agent] = spaces.Box(-vmax.astype(np.float32), vmax.astype(np.float32),
                                                 dtype=np.float32)
            lows.append(low)
            highs.append(high)
        # bounds as the float32 of the observation (so a clipped value is always inside)
        self._obs_low = np.stack(lows)[:, frame_len:].astype(np.float64)
        self._obs_high = np.stack(highs)[:, frame_len:].astype(np.float64)
        self._act_low = np.stack([s.low for s in self._act_spaces.values()]).astype(np.float64)
        self._act_high = np.stack([s.high for s in self._act_spaces.values()]).astype(np.float64)
        for agent, role in self.human_role.items():
            if role == "finger":
                self._obs_spaces[agent] = spaces.Box(0.0, HUMAN_FINGER_MAX_OBSERVED_FORCE_N, (2,), np.float32)
                self._act_spaces[agent] = spaces.Box(0.0, HUMAN_FINGER.max_force_n, (1,), np.float32)
            else:
                wrench = np.array([HUMAN_HAND_MAX_FORCE_N] * 3 + [HUMAN_HAND_MAX_TORQUE_NM] * 3, np.float32)
                self._obs_spaces[agent] = spaces.Box(np.concatenate(([0.0], -wrench)).astype(np.float32),
                                                     np.concatenate(([MAX_OBSERVED_TIME_S], wrench)).astype(
                                                         np.float32), dtype=np.float32)
                self._act_spaces[agent] = spaces.Box(-wrench, wrench, dtype=np.float32)
        n = len(self.fingers)
        self._state_layout = self._make_state_layout(n)
        size = self._state_layout["_size"]
        low = np.full(size, -np.inf, np.float32)
        high = np.full(size, np.inf, np.float32)
        sl = self._state_layout["observations"]
        low[sl] = np.concatenate([self._obs_spaces[a].low for a in self.finger_agents])
        high[sl] = np.concatenate([self._obs_spaces[a].high for a in self.finger_agents])
        self.state_space = spaces.Box(low, high, dtype=np.float32)

    def _make_state_layout(self, n: int) -> dict[str, Any]:
        widths = [("observations", n * self.obs_len), ("object_displacement_m", 3),
                  ("object_orientation_xyzw", 4), ("object_linear_velocity_mps", 3),
                  ("object_angular_velocity_rad_s", 3), ("normal_force_n", n), ("tangential_force_n", n),
                  ("slip_speed_mps", n), ("slip_fraction", n), ("least_holding_force_n", 1)]
        if self._human_finger_agent:
            widths.append(("human_finger_force_n", 1))
        if self._human_hand_agent:
            widths.append(("human_wrench", 6))
        layout: dict[str, Any] = {}
        start = 0
        for name, width in widths:
            layout[name] = slice(start, start + width)
            start += width
        layout["_size"] = start
        return layout

    @property
    def state_layout(self) -> dict[str, slice]:
        """Where each quantity sits in ``state()``."""
        return {k: v for k, v in self._state_layout.items() if not k.startswith("_")}

    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise FingersMarlError(f"agent={agent!r} is not allowed; "
                                   f"the agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> spaces.Box:
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise FingersMarlError(f"agent={agent!r} is not allowed; "
                                   f"the agents are {self.possible_agents}") from None

    # -- reset ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            if not isinstance(seed, int | np.integer) or isinstance(seed, bool) or seed < 0:
                raise FingersMarlError(f"seed={seed!r} is not allowed; it must be None or an integer >= 0")
            self._np_random = np.random.default_rng(np.random.SeedSequence(int(seed)))
        elif self._np_random is None:
            self._np_random = np.random.default_rng()
        cfg = self.config
        # four children as before: the first (the scene build's, which draws nothing) stays unused so
        # that the others keep the streams their seed gave them
        _, domain_rng, sensor_rng, human_rng = self._np_random.spawn(4)
        mass = cfg.object_mass_kg if cfg.object_mass_kg is not None else self.object_spec.mass_kg
        if cfg.randomize_object_mass:
            r = cfg.randomize_object_mass
            mass *= float(domain_rng.uniform(1.0 - r, 1.0 + r))
        skin_mu = np.array([self.hand_spec.finger(f).tip.lateral_friction for f in self.fingers])
        if cfg.randomize_friction:
            skin_mu = skin_mu * domain_rng.uniform(1.0 - cfg.randomize_friction, 1.0 + cfg.randomize_friction,
                                                   len(self.fingers))
        scene = self._acquire_scene(mass)
        world = self._world
        self._scene = scene
        for finger, mu in zip(self.fingers, skin_mu, strict=True):
            joints = self._finger_joints(finger)
            world.set_lateral_friction(joints.body, joints.tip_link, float(mu))
        self._least_n = self._least_holding_force(scene, skin_mu)
        self._setup_episode(scene, sensor_rng, human_rng)
        observations = self._observe()
        infos = self._infos(reset=True)
        return observations, infos

    def _finger_joints(self, finger: str) -> FingerJoints:
        return next(f for f in self._scene.hand.fingers if f.name == finger)

    def _least_holding_force(self, scene: Scene, skin_mu: np.ndarray) -> float:
        mu_obj = self.object_spec.lateral_friction
        if scene.task == "pin":
            mus = np.concatenate(([FIXTURES["wall"].lateral_friction], skin_mu)) * mu_obj
        elif scene.task == "joint_hold":
            mus = np.concatenate(([HUMAN_FINGER.lateral_friction], skin_mu)) * mu_obj
        else:
            mus = skin_mu * mu_obj
        return least_holding_force_n(scene.object_mass_kg, mus)

    def _scene_key(self, mass_kg: float) -> tuple:
        cfg = self.config
        task = "pin" if cfg.task == "grip" and len(self.fingers) == 1 else cfg.task  # the same scene
        return (task, cfg.hand, self.fingers, cfg.object, float(mass_kg), PhysicsSettings(), cfg.grasp)

    def _acquire_scene(self, mass_kg: float) -> Scene:
        """The scene, freshly built or restored from a saved state of the same build.

        Saved states serve only configurations whose scene repeats (no mass randomisation, no GUI);
        for those the key is the same at every reset of this env.
        """
        cfg = self.config
        key = self._scene_key(mass_kg)
        gui = self.render_mode == "human"
        reuse = cfg.reuse_scenes and not gui and not cfg.randomize_object_mass
        if reuse:
            if self._saved is not None and self._saved.key == key:
                self._saved.restore()
                return self._saved.scene
            parked = _unpark(key)
            if parked is not None:
                self._release_world()
                self._saved, self._world = parked, parked.world
                parked.restore()
                return parked.scene
        if self._saved is not None:  # a saved scene of another key (cannot happen today): keep it
            self._release_world()
        if self._world is None:
            self._world = World(gui=gui)
        world = self._world
        world.reset()
        scene = build_scene(world, cfg.task, cfg.hand, self.fingers, cfg.object,
                            object_mass_kg=mass_kg, settings=cfg.grasp)
        # A build draws nothing at random, so it is the same for every seed: save it.
        if reuse:
            self._saved = _SavedScene(key, world, scene)
        return scene

    def _release_world(self) -> None:
        if self._saved is not None:
            _park(self._saved)
        elif self._world is not None:
            self._world.close()
        self._saved = None
        self._world = None

    def _setup_episode(self, scene: Scene, sensor_rng: np.random.Generator,
                       human_rng: np.random.Generator) -> None:
        cfg, world = self.config, self._world
        n = len(self.fingers)
        names = [f.name for f in scene.hand.fingers]
        rows = np.array([names.index(f) for f in self.fingers])
        every_tip = len(rows) == len(names) and np.array_equal(rows, np.arange(len(names)))
        self._rows = None if every_tip else rows  # the sensors get the active fingers' rows only
        joints = np.arange(scene.hand.n_actuated)
        self._joint_index = np.stack([joints[scene.hand.finger_slice(f)] for f in self.fingers])
        # where each finger's observed joint positions, then velocities, sit in [q, qd] of the hand
        self._obs_joints = np.concatenate((self._joint_index, self._joint_index + len(joints)), axis=1)
        self._qdot = np.zeros(scene.hand.n_actuated)
        if not cfg.randomize_sensor_baselines:
            sensor_rng = np.random.default_rng(np.random.SeedSequence(0))
        self._sensor = BioTacArray(self.sensor_spec, n, sensor_rng, material=cfg.object)
        # tare on rest frames (the sensors before they touched the object), then settle on the hold
        dt = self.physics_dt_s
        empty = ContactState.empty(n)
        rest = [f for f in (self._sensor.step(empty, dt) for _ in range(int(round(SENSOR_REST_S / dt))))
                if f is not None]
        self.sensor_grounding = Grounding.fit(self.sensor_spec, np.stack(rest))
        self._baseline = self.sensor_grounding.baseline_counts.astype(np.float32)
        held = self._tips(world.contact_state)
        frame = rest[-1]
        for _ in range(int(round(SENSOR_SETTLE_S / dt))):
            new = self._sensor.step(held, dt)
            if new is not None:
                frame = new
        self._frame = frame
        # episode bookkeeping
        self.agents = self.possible_agents[:]
        self._cycle = 0
        self._untouched_steps = 0
        self._hold = tuple(scene.hold_position_m.tolist())
        steps = self.physics_steps_per_step
        self._slip_scale = -cfg.reward.slip / steps
        self._force_scale = 1.0 / (steps * self._least_n)  # mean force over the least holding force
        self._dropped = False
        self._slip_count = np.zeros(n)
        self._force_sum = np.zeros(n)
        self._contact_last = held
        # slip, excess force and drop terms per finger, of the last step
        self._reward_terms = [[0.0] * n for _ in range(3)]
        self._human_force_n = 0.0
        self._human_contact = (0.0, 0.0)
        self._wrench = np.zeros(6)
        if self._human_finger_agent is not None:
            # the force the scene's builder pressed the human fingertip with (scenes.builders)
            grasp = self.config.grasp
            self._human_force_n = max(grasp.initial_force_ratio * scene.least_holding_force_n,
                                      grasp.min_initial_force_n)
            self._human_contact = _link_contact_forces(world.client_id, scene.human_finger_id,
                                                       scene.human_finger_joint)
        rngs = human_rng.spawn(2)
        self._policies: dict[str, Any] = {}
        if self._human_finger_agent is not None:
            base = self._human_force_n
            mu = HUMAN_FINGER.lateral_friction * self.object_spec.lateral_friction
            self._policies[self._human_finger_agent] = HumanFingerPolicy(
                base, mu, self.dt_s, rngs[0], HumanFingerParameters(max_force_n=HUMAN_FINGER.max_force_n))
        if self._human_hand_agent is not None:
            weight = scene.object_mass_kg * GRAVITY_MPS2
            self._policies[self._human_hand_agent] = DisturbancePolicy(cfg.human, weight, self.dt_s, rngs[1])
        self._pose = world.body_pose(scene.object_id)
        self._velocity = world.body_velocity(scene.object_id)

    def _tips(self, contact: ContactState) -> ContactState:
        return contact if self._rows is None else _contact_rows(contact, self._rows)

    # -- step ---------------------------------------------------------------------------------
    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._scene is None:
            raise FingersMarlError("step() before reset(); call reset() first")
        if not self.agents:
            named = ", ".join(repr(a) for a in actions) if isinstance(actions, dict) else repr(actions)
            raise FingersMarlError(f"action for {named}: no agent is alive, the episode ended after step "
                                   f"{self._cycle}; call reset()")
        self._apply_actions(actions)
        world, sensor, dt = self._world, self._sensor, self.physics_dt_s
        slip, force = self._slip_count, self._force_sum
        slip[:] = 0.0
        force[:] = 0.0
        frame = None
        contact = self._contact_last
        for _ in range(self.physics_steps_per_step):
            contact = self._tips(world.step(1))
            new = sensor.step(contact, dt)
            if new is not None:
                frame = new
            slip += contact.slip
            force += contact.normal_force_n
        if frame is not None:
            self._frame = frame
        self._contact_last = contact
        self._cycle += 1
        scene = self._scene
        self._pose = world.body_pose(scene.object_id)
        self._velocity = world.body_velocity(scene.object_id)
        if self._human_finger_agent is not None:
            self._human_contact = _link_contact_forces(world.client_id, scene.human_finger_id,
                                                       scene.human_finger_joint)
        # termination: displaced beyond the drop distance, or untouched by the hand too long
        displacement = math.dist(self._pose[0].tolist(), self._hold)
        if world.hand_touches(scene.object_id):
            self._untouched_steps = 0
        else:
            self._untouched_steps += 1
        cfg = self.config
        dropped = (displacement > cfg.drop_distance_m
                   or self._untouched_steps * self.dt_s > cfg.release_grace_s + 1e-12)
        self._dropped = dropped
        self._displacement = displacement
        # rewards, local to each finger (Python floats: on a few fingers cheaper than numpy calls)
        w = cfg.reward
        slip_terms = [s * self._slip_scale for s in slip.tolist()]
        excess_terms = [min(max(f * self._force_scale - 1.0, 0.0), w.excess_cap) * -w.excess_force
                        for f in force.tolist()]
        drop_term = -w.drop if dropped else 0.0
        self._reward_terms = [slip_terms, excess_terms, [drop_term] * len(slip_terms)]
        rewards = {agent: s + e + drop_term
                   for agent, s, e in zip(self.finger_agents, slip_terms, excess_terms, strict=True)}
        for agent in self.human_agents:
            rewards[agent] = 0.0
        truncated = self._cycle >= self.max_cycles
        terminations = dict.fromkeys(self.agents, dropped)
        truncations = dict.fromkeys(self.agents, truncated and not dropped)
        observations = self._observe()
        infos = self._infos(reset=False)
        if dropped or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _apply_actions(self, actions: dict[str, Any]) -> None:
        """Check every action (shape, finiteness, a live agent) before anything reaches the world."""
        if not isinstance(actions, dict):
            raise FingersMarlError(f"actions={actions!r} is not allowed; pass a dict agent -> action")
        alive = self.agents
        for agent in actions:
            if agent not in alive:
                if agent in self._act_spaces:
                    raise FingersMarlError(f"action for agent {agent!r}, which is not alive; "
                                           f"the live agents are {alive}")
                raise FingersMarlError(f"action for unknown agent {agent!r}; "
                                       f"the agents are {self.possible_agents}")
        for agent in self.finger_agents:
            if agent not in actions:
                raise FingersMarlError(f"actions has no entry for finger agent {agent!r}; every live "
                                       "finger agent needs one (human agents may be left out: their "
                                       "scripted policy acts)")
        try:  # all fingers at once; on any doubt, check agent by agent for the message
            a = np.array([actions[agent] for agent in self.finger_agents], dtype=float)
            ok = a.shape == self._act_low.shape and bool(np.isfinite(a).all())
        except (TypeError, ValueError):
            ok = False
        if not ok:
            for agent in self.finger_agents:
                self._check_action(agent, actions[agent], self.n_joints)
        qdot = self._qdot
        qdot[self._joint_index] = np.minimum(np.maximum(a, self._act_low), self._act_high)
        human = {}
        for agent in self.human_agents:
            if agent in actions and actions[agent] is not None:
                a = self._check_action(agent, actions[agent], self._act_spaces[agent].shape[0])
            else:
                a = np.asarray(self._policies[agent](self._human_observation(agent)), dtype=float)
            space = self._act_spaces[agent]
            human[agent] = np.minimum(np.maximum(a, space.low), space.high)
        world, scene = self._world, self._scene
        world.command_joint_velocities(qdot)
        if self._human_finger_agent is not None:
            self._human_force_n = float(human[self._human_finger_agent][0])
            world.set_joint_force(scene.human_finger_id, scene.human_finger_joint, self._human_force_n)
        if self._human_hand_agent is not None:
            self._wrench = human[self._human_hand_agent].astype(float)
            world.set_external_wrench(scene.object_id, self._wrench[:3], self._wrench[3:])

    @staticmethod
    def _check_action(agent: str, action: Any, size: int) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise FingersMarlError(f"action for agent {agent!r} is {action!r}: not numbers") from None
        if a.shape != (size,):
            raise FingersMarlError(f"action for agent {agent!r} has shape {a.shape} ({action!r}); it needs "
                                   f"({size},)")
        if not np.isfinite(a).all():
            raise FingersMarlError(f"action for agent {agent!r} is {a.tolist()!r}: it holds NaN or infinity")
        return a

    # -- observations, infos, state -------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        q, qd = _joint_states(self._world)
        obs = np.empty((len(self.fingers), self.obs_len), dtype=np.float32)
        L = self.frame_len
        if self.config.ground_observations:
            np.subtract(self._frame, self._baseline, out=obs[:, :L])
        else:
            obs[:, :L] = self._frame
        joints = np.concatenate((q, qd))[self._obs_joints]
        np.maximum(joints, self._obs_low, out=joints)
        np.minimum(joints, self._obs_high, out=obs[:, L:])
        self._obs = obs
        out = {agent: obs[i] for i, agent in enumerate(self.finger_agents)}
        for agent in self.human_agents:
            out[agent] = self._human_observation(agent)
        return out

    def _human_observation(self, agent: str) -> np.ndarray:
        if agent == self._human_finger_agent:
            normal, tangential = self._human_contact
            return np.array([min(normal, HUMAN_FINGER_MAX_OBSERVED_FORCE_N),
                             min(tangential, HUMAN_FINGER_MAX_OBSERVED_FORCE_N)], dtype=np.float32)
        t = min(self._cycle * self.dt_s, MAX_OBSERVED_TIME_S)
        return np.concatenate(([t], self._wrench)).astype(np.float32)

    def _infos(self, *, reset: bool) -> dict[str, dict[str, Any]]:
        contact = self._contact_last
        steps = self.physics_steps_per_step
        normal = contact.normal_force_n.tolist()
        tangential, speed = _norms(contact)
        touching = contact.in_contact.tolist()
        if reset:
            fraction = contact.slip.astype(float).tolist()
            mean_force = normal
            terms = [[0.0] * len(normal)] * 3
        else:
            fraction = (self._slip_count / steps).tolist()
            mean_force = (self._force_sum / steps).tolist()
            terms = self._reward_terms
        position = tuple(self._pose[0].tolist())
        orientation = tuple(self._pose[1].tolist())
        displacement = 0.0 if reset else self._displacement
        t = self._cycle * self.dt_s
        common = {"time_s": t, "object_position_m": position, "object_orientation_xyzw": orientation,
                  "object_displacement_m": displacement, "least_holding_force_n": self._least_n,
                  "dropped": self._dropped}
        infos = {}
        for i, agent in enumerate(self.finger_agents):
            infos[agent] = {**common, "finger": self.fingers[i], "in_contact": touching[i],
                            "slip": fraction[i] > 0.0, "slip_fraction": fraction[i],
                            "slip_speed_mps": speed[i],
                            "normal_force_n": normal[i], "mean_normal_force_n": mean_force[i],
                            "tangential_force_n": tangential[i], "reward_slip": terms[0][i],
                            "reward_excess_force": terms[1][i], "reward_drop": terms[2][i]}
        if self._human_finger_agent is not None:
            infos[self._human_finger_agent] = {**common, "role": "finger",
                                               "applied_force_n": self._human_force_n,
                                               "normal_force_n": self._human_contact[0],
                                               "tangential_force_n": self._human_contact[1]}
        if self._human_hand_agent is not None:
            infos[self._human_hand_agent] = {**common, "role": "hand", "profile": self.config.human,
                                             "applied_wrench": tuple(self._wrench.tolist())}
        return infos

    def state(self) -> np.ndarray:
        """The global state for centralised critics (layout: :attr:`state_layout`); ground truth."""
        if self._scene is None:
            raise FingersMarlError("state() before reset(); call reset() first")
        lay = self._state_layout
        s = np.zeros(lay["_size"], dtype=np.float32)
        s[lay["observations"]] = self._obs.ravel()
        s[lay["object_displacement_m"]] = self._pose[0] - self._scene.hold_position_m
        s[lay["object_orientation_xyzw"]] = self._pose[1]
        s[lay["object_linear_velocity_mps"]] = self._velocity[0]
        s[lay["object_angular_velocity_rad_s"]] = self._velocity[1]
        c = self._contact_last
        s[lay["normal_force_n"]] = c.normal_force_n
        s[lay["tangential_force_n"]], s[lay["slip_speed_mps"]] = _norms(c)
        s[lay["slip_fraction"]] = self._slip_count / self.physics_steps_per_step if self._cycle else c.slip
        s[lay["least_holding_force_n"]] = self._least_n
        if "human_finger_force_n" in lay:
            s[lay["human_finger_force_n"]] = self._human_force_n
        if "human_wrench" in lay:
            s[lay["human_wrench"]] = self._wrench
        return s

    # -- rendering and life cycle ---------------------------------------------------------------
    def render(self, mode: str | None = None) -> np.ndarray | None:
        """rgb_array: an (H, W, 3) uint8 frame (TinyRenderer); human: the GUI shows it, returns None.

        ``mode`` (optional, for callers such as RLlib that pass one) overrides ``render_mode``.
        """
        mode = self.render_mode if mode is None else check_choice("mode", mode, RENDER_MODES)
        if mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._world is None or self._scene is None:
            raise FingersMarlError("render() before reset(); call reset() first")
        if mode == "human":
            return None
        cfg = self.config
        return render_rgb(self._world.client_id, cfg.render_width, cfg.render_height, cfg.camera,
                          self._scene.hold_position_m)

    def close(self) -> None:
        """Give the world back (its saved scene may serve another env) or disconnect it."""
        self._release_world()
        self._scene = None
        self.agents = []

    def __str__(self) -> str:
        return ENV_NAME


def parallel_env(config: EnvConfig | None = None, **overrides: Any) -> FingersEnv:
    """The ParallelEnv (see the module docstring)."""
    return FingersEnv(config, **overrides)


def raw_env(config: EnvConfig | None = None, **overrides: Any):
    """The AEC form without wrappers: ``parallel_to_aec(parallel_env(...))``."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(FingersEnv(config, **overrides))


def env(config: EnvConfig | None = None, **overrides: Any):
    """The AEC form, order-enforced (PettingZoo's usual ``env()``)."""
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    return OrderEnforcingWrapper(raw_env(config, **overrides))


class _EnvModule(types.ModuleType):
    """Importing ``fingers_marl.env`` binds this module to the package attribute ``env``, where the
    package's ``env()`` function lives: calling the module calls :func:`env`, so both stay usable."""

    def __call__(self, config: EnvConfig | None = None, **overrides: Any):
        return env(config, **overrides)


sys.modules[__name__].__class__ = _EnvModule
