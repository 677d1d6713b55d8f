"""Train one policy shared by every finger, each finger acting on its own sensor and joints only,
with Stable-Baselines3's PPO through SuperSuit (the optional extra ``learn``)::

    pip install -e ".[learn]"
    python examples/train_shared_policy.py --env-steps 20000 --workers 2 --out runs/learn/shared_ppo.zip

Decentralised execution: SuperSuit turns each finger agent into one entry of a vector env, so the
one policy sees one finger's observation at a time, never another finger's nor the simulator's
state. The env is in its learning form: ``normalize=True`` (every finger the same [-1, 1] spaces),
scripted humans part of the environment, 100 decisions per second on every hand, mass and friction
randomised on the saved scene (no rebuild per reset), and the reward that pays for holding. It
trains on the paper's training objects (ball and box); the can and the cup stay for evaluation
(``benchmarks/learned_policy.py``).
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path
from typing import Any

import fingers_marl
from fingers_marl.scenes.builders import GraspSettings

#: the disturbed grip the learned policy and the law are compared on (the stabilisation trials':
#: evaluation.stabilize.TrialSpec, a light 1.3 x start and a human push)
SCENE = {"task": "grip", "hand": "allegro", "fingers": 2, "human": "push",
         "grasp": GraspSettings(initial_force_ratio=1.3, min_initial_force_n=1.0)}
TRAIN_OBJECTS = ("ball", "box")
#: 3 s episodes at 100 decisions per second, as the stabilisation trials run
EPISODE_STEPS = 300
CONTROL_RATE_HZ = 100
#: domain randomisation while training (relative half-ranges; assumption: the spread of the
#: objects' tabled masses and the skins' frictions that one policy should cover)
RANDOMIZE = {"randomize_object_mass": 0.2, "randomize_friction": 0.2}
#: the initial exploration noise, log of the std in [-1, 1] action units: on this light grasp a still
#: hand holds until the push (60..300 steps) while noise of std 1 (SB3's default) drops the object
#: in 6 steps and of std 0.1 in 6..27 (measured, seeds 1..15), so exploration starts small
LOG_STD_INIT = -2.0


def env_config(object_name: str, *, train: bool = True) -> dict[str, Any]:
    """The env's keywords for one object: the learning form, randomised when training."""
    config = {**SCENE, "object": object_name, "normalize": True, "control_rate_hz": CONTROL_RATE_HZ,
              "max_cycles": EPISODE_STEPS}
    return {**config, **RANDOMIZE} if train else config


def _finger_vec_env(object_name: str):
    """One env's finger agents as a vector env (SuperSuit; needs every agent's spaces the same)."""
    import supersuit

    return supersuit.pettingzoo_env_to_vec_env_v1(fingers_marl.parallel_env(**env_config(object_name)))


def make_vec_env(objects: tuple[str, ...], envs_per_object: int, workers: int):
    """Every object's envs concatenated into one SB3 vector env, spread over ``workers`` processes."""
    from supersuit.vector import MakeCPUAsyncConstructor
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededVecEnv(SB3VecEnvWrapper):
        """SuperSuit's SB3 wrapper whose seed reaches the next reset (its process pool has no seed())."""

        _next_seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._next_seed = seed
            return [seed]

        def reset(self, seed: int | None = None, options: dict | None = None):
            seed, self._next_seed = (self._next_seed if seed is None else seed), None
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
            return observations

    fns = [functools.partial(_finger_vec_env, obj) for obj in objects for _ in range(envs_per_object)]
    probe = fingers_marl.parallel_env(**env_config(objects[0]))
    agent = probe.possible_agents[0]
    vec = MakeCPUAsyncConstructor(workers)(fns, probe.observation_space(agent), probe.action_space(agent))
    return SeededVecEnv(vec)


def train(env_steps: int, workers: int, envs_per_object: int = 1,
          seed: int = 0) -> tuple[Any, dict[str, float]]:
    """PPO on the shared policy; returns the model and the run's figures (env steps are steps of the
    multi-agent env: each is one sample per finger)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # one thread per process: the cores go to the env workers
    vec = make_vec_env(TRAIN_OBJECTS, envs_per_object, workers)
    fingers = SCENE["fingers"]
    envs = len(TRAIN_OBJECTS) * envs_per_object
    n_steps = 256  # per vector entry between updates
    try:
        model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=256, learning_rate=3e-4, gamma=0.99,
                    policy_kwargs={"log_std_init": LOG_STD_INIT}, seed=seed, verbose=0, device="cpu")
        start = time.perf_counter()
        model.learn(total_timesteps=env_steps * fingers)
        seconds = time.perf_counter() - start
    finally:
        vec.close()
    done = model.num_timesteps / fingers
    return model, {"train_env_steps": done, "train_s": seconds, "train_env_steps_per_s": done / seconds,
                   "train_envs": envs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-steps", type=int, default=20000, help="steps of the multi-agent env")
    parser.add_argument("--workers", type=int, default=2, help="env processes (one per core)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/learn/shared_ppo.zip"))
    args = parser.parse_args()
    if args.env_steps < 1 or args.workers < 1:
        parser.error("--env-steps and --workers must be >= 1")
    model, figures = train(args.env_steps, args.workers, seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print({**figures, "model": str(args.out)})


if __name__ == "__main__":
    main()
