"""Bare physics step time of a held grip against the solver's iteration count (issue 4).

The Wessling real-time target (an env step of 1 ms in at most 1 ms) is bounded by the bare
physics step. This prints what the step costs at several iteration counts on the held grip, from
one saved state each time, so the cost per iteration and the fixed part can be read off; the last
line is JSON, {"iterations": {count: ms per step}, "contact_points": n, "scene": {...}}.

    python benchmarks/physics_iterations.py [--hand wessling --fingers 5 --object cup]
        [--iterations 150 100 50 20] [--steps 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import pybullet as p

from fingers_marl.fingers_env import FingersEnv

SETTLE_STEPS = 200  # let the released grip take the weight before timing


def step_time_ms(client: int, state: int, steps: int) -> float:
    p.restoreState(state, physicsClientId=client)
    start = time.perf_counter()
    for _ in range(steps):
        p.stepSimulation(physicsClientId=client)
    return (time.perf_counter() - start) / steps * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--hand", default="wessling")
    parser.add_argument("--fingers", type=int, default=5)
    parser.add_argument("--object", default="cup")
    parser.add_argument("--iterations", type=int, nargs="+", default=[150, 100, 50, 20])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    scene = {"task": "grip", "hand": args.hand, "fingers": args.fingers, "object": args.object}
    env = FingersEnv(**scene)
    env.reset(seed=0)
    world = env._world
    client = world.client_id
    for _ in range(SETTLE_STEPS):
        p.stepSimulation(physicsClientId=client)
    state = p.saveState(physicsClientId=client)
    n_points = len(p.getContactPoints(physicsClientId=client))
    default = world.solver_iterations
    result = {}
    for iterations in args.iterations:
        world.set_solver_iterations(iterations)
        times = [step_time_ms(client, state, args.steps) for _ in range(args.repeats)]
        result[iterations] = round(min(times), 3)
        print(f"{iterations} iterations: {result[iterations]:.3f} ms per step (min of {times})")
    world.set_solver_iterations(default)
    env.close()
    print(json.dumps({"iterations": result, "contact_points": n_points, "scene": scene}))


if __name__ == "__main__":
    main()
