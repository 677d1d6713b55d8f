"""Every controller on a few grips under human disturbances: success, weakest settled margin, slip.

Grips: the Allegro finger pinning the box, the Allegro tripod on the ball, the Wessling 2-finger
can; disturbances ``push`` and ``tap``; each controller of ``CONTROLLERS``; ``--seeds`` seeds of
``--seconds`` each. Predictors (for ``slip`` and ``release``) come from ``fingers-marl train``
(DATA_DIR/models). ``--disturbance-scale`` multiplies the profiles' magnitudes (their
``force_n`` and ``torque_nm``), for disturbances that the grips started at 1.3 times their least force notice.
Prints a Markdown table per grip and per controller, then one JSON line (per controller: trials,
success rate, median weakest settled margin over held trials, mean slip fraction).

    python benchmarks/controllers.py --data-dir D [--seeds 2] [--seconds 2] [--disturbance-scale 4]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from fingers_marl.agents import humans
from fingers_marl.agents.baselines import CONTROLLERS
from fingers_marl.evaluation.stabilize import TrialSpec, load_predictors, run_trial

GRIPS = [("pin", "allegro", 1, "box"), ("grip", "allegro", 3, "ball"), ("grip", "wessling", 2, "can")]
HUMANS = ("push", "tap")
#: the settled margin is the mean force over the episode's last half second (TrialSpec's default)
SETTLE_WINDOW_S = 0.5


def _scale_disturbances(scale: float) -> None:
    for name in HUMANS:
        profile = humans.DISTURBANCE_PROFILES[name]
        scaled = dataclasses.replace(profile, force_n=profile.force_n * scale,
                                     torque_nm=profile.torque_nm * scale)
        humans.DISTURBANCE_PROFILES[name] = scaled


def _rows(args: argparse.Namespace) -> list[dict]:
    predictors = load_predictors(Path(args.data_dir) / "models")
    rows = []
    for task, hand, n, obj in GRIPS:
        for human in HUMANS:
            for controller in CONTROLLERS:
                for seed in range(args.seeds):
                    spec = TrialSpec(task, hand, n, obj, human, seed, controller, args.seconds,
                                     settle_window_s=min(SETTLE_WINDOW_S, args.seconds / 2))
                    rows.append(run_trial(spec, predictors))
    return rows


def _cell(row: dict) -> tuple:
    return row["task"], row["hand"], row["n_fingers"], row["object_name"], row["human"], row["controller"]


def _table(rows: list[dict]) -> list[str]:
    lines = ["| grip | human | controller | success | weakest settled margin (per seed; * dropped) | "
             "mean slip fraction (per seed) |", "|---|---|---|---|---|---|"]
    for task, hand, n, obj in GRIPS:
        for human in HUMANS:
            for controller in CONTROLLERS:
                key = (task, hand, n, obj, human, controller)
                cell = [r for r in rows if _cell(r) == key]
                margins = " / ".join(f"{min(r['safety_margin']):.2f}" + ("" if r["success"] else "*")
                                     for r in cell)
                slips = " / ".join(f"{np.mean(r['slip_fraction']):.3f}" for r in cell)
                lines.append(f"| {hand} {n} {obj} | {human} | {controller} | "
                             f"{np.mean([r['success'] for r in cell]):.2f} | {margins} | {slips} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", default="runs")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--disturbance-scale", type=float, default=1.0)
    args = parser.parse_args()
    _scale_disturbances(args.disturbance_scale)
    rows = _rows(args)
    print("\n".join(_table(rows)))
    result = {}
    for controller in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == controller]
        held = [min(r["safety_margin"]) for r in mine if r["success"]]
        result[controller] = {
            "trials": len(mine), "success_rate": float(np.mean([r["success"] for r in mine])),
            "median_min_safety_margin": float(np.median(held)) if held else None,
            "mean_slip_fraction": float(np.mean([np.mean(r["slip_fraction"]) for r in mine]))}
    print(json.dumps({"disturbance_scale": args.disturbance_scale, "seeds": args.seeds,
                      "seconds": args.seconds, "controllers": result}))


if __name__ == "__main__":
    main()
