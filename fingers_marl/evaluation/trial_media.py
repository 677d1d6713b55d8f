"""One trial to look at: its pressure traces per finger and a video of the scene.

The traces are the paper's view of a stabilisation trial: each finger's grounded Pdc (what its
sensor reads), its true normal force against the least force that holds the object, when it
slipped, and how far the object moved. The video is the env's offscreen render (TinyRenderer),
written as an animated GIF with Pillow, captioned with the time and the controller.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.predictors import SlipPredictor
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.stabilize import TrialSpec, TrialTrace, run_trial

#: simulated seconds per second of video: real time
VIDEO_FPS = 25.0


def plot_traces(trace: TrialTrace, row: dict[str, Any], path: str | Path) -> Path:
    """Grounded Pdc, normal force (with the least holding force), slip and displacement against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(trace.time_s)
    pdc, force, slip = (np.asarray(x, dtype=float)
                        for x in (trace.grounded_pdc, trace.normal_force_n, trace.slip))
    figure, axes = plt.subplots(4, 1, sharex=True, figsize=(7.5, 8.5),
                                gridspec_kw={"height_ratios": [3, 3, 1.4, 1.6]})
    for j, finger in enumerate(row["fingers"]):
        axes[0].plot(t, pdc[:, j], label=finger)
        axes[1].plot(t, force[:, j], label=finger)
        moments = t[slip[:, j] > 0]
        axes[2].plot(moments, np.full(len(moments), j), "|", markersize=8)
    axes[1].axhline(row["least_holding_force_n"], color="k", linestyle=":", label="least holding force")
    axes[3].plot(t, trace.displacement_mm, color="k")
    axes[0].set_ylabel("grounded Pdc (counts)")
    axes[1].set_ylabel("normal force (N)")
    axes[2].set_yticks(range(len(row["fingers"])), row["fingers"])
    axes[2].set_ylim(-0.5, len(row["fingers"]) - 0.5)
    axes[2].set_ylabel("true slip")
    axes[3].set_ylabel("object moved (mm)")
    axes[3].set_xlabel("time (s)")
    axes[0].legend(loc="upper left", fontsize="small", ncol=min(5, len(row["fingers"])))
    axes[1].legend(loc="upper left", fontsize="small")
    outcome = "held" if row["success"] else f"dropped at {row['dropped_at_s']:.2f} s"
    axes[0].set_title(f"{row['hand']} {row['task']}, {row['n_fingers']} finger(s), {row['object_name']}, "
                      f"human {row['human']}, controller {row['controller']}: {outcome}")
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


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


def record_trial(spec: TrialSpec, out_dir: str | Path, predictors: dict[str, SlipPredictor] | None = None,
                 *, video: bool = True, progress: bool = False) -> dict[str, Any]:
    """Run one trial with its traces (and video) recorded; writes ``traces.png``, ``trial.gif`` and
    ``trial.json`` into ``out_dir``; returns the trial's row with the files' paths.

    ``progress``: a bar of the simulated seconds done, with the time left (it waits at 0 while the
    scene is built)."""
    from tqdm.auto import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trace = TrialTrace(video_fps=VIDEO_FPS if video else None)
    with tqdm(total=spec.seconds, desc="trial (building the scene)", disable=not progress,
              bar_format="{desc}{percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s simulated "
                         "[{elapsed}<{remaining}]") as bar:
        trace.time_s = _TickingTimes(bar)
        row = run_trial(spec, predictors, trace=trace)
    row["traces"] = str(plot_traces(trace, row, out / "traces.png"))
    if video:
        caption = f"{spec.hand} {spec.n_fingers} {spec.object_name}, {spec.controller}"
        row["video"] = str(write_video(trace.video_frames, out / "trial.gif", caption))
    (out / "trial.json").write_text(json.dumps(row, indent=2))
    return row
