"""Held grips against the solver's iteration count: does a grip closed at 150 hold at fewer? (issue 4)

Every grip (hand x finger count x object) is built as the env builds it (``build_scene``, closing at
``PhysicsSettings.solver_iterations``), saved, and held for 1 s from that state at each iteration
count. A row says whether the grip held at each count (object within 5 mm, every gripping tip
pressing) and, against the highest count as the reference, the largest change of a tip's normal
force and of its tangential force, each as a fraction of the tip's reference normal force. The last
line is JSON: {"grips": [...], "iterations": [...], "reference": n}.

    python benchmarks/holding_iterations.py [--iterations 100 150 300] [--hand wessling]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pybullet as p

# the sibling script (benchmarks/ is on sys.path when this runs): the same grips and hold criterion
from grasp_table import HANDS, HOLD_STEPS, MAX_DISPLACEMENT_MM, OBJECTS, hold_state

from fingers_marl.errors import FingersMarlError
from fingers_marl.scenes.builders import build_scene, default_fingers
from fingers_marl.world import World


def hold_at(world: World, scene, saved: int, iterations: int) -> dict:
    p.restoreState(saved, physicsClientId=world.client_id)
    world.set_solver_iterations(iterations)
    world.step(HOLD_STEPS)
    displacement, normal, tangential, touching = hold_state(world, scene)
    held = displacement * 1e3 < MAX_DISPLACEMENT_MM and touching and normal.min() > 0
    return {"held": bool(held), "normal_n": normal, "tangential_n": tangential}


def measure(hand: str, count: int, obj: str, iterations: list[int]) -> dict:
    row: dict = {"hand": hand, "count": count, "object": obj}
    try:
        with World() as world:
            scene = build_scene(world, "grip", hand, default_fingers(hand, count), obj)
            saved = p.saveState(physicsClientId=world.client_id)
            runs = {n: hold_at(world, scene, saved, n) for n in iterations}
    except FingersMarlError as error:
        row["error"] = str(error)
        return row
    ref = runs[max(iterations)]
    row["held"] = {n: runs[n]["held"] for n in iterations}
    row["normal_change"] = {n: round(float(np.max(np.abs(runs[n]["normal_n"] - ref["normal_n"])
                                                  / ref["normal_n"])), 3) for n in iterations}
    row["tangential_change"] = {n: round(float(np.max(np.abs(runs[n]["tangential_n"] - ref["tangential_n"])
                                                      / ref["normal_n"])), 3) for n in iterations}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, nargs="+", default=[100, 150, 300])
    parser.add_argument("--hand", action="append", choices=[h for h, _ in HANDS],
                        help="repeatable; default both")
    args = parser.parse_args()
    iterations = sorted(set(args.iterations))
    rows = []
    for hand, counts in HANDS:
        if args.hand and hand not in args.hand:
            continue
        for count in counts:
            for obj in OBJECTS:
                row = measure(hand, count, obj, iterations)
                rows.append(row)
                if "error" in row:
                    print(f"{hand:9} {count} {obj:5} not built: {row['error'][:70]}", flush=True)
                    continue
                cells = "  ".join(f"{n}: held {row['held'][n]!s:5} dN/N {row['normal_change'][n]:.3f} "
                                  f"dFt/N {row['tangential_change'][n]:.3f}" for n in iterations[:-1])
                print(f"{hand:9} {count} {obj:5} {cells}  (reference {iterations[-1]}: held "
                      f"{row['held'][iterations[-1]]})", flush=True)
    print(json.dumps({"grips": rows, "iterations": iterations, "reference": iterations[-1]}))


if __name__ == "__main__":
    main()
