"""The tasks: each one's episode start, rewards and termination (:mod:`fingers_marl.tasks.base`)."""

from __future__ import annotations

from fingers_marl.config import EnvConfig
from fingers_marl.scenes.builders import scene_task
from fingers_marl.tasks.base import Task
from fingers_marl.tasks.grip import GripTask
from fingers_marl.tasks.humans import HumanFinger, HumanHand, HumanRole
from fingers_marl.tasks.joint_hold import JointHoldTask
from fingers_marl.tasks.pin import PinTask

__all__ = ["TASK_CLASSES", "GripTask", "HumanFinger", "HumanHand", "HumanRole", "JointHoldTask", "PinTask",
           "Task", "make_task"]

TASK_CLASSES: dict[str, type[Task]] = {"pin": PinTask, "grip": GripTask, "joint_hold": JointHoldTask}


def make_task(config: EnvConfig, step_s: float, physics_steps_per_step: int) -> Task:
    """The task of ``config``; a one-finger grip is the pin (so agent-count sweeps run 1..5 on a hand)."""
    return TASK_CLASSES[scene_task(config.task, len(config.fingers))](config, step_s, physics_steps_per_step)
