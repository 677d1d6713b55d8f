"""Slip-predictor accuracy on held-out objects (issue 5): collect, evaluate, print the issue's JSON.

Runs the paper's data collection (``fingers_marl.evaluation.collection``) for one or both hands into
``DIR/collect/HAND.h5`` (resuming a file that is already there), then the predictor evaluation
(``fingers_marl.evaluation.predictor_eval``: leave-one-object-out over ball and box, can and cup
held out, tau_f in {0, 1, 2, 5, 10} frames) into ``DIR/predictor_eval_HANDS/``. Prints the label agreement
per hand, the selected predictor per sensor, and a final JSON line::

    {"biotac": {"macro_f1_tau0", "slip_f1_tau10", "beats_spectral_all_horizons"},
     "biotac_sp": {...}, "targets": {...}, "meets_targets": {sensor: {"met", "per_target",
     "not_measurable"}}}

Issue 5's targets: macro-F1 >= 0.85 at tau_f = 0 and slip-class F1 >= 0.70 at tau_f = 10 frames on
held-out objects, and the best learned predictor beating the spectral baseline at every horizon.

    python benchmarks/predictor_accuracy.py --dir /tmp/acc [--hand allegro] [--quick-collect]
        [--quick-eval] [--restart]

``--quick-collect`` uses ``CollectionProtocol.quick()`` (one trial per pressure, short surveys);
``--quick-eval`` uses ``EvaluationConfig.quick()`` (small forests, fewer rows). The full run (both
hands, full collection, full evaluation) takes hours: the BioTac grid alone ran 146 of its 240
fits in 75 min on one core; an interrupted evaluation goes on from the fits it finished.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fingers_marl.evaluation.collection import CollectionProtocol, collect, summarize_collection
from fingers_marl.evaluation.predictor_eval import EvaluationConfig, evaluate_predictors

HANDS = ("allegro", "wessling")
TARGETS = {"macro_f1_tau0": 0.85, "slip_f1_tau10": 0.70, "beats_spectral_all_horizons": True}


def meets(summary: dict) -> dict:
    """Each target against a sensor's summary: met or not where the figure is there; a figure the data
    cannot support (listed under the summary's ``omitted``, with why) is not measurable, never a pass.

    Returns ``{"met": True | False | None, "per_target": {name: bool}, "not_measurable": {name: why}}``:
    ``met`` is False when a measured target fails, None ("not measurable") when none fails but some
    could not be measured, True only when every target was measured and met.
    """
    omitted = summary.get("omitted", {})
    per_target, not_measurable = {}, {}
    for name, target in TARGETS.items():
        if name not in summary:
            not_measurable[name] = omitted.get(name, "the summary neither gives this figure nor says why")
        elif isinstance(target, bool):
            per_target[name] = summary[name] is target
        else:
            per_target[name] = summary[name] >= target
    met = False if not all(per_target.values()) else None if not_measurable else True
    return {"met": met, "per_target": per_target, "not_measurable": not_measurable}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", required=True, help="data directory (collections and evaluation output)")
    ap.add_argument("--hand", action="append", choices=HANDS, help="repeatable; default both")
    ap.add_argument("--quick-collect", action="store_true", help="one trial per pressure, short surveys")
    ap.add_argument("--quick-eval", action="store_true", help="small models, fewer rows")
    ap.add_argument("--restart", action="store_true", help="collect anew instead of resuming")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    out = Path(args.dir)
    protocol = CollectionProtocol().quick() if args.quick_collect else CollectionProtocol()
    paths = []
    for hand in args.hand or HANDS:
        path = collect(hand, out / "collect" / f"{hand}.h5", protocol=protocol, seed=args.seed,
                       resume=not args.restart)
        info = summarize_collection(path)
        print(f"{hand}: {info['single_finger_trials']} single-finger trials, {info['frames']} frames, "
              f"labels {info['label_counts']}, agreement {json.dumps(info['label_agreement'])}", flush=True)
        paths.append(path)
    config = EvaluationConfig.quick() if args.quick_eval else EvaluationConfig()
    hands = "_".join(args.hand or HANDS)
    result = evaluate_predictors(paths, out / f"predictor_eval_{hands}", config)
    for sensor, sel in result.selected.items():
        print(f"{sensor}: selected {json.dumps(sel)}")
    print(f"label agreement per hand: {json.dumps(result.label_agreement)}")
    print(f"label persistence (present label held tau_f frames): {json.dumps(result.label_persistence)}")
    final = dict(result.summary)
    final["targets"] = TARGETS
    final["meets_targets"] = {sensor: meets(s) for sensor, s in result.summary.items()}
    print(json.dumps(final))


if __name__ == "__main__":
    main()
