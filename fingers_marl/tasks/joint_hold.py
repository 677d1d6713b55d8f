"""``joint_hold``: the PA-10 arm's BioTac finger and a scripted human fingertip hold the object
between them (the paper's human-robot joint stabilisation)."""

from __future__ import annotations

from fingers_marl.scenes.builders import HUMAN_FINGER
from fingers_marl.tasks.base import Task
from fingers_marl.tasks.humans import HumanFinger, HumanRole


class JointHoldTask(Task):
    scene_name = "joint_hold"

    def _own_humans(self) -> list[HumanRole]:
        return [HumanFinger(self.object_spec.lateral_friction, self.config.grasp)]

    def partner_friction(self) -> list[float]:
        return [HUMAN_FINGER.lateral_friction]
