"""A learned finger policy shared by every finger against the paper's hand-set law, on the same
disturbed trials, and what training costs (issue 21).

1. One core: env steps per second of the training env under random actions, and its reset time
   (a restored scene with mass and friction drawn anew).
2. Training: ``examples/train_shared_policy.py`` (SB3 PPO through SuperSuit, one process per
   ``--workers``), on the training objects (ball, box); its env steps per second, vectorised.
3. Evaluation: the learned policy (deterministic, each finger on its own observation) and the law
   (``evaluation.stabilize.run_trial``, controller ``slip``) on the same trials, the stabilisation
   sweep's ``TrialSpec`` (grip, Allegro, 2 fingers, a human push, a 1.3 x start, 3 s, seeds
   ``0..--seeds-1``), on the box and on the can and cup neither trained on. Hold rate = trials
   without a drop; margin = each finger's mean normal force over the last 0.5 s over the least that
   holds (the sweep's ``safety_margin``), median over fingers and trials.

The law's slip predictor is trained here on synthetic trials, as the stabilisation tests do, unless
``--predictor`` names a model ``fingers-marl train`` wrote. Timings are wall clock on a shared
machine (``load_average`` beside them). The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import fingers_marl
from fingers_marl.agents.predictors import load_predictor, train_slip_predictor
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.stabilize import TrialSpec, run_trial

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from train_shared_policy import SCENE, env_config, train  # noqa: E402

EVAL_OBJECTS = ("box", "can", "cup")
TRIAL_S = 3.0
SETTLE_WINDOW_S = 0.5  # the sweep's TrialSpec default


def one_core(steps: int, resets: int) -> dict[str, float]:
    """Env steps per second under random actions, and reset times, on one env in this process."""
    env = fingers_marl.parallel_env(**env_config("box"))
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    step_s, reset_s = [], []
    for k in range(resets):
        start = time.perf_counter()
        env.reset(seed=k + 1)
        reset_s.append(time.perf_counter() - start)
    done = 0
    while done < steps:
        if not env.agents:
            env.reset(seed=done)
        actions = {a: rng.uniform(-1.0, 1.0, env.action_space(a).shape) for a in env.agents}
        start = time.perf_counter()
        env.step(actions)
        step_s.append(time.perf_counter() - start)
        done += 1
    env.close()
    return {"env_steps_per_s_one_core": steps / sum(step_s), "reset_s_median": float(np.median(reset_s)),
            "step_s_median": float(np.median(step_s))}


def learned_trial(model, object_name: str, seed: int) -> tuple[bool, list[float]]:
    """One trial of the learned policy: success and each finger's settled margin."""
    env = fingers_marl.parallel_env(**env_config(object_name, train=False))
    observations, infos = env.reset(seed=seed)
    agents = env.finger_agents
    least = infos[agents[0]]["least_holding_force_n"]
    forces, dropped = [], False
    for _ in range(int(round(TRIAL_S / env.dt_s))):
        actions = {a: model.predict(observations[a], deterministic=True)[0] for a in agents}
        observations, _, terminations, _, infos = env.step(actions)
        forces.append([infos[a]["mean_normal_force_n"] for a in agents])
        if any(terminations.values()):
            dropped = True
            break
        if not env.agents:
            break
    window = max(1, int(round(SETTLE_WINDOW_S / env.dt_s)))
    env.close()
    return not dropped, (np.mean(forces[-window:], axis=0) / least).tolist()


def law_trial(predictors, object_name: str, seed: int) -> tuple[bool, list[float]]:
    row = run_trial(TrialSpec(SCENE["task"], SCENE["hand"], SCENE["fingers"], object_name, SCENE["human"],
                              seed=seed, controller="slip", seconds=TRIAL_S, settle_window_s=SETTLE_WINDOW_S,
                              initial_force_ratio=SCENE["grasp"].initial_force_ratio,
                              min_initial_force_n=SCENE["grasp"].min_initial_force_n), predictors)
    return row["success"], row["safety_margin"]


def evaluate(trial, seeds: int) -> dict[str, dict[str, float]]:
    out, held, margins = {}, [], []
    for obj in EVAL_OBJECTS:
        results = [trial(obj, seed) for seed in range(seeds)]
        ok = [r[0] for r in results]
        m = [x for r in results for x in r[1]]
        held += ok
        margins += m
        out[obj] = {"hold_rate": float(np.mean(ok)), "margin_median": float(np.median(m))}
    out["all"] = {"hold_rate": float(np.mean(held)), "margin_median": float(np.median(margins))}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-steps", type=int, default=20000, help="training steps of the multi-agent env")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seeds", type=int, default=5, help="evaluation trials per object")
    parser.add_argument("--speed-steps", type=int, default=600)
    parser.add_argument("--predictor", type=Path, help="the law's slip predictor (a BioTac model)")
    args = parser.parse_args()
    if min(args.env_steps, args.workers, args.seeds, args.speed_steps) < 1:
        parser.error("--env-steps, --workers, --seeds and --speed-steps must be >= 1")
    speed = one_core(args.speed_steps, resets=20)
    print("one core", speed, file=sys.stderr, flush=True)
    model, figures = train(args.env_steps, args.workers)
    print("trained", figures, file=sys.stderr, flush=True)
    if args.predictor:
        predictors = {"biotac": load_predictor(args.predictor)}
    else:
        rng = np.random.default_rng(9)
        trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
        predictors = {"biotac": train_slip_predictor(trials, "biotac",
                                                     classifier_params={"n_estimators": 10})}
    learned = evaluate(lambda obj, seed: learned_trial(model, obj, seed), args.seeds)
    law = evaluate(lambda obj, seed: law_trial(predictors, obj, seed), args.seeds)
    report = {
        "hold_rate_learned": learned["all"]["hold_rate"], "hold_rate_law": law["all"]["hold_rate"],
        "margin_median_learned": learned["all"]["margin_median"],
        "margin_median_law": law["all"]["margin_median"],
        "by_object": {"learned": learned, "law": law},
        "train_env_steps_per_s": figures["train_env_steps_per_s"],
        "env_steps_per_s_one_core": speed["env_steps_per_s_one_core"],
        "train_speedup": figures["train_env_steps_per_s"] / speed["env_steps_per_s_one_core"],
        "reset_s_median": speed["reset_s_median"],
        "reset_in_env_steps": speed["reset_s_median"] / speed["step_s_median"],
        "train_env_steps": figures["train_env_steps"], "workers": args.workers, "seeds": args.seeds,
        "predictor": str(args.predictor) if args.predictor else "synthetic",
        "load_average": os.getloadavg()[0],
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
