r"""# The fingers-marl environment

Every finger of a robot hand is a PettingZoo agent that sees only its own BioTac sensor and its own
joints; the fingers "talk" only through the object they hold (Veiga, Edin & Peters 2020).

| Creation           | `fingers_marl.parallel_env(task="grip", hand="allegro", fingers=3)`  |
|--------------------|----------------------------------------------------------------------|
| Registry           | `pettingzoo.make("parallel", "fingers_marl/grip-v0", ...)`           |
| AEC form           | `fingers_marl.env(...)`, `fingers_marl.raw_env(...)`                 |
| Actions            | Continuous: velocities (rad/s) of the agent's own actuated joints    |
| Parallel API       | Yes (native)                                                         |
| Agents             | `thumb_0`, `index_1`, ... (PA-10: `finger_0`); `humans="agents"`: then `human_0`, ... |
| Agents (count)     | 1..5 fingers; plus 0..2 humans with `humans="agents"`                |
| Action shape       | (4,) Allegro, (3,) Wessling, (7,) PA-10; humans (1,) or (6,)         |
| Observation shape  | (52,) Allegro, (38,) Wessling, (58,) PA-10; humans (3,) or (7,)      |
| Observation values | counts [0, 4095], joint limits, joint speed limits; `normalize`: [-1, 1] |
| Spaces             | the same for every finger agent of a hand (one shared policy)        |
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

Each task is an object of `fingers_marl.tasks` (its episode start, rewards and termination);
scenes come from `fingers_marl.scenes.builders.build_scene`. A multi-finger grip the planner finds no
grasp for (the Wessling 4- and 5-finger ball) raises `FingersMarlError` when the env is made; one whose
fingers fail to close on the object raises it at `reset()`; both with the builder's reason.

## Agents and observations

A finger agent observes its own sensor frame (raw 12-bit counts, as the real sensor reports them)
and its own joint positions and velocities; nothing of the object, of the other fingers or of
ground truth. Joint values are clipped into the space (PyBullet's joint limits are soft by a few
mrad; velocities are clipped to the joint's speed limit). Observations are float32 (counts are
exact). With `ground_observations=True` the frame part is `counts - baseline`, the baseline being
each sensor's mean over rest frames taken before it touched the object. Each finger agent's reset
info carries its `baseline_counts`, so any client can ground its frames; `env.sensor_grounding` is
the whole `fingers_marl.sensors.Grounding`. `env.layout` (a `fingers_marl.layout.ObservationLayout`)
says where the frame, its channels and the joints sit: read observations through it.

Every finger agent of a hand has the same observation and action space, so one policy can serve
them all without a padding wrapper (SuperSuit's vector env and RLlib's shared policy check this): the
bounds are the envelope of the hand's fingers' (the Allegro thumb's first joint, 0.26..1.40 rad,
and the others', -0.47..0.47 rad, share -0.47..1.40), whichever fingers are active; each finger's
values are clipped to its own limits. `normalize=True` maps each finger's own bounds onto [-1, 1]
instead (counts, joints and speeds; actions are fractions of each joint's speed limit), the form
for learning; the raw joint values are then in each finger's infos (`joint_positions_rad`,
`joint_velocities_rad_s`). The controllers take the raw form.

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
then runs 0.3 s on the held contact so its lags and Pac high-pass have settled (the world is not
stepped meanwhile; `fingers_marl.rig.SensorRig`).

## Actions

A finger agent's action is the velocity (rad/s) of each of its own actuated joints, within the
hand's speed limits (out-of-range values are clipped to them); the world integrates it into a
torque-limited servo set-point. Every live finger agent needs an action each step. Fingers that are
not agents hold still.

## Human agents

The scene's humans are scripted by default (`humans="scripted"`): part of the environment, run by
their policies (`fingers_marl.agents.humans`), seeded from the env's generator, and not agents, so a
client that sends an action for every agent cannot drive them. Their infos, the reset's draws
included, are in `env.human_infos` (by name, `human_0`, ...). With `humans="agents"` they are
PettingZoo agents after the finger agents, for a user who trains or controls them:

* the human finger of `joint_hold`: observation `[normal_force_n, tangential_force_n,
  slip_speed_mps]` of its own contact (forces in [0, 80] N, the tangential sliding speed in [0, 1]
  m/s); action `[fingertip_force_n]` in [0, 20] N along its slider toward the object. Its scripted
  policy couples grip to load with a safety margin drawn per episode from 10..40 % and reacts to
  load and to its own slip after a reflex delay drawn from 60..80 ms; its reset info carries
  `safety_margin`, `reflex_delay_s` and `reflex_delay_steps`, its infos its `slip_speed_mps`;
* the human hand (`human` set to a disturbance profile): observation `[time_s, force xyz, torque
  xyz]` (time since reset in [0, 3600] s, the wrench it applied last); action `[force xyz (N),
  torque xyz (N m)]` in [-10, 10] N and [-0.3, 0.3] N m, world frame, at the object's centre of mass.
  Profiles, in newtons and newton metres (`fingers_marl.agents.humans.DISTURBANCE_PROFILES`):
  `none` (no hand agent), `tap` (short taps at random times, random directions), `push` (one
  sustained push in a random direction: ramp, hold, release), `pull` (the same along gravity,
  adding load), `twist` (a sustained pure torque about the grip axis, the pads' common normal) and
  `random` (a band-limited random wrench). The episode's schedule of events (`start_s`, `end_s`,
  `ramp_s`, `force_n`, `torque_nm`) is drawn at reset for the episode's `max_cycles` and is in the
  hand's reset info as `schedule`.

A human agent left out of the action dict is driven by its scripted policy; pass its action to
drive it yourself. Human agents' rewards are always 0.

## Rewards

Local to each finger (`fingers_marl.tasks.base`): `r = r_hold + r_margin + r_slip + r_excess + r_drop`
(weights in `RewardWeights`, defaults in brackets):

* `r_hold = hold [2.0]` every step after which the object is still held (0 on the drop step);
* `r_margin = margin [0.5]` when the object is held and the finger's mean normal force over the step
  is within `margin_band [1.1, 1.4]` times `F_min`, the human safety margin (10..40 %,
  docs/sources.md section 4), else 0;
* `r_slip = -slip [1.0] * s`, `s` the fraction of the step's physics steps in which the finger's
  contact slid faster than 1 mm/s (ground truth): range [-1, 0];
* `r_excess = -excess_force [0.1] * min(max(F - F_min, 0) / F_min, excess_cap [10])`, `F` the
  finger's mean normal force over the step, `F_min` the least normal force per contact that holds
  the object: range [-1, 0];
* `r_drop = -drop [10.0]` on the step the object drops, to every finger: range [-10, 0];

`F_min = m g / sum(mu_i)` over the contacts (fingers, and the wall or the human finger), with the
episode's mass and frictions. Why: holding is the task. `hold` is at least the most a step's
penalties can take (`slip + excess_force * excess_cap`, checked), so a held step pays [0, 2.5] and
the drop step -10 with the defaults: ending an episode early never pays more than holding on. (A
reward of penalties alone taught SB3 and RLlib to drop the object sooner, issue 21.) Every term is
in the finger's `infos` (`reward_hold`, `reward_margin`, `reward_slip`, `reward_excess_force`,
`reward_drop`).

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
fields plus `applied_force_n`, `normal_force_n`, `tangential_force_n` and `slip_speed_mps` (finger)
or `profile` and `applied_wrench` (hand); their reset infos add what the episode drew for them
(scripted humans: the same in `env.human_infos`). `state()` (float32) concatenates every finger
agent's observation, the object's displacement from its hold position, orientation, linear and
angular velocity, each finger's normal and tangential force, slip speed and slip fraction, the
least holding force and the humans' applied forces;
`env.state_layout` names the slices. None of this reaches an observation.

## Rates

Physics runs at 1 kHz with the hand's solver iterations (`HandSpec.solver_iterations`: 150 for the
Allegro and PA-10, 100 for the Wessling, whose coupled DIPs the world servos). An env step is one
sensor frame by default: 10 physics steps with the BioTac (Allegro, PA-10), 1 with the BioTac SP
(Wessling); `physics_steps_per_step` overrides it (frames then hold or are skipped as the sensor
delivers them). `control_rate_hz` sets the env steps per simulated second instead, the same on
every hand (100: 10 physics steps a step, so a 5 s episode is 500 decisions on the Allegro and on the
Wessling hand, whose default is 5,000); it must divide the 1 kHz physics rate. `env.dt_s` is the
step's simulated duration.

## Sensor faults

`env.inject_sensor_fault(finger, fault, value)` switches a fault of the sensor model
(`fingers_marl.sensors.BioTacArray`) on for one finger's sensor, from the next frame until the next
`reset()` (each reset makes new sensors): `"drop"` loses each frame with probability `value` (a lost
frame repeats the last delivered one), `"stick"` holds frame channel `value` (its index, or its name
in `sensor_spec.channel_names`, such as `"e7"`) at the value it reads next, for ever; `"stick"` with
`"all"` freezes the whole sensor. `env.sensor_delivered` says which fingers' sensors delivered the
newest frame (what a hand's driver knows of its sensors, not ground truth of the world). The
bridge's `SimHandDriver.set_sensor_fault` uses them. The faults' draws come from the sensors' own
generator, so switching one on changes no other finger's frames.

## Reset and determinism

`reset(seed=...)` seeds the env's own `numpy.random.Generator`; `reset()` without a seed carries it
on. Every random draw (sensor baselines and noise, domain randomisation, scripted humans) comes
from children spawned from it per episode; global generators play no part. Same seed and actions
give bitwise identical observations, rewards and infos.

A reset builds the scene in a fresh world state (`World.reset()` then `build_scene`). Closing a
grasp takes simulated seconds, so the built scene is saved (`World.snapshot()`) and later resets
of the same scene restore it, bitwise identical to a fresh build; a closed env parks its world in
its `scene_cache` (a `fingers_marl.scene_cache.SceneCache`, shared by default) for the next env of
the same scene (`clear_scene_cache()` frees the shared one; `reuse_scenes=False` always rebuilds).
A build takes simulated seconds of closing; a restore, mostly the sensors' tare and settling. A
randomised mass is set on the restored scene (its inertia scaled with it), not rebuilt: the grasp
closes once on the table's (or `object_mass_kg`'s) mass, then each episode's drawn mass and
frictions apply from its first step, and `F_min` follows them.

A copy of an env (`copy.deepcopy`, pickle, or cloudpickle, as SuperSuit's vector envs make theirs)
is the env as made, with its generator and spaces, and no world: it builds or takes its own at its
first `reset()`. (Copies that kept the worlds, their own or those parked in the cache, stepped one
PyBullet client between them and left the fresh build's trajectory from the first step, issue 21;
`World` now refuses to be copied, and a copied cache is empty or, for the shared one, the process's
own.)

## Rendering

`render_mode="rgb_array"`: `render()` returns an (H, W, 3) uint8 frame through PyBullet's
TinyRenderer (headless), `render_width` x `render_height` pixels, from `camera` orbiting the hold
position. `render_mode="human"` opens the PyBullet GUI (needs a display). `render(mode)` also
accepts a mode argument (RLlib passes one).

## Arguments

`FingersEnv(config=None, *, scene_cache=None, **fields)`; the functions below take the same.

```python
fingers_marl.parallel_env(task="pin", hand="allegro", fingers=1, object="box", human="none",
    humans="scripted", max_cycles=None, render_mode=None, physics_steps_per_step=None,
    control_rate_hz=None, ground_observations=False, normalize=False,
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

`human`: the human hand's disturbance profile, `none`, `tap`, `push`, `pull`, `twist` or `random`.

`humans`: `scripted` (part of the environment) or `agents` (PettingZoo agents).

`max_cycles`: env steps per episode; None: 5 s of simulated time. The env's `max_cycles` attribute
may be changed between episodes.

`render_mode`: None, `rgb_array` or `human`.

`physics_steps_per_step`: physics steps per env step; None: one sensor frame.

`control_rate_hz`: env steps per simulated second (instead of `physics_steps_per_step`).

`ground_observations`: subtract each sensor's rest baseline from its counts.

`normalize`: observations and actions in [-1, 1] of each finger's own bounds.

`object_mass_kg`: the object's mass; None: the object table's.

`randomize_object_mass`, `randomize_friction`: relative half-ranges r of domain randomisation,
mass x U(1 - r, 1 + r) and each active fingertip's skin friction x U(1 - r, 1 + r), per episode,
set on the saved scene (no rebuild).

`randomize_sensor_baselines`: True draws each sensor's rest values per episode; False uses the
same sensor instances every episode (their noise sequence then repeats too).

`drop_distance_m`, `release_grace_s`: the drop rule above.

`reward`: `RewardWeights(slip, excess_force, excess_cap, drop, hold, margin, margin_band)`.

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
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from pettingzoo import ParallelEnv

from fingers_marl.config import DEFAULT_EPISODE_S, RENDER_MODES, EnvConfig, RewardWeights
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.layout import ObservationLayout
from fingers_marl.rig import RigStep, SensorRig
from fingers_marl.scene_cache import DEFAULT_SCENE_CACHE, SavedScene, SceneCache
from fingers_marl.scenes.grasps import plan_grasp
from fingers_marl.scenes.scene import Scene
from fingers_marl.sensors import COUNT_MAX, COUNT_MIN, BioTacArray, SensorSpec, get_sensor_spec
from fingers_marl.spec.hands import get_hand_spec
from fingers_marl.spec.objects import get_object_spec
from fingers_marl.tasks import make_task
from fingers_marl.world import Camera, PhysicsSettings, World

__all__ = ["Camera", "EnvConfig", "FingersEnv", "RewardWeights", "agent_name", "clear_scene_cache", "env",
           "parallel_env", "raw_env"]

ENV_NAME = "fingers_marl_v0"
#: the sensor faults :meth:`FingersEnv.inject_sensor_fault` switches on (the sensor model's own)
SENSOR_FAULTS = ("drop", "stick")
#: ``stick`` this: every channel of the sensor sticks (a frozen sensor)
STICK_ALL = "all"
#: before an episode the sensors are tared on rest frames (no contact) for this long, then they run
#: on the held contact for SENSOR_SETTLE_S so that their lags and the Pac high-pass have settled, as
#: on a real hand whose sensors touched the object while the grasp closed (assumptions; the world
#: is not stepped meanwhile). A press from rest leaves a Pac offset that falls with about 30 ms;
#: after 0.1 s of settling the first frames of a held pin still read as slip to the predictors.
SENSOR_REST_S = 0.1
SENSOR_SETTLE_S = 0.3
#: the finger infos' names of the reward's terms, in the order of ``Task.reward_terms``
REWARD_TERMS = ("reward_slip", "reward_excess_force", "reward_drop", "reward_hold", "reward_margin")


def agent_name(hand: str, finger: str) -> str:
    """The agent of ``finger``: its name and its index in the hand, e.g. ``index_1``."""
    return f"{finger}_{get_hand_spec(hand).finger_names.index(finger)}"


def clear_scene_cache() -> None:
    """Close every idle world kept for reuse in the shared cache (they hold PyBullet clients)."""
    DEFAULT_SCENE_CACHE.clear()


def _norms(contact: ContactState) -> tuple[list[float], list[float]]:
    """|tangential force| (N) and slip speed (m/s) per tip, as lists: Python floats on a few rows
    cost less than numpy's row reductions, and give the same bits (numpy sums a row of three in
    this order too, (x x + y y) + z z, and both square roots are IEEE's)."""
    return ([math.sqrt(x * x + y * y + z * z) for x, y, z in contact.tangential_force_tip_n.tolist()],
            [math.sqrt(x * x + y * y + z * z) for x, y, z in contact.sliding_velocity_tip_mps.tolist()])



def check_sensor_fault(sensor_spec: SensorSpec, fingers: Sequence[str], finger: str, fault: str,
                       value: float | int | str) -> None:
    """Raise unless sensor fault ``fault`` with ``value`` is allowed on ``finger`` of ``fingers``
    with this sensor (module docstring, "Sensor faults"); no scene needed, so a command line can be
    checked before one is built."""
    check_choice("finger", finger, fingers)
    check_choice("fault", fault, SENSOR_FAULTS)
    names = sensor_spec.channel_names
    if fault == "drop":
        ok = not isinstance(value, bool) and isinstance(value, int | float) and 0.0 <= value <= 1.0
        allowed = "the probability of losing a frame, in [0, 1]"
    else:
        ok = value == STICK_ALL or value in names or (
            isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names))
        allowed = f"a channel index 0..{len(names) - 1}, a channel name ({names[0]}, ...) or {STICK_ALL!r}"
    if not ok:
        raise FingersMarlError(f"value={value!r} is not allowed for fault {fault!r}; give {allowed}")


class FingersEnv(ParallelEnv):
    """One agent per active finger (its own sensor and joints), plus the task's human agents.

    Build it with ``FingersEnv(config)``, ``FingersEnv(**keywords)`` or both (keywords override the
    config's fields); ``scene_cache`` is where closed envs park their worlds for the next env of the
    same scene (the shared :data:`~fingers_marl.scene_cache.DEFAULT_SCENE_CACHE` unless given).
    """

    metadata = {"name": ENV_NAME, "render_modes": list(RENDER_MODES), "is_parallelizable": True,
                "render_fps": 30}

    def __init__(self, config: EnvConfig | None = None, *, scene_cache: SceneCache | None = None,
                 **overrides: Any) -> None:
        names = {f.name for f in dataclasses.fields(EnvConfig)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise FingersMarlError(f"unknown configuration {unknown}; the fields are {sorted(names)}")
        if config is not None and not isinstance(config, EnvConfig):
            raise FingersMarlError(f"config={config!r} is not allowed; pass an EnvConfig or keywords")
        if scene_cache is not None and not isinstance(scene_cache, SceneCache):
            raise FingersMarlError(f"scene_cache={scene_cache!r} is not allowed; pass a SceneCache or None")
        cfg = dataclasses.replace(config, **overrides) if config is not None else EnvConfig(**overrides)
        self.config = cfg
        self.render_mode = cfg.render_mode
        self.scene_cache = DEFAULT_SCENE_CACHE if scene_cache is None else scene_cache
        self.hand_spec = get_hand_spec(cfg.hand)
        self.object_spec = get_object_spec(cfg.object)
        self.sensor_spec = get_sensor_spec(cfg.sensor)
        dt = PhysicsSettings().dt_s
        self.physics_dt_s = dt
        period_steps = max(1, int(round(self.sensor_spec.frame_period_us * 1e-6 / dt)))
        self.physics_steps_per_step = (cfg.physics_steps_per_step or cfg.control_physics_steps()
                                       or period_steps)
        self.dt_s = self.physics_steps_per_step * dt
        self.max_cycles = cfg.max_cycles or int(round(DEFAULT_EPISODE_S / self.dt_s))
        self.metadata = {**type(self).metadata, "render_fps": max(1, int(round(1.0 / self.dt_s)))}

        self.fingers: tuple[str, ...] = cfg.fingers
        if cfg.task == "grip" and len(self.fingers) > 1:
            plan_grasp(cfg.hand, self.fingers, cfg.object)  # cached; fails early where no grasp exists
        self.task = make_task(cfg, self.dt_s, self.physics_steps_per_step)
        self.finger_agents = [agent_name(cfg.hand, f) for f in self.fingers]
        self.agent_finger = dict(zip(self.finger_agents, self.fingers, strict=True))
        #: every human of the scene, by name; agents only with ``humans="agents"``
        self._scene_humans = {f"human_{i}": human for i, human in enumerate(self.task.humans)}
        self._humans = self._scene_humans if cfg.humans == "agents" else {}
        self.human_agents = list(self._humans)
        self.human_role = {agent: human.role for agent, human in self._humans.items()}
        self.human_infos: dict[str, dict[str, Any]] = {}
        self.possible_agents = self.finger_agents + self.human_agents
        self.agents: list[str] = []
        n_joints = len(self.hand_spec.finger(self.fingers[0]).actuated_joints)
        self.layout = ObservationLayout(self.sensor_spec, n_joints, grounded=cfg.ground_observations)
        self._build_spaces()

        self._world: World | None = None
        self._saved: SavedScene | None = None
        self._scene: Scene | None = None
        self._np_random: np.random.Generator | None = None
        self._obs = None

    # -- copies -------------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """A copy (``copy.deepcopy``, pickle, or cloudpickle, as SuperSuit's vector envs make theirs) is
        this env as made, with its generator and spaces, and no world: it builds or takes its own at
        its first ``reset()``. Copies that kept this env's world, or the worlds parked in its cache,
        would step one PyBullet client between them and leave the same seed's trajectory (issue 21)."""
        return {"config": self.config, "scene_cache": self.scene_cache, "max_cycles": self.max_cycles,
                "np_random": self._np_random, "spaces": (self._obs_spaces, self._act_spaces)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["config"], scene_cache=state["scene_cache"])
        self.max_cycles, self._np_random = state["max_cycles"], state["np_random"]
        self._obs_spaces, self._act_spaces = state["spaces"]

    # -- spaces -------------------------------------------------------------------------------
    def _build_spaces(self) -> None:
        """Every finger agent of a hand gets the same spaces, so one policy can serve them all: raw,
        the envelope of the hand's fingers' bounds (each finger's values are clipped to its own);
        with ``normalize``, [-1, 1] mapped onto each finger's own bounds."""
        lay = self.layout
        count_low = -COUNT_MAX if lay.grounded else COUNT_MIN

        def bounds(finger) -> tuple[np.ndarray, np.ndarray]:
            joints = finger.actuated_joints
            vmax = np.array([j.max_velocity_rad_s for j in joints])
            low = np.concatenate((np.full(lay.frame_len, count_low), [j.lower_rad for j in joints], -vmax))
            high = np.concatenate((np.full(lay.frame_len, COUNT_MAX), [j.upper_rad for j in joints], vmax))
            return low.astype(np.float32).astype(np.float64), high.astype(np.float32).astype(np.float64)

        own = [bounds(self.hand_spec.finger(f)) for f in self.fingers]
        low = np.stack([b[0] for b in own])  # (fingers, observation size): each finger's own bounds
        high = np.stack([b[1] for b in own])
        speed = high[:, lay.joint_velocities]
        # bounds as the float32 of the observation (so a clipped value is always inside)
        self._obs_low, self._obs_high = low[:, lay.joints], high[:, lay.joints]
        self._act_low, self._act_high = -speed, speed
        if self.config.normalize:
            self._obs_centre, self._obs_half = (high + low) / 2.0, (high - low) / 2.0
            self._act_scale = speed
            obs_space = spaces.Box(-1.0, 1.0, (lay.size,), np.float32)
            act_space = spaces.Box(-1.0, 1.0, (lay.n_joints,), np.float32)
        else:
            envelope = [bounds(f) for f in self.hand_spec.fingers if len(f.actuated_joints) == lay.n_joints]
            obs_space = spaces.Box(np.min([b[0] for b in envelope], axis=0).astype(np.float32),
                                   np.max([b[1] for b in envelope], axis=0).astype(np.float32),
                                   dtype=np.float32)
            vmax = obs_space.high[lay.joint_velocities]
            act_space = spaces.Box(-vmax, vmax, dtype=np.float32)
        self._obs_spaces = {agent: obs_space for agent in self.finger_agents}
        self._act_spaces = {agent: act_space for agent in self.finger_agents}
        for agent, human in self._humans.items():
            self._obs_spaces[agent] = human.observation_space
            self._act_spaces[agent] = human.action_space
        self._state_layout = self._make_state_layout(len(self.fingers))
        size = self._state_layout["_size"]
        state_low = np.full(size, -np.inf, np.float32)
        state_high = np.full(size, np.inf, np.float32)
        sl = self._state_layout["observations"]
        state_low[sl] = np.tile(obs_space.low, len(self.fingers))
        state_high[sl] = np.tile(obs_space.high, len(self.fingers))
        self.state_space = spaces.Box(state_low, state_high, dtype=np.float32)

    def _make_state_layout(self, n: int) -> dict[str, Any]:
        widths = [("observations", n * self.layout.size), ("object_displacement_m", 3),
                  ("object_orientation_xyzw", 4), ("object_linear_velocity_mps", 3),
                  ("object_angular_velocity_rad_s", 3), ("normal_force_n", n), ("tangential_force_n", n),
                  ("slip_speed_mps", n), ("slip_fraction", n), ("least_holding_force_n", 1)]
        for human in self.task.humans:
            widths.extend(human.state_fields)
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
        return self._space(self._obs_spaces, agent)

    def action_space(self, agent: str) -> spaces.Box:
        return self._space(self._act_spaces, agent)

    def _space(self, table: dict[str, spaces.Box], agent: str) -> spaces.Box:
        try:
            return table[agent]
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
        # four children, as always: the first once seeded the scene builder, which draws nothing;
        # keeping it keeps every seed's sensor and human draws what they were
        _, domain_rng, sensor_rng, human_rng = self._np_random.spawn(4)
        built_mass = cfg.object_mass_kg if cfg.object_mass_kg is not None else self.object_spec.mass_kg
        mass = built_mass
        if cfg.randomize_object_mass:
            r = cfg.randomize_object_mass
            mass *= float(domain_rng.uniform(1.0 - r, 1.0 + r))
        skin_mu = np.array([self.hand_spec.finger(f).tip.lateral_friction for f in self.fingers])
        if cfg.randomize_friction:
            skin_mu = skin_mu * domain_rng.uniform(1.0 - cfg.randomize_friction, 1.0 + cfg.randomize_friction,
                                                   len(self.fingers))
        scene = self._acquire_scene(built_mass)
        world = self._world
        self._scene = scene
        if mass != built_mass:  # drawn per episode: set on the built grasp, no rebuild
            world.set_mass(scene.object_id, mass)
        tips = {f.name: f for f in scene.hand.fingers}
        for finger, mu in zip(self.fingers, skin_mu, strict=True):
            world.set_lateral_friction(tips[finger].body, tips[finger].tip_link, float(mu))
        self._start_sensors(scene, sensor_rng)
        self.task.initialize_episode(world, scene, skin_mu, human_rng, self.max_cycles * self.dt_s,
                                     object_mass_kg=mass)
        self.agents = self.possible_agents[:]
        return self._observe(), self._infos(reset=True)

    def _acquire_scene(self, mass_kg: float) -> Scene:
        """The scene, freshly built or restored from a saved state of the same build (not with the
        GUI)."""
        cfg = self.config
        key = self.task.scene_key(mass_kg)
        gui = self.render_mode == "human"
        reuse = cfg.reuse_scenes and not gui
        if reuse:
            if self._saved is not None and self._saved.key == key:
                return self._saved.restore()
            parked = self.scene_cache.take(key)
            if parked is not None:
                self._release_world()
                self._saved, self._world = parked, parked.world
                return parked.restore()
        if self._saved is not None:  # a saved scene of another key: keep it for another env
            self._release_world()
        if self._world is None:
            self._world = World(gui=gui)
        world = self._world
        world.reset()
        scene = self.task.build_scene(world, mass_kg)
        if reuse:
            self._saved = SavedScene(key, world, scene)
        return scene

    def _release_world(self) -> None:
        if self._saved is not None:
            self.scene_cache.park(self._saved)
        elif self._world is not None:
            self._world.close()
        self._saved = None
        self._world = None

    def _start_sensors(self, scene: Scene, sensor_rng: np.random.Generator) -> None:
        """New sensors on the active fingertips, tared on rest frames, then settled on the hold."""
        cfg = self.config
        rows = scene.finger_rows()
        joints = np.arange(scene.hand.n_actuated)
        self._joint_index = np.stack([joints[scene.hand.finger_slice(f)] for f in self.fingers])
        # where each finger's observed joint positions, then velocities, sit in [q, qd] of the hand
        self._obs_joints = np.concatenate((self._joint_index, self._joint_index + len(joints)), axis=1)
        self._qdot = np.zeros(scene.hand.n_actuated)
        if not cfg.randomize_sensor_baselines:
            sensor_rng = np.random.default_rng(np.random.SeedSequence(0))
        sensors = BioTacArray(self.sensor_spec, len(rows), sensor_rng, material=cfg.object)
        self._rig = SensorRig(self._world, sensors, rows)
        rest = self._rig.rest_frames(SENSOR_REST_S)
        self.sensor_grounding = self._rig.tare(rest)
        self._baseline = self.sensor_grounding.baseline_counts.astype(np.float32)
        self._frame = self._rig.hold(SENSOR_SETTLE_S, rest[-1])
        self._contact = self._rig.tips(self._world.contact_state)
        self._step: RigStep | None = None

    # -- step ---------------------------------------------------------------------------------
    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self._scene is None:
            raise FingersMarlError("step() before reset(); call reset() first")
        if not self.agents:
            named = ", ".join(repr(a) for a in actions) if isinstance(actions, dict) else repr(actions)
            raise FingersMarlError(f"action for {named}: no agent is alive, the episode ended after step "
                                   f"{self.task.cycle}; call reset()")
        self._apply_actions(actions)
        task = self.task
        step = self._step = self._rig.step(self.physics_steps_per_step)
        if step.frame is not None:
            self._frame = step.frame
        self._contact = step.contact
        task.after_step()
        self._reward_terms = terms = task.reward_terms(step)
        rewards = {agent: sum(parts) for agent, *parts in zip(self.finger_agents, *terms, strict=True)}
        for agent in self.human_agents:
            rewards[agent] = 0.0
        dropped = task.dropped
        truncated = task.cycle >= self.max_cycles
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
                self._check_action(agent, actions[agent], self.layout.n_joints)
        qdot = self._qdot
        if self.config.normalize:  # [-1, 1] of each joint's speed limit
            qdot[self._joint_index] = np.minimum(np.maximum(a, -1.0), 1.0) * self._act_scale
        else:
            qdot[self._joint_index] = np.minimum(np.maximum(a, self._act_low), self._act_high)
        human_actions = {}
        for agent, human in self._scene_humans.items():
            if agent in self._humans and actions.get(agent) is not None:
                human_actions[agent] = self._check_action(agent, actions[agent], human.action_space.shape[0])
            else:
                human_actions[agent] = human.scripted_action(human.observe(self.task.time_s))
        world, scene = self._world, self._scene
        world.command_joint_velocities(qdot)
        for agent, human in self._scene_humans.items():
            human.apply(world, scene, human_actions[agent])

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
        lay = self.layout
        q, qd = self._world.joint_state()
        obs = np.empty((len(self.fingers), lay.size), dtype=np.float32)
        if lay.grounded:
            np.subtract(self._frame, self._baseline, out=obs[:, lay.frame])
        else:
            obs[:, lay.frame] = self._frame
        joints = np.concatenate((q, qd))[self._obs_joints]
        np.maximum(joints, self._obs_low, out=joints)
        np.minimum(joints, self._obs_high, out=obs[:, lay.joints])
        if self.config.normalize:
            self._raw_joints = obs[:, lay.joints].copy()
            obs = np.clip((obs - self._obs_centre) / self._obs_half, -1.0, 1.0).astype(np.float32)
        self._obs = obs
        out = {agent: obs[i] for i, agent in enumerate(self.finger_agents)}
        time_s = self.task.time_s
        for agent, human in self._humans.items():
            out[agent] = human.observe(time_s)
        return out

    def _infos(self, *, reset: bool) -> dict[str, dict[str, Any]]:
        contact, task = self._contact, self.task
        steps = self.physics_steps_per_step
        normal = contact.normal_force_n.tolist()
        tangential, speed = _norms(contact)
        touching = contact.in_contact.tolist()
        if reset:
            fraction = contact.slip.astype(float).tolist()
            mean_force = normal
            terms = [[0.0] * len(normal)] * len(REWARD_TERMS)
        else:
            fraction = (self._step.slip_steps / steps).tolist()
            mean_force = (self._step.normal_force_sum_n / steps).tolist()
            terms = self._reward_terms
        pose = task.object_pose
        common = {"time_s": task.time_s, "object_position_m": tuple(pose[0].tolist()),
                  "object_orientation_xyzw": tuple(pose[1].tolist()),
                  "object_displacement_m": 0.0 if reset else task.displacement_m,
                  "least_holding_force_n": task.least_holding_force_n, "dropped": task.dropped}
        infos = {}
        for i, agent in enumerate(self.finger_agents):
            infos[agent] = {**common, "finger": self.fingers[i], "in_contact": touching[i],
                            "slip": fraction[i] > 0.0, "slip_fraction": fraction[i],
                            "slip_speed_mps": speed[i],
                            "normal_force_n": normal[i], "mean_normal_force_n": mean_force[i],
                            "tangential_force_n": tangential[i],
                            **{name: term[i] for name, term in zip(REWARD_TERMS, terms, strict=True)}}
            if reset:  # what a finger needs to ground its frames, as the env's own grounding does
                infos[agent]["baseline_counts"] = self.sensor_grounding.baseline_counts[i].copy()
            if self.config.normalize:  # the observation's joints in their own units
                raw = self._raw_joints[i]
                infos[agent]["joint_positions_rad"] = raw[:self.layout.n_joints].tolist()
                infos[agent]["joint_velocities_rad_s"] = raw[self.layout.n_joints:].tolist()
        self.human_infos = {}
        for agent, human in self._scene_humans.items():
            info = self.human_infos[agent] = {**common, **human.info()}
            if reset:  # what the episode drew for it: the hand's schedule, the finger's margin and delay
                info.update(human.reset_info())
            if agent in self._humans:
                infos[agent] = info
        return infos

    def state(self) -> np.ndarray:
        """The global state for centralised critics (layout: :attr:`state_layout`); ground truth."""
        if self._scene is None:
            raise FingersMarlError("state() before reset(); call reset() first")
        lay, task = self._state_layout, self.task
        s = np.zeros(lay["_size"], dtype=np.float32)
        s[lay["observations"]] = self._obs.ravel()
        s[lay["object_displacement_m"]] = task.object_pose[0] - self._scene.hold_position_m
        s[lay["object_orientation_xyzw"]] = task.object_pose[1]
        s[lay["object_linear_velocity_mps"]] = task.object_velocity[0]
        s[lay["object_angular_velocity_rad_s"]] = task.object_velocity[1]
        c = self._contact
        s[lay["normal_force_n"]] = c.normal_force_n
        s[lay["tangential_force_n"]], s[lay["slip_speed_mps"]] = _norms(c)
        s[lay["slip_fraction"]] = (self._step.slip_steps / self.physics_steps_per_step
                                   if self._step is not None else c.slip)
        s[lay["least_holding_force_n"]] = task.least_holding_force_n
        for human in self.task.humans:
            (name, _), = human.state_fields
            s[lay[name]] = human.state()
        return s

    # -- sensor faults ------------------------------------------------------------------------
    def check_sensor_fault(self, finger: str, fault: str, value: float | int | str) -> None:
        """Raise unless ``inject_sensor_fault(finger, fault, value)`` is allowed (no reset needed)."""
        check_sensor_fault(self.sensor_spec, self.fingers, finger, fault, value)

    def inject_sensor_fault(self, finger: str, fault: str, value: float | int | str) -> None:
        """Switch ``fault`` on for ``finger``'s sensor until the next reset (module docstring, "Sensor
        faults"): ``"drop"`` with a probability in [0, 1], ``"stick"`` with a channel index, a channel
        name or ``"all"``."""
        if self._scene is None:
            raise FingersMarlError("inject_sensor_fault() before reset(); call reset() first")
        self.check_sensor_fault(finger, fault, value)
        sensors, sensor = self._rig.sensors, self.fingers.index(finger)
        if fault == "drop":
            sensors.set_dropped_frames(float(value), [sensor])
            return
        channels = range(self.sensor_spec.frame_len) if value == STICK_ALL else [value]
        for channel in channels:
            sensors.stick_channel(sensor, channel)

    @property
    def sensor_delivered(self) -> np.ndarray:
        """Per finger (in ``fingers`` order), whether its sensor delivered the newest frame (False:
        the frame was dropped and repeats the last one, or the sensor is silent)."""
        if self._scene is None:
            raise FingersMarlError("sensor_delivered before reset(); call reset() first")
        return self._rig.sensors.delivered.copy()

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
        return self._world.render_rgb(cfg.render_width, cfg.render_height, cfg.camera,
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
