"""Train one residual policy shared by every finger, each finger acting on its own sensor and joints
only, with Stable-Baselines3's PPO through SuperSuit (the optional extra ``learn``)::

    pip install -e ".[learn]"
    python examples/train_shared_policy.py --predictor models/biotac.model --env-steps 100000 \\
        --workers 2 --out runs/learn/residual_policy.npz

What it learns: a residual policy (``fingers_marl.learning.residual``). Each finger runs the paper's
slip-predictive law (on the finger's own predictor, ``--predictor``, a ``fingers-marl train``
model), and the policy adds a learned correction to the law's tip speed along the contact normal, at
most ``MAX_CORRECTION_MPS`` (the law's own cap, 2 mm/s) either way; the finger's own kinematics turn
the sum into joint velocities. The network's output layer starts at zero, so before training the
policy is the law exactly; PPO then fine-tunes the correction on the residual env's reward, which
pays for holding and for a margin in the human band against the weight and the push, and charges a
margin above it (``LoadMarginReward``). It is not a policy learned from scratch: from scratch, PPO
learned to drop the object (docs/results.md, "Learned shared policy").

Decentralised execution: SuperSuit turns each finger agent into one entry of a vector env, so the
one policy sees one finger's features at a time (its own grounded frame, joints and law state),
never another finger's nor the simulator's state. The env inside is the raw env with scripted
humans, 100 decisions per second, mass and friction randomised on the saved scene (no rebuild per
reset). It trains on the paper's training objects (ball and box); the can and the cup stay for
evaluation (``benchmarks/learned_policy.py``).

Speed: ``--workers`` processes step ``--envs`` envs between them; torch runs one thread per
process. PPO's update runs in this process while the workers wait, so the run reports the env
steps per second of collection, of training after the first reset (collection plus update:
``steady_env_steps_per_s``) and of the whole run apart, and the first reset's seconds
(``start_s``: it builds every env's scene, or takes one a closed env of this process parked). The trained
network is written as arrays (``.npz``, no pickles; ``fingers_marl.learning.policy``).
"""

from __future__ import annotations

import argparse
import functools
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.learning import ResidualEnv, policy_from_sb3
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
#: the initial exploration noise, log of the std of the correction in [-1, 1] units: std 0.22 of
#: MAX_CORRECTION_MPS, a tip speed jitter of 0.45 mm/s along the normal, a quarter of the law's cap
#: (assumption; noise of std 0.1 of the joints' full speed limits dropped the light grasp in 6..27
#: steps, seeds 1..15)
LOG_STD_INIT = -1.5


#: envs the example trains on (``--envs``), spread over the workers
TRAIN_ENVS = 16
#: samples (finger steps) per PPO rollout, whatever the envs: ``n_steps`` per vector entry is this
#: over the entries (4 envs of 2 fingers: 512 steps each), so the envs count changes how many
#: episodes run side by side, not how much PPO sees between updates
ROLLOUT_SAMPLES = 4096
#: PPO's update (assumptions, chosen for speed on 2 cores and for fine-tuning): 4 passes over each
#: rollout in minibatches of 1,024 (the update costs per minibatch, nearly not per sample, so few
#: large ones keep the workers' idle time short), a small learning rate, and an early stop of an
#: update whose policy moved more than a KL of 0.02 from the one that collected (the start is the
#: law, which holds; a large first step on a critic still learning would throw that away)
PPO_SETTINGS = {"batch_size": 1024, "n_epochs": 4, "learning_rate": 1e-4, "gamma": 0.99, "target_kl": 0.02}


def env_config(object_name: str, *, train: bool = True) -> dict[str, Any]:
    """The raw env's keywords for one object, randomised when training."""
    config = {**SCENE, "object": object_name, "control_rate_hz": CONTROL_RATE_HZ, "max_cycles": EPISODE_STEPS}
    return {**config, **RANDOMIZE} if train else config


def _without_infos(env):
    """``env`` with every finger's infos left empty, so that nothing the trainer does not read crosses
    from a worker to this process. SuperSuit's process pool pickles each finger's infos (the residual
    env's 21 keys) in the worker, and unpickles and deep-copies them here on every vector step while
    the workers wait (docs/results.md, "Learned shared policy"). PPO needs none of them: SuperSuit
    adds the terminal observation itself and ``SeededVecEnv`` marks the truncations."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class WithoutInfos(BaseParallelWrapper):
        def reset(self, seed: int | None = None, options: dict | None = None):
            observations, infos = self.env.reset(seed=seed, options=options)
            return observations, {agent: {} for agent in infos}

        def step(self, actions):
            observations, rewards, terminations, truncations, infos = self.env.step(actions)
            return observations, rewards, terminations, truncations, {agent: {} for agent in infos}

    return WithoutInfos(env)


def _finger_vec_env(object_name: str, predictor_path: Path):
    """One residual env's finger agents as a vector env (SuperSuit), its infos left in the worker."""
    import supersuit

    env = ResidualEnv(predictor_path, **env_config(object_name))
    return supersuit.pettingzoo_env_to_vec_env_v1(_without_infos(env))


def make_vec_env(predictor_path: Path, envs: int, workers: int):
    """``envs`` envs, the training objects in turn, spread over ``workers`` processes (1: all in this
    one), as one SB3 vector env; its rewards scaled by a running estimate of the returns' spread
    (SB3's ``VecNormalize``, observations untouched) so the critic starts near its targets."""
    from stable_baselines3.common.vec_env import VecNormalize
    from supersuit.vector import MakeCPUAsyncConstructor
    from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

    class SeededVecEnv(SB3VecEnvWrapper):
        """SuperSuit's SB3 wrapper whose seed reaches the next reset (its process pool has no seed()),
        and whose episodes cut at ``max_cycles`` say so (SB3's ``TimeLimit.truncated``): PPO then
        bootstraps their last value instead of taking the cut for an end (the features carry no
        clock, so a critic cannot tell a step before the cut from any other held step)."""

        _next_seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._next_seed = seed
            return [seed]

        def reset(self, seed: int | None = None, options: dict | None = None):
            seed, self._next_seed = (self._next_seed if seed is None else seed), None
            observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
            return observations

        def step_wait(self):
            observations, rewards, terminations, truncations, infos = self.venv.step_wait()
            ended, cut = np.asarray(terminations, dtype=bool), np.asarray(truncations, dtype=bool)
            for info, timed_out in zip(infos, cut & ~ended, strict=True):
                if timed_out:
                    info["TimeLimit.truncated"] = True
            return observations, rewards, ended | cut, infos

    fns = [functools.partial(_finger_vec_env, TRAIN_OBJECTS[k % len(TRAIN_OBJECTS)], predictor_path)
           for k in range(envs)]
    probe = ResidualEnv(predictor_path, **env_config(TRAIN_OBJECTS[0]))
    agent = probe.possible_agents[0]
    vec = MakeCPUAsyncConstructor(workers)(fns, probe.observation_space(agent), probe.action_space(agent))
    return VecNormalize(SeededVecEnv(vec), norm_obs=False, norm_reward=True, gamma=PPO_SETTINGS["gamma"])


def _phase_clock():
    """An SB3 callback that notes when training starts (after the first reset, which builds the
    scenes or takes parked ones) and adds up the seconds spent collecting rollouts."""
    from stable_baselines3.common.callbacks import BaseCallback

    class PhaseClock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.collect_s = 0.0
            self.training_start = 0.0
            self._start = 0.0

        def _on_training_start(self) -> None:
            self.training_start = time.perf_counter()

        def _on_rollout_start(self) -> None:
            self._start = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect_s += time.perf_counter() - self._start

        def _on_step(self) -> bool:
            return True

    return PhaseClock()


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (the workers, once closed)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def train(env_steps: int, workers: int, predictor_path: Path, *, envs: int = TRAIN_ENVS,
          seed: int = 0) -> tuple[Any, dict[str, float]]:
    """PPO on the shared residual policy, starting as the law (zero output layer); returns the model
    and the run's figures (env steps are steps of the multi-agent env: one sample per finger;
    ``cores_used``: CPU seconds of this process and its workers over wall seconds, from building the
    envs to closing them, so a run that shared the machine with other work shows it)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # one thread per process: the cores go to the env workers
    cpu_start, wall_start = _cpu_s(), time.perf_counter()
    vec = make_vec_env(predictor_path, envs, workers)
    fingers = SCENE["fingers"]
    clock = _phase_clock()
    try:
        n_steps = max(1, ROLLOUT_SAMPLES // vec.num_envs)  # vec.num_envs: envs x fingers entries
        model = PPO("MlpPolicy", vec, n_steps=n_steps, **PPO_SETTINGS,
                    policy_kwargs={"log_std_init": LOG_STD_INIT}, seed=seed, verbose=0, device="cpu")
        with torch.no_grad():  # the correction starts at zero: the policy starts as the law
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
        start = time.perf_counter()
        model.learn(total_timesteps=env_steps * fingers, callback=clock)
        seconds = time.perf_counter() - start
    finally:
        vec.close()
    cores_used = (_cpu_s() - cpu_start) / (time.perf_counter() - wall_start)
    done = model.num_timesteps / fingers
    start_s = clock.training_start - start
    return model, {"train_env_steps": done, "train_s": seconds, "train_env_steps_per_s": done / seconds,
                   "start_s": start_s, "steady_env_steps_per_s": done / (seconds - start_s),
                   "collect_s": clock.collect_s, "collect_env_steps_per_s": done / clock.collect_s,
                   "update_s": seconds - start_s - clock.collect_s, "workers": workers,
                   "train_envs": envs, "cores_used": cores_used}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--predictor", type=Path, required=True,
                        help="the law's BioTac slip predictor (a `fingers-marl train` model file)")
    parser.add_argument("--env-steps", type=int, default=100000, help="steps of the multi-agent env")
    parser.add_argument("--workers", type=int, default=2, help="env processes (one per core)")
    parser.add_argument("--envs", type=int, default=TRAIN_ENVS, help="envs, spread over the workers")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/learn/residual_policy.npz"))
    args = parser.parse_args()
    for flag in ("env_steps", "workers", "envs"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')}={getattr(args, flag)} is not allowed; it must be >= 1")
    if not args.predictor.is_file():
        parser.error(f"--predictor={str(args.predictor)!r} is not a file; `fingers-marl train` writes one")
    model, figures = train(args.env_steps, args.workers, args.predictor, envs=args.envs,
                           seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    policy_from_sb3(model).save(args.out)
    print({**figures, "policy": str(args.out)})


if __name__ == "__main__":
    main()
