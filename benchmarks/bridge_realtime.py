"""The simulated Wessling hand served over the bridge, its five fingers driven from another process.

The hand server (`fingers_marl.bridge.serve_hand` on the Wessling 5-finger cup grip, BioTac SP at
1 kHz) runs in its own process, as it would on its own machine; this process runs the paper's
slip-predictive law on every finger through a `RemoteHandDriver`. Two runs:

- ``free``: the server answers as fast as it can; ``bridge_ratio`` = bridge frames per second /
  the same scene's env steps per second, measured in this run (what the socket and the runner cost);
- ``paced``: the server answers on the 1 kHz frame clock (``realtime=True``), as a real hand would;
  ``late_fraction`` = share of frames that came later than one frame period after their tick,
  ``realtime_factor`` = driven seconds per wall-clock second (1.0 when the server keeps the clock).

The law's predictor is trained on synthetic BioTac SP trials (its labels do not matter for timing).
Run: python benchmarks/bridge_realtime.py [--frames 3000]; the last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import time

import numpy as np

from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.bridge import BridgeRunner, RemoteHandDriver, SimHandDriver, finger_agents, serve_hand
from fingers_marl.env import FingersEnv
from fingers_marl.evaluation.datasets import synthetic_trial

SCENE = {"task": "grip", "hand": "wessling", "fingers": 5, "object": "cup"}
SEED = 0


def _serve(realtime: bool, ready: mp.Queue) -> None:
    driver = SimHandDriver(**SCENE)
    serve_hand(driver, realtime=realtime, on_ready=ready.put)
    driver.close()


def _env_steps_per_s(frames: int) -> float:
    """The same scene as an env with still fingers: the rate a bridge frame is compared with."""
    env = FingersEnv(**SCENE)
    env.reset(seed=SEED)
    still = {a: np.zeros(env.action_space(a).shape) for a in env.finger_agents}
    start, done = time.perf_counter(), 0
    while done < frames and env.agents:
        env.step(still)
        done += 1
    elapsed = time.perf_counter() - start
    env.close()
    return done / elapsed


def _bridge_run(realtime: bool, frames: int, predictor) -> dict:
    ready: mp.Queue = mp.get_context("spawn").Queue()
    server = mp.get_context("spawn").Process(target=_serve, args=(realtime, ready), daemon=True)
    server.start()
    address = ready.get(timeout=120)
    driver = RemoteHandDriver(address)
    agents = finger_agents("hand", driver.info, "slip", predictor)
    ticks = []
    original = driver.exchange

    def timed_exchange(commands):
        readings = original(commands)
        ticks.append(time.perf_counter())
        return readings

    driver.exchange = timed_exchange
    report = BridgeRunner({"hand": driver}, agents).run(frames, seed=SEED)
    driver.close()
    server.join(timeout=30)
    period = driver.info.frame_period_s
    t = np.asarray(ticks)
    lateness = t - (t[0] + np.arange(len(t)) * period)  # behind the clock the first answer set
    return {"report": report.as_dict(), "late_fraction": float(np.mean(lateness > period)),
            "max_lateness_ms": float(lateness.max() * 1e3), "frames_per_s": report.realtime_factor / period}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=3000)
    args = parser.parse_args()
    rng = np.random.default_rng(SEED)
    trials = [synthetic_trial("biotac_sp", rng, object_name=o) for o in ("ball", "box")]
    predictor = train_slip_predictor(trials, "biotac_sp", classifier_params={"n_estimators": 30})

    env_rate = _env_steps_per_s(args.frames)
    free = _bridge_run(False, args.frames, predictor)
    paced = _bridge_run(True, args.frames, predictor)
    out = {
        "bridge_ratio": round(free["frames_per_s"] / env_rate, 3),
        "free_frames_per_s": round(free["frames_per_s"], 1),
        "env_steps_per_s": round(env_rate, 1),
        "law_compute_ms_p50": round(free["report"]["compute_ms_p50"], 3),
        "law_compute_ms_p99": round(free["report"]["compute_ms_p99"], 3),
        "paced_realtime_factor": round(paced["report"]["realtime_factor"], 3),
        "paced_late_fraction": round(paced["late_fraction"], 4),
        "paced_max_lateness_ms": round(paced["max_lateness_ms"], 2),
        "frames": paced["report"]["frames"],
        "load_average_1min": round(os.getloadavg()[0], 2),
        "scene": SCENE,
    }
    print(f"free: {out['free_frames_per_s']} frames/s through the bridge against "
          f"{out['env_steps_per_s']} env steps/s (ratio {out['bridge_ratio']}); the law on five fingers "
          f"{out['law_compute_ms_p50']} ms per frame (p99 {out['law_compute_ms_p99']})")
    print(f"paced at 1 kHz: realtime factor {out['paced_realtime_factor']}, {out['paced_late_fraction']:.2%} "
          f"of frames more than a period late (at most {out['paced_max_lateness_ms']} ms)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
