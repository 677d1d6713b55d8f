"""The simulated Wessling hand served over the bridge, its five fingers driven from another process.

The hand server (`fingers-marl serve-hand` on the Wessling 5-finger cup grip, BioTac SP at 1 kHz)
runs in its own process, as it would on its own machine (its address read from its first line);
this process runs the paper's slip-predictive law on every finger through a `RemoteHandDriver`.
Two runs:

- ``free``: the server answers as fast as it can; ``bridge_ratio`` = bridge frames per second /
  the same scene's env steps per second, measured in this run (what the socket and the runner cost);
- ``clocked``: the hand runs on its own 1 kHz frame clock (``realtime=True``), as a real hand does:
  one frame period after each frame it sent, it steps with the newest commands it has (its own
  stepping comes on top of the period, docs/bridge.md); ``clocked_hand_realtime_factor`` =
  simulated seconds per wall-clock second of the served hand, ``clocked_missed_fraction`` = share
  of the finger frames whose command had not come by the next step, ``clocked_skipped_fraction`` =
  share of its frames the agents never saw (they were still busy with an earlier one).

The law's predictor is a `fingers-marl train` model (``--models DIR``: what a user runs; its forest
sets the law's cost) or, by default, a small forest trained on synthetic BioTac SP trials.
Run: python benchmarks/bridge_realtime.py [--frames 3000] [--models DIR]; the last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fingers_marl.agents.predictors import RANDOM_FOREST_TREES, load_predictor, train_slip_predictor
from fingers_marl.bridge import BridgeRunner, RemoteHandDriver, finger_agents
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.fingers_env import FingersEnv

SCENE = {"task": "grip", "hand": "wessling", "fingers": 5, "object": "cup"}
SEED = 0


#: how much of a failed server's log a failed run shows
SERVER_LOG_TAIL_CHARS = 4000


def _serve(realtime: bool, log) -> tuple[subprocess.Popen, tuple[str, int]]:
    """`fingers-marl serve-hand` for one client in a process of its own, its log in ``log``, and its
    address."""
    scene = [f"--{key}={value}" for key, value in SCENE.items()]
    command = [sys.executable, "-m", "fingers_marl.cli", "serve-hand", *scene, "--address", "127.0.0.1:0",
               "--clients", "1", *(["--realtime"] if realtime else [])]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=log, text=True)
    host, port = server.stdout.readline().split(" on ")[-1].strip().rsplit(":", 1)
    return server, (host, int(port))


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
    """One run through a served hand. A run that fails shows the server's log and leaves no server
    behind (a server that stopped answering was seen twice in session 16: it had dropped this client
    as lost while the client built its agents, before its first start, and exited; fixed in the
    server, ``UNSTARTED_LOST_AFTER_S``)."""
    with tempfile.TemporaryFile("w+") as log:
        server, address = _serve(realtime, log)
        try:
            driver = RemoteHandDriver(address)
            agents = finger_agents("hand", driver.info, "slip", predictor)
            report = BridgeRunner({"hand": driver}, agents).run(frames, seed=SEED)
            stats = driver.server_stats()
            driver.close()
            server.wait(timeout=30)
        except BaseException:
            server.kill()
            server.wait()
            log.seek(0)
            print(f"the server's log (exit code {server.returncode}):\n{log.read()[-SERVER_LOG_TAIL_CHARS:]}",
                  file=sys.stderr)
            raise
    return {"report": report.as_dict(), "server": stats,
            "frames_per_s": report.realtime_factor / driver.info.frame_period_s}  # lockstep: none skipped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--models", default=None,
                        help="a `fingers-marl train` models folder: its BioTac SP predictor drives the law "
                             "(default: a forest trained on synthetic trials)")
    args = parser.parse_args()
    if args.models:
        predictor = load_predictor(Path(args.models) / "biotac_sp.model", sensor="biotac_sp")
    else:
        rng = np.random.default_rng(SEED)
        trials = [synthetic_trial("biotac_sp", rng, object_name=o) for o in ("ball", "box")]
        predictor = train_slip_predictor(trials, "biotac_sp")

    env_rate = _env_steps_per_s(args.frames)
    free = _bridge_run(False, args.frames, predictor)
    paced = _bridge_run(True, args.frames, predictor)  # the hand on its clock
    out = {
        "bridge_ratio": round(free["frames_per_s"] / env_rate, 3),
        "free_frames_per_s": round(free["frames_per_s"], 1),
        "env_steps_per_s": round(env_rate, 1),
        "law_compute_ms_p50": round(free["report"]["compute_ms_p50"], 3),
        "law_compute_ms_p99": round(free["report"]["compute_ms_p99"], 3),
        "clocked_hand_realtime_factor": round(paced["server"]["realtime_factor"], 3),
        "clocked_hand_late_ticks": paced["server"]["late_ticks"],
        "clocked_frames_seen": paced["report"]["frames"],
        "clocked_frames_skipped": paced["report"]["skipped_frames"],
        "clocked_skipped_fraction": round(paced["report"]["skipped_frames"] / (
            paced["report"]["skipped_frames"] + paced["report"]["frames"]), 4),
        "clocked_missed_fraction": round(
            paced["server"]["frames_missed"] / max(1, paced["server"]["frames_due"]), 4),
        "predictor": args.models or f"synthetic, {RANDOM_FOREST_TREES} trees",
        "load_average_1min": round(os.getloadavg()[0], 2),
        "scene": SCENE,
    }
    print(f"free: {out['free_frames_per_s']} frames/s through the bridge against "
          f"{out['env_steps_per_s']} env steps/s (ratio {out['bridge_ratio']}); the law on five fingers "
          f"{out['law_compute_ms_p50']} ms per frame (p99 {out['law_compute_ms_p99']})")
    print(f"clocked at 1 kHz: the hand ran at real-time factor {out['clocked_hand_realtime_factor']} "
          f"({out['clocked_hand_late_ticks']} ticks a period late); the agents saw "
          f"{out['clocked_frames_seen']} frames and missed {out['clocked_frames_skipped']} "
          f"({out['clocked_skipped_fraction']:.1%}); {out['clocked_missed_fraction']:.1%} of the finger "
          "frames missed their deadline")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
