"""The scenes of the grasp tables, and the grips that cannot be built (shared by the test modules)."""

from __future__ import annotations

from dataclasses import dataclass

from fingers_marl.scenes.builders import PIN_FINGER, build_scene, default_fingers
from fingers_marl.scenes.grasps import GRASPS
from fingers_marl.spec.objects import OBJECTS
from fingers_marl.world import World


@dataclass(frozen=True)
class SceneCase:
    """One scene of the grasp tables."""

    task: str
    hand: str
    count: int
    obj: str

    @property
    def id(self) -> str:
        return f"{self.task}-{self.hand}-{self.count}-{self.obj}"

    def build(self, world: World):
        return build_scene(world, self.task, self.hand, default_fingers(self.hand, self.count), self.obj)


#: every scene of the tables: the grips GRASPS lists, a pin per hand, the PA-10 joint hold
SCENES = ([SceneCase("grip", hand, n, obj) for hand in GRASPS for n in GRASPS[hand] for obj in OBJECTS]
          + [SceneCase("pin", hand, 1, obj) for hand in PIN_FINGER for obj in OBJECTS]
          + [SceneCase("joint_hold", "pa10", 1, obj) for obj in OBJECTS])

#: grips with no grasp, and why (benchmarks/grasp_table.py): checked to stay impossible
IMPOSSIBLE: dict[SceneCase, str] = {
    SceneCase("grip", "wessling", 4, "ball"): "no plan: the Wessling finger column spans 80 mm (index to "
    "little base) but the ball is 67 mm across; ring/little cannot put their pads on it with normals "
    "through its centre (best residual ~10 mm); a 4-finger ball grip on this proxy hand needs a "
    "different grasp type",
    SceneCase("grip", "wessling", 5, "ball"): "no plan, as for 4 fingers: the little finger sits below the "
    "67 mm ball",
}

