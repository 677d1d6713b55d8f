"""A task's episode logic, apart from the scene and the sensors (after dm_control composer's Task).

A :class:`Task` knows how its scene is built, what besides the fingers holds the object (and so the
least force that holds it), which human agents take part, the rewards and when the episode ends. It
is given the world and a random generator explicitly at every episode start
(:meth:`Task.initialize_episode`), keeps its episode's ground truth, and never touches a finger
agent's observation.

Rewards are local to each finger: ``r = r_hold + r_margin + r_slip + r_excess + r_drop``
(weights and their rationale: :class:`~fingers_marl.config.RewardWeights`):

* ``r_hold = hold`` on every step after which the object is still held (0 on the drop step);
* ``r_margin = margin`` when the finger held and its mean normal force over the step lies within
  ``margin_band`` times ``F_min`` (the human safety margin, 1.1..1.4), else 0;

* ``r_slip = -slip * s``, ``s`` the fraction of the step's physics steps in which the finger's contact
  slid faster than the slip threshold (ground truth): range [-slip, 0];
* ``r_excess = -excess_force * min(max(F - F_min, 0) / F_min, excess_cap)``, ``F`` the finger's mean
  normal force over the step, ``F_min`` the least normal force per contact that holds the object;
* ``r_drop = -drop`` on the step the object drops, to every finger.

``F_min = m g / sum(mu_i)`` over the contacts (fingers, and the wall or the human finger), with the
episode's mass and frictions. The object drops when it moved more than ``drop_distance_m`` from where
it was held, or when no link of the hand touched it for longer than ``release_grace_s``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from fingers_marl.config import EnvConfig
from fingers_marl.rig import RigStep
from fingers_marl.scenes.builders import build_scene, least_holding_force_n
from fingers_marl.scenes.scene import Scene
from fingers_marl.spec.objects import get_object_spec
from fingers_marl.tasks.humans import HumanHand, HumanRole
from fingers_marl.world import World

#: the release grace is compared in whole env steps; this absorbs the float error of steps x dt
_GRACE_ROUNDING_S = 1e-12


class Task:
    """The episode logic of one task on one configuration."""

    #: the scene builder's task name
    scene_name: ClassVar[str]

    def __init__(self, config: EnvConfig, step_s: float, physics_steps_per_step: int) -> None:
        self.config, self.step_s, self.physics_steps = config, step_s, physics_steps_per_step
        self.object_spec = get_object_spec(config.object)
        self.humans: list[HumanRole] = self._own_humans()
        if config.human != "none":
            self.humans.append(HumanHand(config.human))

    def _own_humans(self) -> list[HumanRole]:
        """The human agents the task itself needs (the human hand comes with ``config.human``)."""
        return []

    def partner_friction(self) -> list[float]:
        """Skin friction of what holds the object beside the fingers (the product with the object's
        friction is the contact's coefficient)."""
        return []

    # -- episode ------------------------------------------------------------------------------
    def build_scene(self, world: World, object_mass_kg: float) -> Scene:
        cfg = self.config
        return build_scene(world, self.scene_name, cfg.hand, cfg.fingers, cfg.object,
                           object_mass_kg=object_mass_kg, settings=cfg.grasp)

    def scene_key(self, object_mass_kg: float) -> tuple:
        """What makes two builds of this task's scene the same."""
        cfg = self.config
        return (self.scene_name, cfg.hand, cfg.fingers, cfg.object, float(object_mass_kg), cfg.grasp)

    def initialize_episode(self, world: World, scene: Scene, skin_friction: np.ndarray,
                           random_state: np.random.Generator, episode_s: float, *,
                           object_mass_kg: float | None = None) -> None:
        """A new episode of ``episode_s`` (its scripted humans plan that far) on a freshly built or
        restored scene whose fingertips have ``skin_friction`` and whose object weighs
        ``object_mass_kg`` (None: the mass it was built with)."""
        self.world, self.scene = world, scene
        mass = scene.object_mass_kg if object_mass_kg is None else object_mass_kg
        mus = np.concatenate((self.partner_friction(), skin_friction)) * self.object_spec.lateral_friction
        self.least_holding_force_n = least_holding_force_n(mass, mus)
        w = self.config.reward
        self._slip_scale = -w.slip / self.physics_steps
        self._force_scale = 1.0 / (self.physics_steps * self.least_holding_force_n)
        self.cycle = 0
        self.dropped = False
        self.displacement_m = 0.0
        self._untouched_steps = 0
        self._hold = tuple(scene.hold_position_m.tolist())
        rngs = random_state.spawn(2)
        for human in self.humans:
            human.start(world, scene, self.step_s, rngs[human.rng_slot], episode_s)
        self.read_object()

    @property
    def time_s(self) -> float:
        return self.cycle * self.step_s

    def read_object(self) -> None:
        world, scene = self.world, self.scene
        self.object_pose = world.body_pose(scene.object_id)
        self.object_velocity = world.body_velocity(scene.object_id)

    def after_step(self) -> None:
        """The step's physics ran: read the object and the humans, apply the drop rule."""
        self.cycle += 1
        world, scene = self.world, self.scene
        self.read_object()
        for human in self.humans:
            human.after_physics(world, scene)
        self.displacement_m = math.dist(self.object_pose[0].tolist(), self._hold)
        if world.hand_touches(scene.object_id):
            self._untouched_steps = 0
        else:
            self._untouched_steps += 1
        cfg = self.config
        self.dropped = (self.displacement_m > cfg.drop_distance_m
                        or self._untouched_steps * self.step_s > cfg.release_grace_s + _GRACE_ROUNDING_S)

    def reward_terms(self, step: RigStep) -> list[list[float]]:
        """Per finger, the step's slip, excess-force, drop, hold and margin terms (Python floats: on a
        few fingers cheaper than numpy calls)."""
        w = self.config.reward
        slip = [s * self._slip_scale for s in step.slip_steps.tolist()]
        ratios = [f * self._force_scale for f in step.normal_force_sum_n.tolist()]
        excess = [min(max(r - 1.0, 0.0), w.excess_cap) * -w.excess_force for r in ratios]
        n = len(slip)
        if self.dropped:
            return [slip, excess, [-w.drop] * n, [0.0] * n, [0.0] * n]
        low, high = w.margin_band
        margin = [w.margin if low <= r <= high else 0.0 for r in ratios]
        return [slip, excess, [0.0] * n, [w.hold] * n, margin]
