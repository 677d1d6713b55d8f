"""A real tactile recording against the project (issue 20): import, held-out real objects, sim-to-real.

    python benchmarks/real_data.py FILE --sensor biotac_sp --rate-hz 93 [--rest REST] [--folds 5]
        [--sequences 60] [--trees 100] [--seed 0] [--out DIR]

FILE is a recording in the import format (docs/real_data.md): one row per frame, a sequence id, an
object name, a label (slip / stable, per frame or constant per sequence) and one column per channel.
The benchmark

1. imports it (``fingers_marl.evaluation.real_data.import_recording``);
2. ``real_heldout_macro_f1``: the project's evaluation trained on the real sequences, scored on
   held-out real objects (``--folds`` folds grouped by object), macro-F1 at tau_f = 0 of the
   predictor the selection picks;
3. ``sim_to_real_macro_f1``: a predictor trained only on simulated sequences for this sensor,
   rate and channel set (``fingers_marl.evaluation.sim_to_real``), applied to every real frame;
4. ``stat_factors``: each electrode statistic of the simulated sequences against the real one
   (``real_data.electrode_statistics``), as max(sim / real, real / sim).

Issue 20's targets on real recordings: sim_to_real_macro_f1 >= 0.70, real_heldout_macro_f1 >= 0.80,
every stat factor <= 1.5. The figures count on a real recording: docs/real_data.md, "The public BioTac SP
recording", says how to make one from the public BioTacSP-DoS recording (not shipped: its repository
has no licence) and what it gave. The tests run this on the real-like file of
``fingers_marl.evaluation.real_like``, whose figures say nothing about real data.
The last line printed is the JSON.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from fingers_marl.evaluation.datasets import DatasetReader
from fingers_marl.evaluation.predictor_eval import EvaluationConfig, evaluate_predictors, score
from fingers_marl.evaluation.real_data import electrode_statistics, import_recording, stat_factors
from fingers_marl.evaluation.sim_to_real import SimToRealConfig, simulate_sequences, train_sim_to_real

TARGETS = {"sim_to_real_macro_f1": 0.70, "real_heldout_macro_f1": 0.80, "stat_factor_max": 1.5}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("--sensor", required=True, choices=("biotac", "biotac_sp"))
    parser.add_argument("--rate-hz", type=float, required=True)
    parser.add_argument("--rest", default=None, help="a rest recording of the sensor (else first frames)")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--sequences", type=int, default=60, help="simulated sequences per class")
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated sequences")
    parser.add_argument("--out", default=None, help="keep the outputs here (default a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        out.mkdir(parents=True, exist_ok=True)
        imported = import_recording(args.file, out / "real.h5", sensor=args.sensor, rate_hz=args.rate_hz,
                                    rest_path=args.rest)
        print(f"imported: {json.dumps(imported.to_dict())}")
        with DatasetReader(out / "real.h5") as reader:
            real = list(reader.iter_trials())
        trees = {"random_forest": {"n_estimators": args.trees}}
        config = EvaluationConfig(tau_f_frames=(0,), classifiers=("random_forest", "logistic_regression"),
                                  classifier_params=trees, train_objects=None, test_objects=(),
                                  folds=args.folds, progress=False)
        held = evaluate_predictors([out / "real.h5"], out / "real_eval", config)
        summary = held.summary[args.sensor]
        print(f"held-out real objects: {json.dumps(summary)}")
        sim_config = SimToRealConfig(sensor=args.sensor, frame_rate_hz=args.rate_hz,
                                     channels=tuple(imported.channels), sequences_per_class=args.sequences,
                                     seed=args.seed)
        predictor = train_sim_to_real(out / "sim_to_real.model", sim_config,
                                      classifier_params=trees["random_forest"])
        predictor.check_recording(imported.channels, imported.frame_rate_hz)
        truth = np.concatenate([t.labels for t in real])
        # the simulated-data predictor was trained grounded on each sequence's first frames: ground the
        # real sequences the same way, whatever the import grounded them on
        first = sim_config.baseline_frames
        pred = np.concatenate([predictor.predict_trial(t.counts, t.counts[:first].mean(axis=0))
                               for t in real])
        labelled = truth >= 0
        sim_scores = score(truth[labelled].astype(np.int64), pred[labelled])
        sim_stats = electrode_statistics(simulate_sequences(sim_config), args.sensor)
        real_stats = electrode_statistics(real, args.sensor)
        factors = stat_factors(sim_stats, real_stats)
        print(f"electrode statistics, simulated: {json.dumps(sim_stats)}")
        print(f"electrode statistics, real: {json.dumps(real_stats)}")
        result = {
            "sim_to_real_macro_f1": sim_scores.macro_f1,
            "sim_to_real_balanced_accuracy": sim_scores.balanced_accuracy,
            "real_heldout_macro_f1": summary.get("macro_f1_tau0"),
            "real_heldout_balanced_accuracy": summary.get("balanced_accuracy_tau0"),
            "stat_factors": factors,
            "targets": TARGETS,
            "n_real_sequences": imported.n_trials,
            "real_objects": len(imported.objects),
        }
        print(json.dumps(result))


if __name__ == "__main__":
    main()
