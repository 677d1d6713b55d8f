"""One trial to look at: its pressure traces per finger and a video of the scene.

The traces are the paper's view of a stabilisation trial: each finger's grounded Pdc (what its
sensor reads), its true normal force against the least force that holds the object (and the human
finger's force, in a joint hold, when the trace has it), when it slipped, the human hand's
disturbances as scheduled, and how far the object moved. The video is the env's offscreen render
(TinyRenderer), written as an animated GIF with Pillow, captioned with the time and the controller.
:func:`rerun_trial` records a trial of a sweep again from its row: its specification, its law and the
model file it ran (checked by digest).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.baselines import PREDICTIVE_CONTROLLERS
from fingers_marl.agents.humans import DisturbanceEvent
from fingers_marl.agents.predictors import SlipPredictor, load_predictor
from fingers_marl.agents.slip_control import ControlLaw
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.stabilize import TrialSpec, TrialTrace, run_trial

#: simulated seconds per second of video: real time
VIDEO_FPS = 25.0


def disturbance_envelope(events: list[dict[str, Any]], time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scheduled disturbance at each time: its force's magnitude (N) and its torque's (N m)."""
    force, torque = np.zeros(len(time_s)), np.zeros(len(time_s))
    for fields in events:
        event = DisturbanceEvent(fields["start_s"], fields["end_s"], fields["ramp_s"],
                                 tuple(fields["force_n"]), tuple(fields["torque_nm"]))
        envelope = np.array([event.envelope(t) for t in time_s])
        force += envelope * float(np.linalg.norm(event.force_n))
        torque += envelope * float(np.linalg.norm(event.torque_nm))
    return force, torque


def plot_traces(trace: TrialTrace, row: dict[str, Any], path: str | Path) -> Path:
    """Grounded Pdc, normal force (with the least holding force and any human finger), slip, the
    scheduled disturbance and displacement against time."""
    plt = _pyplot()
    t = np.asarray(trace.time_s)
    pdc, force, slip = (np.asarray(x, dtype=float)
                        for x in (trace.grounded_pdc, trace.normal_force_n, trace.slip))
    figure, axes = plt.subplots(5, 1, sharex=True, figsize=(7.5, 10),
                                gridspec_kw={"height_ratios": [3, 3, 1.4, 1.6, 1.6]})
    for j, finger in enumerate(row["fingers"]):
        axes[0].plot(t, pdc[:, j], label=finger)
        axes[1].plot(t, force[:, j], label=finger)
        moments = t[slip[:, j] > 0]
        axes[2].plot(moments, np.full(len(moments), j), "|", markersize=8)
    human = trace.human_force_n  # the joint hold's human finger (empty without one)
    if human:
        axes[1].plot(t, human, color="k", linewidth=1.2, label="human finger")
    axes[1].axhline(row["least_holding_force_n"], color="k", linestyle=":", label="least holding force")
    _plot_disturbance(axes[3], row.get("disturbances") or [], t)
    axes[4].plot(t, trace.displacement_mm, color="k")
    axes[0].set_ylabel("grounded Pdc (counts)")
    axes[1].set_ylabel("normal force (N)")
    axes[2].set_yticks(range(len(row["fingers"])), row["fingers"])
    axes[2].set_ylim(-0.5, len(row["fingers"]) - 0.5)
    axes[2].set_ylabel("true slip")
    axes[4].set_ylabel("object moved (mm)")
    axes[4].set_xlabel("time (s)")
    axes[0].legend(loc="upper left", fontsize="small", ncol=min(5, len(row["fingers"])))
    axes[1].legend(loc="upper left", fontsize="small")
    outcome = "held" if row["success"] else f"dropped at {row['dropped_at_s']:.2f} s"
    mode = f" ({row['failure_mode']})" if row.get("failure_mode") else ""
    axes[0].set_title(f"{row['hand']} {row['task']}, {row['n_fingers']} finger(s), {row['object_name']}, "
                      f"human {row['human']}, controller {row['controller']}: {outcome}{mode}",
                      fontsize="medium")
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _plot_disturbance(ax: Any, events: list[dict[str, Any]], t: np.ndarray) -> None:
    """The human hand's scheduled force (N, left axis) and torque (N m, right axis)."""
    force, torque = disturbance_envelope(events, t)
    ax.plot(t, force, color="tab:red", label="force")
    ax.set_ylabel("disturbance (N)")
    if torque.any():
        twin = ax.twinx()
        twin.plot(t, torque, color="tab:purple", label="torque")
        twin.set_ylabel("torque (N m)")
        twin.legend(loc="upper right", fontsize="small")
    if not events:
        ax.text(0.5, 0.5, "no disturbance", ha="center", va="center", transform=ax.transAxes)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_video(frames: list[tuple[float, np.ndarray]], path: str | Path, caption: str,
                fps: float = VIDEO_FPS) -> Path:
    """Frames (time, image) into an animated GIF, each captioned with ``caption`` and its time."""
    from PIL import Image, ImageDraw

    if not frames:
        raise FingersMarlError("frames is empty; record the trial with TrialTrace(video_fps=...)")
    images = []
    for time_s, rgb in frames:
        image = Image.fromarray(np.asarray(rgb, dtype=np.uint8))
        ImageDraw.Draw(image).text((6, 4), f"{caption}  t = {time_s:.2f} s", fill=(0, 0, 0))
        images.append(image.convert("P", palette=Image.Palette.ADAPTIVE))
    path = Path(path)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return path


class _TickingTimes(list):
    """A trace's ``time_s`` that moves a progress bar to each step's time as the trial appends it (the
    trial loop has no callback of its own)."""

    def __init__(self, bar: Any) -> None:
        super().__init__()
        self._bar = bar

    def append(self, time_s: float) -> None:
        super().append(time_s)
        if len(self) == 1:
            self._bar.set_description("trial")
        self._bar.update(max(0.0, float(time_s) - self._bar.n))


def record_trial(spec: TrialSpec, out_dir: str | Path, predictors: dict[str, SlipPredictor] | None = None, *,
                 law: ControlLaw | None = None, video: bool = True, progress: bool = False) -> dict[str, Any]:
    """Run one trial with its traces (and video) recorded; writes ``traces.png``, ``trial.gif`` and
    ``trial.json`` into ``out_dir``; returns the trial's row with the files' paths.

    ``progress``: a bar of the simulated seconds done, with the time left (it waits at 0 while the
    scene is built)."""
    from fingers_marl.progress import ProgressBar

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trace = TrialTrace(video_fps=VIDEO_FPS if video else None)
    with ProgressBar(total=spec.seconds, desc="trial (building the scene)", disable=not progress,
              bar_format="{desc}{percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                         "[{elapsed}<{remaining}]") as bar:
        trace.time_s = _TickingTimes(bar)
        row = run_trial(spec, predictors, law, trace=trace)
    row["traces"] = str(plot_traces(trace, row, out / "traces.png"))
    if video:
        caption = f"{spec.hand} {spec.n_fingers} {spec.object_name}, {spec.controller}"
        row["video"] = str(write_video(trace.video_frames, out / "trial.gif", caption))
    (out / "trial.json").write_text(json.dumps(row, indent=2))
    return row


def spec_of(row: dict[str, Any]) -> TrialSpec:
    """The TrialSpec a sweep's row was run from (its fields are in the row)."""
    from dataclasses import fields

    missing = [f.name for f in fields(TrialSpec) if f.name not in row]
    if missing:
        raise FingersMarlError(f"row {row.get('name', row.get('key'))!r} lacks the trial fields {missing}; "
                               "it is not a row a sweep wrote")
    return TrialSpec(**{f.name: row[f.name] for f in fields(TrialSpec)})


def rerun_trial(row: dict[str, Any], out_dir: str | Path, models_dir: str | Path | None, *,
                video: bool = True, progress: bool = False) -> dict[str, Any]:
    """Record a sweep's trial again (:func:`record_trial`) from its row: its specification, its law and,
    for a predictive controller, the model file in ``models_dir`` whose SHA-256 the row names.
    Raises FingersMarlError when that model is missing or another file."""
    from fingers_marl.evaluation.sweep import check_model, trial_sensor

    spec = spec_of(row)
    predictors = None
    if spec.controller in PREDICTIVE_CONTROLLERS:
        sensor = trial_sensor(spec)
        path, digest = check_model(sensor, spec.controller, models_dir)
        if row.get("predictor") and digest != row["predictor"]:
            raise FingersMarlError(f"model {path!r} is not the one trial {spec.key!r} ran (SHA-256 "
                                   f"{digest[:12]}... against {row['predictor'][:12]}...)")
        predictors = {sensor: load_predictor(path, sensor=sensor)}
    law = ControlLaw(**row["law"]) if row.get("law") else None
    return record_trial(spec, out_dir, predictors, law=law, video=video, progress=progress)
