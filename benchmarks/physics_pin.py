"""Slip onset of a pinned box against Coulomb's prediction (issue 2).

One fingertip pins the box against a wall; the finger backs off slowly, so the normal force ramps
down, until the box slides. Coulomb: the box slips once m g > (mu_wall + mu_tip) N, with each mu the
product of the two touching bodies' values (PyBullet's rule, docs/sources.md section 5). Prints the onset
force
over that threshold; target 0.97..1.03.

    python benchmarks/physics_pin.py [--hand allegro] [--ramp-mm-s 0.2]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pybullet as p

from fingers_marl.constants import GRAVITY_MPS2, PAD_NORMAL_TIP
from fingers_marl.scenes.builders import PIN_FINGER, build_scene
from fingers_marl.spec.objects import FIXTURES
from fingers_marl.world import World

#: the box has slipped once it moved this far down from where it was held (docs/sources.md 3: the lab's slip
#: labels use 0.05 mm); the onset is then the last step before that at which it still stuck
SLIP_DISPLACEMENT_M = 5e-5
#: sticking: the box moves slower than this (a tenth of the 1 mm/s slip speed of docs/sources.md section 5)
STICK_SPEED_MPS = 1e-4


def slip_onset_ratio(hand: str, ramp_speed_mps: float) -> dict:
    with World() as world:
        finger = PIN_FINGER[hand]
        scene = build_scene(world, "pin", hand, (finger,), "box")
        row = scene.finger_rows()[0]
        mu_box = scene.object_spec.lateral_friction
        mu_wall = FIXTURES["wall"].lateral_friction * mu_box
        mu_tip = scene.hand.spec.finger(finger).tip.lateral_friction * mu_box
        threshold_n = scene.object_mass_kg * GRAVITY_MPS2 / (mu_wall + mu_tip)
        world.step(200)  # settle
        start, _ = world.body_pose(scene.object_id)
        n_joints = scene.hand.n_actuated
        force_at_last_stick = None
        for _ in range(200_000):
            # Back the tip off along its pad normal at the ramp speed.
            _, orientations = world.tip_poses()
            normal = np.reshape(p.getMatrixFromQuaternion(orientations[row]), (3, 3)) @ PAD_NORMAL_TIP
            qdot = np.zeros(n_joints)
            away = -normal * ramp_speed_mps
            qdot[scene.hand.finger_slice(finger)] = world.tip_velocity_to_joints(finger, away)
            world.command_joint_velocities(qdot)
            force = world.step().normal_force_n[row]
            position, _ = world.body_pose(scene.object_id)
            velocity, _ = world.body_velocity(scene.object_id)
            if np.linalg.norm(velocity) < STICK_SPEED_MPS:
                force_at_last_stick = force
            if start[2] - position[2] > SLIP_DISPLACEMENT_M:
                return {"slip_onset_force_n": float(force_at_last_stick),
                        "coulomb_threshold_n": float(threshold_n),
                        "slip_onset_ratio": float(force_at_last_stick / threshold_n), "hand": hand,
                        "ramp_speed_mm_s": ramp_speed_mps * 1e3}
    raise RuntimeError("the box never slipped")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hand", default="allegro")
    parser.add_argument("--ramp-mm-s", type=float, default=0.05)
    args = parser.parse_args()
    print(json.dumps(slip_onset_ratio(args.hand, args.ramp_mm_s * 1e-3)))


if __name__ == "__main__":
    main()
