"""Env steps per second with random actions, beside the bare physics of the same scene.

Two scenes (issue 4): Wessling 5 fingers (BioTac SP, 1 physics step per env step) and Allegro
4 fingers (BioTac, 10 physics steps per env step). For each, the env runs ``--steps`` steps with
random actions (``action_space.sample()``, seeded) and resets when an episode ends; only ``step()``
calls are timed. The bare run then replays the same episodes on the same world: the same joint
velocity commands through ``World.command_joint_velocities`` and ``World.step(1)`` per physics
step (physics, servo set-points and the world's contact query), so the difference is what the env
adds (sensors, observations, rewards, infos, checks). Env and bare alternate episode by episode
(the machine is shared, so both see the same load); the median of ``--rounds`` rounds counts.

``ratio`` = env physics steps per second / bare physics steps per second (target >= 0.65);
``realtime_factor`` = simulated seconds per wall-clock second of the env (Wessling target >= 1);
``cpu_realtime_factor`` = the same per second of this process's CPU time, beside it: on a shared
virtual machine the wall clock also counts the time the host gives to others.
If a Wessling five-finger grip does not build yet, the Wessling pin scene stands in and the
output says so. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import FingersEnv

WESSLING5_OBJECTS = ("cup", "ball", "box", "can")  # the paper's five-finger grip is the cup


def _episodes(env: FingersEnv, steps: int, seed: int) -> list[tuple[int, list[dict]]]:
    """Random-action episodes (reset seed, actions) covering ``steps`` env steps, recorded by running them."""
    rng_seed = seed
    episodes, total = [], 0
    while total < steps:
        env.reset(seed=rng_seed)
        for i, agent in enumerate(env.finger_agents):
            env.action_space(agent).seed(rng_seed * 100 + i)
        actions = []
        while env.agents and total < steps:
            a = {agent: env.action_space(agent).sample() for agent in env.finger_agents}
            env.step(a)
            actions.append(a)
            total += 1
        episodes.append((rng_seed, actions))
        rng_seed += 1
    return episodes


def _time_env(env: FingersEnv, seed: int, actions: list[dict]) -> tuple[float, float]:
    """Wall-clock and CPU seconds of the episode's steps."""
    env.reset(seed=seed)
    elapsed = cpu = 0.0
    for a in actions:
        t, c = time.perf_counter(), time.process_time()
        env.step(a)
        elapsed += time.perf_counter() - t
        cpu += time.process_time() - c
    return elapsed, cpu


def _time_bare(env: FingersEnv, seed: int, actions: list[dict]) -> float:
    env.reset(seed=seed)
    world, n = env._world, env.physics_steps_per_step
    qdots = []
    for a in actions:
        qdot = np.zeros_like(env._qdot)
        for i, agent in enumerate(env.finger_agents):
            qdot[env._joint_index[i]] = a[agent]
        qdots.append(qdot)
    elapsed = 0.0
    for qdot in qdots:
        t = time.perf_counter()
        world.command_joint_velocities(qdot)
        for _ in range(n):
            world.step(1)
        elapsed += time.perf_counter() - t
    return elapsed


def measure(config: dict, steps: int, rounds: int, seed: int = 0) -> dict:
    """Env and bare timings, interleaved episode by episode so both see the same machine load."""
    env = FingersEnv(**config)
    episodes = _episodes(env, steps, seed)
    n_env = sum(len(a) for _, a in episodes)
    physics = n_env * env.physics_steps_per_step
    per_round = []
    for _ in range(rounds):
        t_env = t_bare = cpu_env = 0.0
        for episode_seed, actions in episodes:
            wall, cpu = _time_env(env, episode_seed, actions)
            t_env += wall
            cpu_env += cpu
            t_bare += _time_bare(env, episode_seed, actions)
        per_round.append((physics / t_env / (physics / t_bare), t_env, t_bare, cpu_env))
    env.close()
    ratio, t_env, t_bare, cpu_env = sorted(per_round)[len(per_round) // 2]  # the median round
    env_rate = n_env / t_env
    return {
        "config": config, "env_steps": n_env, "episodes": len(episodes),
        "env_steps_per_s": env_rate, "env_physics_steps_per_s": physics / t_env,
        "bare_physics_steps_per_s": physics / t_bare, "ratio": ratio,
        "realtime_factor": env_rate * env.dt_s, "cpu_realtime_factor": n_env / cpu_env * env.dt_s,
        "round_ratios": [round(r[0], 3) for r in per_round],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--wessling-steps", type=int, default=3000)
    parser.add_argument("--allegro-steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()

    wessling = None
    for obj in WESSLING5_OBJECTS:
        config = {"task": "grip", "hand": "wessling", "fingers": 5, "object": obj}
        try:
            FingersEnv(**config).reset(seed=0)
        except FingersMarlError as error:
            print(f"wessling 5-finger grip of {obj!r} does not build: {error}")
            continue
        wessling = config
        break
    note = None
    if wessling is None:
        wessling = {"task": "pin", "hand": "wessling", "fingers": 1, "object": "ball"}
        note = "no Wessling five-finger grip builds yet: measured the Wessling pin scene instead"
        print(note)
    allegro = {"task": "grip", "hand": "allegro", "fingers": 4, "object": "box"}
    try:
        FingersEnv(**allegro).reset(seed=0)
    except FingersMarlError as error:
        print(f"allegro 4-finger grip of 'box' does not build: {error}")
        allegro = {"task": "grip", "hand": "allegro", "fingers": 4, "object": "ball"}

    results = {}
    runs = (("wessling5", wessling, args.wessling_steps), ("allegro4", allegro, args.allegro_steps))
    for key, config, steps in runs:
        r = measure(config, steps, args.rounds)
        results[key] = r
        print(f"{key}: {config}: env {r['env_steps_per_s']:.0f} steps/s ({r['env_physics_steps_per_s']:.0f} "
              f"physics steps/s) vs bare {r['bare_physics_steps_per_s']:.0f} physics steps/s: ratio "
              f"{r['ratio']:.2f} (rounds {r['round_ratios']}), realtime factor {r['realtime_factor']:.2f} "
              f"(by CPU time {r['cpu_realtime_factor']:.2f}; {r['episodes']} episodes)")
    out = {
        "wessling5_ratio": round(results["wessling5"]["ratio"], 3),
        "wessling5_realtime_factor": round(results["wessling5"]["realtime_factor"], 3),
        "wessling5_cpu_realtime_factor": round(results["wessling5"]["cpu_realtime_factor"], 3),
        "allegro4_ratio": round(results["allegro4"]["ratio"], 3),
        "allegro4_realtime_factor": round(results["allegro4"]["realtime_factor"], 3),
        "wessling5_scene": wessling, "allegro4_scene": allegro,
    }
    if note:
        out["note"] = note
    print(json.dumps(out))


if __name__ == "__main__":
    main()
