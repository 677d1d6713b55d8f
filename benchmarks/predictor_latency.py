"""Single-frame slip decision latency: incremental feature update + ONNX forest, beside scikit-learn.

The control loop of a BioTac SP finger runs at 1 kHz (one frame per ms), so one decision must take
a small part of a millisecond; docs/sources.md section 7 measured scikit-learn's single-sample predict of
a 50-tree forest at 2.4 ms, onnxruntime at 11 us median. This benchmark trains a 50-tree random
forest on synthetic BioTac SP trials (raw_delta features, 64 values), then times ~5000 frames of a
held-out trial through ``FastSlipInference.step`` (the full decision) and, on the same frames and
model, scikit-learn's own ``predict`` on one row. It checks the labels agree and prints a final
JSON line: p50_us, p99_us (ONNX path), sklearn_p50_us, sklearn_p99_us, target_p99_us.

    python benchmarks/predictor_latency.py [--frames 5000] [--sklearn-frames 300]
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np

from fingers_marl.agents.features import FeatureConfig
from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.evaluation.datasets import SyntheticConfig, synthetic_trial

TARGET_P99_US = 50.0  # issue 5: single-frame decision p99 <= 50 us
SENSOR = "biotac_sp"


def percentiles_us(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=5000, help="frames timed through the fast path")
    ap.add_argument("--sklearn-frames", type=int, default=300, help="frames timed through sklearn predict")
    ap.add_argument("--trees", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    train = [
        synthetic_trial(SENSOR, rng, object_name=o, config=SyntheticConfig(duration_s=4.0, p_target_counts=p))
        for o in ("ball", "box")
        for p in (20.0, 50.0, 80.0)
    ]
    t0 = time.perf_counter()
    predictor = train_slip_predictor(
        train,
        SENSOR,
        features=FeatureConfig("raw_delta"),
        tau_f_frames=0,
        classifier="random_forest",
        classifier_params={"n_estimators": args.trees},
        seed=args.seed,
    )
    fit_s = time.perf_counter() - t0
    n_test_s = max(args.frames, args.sklearn_frames) / 1000.0 + 0.5
    test = synthetic_trial(SENSOR, rng, object_name="can", config=SyntheticConfig(duration_s=n_test_s))
    frames = test.counts[: args.frames]

    fast = FastSlipInference(predictor, test.baseline_counts, backend="onnx")
    for f in frames[:200]:  # warm-up: caches, ONNX arena
        fast.step(f)
    fast.reset()
    gc.collect()
    gc.disable()
    fast_ns, fast_labels = [], []
    clock = time.perf_counter_ns
    for f in frames:
        t = clock()
        label = fast.step(f)
        fast_ns.append(clock() - t)
        fast_labels.append(label)
    gc.enable()

    # scikit-learn on the same model and the same feature rows, one row per call
    extractor = predictor.extractor()
    x = extractor.batch(frames, test.baseline_counts).astype(np.float32)
    est = predictor.classifier.estimator  # scikit-learn's own RandomForestClassifier
    sk_ns, sk_labels = [], []
    for i in range(min(args.sklearn_frames, len(x))):
        row = x[i : i + 1]
        t = clock()
        sk_labels.append(int(est.predict(row)[0]))
        sk_ns.append(clock() - t)
    batch_labels = predictor.classifier.predict(x)
    agree = bool(np.array_equal(np.asarray(fast_labels), batch_labels))
    p50, p99 = percentiles_us(fast_ns)
    sk50, sk99 = percentiles_us(sk_ns)
    print(
        f"trained {args.trees}-tree forest on {predictor.extra['n_rows']} frames in {fit_s:.1f} s; "
        f"{extractor.dim} features ({SENSOR}, raw_delta)"
    )
    print(f"fast path (feature update + ONNX): p50 {p50:.1f} us, p99 {p99:.1f} us over {len(fast_ns)} frames")
    print(f"scikit-learn predict (1 row):      p50 {sk50:.1f} us, p99 {sk99:.1f} us over {len(sk_ns)} frames")
    print(f"labels identical to scikit-learn: {agree}")
    print(
        json.dumps(
            {
                "p50_us": round(p50, 2),
                "p99_us": round(p99, 2),
                "sklearn_p50_us": round(sk50, 2),
                "sklearn_p99_us": round(sk99, 2),
                "target_p99_us": TARGET_P99_US,
                "meets_target": p99 <= TARGET_P99_US,
                "labels_identical": agree,
                "frames": len(fast_ns),
                "sklearn_frames": len(sk_ns),
                "n_trees": args.trees,
                "n_features": extractor.dim,
                "sensor": SENSOR,
            }
        )
    )


if __name__ == "__main__":
    main()
