"""Physics steps per second with the full per-fingertip contact state, beside bare stepSimulation.

Scenes (issue 2): the 5-finger Wessling hand holding the can (it has no 5-finger ball grasp), and
the 2-finger Allegro grip (the can, the paper's two-finger object). Both rates are measured in the
same run on the same held scene, in alternating blocks so that machine noise hits both alike; the
ratio is the median over blocks.
Targets: Wessling ratio >= 0.75, Allegro 2-finger ratio >= 0.6.

    python benchmarks/world_speed.py [--blocks 10] [--steps 500]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pybullet as p

from fingers_marl.scenes.builders import build_scene, default_fingers
from fingers_marl.world import World

#: the Wessling hand has no five-finger ball grasp (the ball is narrower than its finger span,
#: tests/test_grasps.py): its five fingers hold the can, the heaviest object
SCENES = {"wessling5": ("wessling", 5, "can"), "allegro2": ("allegro", 2, "can")}


def rates(hand: str, n_fingers: int, object_name: str, blocks: int, steps: int) -> dict:
    with World() as world:
        scene = build_scene(world, "grip", hand, default_fingers(hand, n_fingers), object_name)
        world.step(200)  # settle the grasp
        client = world.client_id
        bare, full = [], []
        for _ in range(blocks):
            start = time.perf_counter()
            for _ in range(steps):
                p.stepSimulation(physicsClientId=client)
            bare.append(steps / (time.perf_counter() - start))
            start = time.perf_counter()
            for _ in range(steps):
                world.step()
            full.append(steps / (time.perf_counter() - start))
        contacts = int(np.sum(world.contact_state.in_contact[scene.finger_rows()]))
    ratios = np.array(full) / np.array(bare)
    return {"bare_steps_per_s": float(np.median(bare)), "contact_steps_per_s": float(np.median(full)),
            "ratio": float(np.median(ratios)), "tips_in_contact": contacts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    result = {}
    for name, (hand, n_fingers, object_name) in SCENES.items():
        measured = rates(hand, n_fingers, object_name, args.blocks, args.steps)
        print(name, measured, flush=True)
        result[f"{name}_contact_ratio"] = measured["ratio"]
        result[f"{name}_bare_steps_per_s"] = measured["bare_steps_per_s"]
        result[f"{name}_contact_steps_per_s"] = measured["contact_steps_per_s"]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
