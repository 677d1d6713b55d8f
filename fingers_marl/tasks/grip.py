"""``grip``: the chosen fingers hold the object in a grasp planned for that finger count and object;
once the grasp is closed the object is free, gravity in the pads' planes."""

from __future__ import annotations

from fingers_marl.tasks.base import Task


class GripTask(Task):
    scene_name = "grip"
