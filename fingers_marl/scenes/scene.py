"""A built task scene: what the env needs to know about the world it runs.

``fingers_marl.scenes.builders.build_scene`` fills one of these; the env keeps it and reads ground
truth (object pose, least holding force) from it for ``infos`` and ``state()``, never for an
observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fingers_marl.spec.objects import ObjectSpec
from fingers_marl.world import HandInWorld, World


@dataclass
class Scene:
    """One task's bodies in one world, right after the grasp (or pin) was established."""

    task: str  # "pin", "joint_hold" or "grip"
    world: World
    hand: HandInWorld
    active_fingers: tuple[str, ...]  # the fingers that are agents, in the hand's order
    object_spec: ObjectSpec
    object_id: int
    object_mass_kg: float
    hold_position_m: np.ndarray  # object position once held: the drop check measures from here
    least_holding_force_n: float  # normal force per contact that just holds the weight (ground truth)
    fixtures: dict[str, int] = field(default_factory=dict)  # name -> body id (wall, table, plates)
    human_finger_id: int | None = None  # joint_hold: the scripted human fingertip's body
    human_finger_joint: int | None = None  # its prismatic joint, force-driven along the hold axis
    #: the grip axis, world frame, unit: the line the pads press along (their common normal; the
    #: pin's and the joint hold's pad normal, a grip's principal axis of its planned approach
    #: directions); what a human hand's ``twist`` turns the object about. None: not known
    grip_axis: np.ndarray | None = None
    #: how the fingers' closings went (``fingers_marl.scenes.builders.Closing``): a grip's one, a pin's
    #: first and each later press on the released object
    closings: tuple = ()
    #: finger -> its normal force in the balanced grip that just holds over the equal share
    #: (``builders.balanced_force_shares``, a grip's plan); None: the one finger of a pin or a joint hold
    force_shares: dict[str, float] | None = None

    def finger_rows(self) -> list[int]:
        """Rows of the active fingers in the world's per-fingertip arrays."""
        names = [f.name for f in self.hand.fingers]
        return [names.index(f) for f in self.active_fingers]
