"""Digests of the env's trajectories for fixed seeds and actions: behaviour under a refactor.

Each case builds an env through the public API, resets it with a fixed seed, steps it with seeded
random actions (finger agents only: scripted humans act) and hashes, step by step, the observations,
rewards, terminations, truncations and the infos' ground-truth fields. A second episode of the same
env (a restored scene) and a second env after the first closed (a parked scene) are hashed too.
The data collection is hashed too: one quick-protocol trial per hand (counts, labels, true slip,
fingertip positions). Run it on two commits on one machine: equal digests mean bit-for-bit equal
trajectories.

``--write FILE`` stores the digests; ``--compare FILE`` prints which cases differ. The last line is JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import fingers_marl

#: (name, env keywords, steps): every task, both sensors, humans of both kinds, grounding; the cases
#: with a human hand run past its first events (none starts before 0.2 s; a push by 1 s)
CASES = [
    ("pin_allegro_box", {"task": "pin", "hand": "allegro", "fingers": 1, "object": "box"}, 40),
    ("grip_allegro3_ball_push", {"task": "grip", "hand": "allegro", "fingers": 3, "object": "ball",
                                 "human": "push"}, 100),
    ("grip_allegro2_cup_grounded", {"task": "grip", "hand": "allegro", "fingers": 2, "object": "cup",
                                    "ground_observations": True}, 30),
    ("grip_wessling2_can_random", {"task": "grip", "hand": "wessling", "fingers": 2, "object": "can",
                                   "human": "random"}, 400),
    ("pin_wessling_cup_tap", {"task": "pin", "hand": "wessling", "fingers": 1, "object": "cup",
                              "human": "tap"}, 400),
    ("joint_hold_pa10_box_tap", {"task": "joint_hold", "hand": "pa10", "fingers": 1, "object": "box",
                                 "human": "tap"}, 100),
]

#: the infos' fields hashed (those of every version since the digests began)
INFO_KEYS = ("time_s", "in_contact", "slip_fraction", "slip_speed_mps", "normal_force_n",
             "tangential_force_n", "mean_normal_force_n", "least_holding_force_n", "object_position_m",
             "object_displacement_m", "dropped", "applied_force_n", "applied_wrench")


def _update(h, observations: dict, *rest: dict) -> None:
    for agent in sorted(observations):
        h.update(agent.encode())
        h.update(np.ascontiguousarray(observations[agent], dtype=np.float32).tobytes())
    for part in rest:
        for agent in sorted(part):
            value = part[agent]
            if isinstance(value, dict):
                value = {k: value[k] for k in INFO_KEYS if k in value}
            h.update(json.dumps([agent, value], sort_keys=True, default=float).encode())


def _episode(env, seed: int, steps: int) -> str:
    h = hashlib.sha256()
    observations, infos = env.reset(seed=seed)
    _update(h, observations, infos)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        if not env.agents:
            break
        actions = {}
        for agent in env.possible_agents:
            if agent in env.agents and not agent.startswith("human"):
                space = env.action_space(agent)
                actions[agent] = (rng.uniform(space.low, space.high) * 0.2).astype(np.float32)
        _update(h, *env.step(actions))
    return h.hexdigest()[:16]


def collection_digests() -> dict[str, dict[str, str]]:
    from fingers_marl.evaluation.collection import CollectionProtocol, run_trial, trial_plans

    out = {}
    protocol = CollectionProtocol().quick()
    for hand in ("allegro", "wessling"):
        h = hashlib.sha256()
        for trial in run_trial(trial_plans(hand, protocol, seed=0)[0], protocol):
            for part in (trial.counts, trial.baseline_counts, trial.labels, trial.true_slip,
                         trial.fingertip_pos_m):
                h.update(np.ascontiguousarray(part).tobytes())
        out[f"collect_{hand}"] = {"trial0": h.hexdigest()[:16]}
        print(f"collect_{hand}", out[f"collect_{hand}"], file=sys.stderr, flush=True)
    return out


def digests() -> dict[str, dict[str, str]]:
    out = collection_digests()
    for name, keywords, steps in CASES:
        env = fingers_marl.parallel_env(**keywords)
        first = _episode(env, 0, steps)
        again = _episode(env, 1, steps)
        env.close()
        env = fingers_marl.parallel_env(**keywords)
        parked = _episode(env, 0, steps)
        env.close()
        out[name] = {"seed0": first, "seed1_restored": again, "seed0_parked": parked}
        print(name, out[name], file=sys.stderr, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="store the digests in this JSON file")
    parser.add_argument("--compare", type=Path, help="compare with digests stored by --write")
    args = parser.parse_args()
    result = digests()
    report: dict = {"cases": len(result), "digests": result}
    if args.write:
        args.write.write_text(json.dumps(result, indent=1, sort_keys=True))
    if args.compare:
        stored = json.loads(args.compare.read_text())
        report["differ"] = sorted(f"{case}/{k}" for case, d in result.items() for k, v in d.items()
                                  if stored.get(case, {}).get(k) != v)
        report["equal"] = not report["differ"]
    print(json.dumps(report))


if __name__ == "__main__":
    main()
