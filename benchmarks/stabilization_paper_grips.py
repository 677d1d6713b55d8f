"""The paper's grips under human pushes, every finger on its own slip-predictive law, beside 'hold'.

Configurations (paper, Fig. grip stabilisation and Sec. One Finger Control): the PA-10 finger with a
human finger (joint holding), one finger pinning the box, two fingers on the tuna can, three on the
ball (tripod), four on the box, five on the plastic cup (Wessling only). Predictors come from
``fingers-marl train`` (DATA_DIR/models). Prints the per-configuration table and a final JSON line with
the success rate and median settled safety margin (least finger) per controller.

    python benchmarks/stabilization_paper_grips.py --data-dir runs [--seeds 2] [--seconds 2]
        [--human push] [--l-max 5] [--workers N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fingers_marl.agents.slip_control import ControlLaw
from fingers_marl.evaluation.report import summarize, write_report
from fingers_marl.evaluation.stabilize import TrialSpec
from fingers_marl.evaluation.sweep import settle_window_for, sweep

PAPER_GRIPS = [("joint_hold", "pa10", 1, "box"), ("pin", "allegro", 1, "box"),
               ("pin", "wessling", 1, "box"),
               ("grip", "allegro", 2, "can"), ("grip", "wessling", 2, "can"),
               ("grip", "allegro", 3, "ball"), ("grip", "wessling", 3, "ball"),
               ("grip", "allegro", 4, "box"), ("grip", "wessling", 4, "box"),
               ("grip", "wessling", 5, "cup")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", default="runs")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--human", default="push")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--l-max", type=float, default=None,
                        help=f"the law's cap on l (default {ControlLaw().l_max}); own results folder")
    args = parser.parse_args()
    law = None if args.l_max is None else ControlLaw(l_max=args.l_max)
    specs = [TrialSpec(task, hand, n, obj, args.human, seed, controller, args.seconds,
                       settle_window_s=settle_window_for(args.seconds))
             for task, hand, n, obj in PAPER_GRIPS for controller in ("slip", "hold")
             for seed in range(args.seeds)]
    out = Path(args.data_dir) / ("paper_grips" if law is None else f"paper_grips_l_max_{args.l_max:g}")
    rows = sweep(specs, out / "results.jsonl", Path(args.data_dir) / "models", law, workers=args.workers)
    print(write_report(rows, out).read_text())
    result = {}
    for controller in ("slip", "hold"):
        ran = [r for r in rows if r["controller"] == controller and r.get("success") is not None]
        margins = [min(r["safety_margin"]) for r in ran if r["success"]]
        planned = sum(r["controller"] == controller for r in rows)
        result[controller] = {"trials": len(ran), "not_built": planned - len(ran),
                              "success_rate": float(np.mean([r["success"] for r in ran])) if ran else None,
                              "median_min_safety_margin": float(np.median(margins)) if margins else None}
    result["configurations"] = summarize(rows)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
