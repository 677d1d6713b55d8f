"""One finger's whole decision (`SlipPredictiveFinger.act`), beside a straightforward numpy reference.

Issue 18 asks one finger's decision (features, the trained predictor, the contact
normal, the kinematics) for p99 <= 100 us on one core, so five fingers fit in a core's millisecond.
This benchmark times, in one process on the same observations:

- ``decision``: ``SlipPredictiveFinger.act`` as the package runs it (the forest and the kinematics
  chain in compiled code, plain floats for the rest of the joints' part, the normal estimator's
  buffers made once);
- ``reference_decision``: the same law on the same predictor written the straightforward way (the
  forest through onnxruntime, numpy for every 3-vector and 3 x 3 product, ``np.linalg.solve`` for
  the damped least squares, the public ``estimate_contact_normal``, numpy for the servo
  anti-windup): the path before issue 18;
- the parts of each: ``label`` (features and forest; the reference's through ONNX), ``normal``,
  ``kinematics`` (chain and solve), and their reference twins;
- each decision again on the thread's CPU time (``decision_cpu_*``, ``met_cpu``): on a shared
  machine the wall time's tail holds the time other processes took the core; the CPU time's does not
  (it still holds the caches they emptied).

It checks the two decisions agree: the labels exactly, the joint velocities up to floating-point
rounding (``max_action_difference``, relative to the largest command), and counts the frames where
they differ by more (``frames_differing``). Both anti-windups take a command within
``NOISE_COMMAND_RAD_S`` of zero as no press: before that threshold, a joint whose exact command is
zero (the Wessling abduction pressing along the pad normal) got rounding noise of either sign, the
anti-windup read that sign, and the two paths stalled the finger on different frames (132 of 5000).

The predictor: ``--models DIR`` (DIR/biotac_sp.model, as `fingers-marl train` writes it), else a
forest of `fingers-marl train`'s default size (raw_delta features, tau_f 2 frames) trained here on
synthetic BioTac SP trials in a few seconds. The frames: a held-out synthetic trial; the joint
angles: a slow sweep through the middle of the Wessling index finger's range.

    python benchmarks/decision_latency.py [--models DIR] [--frames 5000]

The last line is JSON: decision_p50_us, decision_p99_us (wall time), their CPU-time twins, the
parts, the reference's figures, the speed-up and the agreement.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import RANDOM_FOREST_TREES, load_predictor, train_slip_predictor
from fingers_marl.agents.slip_control import SlipPredictiveFinger
from fingers_marl.agents.tip_control import NOISE_COMMAND_RAD_S
from fingers_marl.constants import PAD_NORMAL_TIP
from fingers_marl.evaluation.datasets import SyntheticConfig, synthetic_trial
from fingers_marl.sensors.normal import estimate_contact_normal
from fingers_marl.spec.hands import FingerSpec, get_hand_spec, origin_transform
from fingers_marl.tip_velocity import damped_least_squares

TARGET_P99_US = 100.0  # issue 18
SENSOR = "biotac_sp"
HAND, FINGER = "wessling", "index"
TAU_F_FRAMES = 2  # `fingers-marl train`'s default horizon
WARMUP_FRAMES = 200
#: a difference above this share of the largest command is more than rounding
ROUNDING_SHARE = 1e-9


class ReferenceFinger(SlipPredictiveFinger):
    """The same law written the straightforward way: numpy throughout the joints' part."""

    def start_episode(self, baseline_counts: np.ndarray) -> None:
        super().start_episode(baseline_counts)
        n = self.kinematics.n_joints
        self._ref_lead, self._ref_command, self._ref_q = np.zeros(n), np.zeros(n), None
        self._ref_limits = np.array(self._limits)
        self._ref_joints, self._ref_tip, self._ref_to_actuated = reference_chain(self.finger)

    def act(self, observation: np.ndarray) -> np.ndarray:
        frame_counts = np.asarray(self.layout.frame_counts(observation), dtype=float)
        q = np.asarray(self.layout.joint_positions_rad(observation), dtype=float)
        grounded = frame_counts - self._baseline
        self.grounded_pdc = float(grounded[self._pdc])
        speed = self.tip_speed = float(self.tip_speed_mps(frame_counts, grounded))
        normal = (estimate_contact_normal(grounded, self.spec)
                  if self.grounded_pdc > self.contact_pdc_counts else PAD_NORMAL_TIP)
        qdot = reference_joint_velocities(self, q, normal, speed)
        return self._reference_windup(np.clip(qdot, -self._ref_limits, self._ref_limits), q, speed)

    def _reference_windup(self, qdot: np.ndarray, q: np.ndarray, speed: float) -> np.ndarray:
        if self._ref_q is not None:
            self._ref_lead += self._ref_command * self.frame_period_s - (q - self._ref_q)
        self._ref_q = q.copy()
        bound, lim = self.max_lead_rad, self._ref_limits
        pressing = np.where(np.abs(qdot) <= NOISE_COMMAND_RAD_S, 0.0, np.sign(qdot)) * np.sign(speed)
        ahead = self._ref_lead * pressing
        over = ahead > bound
        if over.any():
            self.stalled = True
        elif self.stalled and ahead.max() < bound / 2:
            self.stalled = False
        if self.stalled and speed > 0:
            qdot = np.zeros_like(qdot)
        if over.any():
            unwind = np.clip(-(self._ref_lead - pressing * bound) / self.frame_period_s, -lim, lim)
            qdot = np.where(over, unwind, qdot)
        self._ref_lead = np.where(ahead < -bound, -pressing * bound, self._ref_lead)
        self._ref_command = qdot
        return qdot


def reference_chain(finger: FingerSpec):
    """Per joint, from the spec in numpy: its offset, A, A K, A K^2 (A its origin rotation, K its axis'
    cross matrix), A axis and its actuated joint; the tip's rotation and offset; the coupling matrix."""
    actuated = [j.name for j in finger.actuated_joints]
    joints, to_actuated = [], np.zeros((len(finger.joints), len(actuated)))
    for row, joint in enumerate(finger.joints):
        o = origin_transform(joint.origin_xyz_m, joint.origin_rpy_rad)
        x, y, z = np.asarray(joint.axis, dtype=float) / np.linalg.norm(joint.axis)
        a, k = o[:3, :3], np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        column = actuated.index(joint.coupled_to or joint.name)
        joints.append((o[:3, 3], a, a @ k, a @ k @ k, a @ np.array([x, y, z]), column))
        to_actuated[row, column] = 1.0
    tip = origin_transform(finger.tip.origin_xyz_m, finger.tip.origin_rpy_rad)
    return joints, (tip[:3, :3], tip[:3, 3]), to_actuated


def reference_joint_velocities(finger: ReferenceFinger, q: np.ndarray, normal, speed: float) -> np.ndarray:
    """The kinematics chain in numpy 3 x 3 products, then numpy's damped least squares."""
    rotation, position = np.eye(3), np.zeros(3)
    axes, origins = [], []
    for offset, a, ak, ak2, a_axis, column in finger._ref_joints:
        position = position + rotation @ offset
        origins.append(position)
        axes.append(rotation @ a_axis)
        angle = q[column]
        rotation = rotation @ (a + math.sin(angle) * ak + (1.0 - math.cos(angle)) * ak2)
    tip_rotation, tip_offset = finger._ref_tip
    tip = position + rotation @ tip_offset
    axes, r = np.array(axes), tip - np.array(origins)
    linear = np.cross(axes, r).T @ finger._ref_to_actuated
    velocity = (rotation @ tip_rotation) @ (np.asarray(normal, dtype=float) * speed)
    return damped_least_squares(linear, velocity, finger.damping_m)


def timed_us(call, items, clock=time.perf_counter_ns) -> tuple[np.ndarray, list]:
    """Each call's time (us) on ``clock`` (ns; default wall time) and result, the garbage collector
    off while timing."""
    times, results = np.empty(len(items)), []
    gc.collect()
    gc.disable()
    try:
        for k, item in enumerate(items):
            t0 = clock()
            results.append(call(item))
            times[k] = (clock() - t0) / 1e3
    finally:
        gc.enable()
    return times, results


def synthetic_predictor(seed: int):
    rng = np.random.default_rng(seed)
    trials = [synthetic_trial(SENSOR, rng, object_name=o,
                              config=SyntheticConfig(duration_s=4.0, p_target_counts=p))
              for o in ("ball", "box") for p in (20.0, 50.0, 80.0)]
    return train_slip_predictor(trials, SENSOR, tau_f_frames=TAU_F_FRAMES, classifier="random_forest",
                                seed=seed)


def observations(agent: SlipPredictiveFinger, n_frames: int, seed: int):
    """A held-out trial's frames, its baseline, and joint angles sweeping the finger's mid-range."""
    trial = synthetic_trial(SENSOR, np.random.default_rng(seed + 1), object_name="can",
                            config=SyntheticConfig(duration_s=n_frames / agent.spec.frame_rate_hz + 0.5))
    frames = trial.counts[:n_frames]
    joints = agent.finger.actuated_joints
    low, high = np.array([j.lower_rad for j in joints]), np.array([j.upper_rad for j in joints])
    phase = np.arange(len(frames))[:, None] / 300.0 + np.arange(len(joints))
    q = low + (high - low) * (0.5 + 0.2 * np.sin(phase))
    obs = [agent.layout.compose(f, a, np.zeros(len(joints))) for f, a in zip(frames, q, strict=True)]
    return trial.baseline_counts, frames, q, obs


def summary(times: dict[str, np.ndarray]) -> dict[str, float]:
    out = {}
    for name, t in times.items():
        out[f"{name}_p50_us"] = round(float(np.median(t)), 1)
        out[f"{name}_p99_us"] = round(float(np.percentile(t, 99)), 1)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=None,
                        help="a `fingers-marl train` folder (default: a forest trained here, synthetic data)")
    parser.add_argument("--frames", type=int, default=5000, help="frames timed (default 5000)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.frames <= WARMUP_FRAMES:
        parser.error(f"argument --frames: {args.frames} is not allowed; it must exceed {WARMUP_FRAMES}")
    t0 = time.perf_counter()
    predictor = (load_predictor(Path(args.models) / f"{SENSOR}.model", sensor=SENSOR) if args.models
                 else synthetic_predictor(args.seed))
    setup_s = time.perf_counter() - t0
    spec = get_hand_spec(HAND).finger(FINGER)
    agent, reference = SlipPredictiveFinger(spec, predictor), ReferenceFinger(spec, predictor, backend="onnx")
    baseline, frames, q, obs = observations(agent, args.frames, args.seed)
    grounded = [f - baseline for f in frames.astype(float)]
    times, actions = {}, {}
    for name, finger in (("decision", agent), ("reference_decision", reference)):
        finger.reset(baseline)
        for o in obs[:WARMUP_FRAMES]:
            finger.act(o)
        finger.reset(baseline)
        times[name], actions[name] = timed_us(finger.act, obs)
        finger.reset(baseline)  # again on this thread's CPU time: the time the machine's load took out
        times[f"{name}_cpu"], _ = timed_us(finger.act, obs, time.thread_time_ns)
    labels = {}
    for name, finger in (("label", agent), ("reference_label", reference)):
        inference = FastSlipInference(finger.predictor, baseline, backend=finger.backend)
        times[name], labels[name] = timed_us(inference.step, frames)
    times["normal"], normals = timed_us(agent.normal_estimator.estimate, grounded)
    times["reference_normal"], reference_normals = timed_us(lambda g: estimate_contact_normal(g, SENSOR),
                                                           grounded)
    press = (0.0, 0.0, -1.0)
    times["kinematics"], _ = timed_us(lambda a: agent.kinematics.velocities(a.tolist(), press, 1e-3,
                                                                            agent.damping_m), q)
    times["reference_kinematics"], _ = timed_us(
        lambda a: reference_joint_velocities(reference, a, press, 1e-3), q)
    new, ref = np.array(actions["decision"]), np.array(actions["reference_decision"])
    scale = float(np.abs(ref).max()) or 1.0
    difference = np.abs(new - ref).max(axis=1) / scale
    differing = difference > ROUNDING_SHARE
    s = summary(times)
    out = {
        "decision_p50_us": s["decision_p50_us"], "decision_p99_us": s["decision_p99_us"],
        "target_p99_us": TARGET_P99_US, "met": s["decision_p99_us"] <= TARGET_P99_US,
        "speedup_p50": round(s["reference_decision_p50_us"] / s["decision_p50_us"], 2),
        "speedup_p99": round(s["reference_decision_p99_us"] / s["decision_p99_us"], 2),
        "met_cpu": s["decision_cpu_p99_us"] <= TARGET_P99_US,
        **s,
        "labels_equal": labels["label"] == labels["reference_label"],
        "normals_equal": bool(np.array_equal(normals, np.array(reference_normals))),
        "max_action_difference": float(difference.max()),
        "frames_differing": int(differing.sum()),
        "first_differing_frame": int(np.argmax(differing)) if differing.any() else None,
        "frames": len(obs), "backend": agent.backend_in_use,
        "predictor": args.models or f"synthetic forest ({RANDOM_FOREST_TREES} trees, trained here)",
        "setup_s": round(setup_s, 1), "load_average_1min": round(os.getloadavg()[0], 2),
    }
    print(f"one finger's decision: p50 {out['decision_p50_us']} us, p99 {out['decision_p99_us']} us "
          f"(reference p50 {s['reference_decision_p50_us']}, p99 {s['reference_decision_p99_us']} us); "
          f"label p99 {s['label_p99_us']}, normal p99 {s['normal_p99_us']}, kinematics p99 "
          f"{s['kinematics_p99_us']} us; actions agree to {out['max_action_difference']:.1e} of the largest")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
