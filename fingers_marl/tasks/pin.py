"""``pin``: one finger pins the object against a wooden wall across from its pad, the single-finger
stabilisation the paper builds on (and ``grip`` with one finger)."""

from __future__ import annotations

from fingers_marl.spec.objects import FIXTURES
from fingers_marl.tasks.base import Task


class PinTask(Task):
    scene_name = "pin"

    def partner_friction(self) -> list[float]:
        return [FIXTURES["wall"].lateral_friction]
