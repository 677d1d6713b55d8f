"""Grasp table: every hand, finger count and object -- plan residual, settled displacement, forces.

For each (hand, count, object) the grip is built with ``build_scene(World(), "grip", ...)``, then
simulated for 1 s with the fingers holding their set-points. Prints one row per grip and a final JSON
line {"grips": [...], "held": n, "total": n, "closing_timeout_fraction_max": x}. A grip holds when
the object moved less than 5 mm and every gripping tip still presses on it (tests/test_grasps.py
checks this and more: 0.5 mm in 0.5 s, each tip keeping two thirds of its force). Each row has the
closing's simulated time (``closing_s``, against ``GraspSettings.close_timeout_s``) and the whole
build's (``build_s``).
"""

from __future__ import annotations

import json
import time

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import GraspSettings, build_scene, default_fingers
from fingers_marl.scenes.grasps import GRASPS, plan_grasp
from fingers_marl.spec.objects import OBJECTS
from fingers_marl.world import World

HANDS = tuple((hand, tuple(sorted(counts))) for hand, counts in GRASPS.items())
HOLD_STEPS = 1000
MAX_DISPLACEMENT_MM = 5.0


def hold_state(world: World, scene) -> tuple[float, np.ndarray, np.ndarray, bool]:
    """The grip now: the object's displacement from where it was held (m), the gripping tips' normal
    and tangential forces (N), and whether every gripping tip touches it."""
    position, _ = world.body_pose(scene.object_id)
    state = world.contact_state
    rows = scene.finger_rows()
    return (float(np.linalg.norm(position - scene.hold_position_m)), state.normal_force_n[rows].copy(),
            state.tangential_force_magnitude_n[rows].copy(), bool(state.in_contact[rows].all()))


def measure(hand: str, count: int, obj: str) -> dict:
    row: dict = {"hand": hand, "count": count, "object": obj}
    start = time.perf_counter()
    fingers = default_fingers(hand, count)
    try:
        plan = plan_grasp(hand, fingers, obj)
        row.update(model=plan.model, residual_mm=round(plan.residual_m * 1e3, 2))
        with World() as world:
            scene = build_scene(world, "grip", hand, fingers, obj)
            row["closing_s"] = round(max(c.duration_s for c in scene.closings), 3)
            row["closing_settled"] = all(c.settled for c in scene.closings)
            row["build_s"] = round(world.time_s, 2)
            world.step(HOLD_STEPS)
            displacement, forces, _, touching = hold_state(world, scene)
            row.update(displacement_mm=round(displacement * 1e3, 2),
                       min_normal_force_n=round(float(forces.min()), 3), all_touching=touching)
            row["held"] = bool(row["displacement_mm"] < MAX_DISPLACEMENT_MM and row["all_touching"]
                               and forces.min() > 0)
    except FingersMarlError as error:
        row.update(held=False, error=str(error))
    row["wall_s"] = round(time.perf_counter() - start, 2)
    return row


def main() -> None:
    rows = []
    print(f"{'hand':9} {'n':>2} {'object':6} {'model':6} {'resid mm':>8} {'disp mm':>8} {'min N':>6}  held")
    for hand, counts in HANDS:
        for count in counts:
            for obj in OBJECTS:
                row = measure(hand, count, obj)
                rows.append(row)
                model, residual = row.get("model", "-"), row.get("residual_mm", "-")
                print(f"{hand:9} {count:>2} {obj:6} {model:6} {residual:>8} "
                      f"{row.get('displacement_mm', '-'):>8} {row.get('min_normal_force_n', '-'):>6}  "
                      f"{row['held']}  {row.get('error', '')[:90]}", flush=True)
    closings = [r["closing_s"] for r in rows if "closing_s" in r]
    slowest = max(closings) / GraspSettings().close_timeout_s
    print(json.dumps({"grips": rows, "held": sum(r["held"] for r in rows), "total": len(rows),
                      "closing_timeout_fraction_max": round(slowest, 3)}))


if __name__ == "__main__":
    main()
