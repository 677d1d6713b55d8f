"""Classifiers behind one interface, model files that refuse the wrong sensor or damage, ONNX
inference identical to scikit-learn, and the leave-one-object-out evaluation's outputs."""

from __future__ import annotations

import hashlib
import json
import pickle
import warnings
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier

from fingers_marl.agents.features import FeatureConfig
from fingers_marl.agents.inference import FastSlipInference, ForestClassifier
from fingers_marl.agents.predictors import (
    CLASSIFIERS,
    MODEL_MAGIC,
    SlipClassifier,
    SlipPredictor,
    build_training_set,
    classifier_to_onnx,
    load_predictor,
    make_classifier,
    train_slip_predictor,
)
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import DatasetWriter, SyntheticConfig, Trial, synthetic_trial
from fingers_marl.evaluation.predictor_eval import (
    PARTIAL_ROWS_FILE,
    EvaluationConfig,
    evaluate_predictors,
    train_from_datasets,
)

SMALL = {"random_forest": {"n_estimators": 10}, "gradient_boosting": {"max_iter": 10}}
PAC_TAU_H = {"biotac": 5, "biotac_sp": 50}


def trials(
    sensor: str,
    objects: tuple[str, ...] = ("ball", "box"),
    seed: int = 0,
    duration_s: float = 1.5,
    per_object: int = 2,
) -> list[Trial]:
    rng = np.random.default_rng(seed)
    cfg = SyntheticConfig(duration_s=duration_s, no_contact_s=0.2)
    return [
        synthetic_trial(sensor, rng, object_name=o, config=cfg) for o in objects for _ in range(per_object)
    ]


@pytest.fixture(scope="module")
def biotac_trials() -> list[Trial]:
    return trials("biotac")


def features_for(name: str, sensor: str = "biotac") -> FeatureConfig:
    return FeatureConfig("pac_band", PAC_TAU_H[sensor]) if name == "spectral" else FeatureConfig("raw_delta")


@pytest.mark.parametrize("name", CLASSIFIERS)
def test_common_interface(name: str, biotac_trials: list[Trial]) -> None:
    p = train_slip_predictor(
        biotac_trials,
        "biotac",
        features=features_for(name),
        tau_f_frames=1,
        classifier=name,
        classifier_params=SMALL.get(name),
    )
    x, y, _ = build_training_set(biotac_trials[:1], p.extractor(), 1)
    proba = p.classifier.predict_proba(x)
    labels = p.classifier.predict(x)
    assert proba.shape == (len(x), 3) and np.allclose(proba.sum(axis=1), 1.0)
    assert labels.shape == (len(x),) and set(np.unique(labels)) <= {0, 1, 2}
    assert np.mean(labels == y) > 0.7  # learns something on its own training data
    json.dumps(p.metadata())  # metadata is plain JSON


def test_proba_keeps_three_columns_when_a_class_is_missing() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(60, 4)).astype(np.float32)
    y = (x[:, 0] > 0).astype(int)  # classes 0 and 1 only: no slip in this training set
    clf = make_classifier("logistic_regression").fit(x, y)
    proba = clf.predict_proba(x)
    assert proba.shape == (60, 3) and np.all(proba[:, 2] == 0)


def test_spectral_threshold_is_fitted_on_training_data() -> None:
    rng = np.random.default_rng(1)
    n = 400
    pdc = np.where(np.arange(n) < 100, 0.0, 40.0)
    slip = np.arange(n) >= 250
    band = np.where(slip, rng.uniform(60, 120, n), rng.uniform(0, 40, n))
    x = np.stack([pdc, band], axis=1)
    y = np.where(pdc > 8, np.where(slip, 2, 1), 0)
    clf = make_classifier("spectral", pdc_column=0, band_column=1).fit(x, y)
    assert 40 <= clf.threshold_counts < 60
    assert np.array_equal(clf.predict(x), y)
    assert all(clf.predict_one(row) == lab for row, lab in zip(x, y, strict=True))
    with pytest.raises(FingersMarlError, match="kind='pac_band'"):
        train_slip_predictor(trials("biotac", per_object=1), "biotac", classifier="spectral")
    with pytest.raises(FingersMarlError, match="classifier='svm' is not allowed"):
        make_classifier("svm")


@pytest.mark.parametrize(
    ("sensor", "name", "feats"),
    [
        ("biotac", "random_forest", "raw_delta"),
        ("biotac_sp", "random_forest", "raw_delta"),
        ("biotac", "gradient_boosting", "window"),
        ("biotac", "logistic_regression", "raw_delta"),
        ("biotac_sp", "gradient_boosting", "pac_band"),
        ("biotac", "spectral", "pac_band"),
    ],
)
def test_fast_inference_labels_equal_sklearn_predict(sensor: str, name: str, feats: str) -> None:
    train = trials(sensor, duration_s=1.0 if sensor == "biotac_sp" else 1.5, per_object=1)
    cfg = {
        "raw_delta": FeatureConfig("raw_delta"),
        "window": FeatureConfig("window", 3),
        "pac_band": FeatureConfig("pac_band", PAC_TAU_H[sensor]),
    }[feats]
    p = train_slip_predictor(
        train,
        sensor,
        features=cfg,
        tau_f_frames=2,
        classifier=name,
        classifier_params=SMALL.get(name),
        max_rows=3000,
    )
    test = synthetic_trial(
        sensor,
        np.random.default_rng(7),
        object_name="can",
        config=SyntheticConfig(duration_s=0.4 if sensor == "biotac_sp" else 3.0, no_contact_s=0.1),
    )
    expected = p.classifier.predict(p.extractor().batch(test.counts, test.baseline_counts).astype(np.float32))
    fast = FastSlipInference(p, test.baseline_counts)
    assert fast.backend == {"spectral": "native", "random_forest": "forest"}.get(name, "onnx")
    got = np.array([fast.step(frame) for frame in test.counts])
    assert len(got) >= 300 and np.array_equal(got, expected)
    assert len(np.unique(expected)) >= 2  # the comparison covers more than one class
    if name == "random_forest":  # the forest through ONNX (the path before the compiled walk): the same
        onnx = FastSlipInference(p, test.baseline_counts, backend="onnx")
        assert onnx.backend == "onnx" and [onnx.step(frame) for frame in test.counts] == got.tolist()


@pytest.mark.parametrize("forest_type", [RandomForestClassifier, ExtraTreesClassifier])
def test_the_compiled_forest_gives_predict_probas_bits_missing_values_included(forest_type) -> None:
    """Trees grown on features with missing values (NaN goes where each node learnt to send it) and
    classes given as 0 and 2 only: probabilities bit for bit, labels as ``predict``'s."""
    rng = np.random.default_rng(11)
    x = rng.normal(size=(600, 12)).astype(np.float32)
    y = np.where(x[:, 0] + 0.5 * x[:, 3] > 0.2, 2, 0)
    x[rng.random(x.shape) < 0.1] = np.nan
    forest = forest_type(n_estimators=15, random_state=0).fit(x, y)
    walk = ForestClassifier(forest, x.shape[1])
    probe = rng.normal(size=(400, 12)).astype(np.float32)
    probe[rng.random(probe.shape) < 0.2] = np.nan
    proba = np.array([walk.predict_proba_one(row).copy() for row in probe])
    assert np.array_equal(proba, forest.predict_proba(probe))
    assert [walk.predict_one(row) for row in probe] == forest.predict(probe).tolist()
    assert set(forest.predict(probe)) == {0, 2}


def test_the_forest_backend_refuses_another_classifier(biotac_trials: list[Trial]) -> None:
    p = train_slip_predictor(biotac_trials, "biotac", classifier="gradient_boosting",
                             classifier_params=SMALL["gradient_boosting"], max_rows=2000)
    baseline = biotac_trials[0].baseline_counts
    assert FastSlipInference(p, baseline).backend == "onnx"  # "fast": ONNX where no forest
    with pytest.raises(FingersMarlError, match="compiled forest runs RandomForestClassifier"):
        FastSlipInference(p, baseline, backend="forest")


def test_conversion_failure_is_a_clear_error(biotac_trials: list[Trial]) -> None:
    class Threshold(SlipClassifier):
        name = "threshold"

        def fit(self, features, labels):  # noqa: ANN001, ANN201
            return self

        def predict(self, features):  # noqa: ANN001, ANN201
            return (features[:, 0] > 8).astype(np.int64)

        def predict_proba(self, features):  # noqa: ANN001, ANN201
            return np.eye(3)[self.predict(features)]

        def metadata(self):  # noqa: ANN201
            return {"classifier": self.name}

    p = train_slip_predictor(biotac_trials[:1], "biotac", classifier_params={"n_estimators": 2})
    p.classifier = Threshold()
    with pytest.raises(FingersMarlError, match="'threshold'.*no ONNX conversion.*backend='sklearn'"):
        classifier_to_onnx(p.classifier, 88)
    with pytest.raises(FingersMarlError, match="backend='sklearn'"):
        FastSlipInference(p, biotac_trials[0].baseline_counts)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fast = FastSlipInference(p, biotac_trials[0].baseline_counts, backend="auto")
    assert fast.backend == "sklearn" and any("falling back" in str(w.message) for w in caught)
    t = biotac_trials[0]
    assert [fast.step(f) for f in t.counts[:20]] == p.predict_trial(t.counts[:20], t.baseline_counts).tolist()


@pytest.fixture(scope="module")
def saved_model(
    tmp_path_factory: pytest.TempPathFactory, biotac_trials: list[Trial]
) -> tuple[Path, SlipPredictor]:
    p = train_slip_predictor(
        biotac_trials,
        "biotac",
        features=FeatureConfig("window", 3),
        tau_f_frames=5,
        classifier_params={"n_estimators": 5},
    )
    return p.save(tmp_path_factory.mktemp("models") / "biotac.fmslip"), p


def test_model_file_round_trip_carries_metadata(
    saved_model: tuple[Path, SlipPredictor], biotac_trials: list[Trial]
) -> None:
    path, p = saved_model
    q = load_predictor(path, sensor="biotac")
    t = biotac_trials[-1]
    assert np.array_equal(
        q.predict_trial(t.counts, t.baseline_counts), p.predict_trial(t.counts, t.baseline_counts)
    )
    meta = q.metadata()
    assert meta["features"]["kind"] == "window" and meta["tau_h_frames"] == 3 and meta["tau_f_frames"] == 5
    assert meta["sensor"] == "biotac" and meta["grounding"]["grounded_channels"] == [
        "pdc",
        "pac",
        "electrodes",
    ]
    assert len(meta["training_digest"]) == 64 and meta["code_version"] == p.code_version
    assert q._onnx is not None  # stored: the control loop needs no skl2onnx conversion at start-up
    # the digest is a function of the training data
    _, _, d1 = build_training_set(biotac_trials, p.extractor(), 5)
    _, _, d2 = build_training_set(biotac_trials[::-1], p.extractor(), 5)
    assert d1 == meta["training_digest"] != d2


def test_model_file_refuses_wrong_sensor_and_damage(
    saved_model: tuple[Path, SlipPredictor], tmp_path: Path
) -> None:
    path, _ = saved_model
    with pytest.raises(FingersMarlError, match=r"biotac\.fmslip.*trained for sensor 'biotac'.*'biotac_sp'"):
        load_predictor(path, sensor="biotac_sp")
    raw = path.read_bytes()
    cases = {
        "truncated": (raw[: len(raw) - 100], "truncated"),
        "flipped": (raw[:-50] + bytes([raw[-50] ^ 0xFF]) + raw[-49:], "SHA-256"),
        "header": (raw[:28] + b"[" + raw[29:], "JSON header"),
        "format": (
            raw.replace(b"fingers-marl-slip-predictor", b"fingers-marl-slip-predictoX", 1),
            "JSON header",
        ),
        "foreign": (b"PK\x03\x04 a zip file", "not a fingers-marl slip predictor"),
        "cut_header": (raw[:60], "header has no end"),
    }
    for name, (data, message) in cases.items():
        bad = tmp_path / f"{name}.fmslip"
        bad.write_bytes(data)
        with pytest.raises(FingersMarlError, match=f"{name}.fmslip.*{message}"):
            load_predictor(bad)
    with pytest.raises(FingersMarlError, match="missing.fmslip.*cannot be read"):
        load_predictor(tmp_path / "missing.fmslip")


def _with_payload(path: Path, name: str, data: bytes, *, version: int | None = None) -> bytes:
    """The model file at ``path`` with payload ``name`` replaced (sizes and digests made right)."""
    raw = path.read_bytes()
    end = raw.index(b"\n", len(MODEL_MAGIC))
    header = json.loads(raw[len(MODEL_MAGIC):end])
    body = raw[end + 1:]
    blobs = {e["name"]: body[e["offset"]:e["offset"] + e["size"]] for e in header["payloads"]}
    blobs[name] = data
    offset, entries = 0, []
    for key, blob in blobs.items():
        entries.append({"name": key, "offset": offset, "size": len(blob),
                        "sha256": hashlib.sha256(blob).hexdigest()})
        offset += len(blob)
    header["payloads"] = entries
    if version is not None:
        header["format_version"] = version
    return MODEL_MAGIC + json.dumps(header).encode() + b"\n" + b"".join(blobs.values())


def test_a_model_file_builds_only_trusted_types_and_never_a_pickle(
    saved_model: tuple[Path, SlipPredictor], tmp_path: Path
) -> None:
    import skops.io

    path, _ = saved_model
    foreign = tmp_path / "foreign.fmslip"  # a well-formed file whose classifier is some other type
    foreign.write_bytes(_with_payload(path, "classifier", skops.io.dumps(Fraction(1, 3))))
    with pytest.raises(FingersMarlError, match=r"foreign.fmslip' holds types this code does not trust: "
                                               r"\['fractions.Fraction'\]"):
        load_predictor(foreign)
    pickled = tmp_path / "pickled.fmslip"  # the first format: the classifier was a pickle
    pickled.write_bytes(_with_payload(path, "classifier", pickle.dumps(Fraction(1, 3)), version=1))
    with pytest.raises(FingersMarlError, match="pickled.fmslip' has format_version=1.*retrain"):
        load_predictor(pickled)
    not_zip = tmp_path / "not_zip.fmslip"
    not_zip.write_bytes(_with_payload(path, "classifier", pickle.dumps(Fraction(1, 3))))
    with pytest.raises(FingersMarlError, match="not_zip.fmslip' is damaged: its classifier cannot be read"):
        load_predictor(not_zip)


def test_inference_accepts_a_sensor_grounding(
    saved_model: tuple[Path, SlipPredictor], biotac_trials: list[Trial]
) -> None:
    from fingers_marl.sensors import Grounding

    _, p = saved_model
    t = biotac_trials[0]
    rest = t.counts[:10][:, None, :]
    g = Grounding.fit("biotac", rest)
    a = FastSlipInference(p, g)
    b = FastSlipInference(p, g.baseline_counts[0])
    assert [a.step(f) for f in t.counts[:50]] == [b.step(f) for f in t.counts[:50]]


def test_evaluation_writes_table_plot_and_summary(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    path = tmp_path / "allegro.h5"
    cfg = SyntheticConfig(duration_s=1.5, no_contact_s=0.2)
    with DatasetWriter(path, hand="allegro", sensor="biotac") as w:
        for obj in ("ball", "box", "can"):
            for _ in range(2):
                w.append(synthetic_trial("biotac", rng, object_name=obj, hand="allegro", config=cfg))
    config = EvaluationConfig(
        tau_f_frames=(0, 10),
        classifiers=("random_forest", "spectral"),
        feature_sets=(FeatureConfig("pac_band", 5),),
        classifier_params=SMALL,
        progress=False,
    )
    res = evaluate_predictors([path], tmp_path / "out", config)
    assert set(res.summary) == {"biotac"}
    summary = res.summary["biotac"]
    assert set(summary) == {"macro_f1_tau0", "balanced_accuracy_tau0", "f1_per_class_tau0", "slip_f1_tau10",
                            "beats_spectral_all_horizons"}  # every class held out: nothing omitted
    assert 0.0 <= summary["macro_f1_tau0"] <= 1.0 and isinstance(summary["beats_spectral_all_horizons"], bool)
    assert set(summary["f1_per_class_tau0"]) == {"no_contact", "contact", "slip"}
    assert 0.0 <= summary["balanced_accuracy_tau0"] <= 1.0
    folds = {r["fold"] for r in res.rows}
    assert folds == {"loo:ball", "loo:box", "test:can", "held_out", "loo_pooled"}
    for name in (
        "predictor_results.csv",
        "predictor_results.md",
        "macro_f1_vs_tau_f_biotac.png",
        "summary.json",
    ):
        assert (tmp_path / "out" / name).stat().st_size > 0
    assert "allegro" in res.label_agreement["biotac"]
    for row in res.rows:
        assert 0.0 <= row["f1_slip_vs_true_slip"] <= 1.0  # synthetic trials carry their true slip
    persistence = res.label_persistence["biotac"]
    assert persistence["slip_f1"][0] == 1.0  # the present label is the label at tau_f = 0
    assert persistence["slip_f1"][10] < 1.0  # slip starts and stops within the trials
    model = train_from_datasets(
        [path], "biotac", tmp_path / "m.fmslip", classifier_params={"n_estimators": 5}
    )
    assert load_predictor(tmp_path / "m.fmslip", sensor="biotac").training_digest == model.training_digest
    assert model.extra["objects"] == ["ball", "box"]


def _one_trial_per_object(tmp_path: Path, *, seed: int) -> Path:
    """A 1 s synthetic BioTac trial of each of ball, box and can in one collection file."""
    rng = np.random.default_rng(seed)
    path = tmp_path / "allegro.h5"
    cfg = SyntheticConfig(duration_s=1.0, no_contact_s=0.2)
    with DatasetWriter(path, hand="allegro", sensor="biotac") as w:
        for obj in ("ball", "box", "can"):
            w.append(synthetic_trial("biotac", rng, object_name=obj, hand="allegro", config=cfg))
    return path


def test_an_interrupted_evaluation_goes_on_from_its_finished_jobs(tmp_path: Path, monkeypatch) -> None:
    """Stopped at its 7th of 12 fits, a rerun fits only what was not finished and gives the rows of
    an uninterrupted run; another configuration does not reuse them; success removes the file."""
    from fingers_marl.evaluation import predictor_eval

    path = _one_trial_per_object(tmp_path, seed=3)
    config = EvaluationConfig(tau_f_frames=(0, 10), classifiers=("random_forest", "spectral"),
                              feature_sets=(FeatureConfig("pac_band", 5),), classifier_params=SMALL,
                              progress=False)
    real = predictor_eval.make_classifier
    fits = []

    def counting(*args, fail_at=None, **kwargs):
        fits.append(args[0])
        if len(fits) == fail_at:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    whole = evaluate_predictors([path], tmp_path / "whole", config).rows
    out = tmp_path / "out"
    monkeypatch.setattr(predictor_eval, "make_classifier", lambda *a, **k: counting(*a, fail_at=7, **k))
    with pytest.raises(KeyboardInterrupt):
        evaluate_predictors([path], out, config)
    partial = out / predictor_eval.PARTIAL_ROWS_FILE
    assert len(partial.read_text().splitlines()) == 2  # two jobs of three folds each were finished
    fits.clear()
    monkeypatch.setattr(predictor_eval, "make_classifier", lambda *a, **k: counting(*a, **k))
    resumed = evaluate_predictors([path], out, config).rows
    assert len(fits) == 6
    assert json.dumps(resumed) == json.dumps(whole)
    assert not partial.exists()

    fits.clear()
    monkeypatch.setattr(predictor_eval, "make_classifier", lambda *a, **k: counting(*a, fail_at=4, **k))
    with pytest.raises(KeyboardInterrupt):
        evaluate_predictors([path], out, config)  # leaves one job of this configuration
    fits.clear()
    monkeypatch.setattr(predictor_eval, "make_classifier", lambda *a, **k: counting(*a, **k))
    evaluate_predictors([path], out, replace(config, seed=1))
    assert len(fits) == 12


def test_the_grid_on_two_processes_gives_the_rows_of_one(tmp_path: Path) -> None:
    """Each feature set runs on a worker of its own; the rows, their order and the checkpoint's
    removal do not depend on how many."""
    path = _one_trial_per_object(tmp_path, seed=5)
    config = EvaluationConfig(tau_f_frames=(0, 2), classifiers=("random_forest", "spectral"),
                              feature_sets=(FeatureConfig("raw_delta"), FeatureConfig("pac_band", 5)),
                              classifier_params=SMALL, progress=False)
    one = evaluate_predictors([path], tmp_path / "one", config, workers=1)
    two = evaluate_predictors([path], tmp_path / "two", config, workers=2)
    assert json.dumps(two.rows) == json.dumps(one.rows)
    assert {r["features"] for r in two.rows} >= {"raw_delta", "pac_band"}
    assert two.summary == one.summary
    assert not (tmp_path / "two" / PARTIAL_ROWS_FILE).exists()


def test_the_selection_is_made_per_horizon_on_the_leave_one_object_out_folds():
    """Each horizon takes the configuration best at that horizon on the training objects' folds;
    the held-out scores of that configuration are the ones reported."""
    from fingers_marl.evaluation.predictor_eval import summarize

    def row(clf, features, fold, tau_f, macro, slip=0.5):
        return {"sensor": "biotac", "classifier": clf, "features": features, "tau_h": 5, "fold": fold,
                "tau_f": tau_f, "macro_f1": macro, "f1_slip": slip, "f1_slip_vs_true_slip": slip}

    rows = [
        # on the leave-one-object-out folds: window best at tau_f = 0, pac_band at 10 and on the mean
        row("random_forest", "window", "loo_pooled", 0, 0.95),
        row("random_forest", "window", "loo_pooled", 10, 0.70),
        row("random_forest", "pac_band", "loo_pooled", 0, 0.94),
        row("random_forest", "pac_band", "loo_pooled", 10, 0.80),
        row("random_forest", "window", "held_out", 0, 0.90, 0.81),
        row("random_forest", "window", "held_out", 10, 0.60),
        row("random_forest", "pac_band", "held_out", 0, 0.99),
        row("random_forest", "pac_band", "held_out", 10, 0.75, 0.72),
        row("spectral", "pac_band", "held_out", 0, 0.85),
        row("spectral", "pac_band", "held_out", 10, 0.76),
    ]
    summary, selected = summarize(rows, "biotac")
    assert selected["per_horizon"][0]["features"] == "window"
    assert selected["per_horizon"][10]["features"] == "pac_band"
    assert summary["macro_f1_tau0"] == 0.90  # window's held-out score, not the better pac_band's
    assert summary["slip_f1_tau10"] == 0.72
    assert summary["beats_spectral_all_horizons"] is False  # 0.75 < 0.76 at tau_f = 10
    single = selected["single_configuration"]
    assert single["features"] == "pac_band" and single["held_out_macro_f1"] == {0: 0.99, 10: 0.75}


def test_the_one_standard_error_rule_takes_the_simpler_model_only_when_the_folds_cannot_tell():
    """Gradient boosting beats a random forest on the pooled training folds by 0.01; the forest is
    taken when the best one's two object folds spread wider than that (standard error 0.02), the
    boosting when they agree (0.005). The plain best is reported beside the rule's choice."""
    from fingers_marl.evaluation.predictor_eval import summarize

    def rows_with_fold_spread(half_spread):
        out = []
        for clf, pooled, held in (("gradient_boosting", 0.92, 0.84), ("random_forest", 0.91, 0.87)):
            spread = half_spread if clf == "gradient_boosting" else 0.0
            for fold, macro in (("loo_pooled", pooled), ("loo:ball", pooled + spread),
                                ("loo:box", pooled - spread), ("held_out", held)):
                out.append({"sensor": "biotac", "classifier": clf, "features": "raw_delta", "tau_h": 2,
                            "fold": fold, "tau_f": 0, "macro_f1": macro, "f1_slip": held,
                            "f1_slip_vs_true_slip": held})
        out.append({"sensor": "biotac", "classifier": "spectral", "features": "pac_band", "tau_h": 5,
                    "fold": "held_out", "tau_f": 0, "macro_f1": 0.85, "f1_slip": 0.8,
                    "f1_slip_vs_true_slip": 0.8})
        return out

    summary, selected = summarize(rows_with_fold_spread(0.02), "biotac")
    assert selected["per_horizon"][0]["classifier"] == "random_forest"
    assert selected["rule_per_horizon"][0]["standard_error"] == pytest.approx(0.02)
    assert summary["macro_f1_tau0"] == 0.87 and summary["beats_spectral_all_horizons"] is True
    plain = selected["best_on_training_folds"]
    assert plain["per_horizon"][0]["classifier"] == "gradient_boosting"
    assert plain["held_out_macro_f1"] == {0: 0.84} and plain["beats_spectral_all_horizons"] is False

    summary, selected = summarize(rows_with_fold_spread(0.005), "biotac")
    assert selected["per_horizon"][0]["classifier"] == "gradient_boosting"
    assert summary["macro_f1_tau0"] == 0.84 and summary["beats_spectral_all_horizons"] is False
