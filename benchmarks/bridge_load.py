"""The bridge under load: simulated hands on their own frame clocks, one OS process per finger agent.

1. The Wessling hand (5-finger cup, BioTac SP at 1 kHz) served on its frame clock from this process
   (`HandServer(realtime=True)`), five finger processes (`fingers_marl.bridge.finger_process`) running
   the paper's law with the trained BioTac SP predictor for ``--seconds``; then the Allegro hand
   (4-finger box, BioTac at 100 Hz) the same way. ``*_missed_fraction`` = the fingers' missed
   deadlines as the hand counts them: finger frames whose command had not come when the hand took its
   next step, one frame period after sending the frame (a late command and a frame the agent never
   saw both count), over all finger frames due. The frames the agents never saw (skipped), the hand's
   real-time factor (its own stepping stretches its clock: docs/bridge.md) and late ticks beside it.
   ``median_latency_us``: frame-to-command latency on the Wessling hand as the server sees it (a
   frame's tick to the command answering it). ``runs.HAND.cpu``: the CPU budget per hand tick, the
   served hand's (this process's CPU time: its thread and ZeroMQ's; the part its thread spent
   stepping and sending, outside the agents' periods) and the finger processes' (each one's CPU
   time per frame it saw, summed per tick), beside the wall time per tick.
2. ``decision_p99_us``: one finger's whole decision (`SlipPredictiveFinger.act`: features, the trained
   predictor through ONNX, contact normal, kinematics) on the frames and joint angles a Wessling
   finger process logged, in this process; its parts timed beside it in the same run.
3. ``faults``: each fault injected on a small Allegro scene, name -> survived (the run ended, the
   other fingers went on, the affected finger held still and the watchdog or the client said so).

The models come from ``--models DIR`` (`fingers-marl train` writes DIR/biotac.model and
DIR/biotac_sp.model; `fingers-marl collect --quick` and `train` make a quick pair).
Run: python benchmarks/bridge_load.py --models DIR [--seconds 60]; the last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from fingers_marl.agents.baselines import HoldFinger
from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import load_predictor
from fingers_marl.agents.slip_control import SlipPredictiveFinger
from fingers_marl.bridge import (
    BridgeRunner,
    FingerMap,
    GuardedHand,
    LinkFaults,
    RemoteHandDriver,
    SimHandDriver,
    read_log,
    serving_in_thread,
)
from fingers_marl.bridge.processes import BridgeMap, collect, run_finger_processes, start_finger_processes
from fingers_marl.bridge.watchdog import CLIENT_LOST, SENSOR_SILENT, SENSOR_STUCK, STALE
from fingers_marl.config import EnvConfig
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import get_sensor_spec
from fingers_marl.sensors.normal import estimate_contact_normal
from fingers_marl.spec.hands import get_hand_spec

LOADED = {"wessling": {"task": "grip", "hand": "wessling", "fingers": 5, "object": "cup"},
          "allegro": {"task": "grip", "hand": "allegro", "fingers": 4, "object": "box"}}
SMALL = {"task": "grip", "hand": "allegro", "fingers": 3, "object": "ball"}
PIN = {"task": "pin", "hand": "allegro", "fingers": 1, "object": "box"}
TARGETS = {"wessling_missed_fraction": 0.01, "allegro_missed_fraction": 0.001, "decision_p99_us": 100.0}
SEED = 0
#: frames of a fault run, and the wall-clock budget a fault scenario may take before it counts as a hang
FAULT_FRAMES = 60
FAULT_BUDGET_S = 120.0
DECISION_FRAMES = 5000
#: the delay fault's watchdog deadline, frames: 20 ms at 100 Hz, so the 50 ms delay exceeds it even
#: when the simulated hand's stepping stretches each 10 ms frame by up to 15 ms (docs/bridge.md)
DELAY_DEADLINE_FRAMES = 2


@contextmanager
def served(scene, **options):
    driver = SimHandDriver(**scene, max_cycles=options.pop("max_cycles", None))
    try:
        with serving_in_thread(driver, **options) as server:
            yield server
    finally:
        driver.close()


def loaded_run(hand: str, seconds: float, models: str, log_dir: Path) -> dict:
    """A clocked hand and one process per finger for ``seconds``: missed frames, latency, clock."""
    period = 1.0 / get_sensor_spec(EnvConfig(**LOADED[hand]).sensor).frame_rate_hz
    frames = round(seconds / period)
    with served(LOADED[hand], realtime=True, max_cycles=2 * frames) as server:
        agents = {f"{hand}/{f}": ("hand", f, None) for f in server.info.fingers}
        cpu_before = time.process_time()  # this process: the served hand's thread and ZeroMQ's
        results = run_finger_processes(BridgeMap({"hand": (server.address, None)}, agents), controller="slip",
                                       models_dir=models, frames=frames, seed=SEED, log_dir=log_dir,
                                       frame_period_s=period)
        hand_cpu_s = time.process_time() - cpu_before
        stats = server.stats()
    failed = {a: r["error"] for a, r in results.items() if "error" in r}
    reports = [r["report"] for r in results.values() if "report" in r]
    seen, skipped = sum(r["frames"] for r in reports), sum(r["skipped_frames"] for r in reports)
    due, missed = stats["frames_due"], stats["frames_missed"]
    ticks = max(1, stats["ticks"])
    fingers_cpu_ms = sum(r["cpu_ms_per_frame"] * r["frames"] for r in reports) / ticks
    budget = {"hand_cpu_ms_per_tick": round(hand_cpu_s * 1e3 / ticks, 3),
              "hand_step_cpu_ms_per_tick": round(stats["step_cpu_s"] * 1e3 / ticks, 3),
              "fingers_cpu_ms_per_tick": round(fingers_cpu_ms, 3),
              "finger_cpu_ms_per_frame": [round(r["cpu_ms_per_frame"], 3) for r in reports],
              "wall_ms_per_tick": round(stats["wall_s"] * 1e3 / ticks, 3), "cores": os.cpu_count()}
    return {"missed_fraction": missed / due if due else 1.0, "frames_due": due, "frames_missed": missed,
            "frames_seen": seen, "cpu": budget,
            "frames_skipped": skipped, "overruns": sum(r["overruns"] for r in reports), "failed": failed,
            "stopped_by": sorted({r["stopped_by"] for r in reports}), "hand": stats,
            "logs": [r["log_path"] for r in reports]}


def timed_us(call, items) -> np.ndarray:
    out = np.empty(len(items))
    for k, item in enumerate(items):
        t0 = time.perf_counter_ns()
        call(item)
        out[k] = (time.perf_counter_ns() - t0) / 1e3
    return out


def decision_latency(log_path: str, models: str) -> dict:
    """One Wessling finger's decision on its logged frames: the whole act() and its parts."""
    log = read_log(log_path)
    (finger, columns), = log["drivers"]["hand"].items()
    spec = get_hand_spec("wessling").finger(finger)
    agent = SlipPredictiveFinger(spec, load_predictor(Path(models) / "biotac_sp.model", sensor="biotac_sp"))
    baseline = columns["baseline_counts"]
    agent.reset(baseline)
    frames = columns["frame_counts"][:DECISION_FRAMES]
    q = columns["joint_positions_rad"][:DECISION_FRAMES]
    qd = columns["joint_velocities_rad_s"][:DECISION_FRAMES]
    observations = [agent.layout.compose(f, a, b) for f, a, b in zip(frames, q, qd, strict=True)]
    whole = timed_us(agent.act, observations)
    label = timed_us(FastSlipInference(agent.predictor, baseline).step, frames)
    grounded = [f - baseline for f in frames.astype(float)]
    normal = timed_us(lambda g: estimate_contact_normal(g, agent.spec), grounded)
    kinematics = timed_us(lambda a: agent.kinematics.joint_velocities_for(a, (0.0, 0.0, 1.0), 1e-3,
                                                                          agent.damping_m), q)
    parts = {"decision": whole, "label": label, "normal": normal, "kinematics": kinematics}
    p = {name: (float(np.median(t)), float(np.percentile(t, 99))) for name, t in parts.items()}
    return {"frames": len(frames), "backend": agent.backend_in_use,
            **{f"{name}_p50_us": round(v[0], 1) for name, v in p.items()},
            **{f"{name}_p99_us": round(v[1], 1) for name, v in p.items()}}


# ------------------------------------------------------------------------------------------------
# Faults: each returns whether the bridge survived it


def _hold_run(driver, frames: int, log_path: Path):
    agents = {f: HoldFinger(driver.info.n_joints[f]) for f in driver.info.fingers}
    return BridgeRunner({"hand": driver}, agents, FingerMap({f: ("hand", f) for f in agents})).run(
        frames, seed=SEED, log_path=log_path, overwrite=True)


def fault_packet_loss(tmp: Path) -> bool:
    with served(PIN) as server:
        link = LinkFaults(loss_probability=0.1, seed=SEED)
        driver = RemoteHandDriver(server.address, faults=link)
        report = _hold_run(driver, FAULT_FRAMES, tmp / "loss.h5")
        driver.close()
    return report.frames == FAULT_FRAMES and link.lost > 0


def fault_delay(tmp: Path) -> bool:
    """A 50 ms delay on every message against a watchdog deadline of DELAY_DEADLINE_FRAMES: the
    default deadline (5 frames) is 50 ms on a true 100 Hz clock, a tie with the delay, and more on
    a simulated hand whose stepping stretches its clock (a loaded machine's 3-frame deadline did
    not trip: session 14)."""
    with served(PIN, realtime=True, deadline_frames=DELAY_DEADLINE_FRAMES) as server:
        driver = RemoteHandDriver(server.address, faults=LinkFaults(delay_s=0.05))
        report = _hold_run(driver, FAULT_FRAMES // 4, tmp / "delay.h5")
        driver.close()
    events = read_log(tmp / "delay.h5")["watchdog_events"]["hand"]
    return report.frames == FAULT_FRAMES // 4 and any(e["reason"] == STALE for e in events)


def fault_stalled_client(tmp: Path) -> bool:
    with served(PIN, realtime=True) as server:
        driver = RemoteHandDriver(server.address)
        driver.start(seed=SEED)
        for stall_s in (0.0, 0.3, 0.0):
            time.sleep(stall_s)
            driver.exchange({"index": np.zeros(4)})
        events = [(e["action"], e["reason"]) for e in driver.events()]
        driver.close()
    return events[:2] == [("hold", STALE), ("resume", STALE)]


def _sensor_fault(fault: str, value, reason: str = SENSOR_SILENT) -> bool:
    """The index finger's sensor faulted on a small scene: only that finger holds, for ``reason``."""
    driver = SimHandDriver(**SMALL)
    driver.set_sensor_fault("index", fault, value)
    hand = GuardedHand(driver)
    hand.start(seed=SEED)
    for _ in range(FAULT_FRAMES):
        for finger in driver.info.fingers:
            hand.submit(finger, np.zeros(4))
        hand.tick()
    driver.close()
    return hand.watchdog.holding == {"thumb": None, "index": reason, "middle": None}


def fault_killed_finger_process(tmp: Path, models: str) -> bool:
    with served(SMALL, lost_after_s=0.5) as server:
        agents = {f"hand/{f}": ("hand", f, None) for f in server.info.fingers}
        bridge_map = BridgeMap({"hand": (server.address, None)}, agents)
        started = start_finger_processes(bridge_map, controller="hold", models_dir=models,
                                         frames=5 * FAULT_FRAMES, seed=SEED, log_dir=tmp)
        logs = [tmp / f"{a.replace('/', '_')}.h5" for a in agents]
        deadline = time.monotonic() + FAULT_BUDGET_S
        while not all(p.exists() for p in logs) and time.monotonic() < deadline:
            time.sleep(0.05)
        started["hand/index"].send_signal(signal.SIGKILL)
        results = collect(started, FAULT_BUDGET_S)
        lost = any((e.finger, e.reason) == ("index", CLIENT_LOST) for e in server.hand.events)
    finished = [results[a].get("report", {}).get("frames") for a in ("hand/thumb", "hand/middle")]
    return lost and finished == [5 * FAULT_FRAMES] * 2


def fault_killed_hand_server(tmp: Path) -> bool:
    scene = [f"--{k}={v}" for k, v in PIN.items()]
    server = subprocess.Popen([sys.executable, "-m", "fingers_marl.cli", "serve-hand", *scene, "--address",
                               "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        host, port = server.stdout.readline().split(" on ")[-1].strip().rsplit(":", 1)
        driver = RemoteHandDriver((host, int(port)), timeout_s=1.0)
        driver.start(seed=SEED)
        server.kill()
        server.wait(timeout=FAULT_BUDGET_S)
        try:
            driver.exchange({"index": np.zeros(4)})
            return False
        except FingersMarlError:
            return True
        finally:
            driver.close()
    finally:
        server.kill()


def faults(tmp: Path, models: str) -> dict[str, bool]:
    scenarios = {
        "packet_loss_10pct": lambda: fault_packet_loss(tmp), "delay_50ms": lambda: fault_delay(tmp),
        "stalled_client": lambda: fault_stalled_client(tmp),
        "sensor_drops_frames": lambda: _sensor_fault("drop", 1.0),
        "sensor_sticks": lambda: _sensor_fault("stick", "all"),
        "electrode_sticks": lambda: _sensor_fault("stick", "e7", SENSOR_STUCK),
        "killed_finger_process": lambda: fault_killed_finger_process(tmp, models),
        "killed_hand_server": lambda: fault_killed_hand_server(tmp),
    }
    out = {}
    for name, scenario in scenarios.items():
        try:
            out[name] = bool(scenario())
        except Exception as error:  # a fault that breaks the bridge is a result here, not a crash
            print(f"fault {name}: {type(error).__name__}: {error}", file=sys.stderr)
            out[name] = False
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", required=True, help="a `fingers-marl train` models folder")
    parser.add_argument("--seconds", type=float, default=60.0, help="each loaded run's length (default 60)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        loaded = {hand: loaded_run(hand, args.seconds, args.models, tmp / hand) for hand in LOADED}
        decision = decision_latency(loaded["wessling"]["logs"][1], args.models)
        survived = faults(tmp / "faults", args.models)
    out = {
        "wessling_missed_fraction": round(loaded["wessling"]["missed_fraction"], 5),
        "allegro_missed_fraction": round(loaded["allegro"]["missed_fraction"], 5),
        "median_latency_us": round(loaded["wessling"]["hand"]["latency_us_p50"] or float("nan"), 1),
        "decision_p99_us": decision["decision_p99_us"],
        "faults": survived,
        "targets": TARGETS,
        "decision": decision,
        "runs": {hand: {k: v for k, v in run.items() if k != "logs"} for hand, run in loaded.items()},
        "seconds": args.seconds, "models": args.models,
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
    for hand, run in loaded.items():
        clock = run["hand"]
        print(f"{hand}: {run['frames_missed']} of {run['frames_due']} finger frames missed their deadline "
              f"({run['missed_fraction']:.2%}), {run['frames_skipped']} never seen; hand real-time factor "
              f"{clock['realtime_factor']:.3f}, {clock['late_ticks']} late ticks; frame-to-command p50 "
              f"{clock['latency_us_p50']:.0f} us")
        cpu = run["cpu"]
        print(f"  CPU per tick: hand {cpu['hand_cpu_ms_per_tick']:.3f} ms (stepping and sending "
              f"{cpu['hand_step_cpu_ms_per_tick']:.3f} ms of it) + fingers "
              f"{cpu['fingers_cpu_ms_per_tick']:.3f} ms (per frame seen {cpu['finger_cpu_ms_per_frame']}) "
              f"in {cpu['wall_ms_per_tick']:.3f} ms of wall time on {cpu['cores']} cores")
    print(f"one finger's decision: p50 {decision['decision_p50_us']} us, "
          f"p99 {decision['decision_p99_us']} us "
          f"(label {decision['label_p99_us']}, normal {decision['normal_p99_us']}, kinematics "
          f"{decision['kinematics_p99_us']} us p99)")
    print(f"faults survived: {sum(survived.values())} of {len(survived)}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
