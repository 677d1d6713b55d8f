"""The scene demo: build a task scene, let the fingers hold their set-points, record and plot forces.

It shows the world and its per-fingertip contact state end to end, before any controller runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fingers_marl.scenes.builders import build_scene, default_fingers
from fingers_marl.world import World


def run_demo(*, task: str, hand: str, n_fingers: int, object_name: str, seconds: float,
             out_dir: str | Path) -> dict:
    """Run the demo; writes ``forces.png`` and ``summary.json`` into ``out_dir`` and returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with World() as world:
        fingers = default_fingers(hand, n_fingers)
        scene = build_scene(world, task, hand, fingers, object_name)
        rows = scene.finger_rows()
        n_steps = int(round(seconds / world.settings.dt_s))
        normal = np.zeros((n_steps, len(rows)))
        tangential = np.zeros((n_steps, len(rows)))
        for k in range(n_steps):
            contact = world.step()
            normal[k] = contact.normal_force_n[rows]
            tangential[k] = contact.tangential_force_magnitude_n[rows]
        position, _ = world.body_pose(scene.object_id)
        moved_mm = float(np.linalg.norm(position - scene.hold_position_m) * 1e3)
    time_s = np.arange(1, n_steps + 1) * world.settings.dt_s
    figure, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    for j, finger in enumerate(scene.active_fingers):
        axes[0].plot(time_s, normal[:, j], label=finger)
        axes[1].plot(time_s, tangential[:, j], label=finger)
    axes[0].axhline(scene.least_holding_force_n, color="k", linestyle=":", label="least holding force")
    axes[0].set_ylabel("normal force (N)")
    axes[1].set_ylabel("tangential force (N)")
    axes[1].set_xlabel("time after the grasp (s)")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title(f"{hand}, {task}, {len(fingers)} finger(s), {object_name}")
    figure.tight_layout()
    figure.savefig(out / "forces.png", dpi=120)
    plt.close(figure)
    summary = {
        "task": scene.task, "hand": hand, "fingers": list(scene.active_fingers), "object": object_name,
        "seconds": seconds, "object_moved_mm": moved_mm,
        "least_holding_force_n": scene.least_holding_force_n,
        "final_normal_force_n": dict(zip(scene.active_fingers, normal[-1].round(4).tolist(), strict=True)),
        "plot": str(out / "forces.png"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
