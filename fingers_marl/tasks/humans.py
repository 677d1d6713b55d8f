"""The human agents of a task, as the env runs them: spaces, what they observe, how they act on the world.

The scripted policies themselves are in :mod:`fingers_marl.agents.humans` (they see only their
agent's observation). A role here is the world's side of one human agent: it reads the agent's
observation off the world, applies the agent's action to the world, and reports ground truth for
the infos and the global state.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from fingers_marl.agents.humans import (
    HUMAN_FINGER_MAX_OBSERVED_FORCE_N,
    HUMAN_FINGER_MAX_OBSERVED_SLIP_MPS,
    HUMAN_HAND_MAX_FORCE_N,
    HUMAN_HAND_MAX_TORQUE_NM,
    DisturbancePolicy,
    HumanFingerParameters,
    HumanFingerPolicy,
)
from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import HUMAN_FINGER, GraspSettings
from fingers_marl.scenes.scene import Scene
from fingers_marl.world import World

#: the human hand observes the time since reset clipped to this (an hour)
MAX_OBSERVED_TIME_S = 3600.0


class HumanRole:
    """One human agent's world side. ``rng_slot`` is its child of the episode's human generator."""

    role: ClassVar[str]
    rng_slot: ClassVar[int]
    #: (name, width) of what it adds to the env's global state
    state_fields: ClassVar[tuple[tuple[str, int], ...]]
    observation_space: spaces.Box
    action_space: spaces.Box

    def start(self, world: World, scene: Scene, step_s: float, rng: np.random.Generator,
              episode_s: float) -> None:
        """A new episode of ``episode_s``: read the world, make the scripted policy."""
        raise NotImplementedError

    def observe(self, time_s: float) -> np.ndarray:
        raise NotImplementedError

    def scripted_action(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(self._policy(observation), dtype=float)

    def apply(self, world: World, scene: Scene, action: np.ndarray) -> None:
        """Send a checked action (clipped into the action space here) to the world."""
        raise NotImplementedError

    def after_physics(self, world: World, scene: Scene) -> None:
        """Read what the agent observes once the step's physics ran."""

    def info(self) -> dict[str, Any]:
        raise NotImplementedError

    def reset_info(self) -> dict[str, Any]:
        """What the episode drew for this agent, added to its reset info (JSON-able)."""
        return {}

    def state(self) -> np.ndarray:
        raise NotImplementedError

    def _clip(self, action: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(action, self.action_space.low), self.action_space.high)


class HumanFinger(HumanRole):
    """The human fingertip of ``joint_hold``: observes its own contact ``[normal (N), tangential (N),
    slip speed (m/s)]``, presses ``[fingertip_force_n]`` along its slider toward the object. Its reset
    info carries the trial's drawn ``safety_margin``, ``reflex_delay_s`` and ``reflex_delay_steps``."""

    role = "finger"
    rng_slot = 0
    state_fields = (("human_finger_force_n", 1),)

    def __init__(self, object_friction: float, grasp: GraspSettings) -> None:
        high = np.array([HUMAN_FINGER_MAX_OBSERVED_FORCE_N, HUMAN_FINGER_MAX_OBSERVED_FORCE_N,
                         HUMAN_FINGER_MAX_OBSERVED_SLIP_MPS], np.float32)
        self.observation_space = spaces.Box(np.zeros(3, np.float32), high, dtype=np.float32)
        self.action_space = spaces.Box(0.0, HUMAN_FINGER.max_force_n, (1,), np.float32)
        self._friction = HUMAN_FINGER.lateral_friction * object_friction
        self._grasp = grasp
        self.force_n = 0.0
        self.contact = (0.0, 0.0, 0.0)

    def start(self, world: World, scene: Scene, step_s: float, rng: np.random.Generator,
              episode_s: float) -> None:
        # the force the scene's builder pressed the human fingertip with (scenes.tasks)
        grasp = self._grasp
        self.force_n = max(grasp.initial_force_ratio * scene.least_holding_force_n, grasp.min_initial_force_n)
        self.after_physics(world, scene)
        self._policy = HumanFingerPolicy(self.force_n, self._friction, step_s, rng,
                                         HumanFingerParameters(max_force_n=HUMAN_FINGER.max_force_n))

    def observe(self, time_s: float) -> np.ndarray:
        normal, tangential, speed = self.contact
        return np.array([min(normal, HUMAN_FINGER_MAX_OBSERVED_FORCE_N),
                         min(tangential, HUMAN_FINGER_MAX_OBSERVED_FORCE_N),
                         min(speed, HUMAN_FINGER_MAX_OBSERVED_SLIP_MPS)], dtype=np.float32)

    def apply(self, world: World, scene: Scene, action: np.ndarray) -> None:
        self.force_n = float(self._clip(action)[0])
        world.set_joint_force(scene.human_finger_id, scene.human_finger_joint, self.force_n)

    def after_physics(self, world: World, scene: Scene) -> None:
        self.contact = world.link_contact(scene.human_finger_id, scene.human_finger_joint)

    def info(self) -> dict[str, Any]:
        normal, tangential, speed = self.contact
        return {"role": self.role, "applied_force_n": self.force_n, "normal_force_n": normal,
                "tangential_force_n": tangential, "slip_speed_mps": speed}

    def reset_info(self) -> dict[str, Any]:
        return self._policy.drawn()

    def state(self) -> np.ndarray:
        return np.array([self.force_n])


class HumanHand(HumanRole):
    """A human hand disturbing the object: observes ``[time_s, the wrench it applied last]``, applies
    ``[force xyz (N), torque xyz (N m)]`` at the object's centre of mass, world frame. Its reset info
    carries the episode's ``schedule`` (the scripted policy's events, as dicts of ``start_s``,
    ``end_s``, ``ramp_s``, ``force_n``, ``torque_nm``)."""

    role = "hand"
    rng_slot = 1
    state_fields = (("human_wrench", 6),)

    def __init__(self, profile: str) -> None:
        wrench = np.array([HUMAN_HAND_MAX_FORCE_N] * 3 + [HUMAN_HAND_MAX_TORQUE_NM] * 3, np.float32)
        low = np.concatenate(([0.0], -wrench)).astype(np.float32)
        high = np.concatenate(([MAX_OBSERVED_TIME_S], wrench)).astype(np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-wrench, wrench, dtype=np.float32)
        self.profile = profile
        self.wrench = np.zeros(6)

    def start(self, world: World, scene: Scene, step_s: float, rng: np.random.Generator,
              episode_s: float) -> None:
        self.wrench = np.zeros(6)
        if scene.grip_axis is None:
            raise FingersMarlError(f"scene {scene.task!r} has no grip axis; the human hand needs one")
        self._policy = DisturbancePolicy(self.profile, step_s, rng, horizon_s=episode_s,
                                         grip_axis=scene.grip_axis, gravity_direction=world.gravity_direction)

    def observe(self, time_s: float) -> np.ndarray:
        return np.concatenate(([min(time_s, MAX_OBSERVED_TIME_S)], self.wrench)).astype(np.float32)

    def apply(self, world: World, scene: Scene, action: np.ndarray) -> None:
        self.wrench = self._clip(action).astype(float)
        world.set_external_wrench(scene.object_id, self.wrench[:3], self.wrench[3:])

    def info(self) -> dict[str, Any]:
        return {"role": self.role, "profile": self.profile, "applied_wrench": tuple(self.wrench.tolist())}

    def reset_info(self) -> dict[str, Any]:
        return {"schedule": [event.as_dict() for event in self._policy.schedule()]}

    @property
    def policy(self) -> DisturbancePolicy:
        """The episode's scripted policy (its :meth:`~DisturbancePolicy.schedule`)."""
        return self._policy

    def state(self) -> np.ndarray:
        return self.wrench
