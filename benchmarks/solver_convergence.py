"""How close one physics step of a held grip comes to the converged step, per solver iteration count.

Bullet's solver is iterative: after k iterations its contact forces are an approximation of the
step's answer. For each grip (built as the env builds it, then held 0.3 s) this runs one step
at each iteration count and at ``--reference`` iterations (the converged answer), all from one saved
state, and prints the largest change of a contact's normal force (N), of its friction force (N) and
of the object's velocity (mm/s; the slip threshold is 1 mm/s). Coupled joints (the Wessling DIPs)
are the world's: each servoed to its driver's command. The last line is JSON.

    python benchmarks/solver_convergence.py [--iterations 50 100 150] [--reference 3000]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pybullet as p

from fingers_marl.constants import SLIP_SPEED_THRESHOLD_MPS
from fingers_marl.scenes.builders import build_scene, default_fingers
from fingers_marl.world import World

GRIPS = (("wessling", 5, "cup"), ("wessling", 3, "can"), ("wessling", 2, "can"), ("wessling", 1, "box"),
         ("allegro", 4, "box"), ("allegro", 3, "ball"))
HOLD_STEPS = 300  # let the released grip take the weight before the measured step


def step_result(world: World, scene, saved: int, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Contact forces [normal, friction 1, friction 2] per object contact, and the object's velocity."""
    c = world.client_id
    p.restoreState(saved, physicsClientId=c)
    world.set_solver_iterations(iterations)
    p.stepSimulation(physicsClientId=c)
    points = sorted(p.getContactPoints(bodyA=scene.object_id, physicsClientId=c), key=lambda q: (q[2], q[4]))
    forces = np.array([[q[9], q[10], q[12]] for q in points])
    return forces, np.array(p.getBaseVelocity(scene.object_id, physicsClientId=c)[0])


def measure(hand: str, count: int, obj: str, iterations: list[int], reference: int) -> dict:
    row: dict = {"hand": hand, "count": count, "object": obj}
    with World() as world:
        scene = build_scene(world, "grip", hand, default_fingers(hand, count), obj)
        c = world.client_id
        row["hand_iterations"] = world.solver_iterations
        for _ in range(HOLD_STEPS):
            p.stepSimulation(physicsClientId=c)
        saved = p.saveState(physicsClientId=c)
        ref_forces, ref_velocity = step_result(world, scene, saved, reference)
        row["normal_n"] = round(float(ref_forces[:, 0].sum()), 3)
        for k in iterations:
            forces, velocity = step_result(world, scene, saved, k)
            if forces.shape != ref_forces.shape:
                row[k] = "contacts differ"
                continue
            row[k] = {"normal_n": round(float(np.abs(forces[:, 0] - ref_forces[:, 0]).max()), 3),
                      "friction_n": round(float(np.abs(forces[:, 1:] - ref_forces[:, 1:]).max()), 3),
                      "velocity_mm_s": round(1e3 * float(np.abs(velocity - ref_velocity).max()), 2)}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, nargs="+", default=[50, 100, 150])
    parser.add_argument("--reference", type=int, default=3000)
    args = parser.parse_args()
    print(f"largest change from the step at {args.reference} iterations: normal force N / friction N / "
          f"object velocity mm/s (slip threshold {SLIP_SPEED_THRESHOLD_MPS * 1e3:g} mm/s)")
    rows = []
    for hand, count, obj in GRIPS:
        row = measure(hand, count, obj, args.iterations, args.reference)
        rows.append(row)
        cells = [f"{k}: " + (f"{row[k]['normal_n']:.3f} / {row[k]['friction_n']:.3f} / "
                             f"{row[k]['velocity_mm_s']:.2f}" if isinstance(row[k], dict) else row[k])
                 for k in args.iterations]
        print(f"{hand:9s} {count} {obj:5s} (hand's {row['hand_iterations']}, sum N "
              f"{row['normal_n']:.2f})  " + "   ".join(cells), flush=True)
    print(json.dumps({"grips": rows, "iterations": args.iterations, "reference": args.reference}))


if __name__ == "__main__":
    main()
