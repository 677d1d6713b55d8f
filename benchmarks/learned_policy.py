"""A learned finger policy shared by every finger against the paper's hand-set law, on the same
disturbed trials, and what training costs (issue 21).

The learned policy is the residual one of ``examples/train_shared_policy.py``: the law's action plus
a learned, bounded correction, starting as the law (``fingers_marl.learning.residual``).

1. One core: env steps per second of the training env (the residual env, correction zero: the law
   runs in it) stepped in this process, and its reset time (a restored scene, mass and friction
   drawn anew).
2. Training speed: the same trainer (same ``--envs`` envs, PPO settings and seed, so the same policies and
   the same drops and resets along the way) for ``--speed-train-steps`` all in this process, then on
   ``--workers`` processes, ``--speed-rounds`` times in turn (one, many, one, many, ...), so that a
   change in the machine's load meets both sides; each run reports env steps per second of
   collection alone and of training (collection plus PPO's update, which runs in the main process
   while the workers wait) after the first reset. The speedups are the median over the rounds of
   each round's ratio (every round's ratio beside, ``train_speedup_rounds``, and the cores each
   run used, ``cores_used_rounds``: one process and the workers, CPU over wall seconds, so that a
   round another job shared shows). Why after the first reset: it builds every env's scene in the
   one-process run, while the workers, forked from this process, can take the worlds that run
   parked (16 envs, session 14: 7.1 s against 0.75 s of first reset and updates), so a whole-run
   ratio (``train_speedup_whole_run``, beside) credits the workers with builds they skipped. Then
   the training proper, ``--env-steps`` on ``--workers`` processes with PPO's seed ``--train-seed``
   (its own rates reported beside).
3. Evaluation: the learned policy (each finger on its own observation, the exported network in
   numpy) and the law (controller ``slip``) through the same ``evaluation.stabilize.run_trial``
   on the same trials: the stabilisation sweep's ``TrialSpec`` (grip, Allegro, 2 fingers, a human
   push, a 1.3 x start, 3 s, seeds ``0..--seeds-1``) on the box and on the can and cup neither
   trained on. Hold rate = trials without a drop; margin = the sweep's ``safety_margin`` (each
   finger's settled force over the least that holds the weight and the push), median over fingers
   and trials.

The law's slip predictor is trained here on synthetic trials, as the stabilisation tests do, unless
``--predictor`` names a model ``fingers-marl train`` wrote; the learned policy's law uses the same.
Timings are wall clock on a shared machine (``load_average`` at the end and ``load_average_speed``
before and after the speed rounds, beside them). The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fingers_marl.agents.predictors import load_predictor, train_slip_predictor
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.stabilize import TrialSpec, run_trial
from fingers_marl.learning import (
    PolicyWeights,
    ResidualEnv,
    ResidualFinger,
    policy_from_sb3,
    residual_fingers,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from train_shared_policy import SCENE, TRAIN_ENVS, env_config, train  # noqa: E402

EVAL_OBJECTS = ("box", "can", "cup")
TRIAL_S = 3.0
SETTLE_WINDOW_S = 0.5  # the sweep's TrialSpec default


def one_core(predictor_path: Path, steps: int, resets: int) -> dict[str, float]:
    """Env steps per second of the training env under a zero correction, and its reset times."""
    env = ResidualEnv(predictor_path, **env_config("box"))
    env.reset(seed=0)
    reset_s, step_s = [], []
    for k in range(resets):
        start = time.perf_counter()
        env.reset(seed=k + 1)
        reset_s.append(time.perf_counter() - start)
    zero = np.zeros(env.action_space(env.possible_agents[0]).shape)
    for done in range(steps):
        if not env.agents:
            env.reset(seed=resets + done)
        start = time.perf_counter()
        env.step({a: zero for a in env.agents})
        step_s.append(time.perf_counter() - start)
    env.close()
    return {"env_steps_per_s_one_core": steps / sum(step_s), "reset_s_median": float(np.median(reset_s)),
            "step_s_median": float(np.median(step_s))}


def speed_rounds(args: argparse.Namespace, predictor_path: Path) -> tuple[list[dict], list[dict]]:
    """The trainer's figures in one process and on ``args.workers``, ``args.speed_rounds`` times in turn."""
    single, multi = [], []
    for round_ in range(args.speed_rounds):
        single.append(train(args.speed_train_steps, 1, predictor_path, envs=args.envs)[1])  # this process
        print(f"round {round_}: trained on one core", single[-1], file=sys.stderr, flush=True)
        multi.append(train(args.speed_train_steps, args.workers, predictor_path, envs=args.envs)[1])
        print(f"round {round_}: trained on {args.workers} processes", multi[-1], file=sys.stderr, flush=True)
    return single, multi


def _ratios(multi: list[dict], single: list[dict], key: str) -> list[float]:
    return [m[key] / s[key] for m, s in zip(multi, single, strict=True)]


def _median_ratio(multi: list[dict], single: list[dict], key: str) -> float:
    return float(np.median(_ratios(multi, single, key)))


def _median(runs: list[dict], key: str) -> float:
    return float(np.median([run[key] for run in runs]))


def _spec(object_name: str, seed: int) -> TrialSpec:
    return TrialSpec(SCENE["task"], SCENE["hand"], SCENE["fingers"], object_name, SCENE["human"], seed=seed,
                     controller="slip", seconds=TRIAL_S, settle_window_s=SETTLE_WINDOW_S,
                     initial_force_ratio=SCENE["grasp"].initial_force_ratio,
                     min_initial_force_n=SCENE["grasp"].min_initial_force_n)


def evaluate(predictor, policy: PolicyWeights | None, seeds: int) -> dict[str, dict[str, float]]:
    """Hold rate and margin median per object and over all, of the law (``policy`` None) or the
    learned residual policy, on the same trials."""
    def make_agents(env):
        return {agent: ResidualFinger(r, policy) for agent, r in residual_fingers(env, predictor).items()}

    out, held, margins = {}, [], []
    for obj in EVAL_OBJECTS:
        rows = [run_trial(_spec(obj, seed), {"biotac": predictor},
                          make_agents=None if policy is None else make_agents) for seed in range(seeds)]
        ok = [row["success"] for row in rows]
        m = [x for row in rows for x in row["safety_margin"]]
        held += ok
        margins += m
        out[obj] = {"hold_rate": float(np.mean(ok)), "margin_median": float(np.median(m))}
    out["all"] = {"hold_rate": float(np.mean(held)), "margin_median": float(np.median(margins))}
    return out


def _predictor_file(given: Path | None, folder: Path) -> Path:
    """The law's predictor file: ``given``, or one trained here on synthetic trials."""
    if given:
        return given
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    predictor = train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 10})
    return predictor.save(folder / "biotac.model")


def _parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-steps", type=int, default=100000, help="training steps of the multi-agent env")
    parser.add_argument("--speed-train-steps", type=int, default=16384,
                        help="env steps of each training run that measures the speedup")
    parser.add_argument("--speed-rounds", type=int, default=3,
                        help="rounds of the speed runs (one process, then the workers), in turn")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--envs", type=int, default=TRAIN_ENVS, help="training envs, as the example's --envs")
    parser.add_argument("--seeds", type=int, default=5, help="evaluation trials per object")
    parser.add_argument("--train-seed", type=int, default=0,
                        help="PPO's seed for the training proper (another seed: another policy)")
    parser.add_argument("--speed-steps", type=int, default=600)
    parser.add_argument("--predictor", type=Path, help="the law's slip predictor (a BioTac model)")
    parser.add_argument("--out", type=Path, help="write the trained policy here (.npz)")
    args = parser.parse_args()
    if args.train_seed < 0:
        parser.error(f"--train-seed={args.train_seed} is not allowed; it must be >= 0")
    for flag in ("env_steps", "speed_train_steps", "speed_rounds", "workers", "envs", "seeds", "speed_steps"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')}={getattr(args, flag)} is not allowed; it must be >= 1")
    return args


def main() -> None:
    args = _parse()
    with tempfile.TemporaryDirectory() as folder:
        predictor_path = _predictor_file(args.predictor, Path(folder))
        predictor = load_predictor(predictor_path, sensor="biotac")
        speed = one_core(predictor_path, args.speed_steps, resets=20)
        print("one core", speed, file=sys.stderr, flush=True)
        load_before_speed = os.getloadavg()[0]
        single, multi = speed_rounds(args, predictor_path)
        load_after_speed = os.getloadavg()[0]
        model, figures = train(args.env_steps, args.workers, predictor_path, envs=args.envs,
                               seed=args.train_seed)
        print("trained", figures, file=sys.stderr, flush=True)
    policy = policy_from_sb3(model)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        policy.save(args.out)
    learned = evaluate(predictor, policy, args.seeds)
    law = evaluate(predictor, None, args.seeds)
    report = {
        "hold_rate_learned": learned["all"]["hold_rate"], "hold_rate_law": law["all"]["hold_rate"],
        "margin_median_learned": learned["all"]["margin_median"],
        "margin_median_law": law["all"]["margin_median"],
        "by_object": {"learned": learned, "law": law},
        "train_env_steps_per_s": _median(multi, "train_env_steps_per_s"),
        "collect_env_steps_per_s": _median(multi, "collect_env_steps_per_s"),
        "train_env_steps_per_s_one_core": _median(single, "train_env_steps_per_s"),
        "collect_env_steps_per_s_one_core": _median(single, "collect_env_steps_per_s"),
        "env_steps_per_s_one_core": speed["env_steps_per_s_one_core"],
        "train_speedup": _median_ratio(multi, single, "steady_env_steps_per_s"),
        "train_speedup_rounds": _ratios(multi, single, "steady_env_steps_per_s"),
        "cores_used_rounds": [[s["cores_used"], m["cores_used"]] for s, m in zip(single, multi, strict=True)],
        "train_speedup_whole_run": _median_ratio(multi, single, "train_env_steps_per_s"),
        "start_s": [single[0]["start_s"], multi[0]["start_s"]],
        "collect_speedup": _median_ratio(multi, single, "collect_env_steps_per_s"),
        "update_fraction": float(np.median([m["update_s"] / (m["train_s"] - m["start_s"]) for m in multi])),
        "training_env_steps_per_s": figures["train_env_steps_per_s"],
        "training_update_fraction": figures["update_s"] / (figures["train_s"] - figures["start_s"]),
        "train_s": figures["train_s"],
        "reset_s_median": speed["reset_s_median"],
        "reset_in_env_steps": speed["reset_s_median"] / speed["step_s_median"],
        "train_env_steps": figures["train_env_steps"], "workers": args.workers, "train_envs": args.envs,
        "seeds": args.seeds, "train_seed": args.train_seed,
        "load_average_speed": [load_before_speed, load_after_speed],
        "predictor": str(args.predictor) if args.predictor else "synthetic",
        "load_average": os.getloadavg()[0],
    }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
