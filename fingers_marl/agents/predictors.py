"""Slip classifiers behind one interface, and the SlipPredictor model file a finger agent loads.

Classifiers (docs/sources.md section 3, the lab's slip_prediction_framework compared these and more):

=====================  ===========================================================================
name                   model
=====================  ===========================================================================
random_forest          scikit-learn RandomForestClassifier (the lab's best with delta features)
gradient_boosting      HistGradientBoostingClassifier
logistic_regression    StandardScaler + LogisticRegression
spectral               Fishel-style baseline: no contact if grounded Pdc <= T_contact, else slip if
                       the Pac 30..200 Hz band amplitude exceeds a threshold fitted on training data
=====================  ===========================================================================

Model file (one file, ``.fmslip``)::

    line 1   b"FINGERS-MARL-SLIP-PREDICTOR\\n"
    line 2   JSON header: format_version, metadata, payloads [{name, offset, size, sha256}]
    rest     payloads back to back: "classifier" (skops), optionally "onnx" (ONNX model)

Loading checks the header, every payload's size and SHA-256 and the sensor, and raises a
``FingersMarlError`` naming the file and what is wrong. The classifier payload is written with
skops (``skops.io``), which stores an object's state as data and on loading builds only types it
is told to trust: skops's own list (scikit-learn's estimators, numpy) and
:data:`TRUSTED_CLASSIFIER_TYPES`. A file naming any other type is refused, so a model file can
never run code (a pickle could). Files of format version 1 held a pickle and are refused too.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import json
import subprocess
import warnings
import zipfile
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fingers_marl.agents.features import (
    FEATURE_QUANTUM_COUNTS,
    RAW_DELTA,
    FeatureConfig,
    FeatureExtractor,
    resolve_spec,
    shift_for_horizon,
)
from fingers_marl.constants import CONTACT, CONTACT_THRESHOLD_COUNTS, NO_CONTACT, SLIP
from fingers_marl.errors import FingersMarlError, check_choice

CLASSES: tuple[int, ...] = (NO_CONTACT, CONTACT, SLIP)
CLASSIFIERS: tuple[str, ...] = ("random_forest", "gradient_boosting", "logistic_regression", "spectral")
#: the lab's random forest had 200 trees (docs/sources.md section 3); 30 here, measured
#: (docs/results.md "One finger's whole decision"): on the held-out can and cup 200 trees add 0.003..0.004 of
#: macro-F1 and slip F1 over 30, and cost a finger's decision 154 against 94 us at p99, over the
#: 100 us a frame of the 1 kHz BioTac SP leaves one finger of five on one core
RANDOM_FOREST_TREES = 30
#: forest settings for objects never seen in training (assumption, measured on the Allegro collection:
#: held-out macro-F1 +0.01..0.03 at tau_f 0 and 10 against min_samples_leaf=2, all features per
#: split): leaves of 20 frames and 30 % of the features per split keep the trees off trial-specific
#: detail, and per-tree balanced class weights keep the rarer slip class from being outvoted
RANDOM_FOREST_DEFAULTS: dict = {
    "min_samples_leaf": 20, "max_features": 0.3, "class_weight": "balanced_subsample",
}
#: the electrodes' rest noise, counts: the noisiest sensor's median per electrode (docs/sources.md
#: section 2: medians 4..7 per sensor, 7.28 on the shipped recording)
ELECTRODE_REST_NOISE_COUNTS = 7.28
#: standard deviations of the electrodes' grounded mean at rest that a contact must exceed: at 4 a
#: sensor at rest reads "contact" in fewer than 1 frame in 10**4 (Gaussian tail)
CONTACT_NOISE_MARGIN = 4.0


@dataclass(frozen=True)
class ContactTest:
    """How a predictor tells contact from none with the channels it has: the mean of the grounded
    ``channel`` values, times ``sign``, above ``threshold_counts``."""

    channel: str
    sign: float
    threshold_counts: float
    source: str


def contact_tests(n_electrodes: int) -> dict[str, ContactTest]:
    """The contact tests by channel, the preferred first. Pdc: the practice with real BioTacs
    (docs/sources.md sections 2, 3). Electrodes (a recording without Pdc): they fall when the skin
    over them is pressed (docs/sources.md section 2), so contact is their grounded mean below
    minus ``CONTACT_NOISE_MARGIN`` standard deviations of that mean at rest."""
    noise_of_mean = ELECTRODE_REST_NOISE_COUNTS / np.sqrt(n_electrodes)
    return {
        "pdc": ContactTest("pdc", 1.0, CONTACT_THRESHOLD_COUNTS,
                           "grounded Pdc above 8 counts (docs/sources.md sections 2, 3)"),
        "electrodes": ContactTest("electrodes", -1.0, float(CONTACT_NOISE_MARGIN * noise_of_mean),
                                  "grounded electrode mean below -4 standard deviations of its rest noise "
                                  "(docs/sources.md section 2)"),
    }


def contact_test_for(extractor: FeatureExtractor) -> tuple[ContactTest, slice]:
    """The contact test of the channels ``extractor`` uses, and where its columns sit."""
    spec = extractor.spec
    for test in contact_tests(int(spec.channel_slices["electrodes"].stop
                                  - spec.channel_slices["electrodes"].start)).values():
        if test.channel in extractor.config.channels:
            sl = spec.channel_slices[test.channel]
            first = extractor.column(extractor._channel_names()[sl.start])
            return test, slice(first, first + sl.stop - sl.start)
    raise FingersMarlError(
        f"features of channels {list(extractor.config.channels)} have no contact test; it needs 'pdc' or "
        "'electrodes'"
    )


#: how far a recording's frame rate may be from a predictor's (assumption: 2 % keeps a 50-frame
#: window or horizon within one frame of its length)
RATE_TOLERANCE = 0.02
MODEL_MAGIC = b"FINGERS-MARL-SLIP-PREDICTOR\n"
MODEL_FORMAT_VERSION = 2  # 1: the classifier was a pickle (refused since)
#: the types beyond skops's default trusted ones that a model file's classifier may hold: this
#: module's wrappers and scikit-learn's tree internals (their state is arrays)
TRUSTED_CLASSIFIER_TYPES = frozenset({
    "fingers_marl.agents.predictors.SklearnSlipClassifier",
    "fingers_marl.agents.predictors.SpectralBaseline",
    "sklearn.tree._tree.Tree",
    "sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",
})
#: the classifier payload is a zip archive (skops): deflated at this level
CLASSIFIER_COMPRESS_LEVEL = 6
_MAX_HEADER_BYTES = 16 * 1024 * 1024


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """Package version plus the git commit when run from a checkout (recorded in data and models)."""
    try:
        version = importlib_metadata.version("fingers-marl")
    except importlib_metadata.PackageNotFoundError:
        version = "0+unknown"
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if out.returncode == 0 and out.stdout.strip():
            version += "+g" + out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return version


# ----------------------------------------------------------------------------------------------
# Classifiers


class SlipClassifier(ABC):
    """fit / predict / predict_proba / metadata; labels are codes 0, 1, 2; proba has those 3 columns."""

    name: str = ""

    @abstractmethod
    def fit(self, features: np.ndarray, labels: np.ndarray) -> SlipClassifier: ...

    @abstractmethod
    def predict(self, features: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def predict_proba(self, features: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def metadata(self) -> dict[str, Any]: ...


def _check_xy(features: np.ndarray, labels: np.ndarray | None = None) -> None:
    if features.ndim != 2:
        raise FingersMarlError(f"features has shape {features.shape}; expected (n_samples, n_features)")
    if labels is not None:
        if labels.shape != (features.shape[0],):
            raise FingersMarlError(f"labels has shape {labels.shape}; expected ({features.shape[0]},)")
        bad = np.setdiff1d(np.unique(labels), CLASSES)
        if bad.size:
            raise FingersMarlError(f"labels contain {bad.tolist()}; allowed codes are {list(CLASSES)}")
        if features.shape[0] == 0:
            raise FingersMarlError("features has 0 rows; cannot fit a classifier on no data")


class SklearnSlipClassifier(SlipClassifier):
    """A scikit-learn estimator behind the common interface (3 probability columns always).

    Native thread pools (OpenMP in HistGradientBoosting, BLAS) are limited to ``n_threads``: on a
    2-core machine shared with other work an unlimited OpenMP pool made a fit several times slower.
    """

    def __init__(self, name: str, estimator: Any, params: dict[str, Any], n_threads: int = 1) -> None:
        self.name = name
        self.estimator = estimator
        self.params = dict(params)
        self.n_threads = int(n_threads)
        self.n_features: int | None = None

    def _limits(self, n_rows: int) -> Any:
        """Cap native threads for real work; a few rows are not worth the ~ms threadpoolctl costs."""
        if n_rows < 256:
            return contextlib.nullcontext()
        from threadpoolctl import threadpool_limits

        return threadpool_limits(limits=self.n_threads)

    def fit(self, features: np.ndarray, labels: np.ndarray) -> SklearnSlipClassifier:
        _check_xy(features, labels)
        with self._limits(features.shape[0]):
            self.estimator.fit(features, np.asarray(labels, dtype=np.int64))
        self.n_features = int(features.shape[1])
        return self

    @property
    def classes_(self) -> np.ndarray:
        return np.asarray(self.estimator.classes_)

    def predict(self, features: np.ndarray) -> np.ndarray:
        _check_xy(features)
        with self._limits(features.shape[0]):
            return np.asarray(self.estimator.predict(features), dtype=np.int64)

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        _check_xy(features)
        with self._limits(features.shape[0]):
            p = self.estimator.predict_proba(features)
        out = np.zeros((features.shape[0], len(CLASSES)))
        out[:, self.classes_.astype(int)] = p
        return out

    def metadata(self) -> dict[str, Any]:
        return {
            "classifier": self.name,
            "estimator": type(self.estimator).__name__,
            "params": _jsonable(self.params),
            "n_features": self.n_features,
        }


class SpectralBaseline(SlipClassifier):
    """Fishel-style spectral slip detector (docs/sources.md section 3): thresholded Pac 30..200 Hz amplitude.

    Needs features with a Pac band column (kind "pac_band") and a contact test (``contact_tests``):
    grounded Pdc in column ``pdc_column`` above ``contact_threshold_counts``, or, for data without
    Pdc, the mean of columns ``pdc_column .. contact_stop`` (the grounded electrodes) times
    ``contact_sign`` above it. The slip threshold is the one that maximises slip-class F1 on the
    training frames in contact.
    """

    name = "spectral"

    def __init__(
        self, pdc_column: int, band_column: int, contact_threshold_counts: float = CONTACT_THRESHOLD_COUNTS,
        contact_stop: int | None = None, contact_sign: float = 1.0,
    ) -> None:
        self.pdc_column = int(pdc_column)
        self.band_column = int(band_column)
        self.contact_threshold_counts = float(contact_threshold_counts)
        self.contact_stop = self.pdc_column + 1 if contact_stop is None else int(contact_stop)
        self.contact_sign = float(contact_sign)
        self.threshold_counts: float | None = None

    def _span(self) -> tuple[int, int, float]:
        return self.pdc_column, self.contact_stop, self.contact_sign

    def _contact(self, features: np.ndarray) -> np.ndarray:
        first, stop, sign = self._span()
        value = features[:, first] if stop == first + 1 else features[:, first:stop].mean(axis=1)
        return sign * value > self.contact_threshold_counts

    def fit(self, features: np.ndarray, labels: np.ndarray) -> SpectralBaseline:
        _check_xy(features, labels)
        contact = self._contact(features)
        band = features[contact, self.band_column]
        is_slip = labels[contact] == SLIP
        if band.size == 0:
            self.threshold_counts = float("inf")
            return self
        candidates = np.unique(np.quantile(band, np.linspace(0.0, 1.0, 401)))
        order = np.sort(band)
        slip_sorted = np.sort(band[is_slip])
        # frames above a threshold: predicted slip; count them and the true slips among them
        n_pred = order.size - np.searchsorted(order, candidates, side="right")
        tp = slip_sorted.size - np.searchsorted(slip_sorted, candidates, side="right")
        f1 = np.where(n_pred + slip_sorted.size > 0, 2 * tp / np.maximum(n_pred + slip_sorted.size, 1), 0.0)
        self.threshold_counts = float(candidates[int(np.argmax(f1))])
        return self

    def _require_fit(self) -> float:
        if self.threshold_counts is None:
            raise FingersMarlError("the spectral baseline is not fitted; call fit(features, labels) first")
        return self.threshold_counts

    def predict(self, features: np.ndarray) -> np.ndarray:
        _check_xy(features)
        thr = self._require_fit()
        contact = self._contact(features)
        slip = features[:, self.band_column] > thr
        return np.where(contact, np.where(slip, SLIP, CONTACT), NO_CONTACT).astype(np.int64)

    def predict_one(self, feature_vector: np.ndarray) -> int:
        """One frame's label without array allocation (the control loop's path)."""
        first, stop, sign = self._span()
        value = (feature_vector[first] if stop == first + 1
                 else feature_vector[first:stop].sum() / (stop - first))
        if sign * value <= self.contact_threshold_counts:
            return NO_CONTACT
        return SLIP if feature_vector[self.band_column] > self._require_fit() else CONTACT

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """A soft slip score (logistic in the band amplitude about the threshold) for PR curves."""
        _check_xy(features)
        thr = self._require_fit()
        contact = self._contact(features)
        scale = max(abs(thr) * 0.25, 1.0) if np.isfinite(thr) else 1.0
        with np.errstate(over="ignore"):
            p_slip = 1.0 / (1.0 + np.exp(-(features[:, self.band_column] - thr) / scale))
        out = np.zeros((features.shape[0], 3))
        out[:, NO_CONTACT] = ~contact
        out[:, CONTACT] = contact * (1.0 - p_slip)
        out[:, SLIP] = contact * p_slip
        return out

    def metadata(self) -> dict[str, Any]:
        return {
            "classifier": self.name,
            "pdc_column": self.pdc_column,
            "band_column": self.band_column,
            "contact_threshold_counts": self.contact_threshold_counts,
            "contact_columns": list(self._span()[:2]),
            "contact_sign": self._span()[2],
            "threshold_counts": self.threshold_counts,
        }


def spectral_parameters(extractor: FeatureExtractor) -> dict[str, Any]:
    """The spectral baseline's columns for ``extractor``'s features: its Pac band and the contact
    test of the channels it has (Pdc, else the electrodes)."""
    test, columns = contact_test_for(extractor)
    return {"pdc_column": columns.start, "band_column": extractor.band_column,
            "contact_threshold_counts": test.threshold_counts, "contact_stop": columns.stop,
            "contact_sign": test.sign}


def make_classifier(name: str, *, seed: int = 0, **params: Any) -> SlipClassifier:
    """A fresh classifier by name (see the module table); ``params`` override the defaults.

    ``spectral`` needs ``pdc_column`` and ``band_column`` (``SlipPredictor`` fills them in);
    ``n_threads`` (default 1) caps the native threads of the scikit-learn ones.
    """
    check_choice("classifier", name, CLASSIFIERS)
    if name == "spectral":
        try:
            return SpectralBaseline(**params)
        except TypeError as e:
            raise FingersMarlError(
                "classifier='spectral' takes pdc_column, band_column, contact_threshold_counts, "
                "contact_stop, contact_sign; "
                f"got {params} ({e})"
            ) from e
    from sklearn.ensemble import HistGradientBoostingClassifier, RandomForestClassifier
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    params = dict(params)
    n_threads = int(params.pop("n_threads", 1))
    try:
        if name == "random_forest":
            p = {"n_estimators": RANDOM_FOREST_TREES, "n_jobs": 1, **RANDOM_FOREST_DEFAULTS} | params
            est = RandomForestClassifier(random_state=seed, **p)
        elif name == "gradient_boosting":
            p = {"max_iter": 200, "learning_rate": 0.1} | params
            est = HistGradientBoostingClassifier(random_state=seed, **p)
        else:
            p = {"max_iter": 2000, "C": 1.0} | params
            est = make_pipeline(StandardScaler(), LogisticRegression(random_state=seed, **p))
    except TypeError as e:
        raise FingersMarlError(f"classifier={name!r}: parameters {params} are not accepted ({e})") from e
    return SklearnSlipClassifier(name, est, p | {"random_state": seed}, n_threads=n_threads)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return repr(obj)


# ----------------------------------------------------------------------------------------------
# ONNX conversion: the fast inference path runs the graph, model files store it


#: estimators whose ONNX graph runs in double precision (their arithmetic is not exact in float32)
_DOUBLE_PRECISION = ("logistic_regression",)


@contextlib.contextmanager
def _hist_gradient_boosting_fix() -> Iterator[None]:
    """skl2onnx 1.20 passes numpy ints and a Python bool into ONNX int attributes for
    HistGradientBoosting trees (rejected by recent protobuf); cast them while converting."""
    try:
        import skl2onnx.common.tree_ensemble as te
    except ImportError:
        yield
        return
    original = te.add_node
    sig = inspect.signature(original)
    int_args = (
        "tree_id",
        "node_id",
        "feature_id",
        "true_child_id",
        "false_child_id",
        "nodes_missing_value_tracks_true",
    )

    def add_node(*args: Any, **kwargs: Any) -> Any:
        bound = sig.bind(*args, **kwargs)
        for key in int_args:
            if key in bound.arguments:
                bound.arguments[key] = int(bound.arguments[key])
        return original(*bound.args, **bound.kwargs)

    te.add_node = add_node
    try:
        yield
    finally:
        te.add_node = original


def classifier_to_onnx(classifier: SlipClassifier, n_features: int) -> bytes:
    """Convert a fitted scikit-learn classifier to ONNX bytes, or raise a FingersMarlError saying why."""
    if not isinstance(classifier, SklearnSlipClassifier):
        raise FingersMarlError(
            f"classifier {classifier.name!r} ({type(classifier).__name__}) has no ONNX conversion; "
            "use backend='sklearn' (or the classifier's own predict_one)"
        )
    try:
        from skl2onnx import to_onnx
        from skl2onnx.common.data_types import DoubleTensorType, FloatTensorType
    except ImportError as e:
        raise FingersMarlError(f"skl2onnx is not installed ({e}); use backend='sklearn'") from e
    est = classifier.estimator
    tensor = DoubleTensorType if classifier.name in _DOUBLE_PRECISION else FloatTensorType
    final = est.steps[-1][1] if hasattr(est, "steps") else est
    try:
        with _hist_gradient_boosting_fix(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            onx = to_onnx(
                est,
                initial_types=[("features", tensor([None, int(n_features)]))],
                options={id(final): {"zipmap": False}},
                target_opset={"": 17, "ai.onnx.ml": 3},
            )
    except Exception as e:  # skl2onnx raises many types for unsupported models
        raise FingersMarlError(
            f"classifier {classifier.name!r} ({type(final).__name__}) cannot be converted to ONNX "
            f"({type(e).__name__}: {str(e)[:300]}); use backend='sklearn'"
        ) from e
    return onx.SerializeToString()


# ----------------------------------------------------------------------------------------------
# Training sets


class TrialArrays(Protocol):
    """What training needs of a trial (``fingers_marl.evaluation.datasets.Trial`` has it)."""

    counts: np.ndarray
    baseline_counts: np.ndarray
    labels: np.ndarray


def build_training_set(
    trials: Iterable[TrialArrays], extractor: FeatureExtractor, tau_f_frames: int
) -> tuple[np.ndarray, np.ndarray, str]:
    """Features and horizon-shifted labels of all trials (never across trials), and their digest.

    Frames labelled -1 (unlabelled) are left out. Returns X (n, dim) float32 (exact: features are
    multiples of 1/16 count), y (n,) int64, and the SHA-256 of the trials' counts, baselines and
    labels in order (the training-data digest).
    """
    xs, ys = [], []
    digest = hashlib.sha256()
    for trial in trials:
        counts = np.ascontiguousarray(trial.counts)
        digest.update(counts.astype(np.int16).tobytes())
        digest.update(np.asarray(trial.baseline_counts, dtype=np.float64).tobytes())
        digest.update(np.asarray(trial.labels, dtype=np.int8).tobytes())
        feats = extractor.batch(counts, trial.baseline_counts)
        x, y = shift_for_horizon(feats, np.asarray(trial.labels), tau_f_frames)
        labelled = y >= 0  # -1: a frame nobody labelled (an unlabelled recording) is not trained on
        xs.append(x[labelled].astype(np.float32))
        ys.append(y[labelled].astype(np.int64))
    if not xs:
        raise FingersMarlError("trials is empty; training needs at least one trial")
    return np.concatenate(xs), np.concatenate(ys), digest.hexdigest()


# ----------------------------------------------------------------------------------------------
# The predictor a finger agent loads


def grounding_metadata(config: FeatureConfig, grounding: Any = None) -> dict[str, Any]:
    """How frames are grounded before features: recorded in the model so users ground the same way."""
    d: dict[str, Any] = {
        "method": "subtract the finger's own rest baseline, rounded to the feature quantum",
        "grounded_channels": list(config.grounded_channels),
        "quantum_counts": FEATURE_QUANTUM_COUNTS,
    }
    if grounding is not None:
        d["sensor_grounding"] = grounding.to_dict() if hasattr(grounding, "to_dict") else _jsonable(grounding)
    return d


@dataclass
class SlipPredictor:
    """Feature spec + fitted classifier + grounding + provenance: everything a finger needs."""

    features: FeatureConfig
    sensor: str
    tau_f_frames: int
    classifier: SlipClassifier
    grounding: dict[str, Any]
    training_digest: str = ""
    code_version: str = field(default_factory=code_version)
    frame_len: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    _onnx: bytes | None = field(default=None, repr=False)

    def extractor(self) -> FeatureExtractor:
        return FeatureExtractor(self.sensor, self.features)

    def check_recording(self, channels: Iterable[str], frame_rate_hz: float) -> None:
        """Raise a FingersMarlError if a recording lacks a channel this predictor reads, or runs at
        another frame rate (its windows and horizon count frames) by more than ``RATE_TOLERANCE``."""
        channels = tuple(channels)
        lacking = [c for c in self.features.channels if c not in channels]
        if lacking:
            raise FingersMarlError(
                f"the predictor reads channels {lacking} that the recording lacks (it has "
                f"{list(channels)}); train one on the recording's channels"
            )
        rate = self.extractor().frame_rate_hz
        if abs(float(frame_rate_hz) - rate) > RATE_TOLERANCE * rate:
            raise FingersMarlError(
                f"the predictor counts frames at {rate:g} Hz; the recording runs at "
                f"{float(frame_rate_hz):g} Hz (train one for that rate, e.g. train --sim-to-real --rate-hz)"
            )

    def predict_trial(self, counts: np.ndarray, baseline_counts: np.ndarray) -> np.ndarray:
        """Labels predicted for t + tau_f from every frame t of one trial (batch path)."""
        x = self.extractor().batch(counts, baseline_counts).astype(np.float32)
        return self.classifier.predict(x)

    def metadata(self) -> dict[str, Any]:
        return {
            "features": self.features.to_dict(),
            "tau_h_frames": self.features.tau_h,
            "tau_f_frames": int(self.tau_f_frames),
            "sensor": self.sensor,
            "frame_len": int(self.frame_len),
            "grounding": self.grounding,
            "training_digest": self.training_digest,
            "code_version": self.code_version,
            "classifier": self.classifier.metadata(),
            "classes": ["no_contact", "contact", "slip"],
            "extra": _jsonable(self.extra),
        }

    def onnx_bytes(self) -> bytes:
        """The classifier as an ONNX model (converted once, cached; stored in saved model files)."""
        if self._onnx is None:
            self._onnx = classifier_to_onnx(self.classifier, self.extractor().dim)
        return self._onnx

    def save(self, path: str | Path, *, include_onnx: bool = True) -> Path:
        """Write the model file (see the module docstring); the ONNX payload is added when convertible."""
        path = Path(path)
        payloads: list[tuple[str, bytes]] = []
        import skops.io as skops_io  # (0.7 s of imports: only where a model is written or read)

        payloads.append(("classifier", skops_io.dumps(self.classifier, compression=zipfile.ZIP_DEFLATED,
                                                      compresslevel=CLASSIFIER_COMPRESS_LEVEL)))
        onnx_note = "not requested"
        if include_onnx and not isinstance(self.classifier, SpectralBaseline):
            try:
                payloads.append(("onnx", self.onnx_bytes()))
                onnx_note = "included"
            except FingersMarlError as e:
                onnx_note = f"not convertible: {e}"
        entries, offset = [], 0
        for name, data in payloads:
            entries.append({"name": name, "offset": offset, "size": len(data), "sha256": _sha256(data)})
            offset += len(data)
        header = {
            "format": "fingers-marl-slip-predictor",
            "format_version": MODEL_FORMAT_VERSION,
            "metadata": self.metadata(),
            "onnx": onnx_note,
            "payloads": entries,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            fh.write(MODEL_MAGIC)
            fh.write(json.dumps(header, sort_keys=True).encode() + b"\n")
            for _, data in payloads:
                fh.write(data)
        tmp.replace(path)  # a crash mid-write never leaves a half model under the real name
        return path


def _load_classifier(data: bytes, where: str) -> SlipClassifier:
    """The classifier payload, built only from trusted types (the module docstring)."""
    import skops.io as skops_io

    try:
        needed = set(skops_io.get_untrusted_types(data=data))
    except Exception as e:  # a damaged archive fails in many ways
        raise FingersMarlError(f"{where} is damaged: its classifier cannot be read ({e})") from e
    foreign = sorted(needed - TRUSTED_CLASSIFIER_TYPES)
    if foreign:
        raise FingersMarlError(f"{where} holds types this code does not trust: {foreign}; it was not "
                               "written by `fingers-marl train`")
    try:
        classifier = skops_io.loads(data, trusted=sorted(needed))
    except Exception as e:
        raise FingersMarlError(f"{where} is damaged: its classifier cannot be read ({e})") from e
    if not isinstance(classifier, SlipClassifier):
        raise FingersMarlError(f"{where} holds a {type(classifier).__name__}, not a slip classifier")
    return classifier


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def load_predictor(path: str | Path, *, sensor: str | None = None) -> SlipPredictor:
    """Read a model file; ``sensor`` (the finger's sensor spec name) must match the model's.

    Raises FingersMarlError naming the file for: a missing file, a file that is not a model,
    a damaged or truncated header or payload (size / SHA-256 mismatch), the wrong sensor.
    """
    path = Path(path)
    where = f"model file {str(path)!r}"
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise FingersMarlError(f"{where} cannot be read ({e})") from e
    if not raw.startswith(MODEL_MAGIC):
        raise FingersMarlError(f"{where} is not a fingers-marl slip predictor (bad magic line)")
    end = raw.find(b"\n", len(MODEL_MAGIC), len(MODEL_MAGIC) + _MAX_HEADER_BYTES)
    if end < 0:
        raise FingersMarlError(f"{where} is truncated or damaged: its JSON header has no end")
    try:
        header = json.loads(raw[len(MODEL_MAGIC) : end])
        meta = header["metadata"]
        entries = header["payloads"]
        version = int(header["format_version"])
        if header["format"] != "fingers-marl-slip-predictor":
            raise ValueError(f"format={header['format']!r}")
    except (ValueError, KeyError, TypeError) as e:
        raise FingersMarlError(f"{where} is damaged: its JSON header cannot be read ({e})") from e
    if version > MODEL_FORMAT_VERSION:
        raise FingersMarlError(
            f"{where} has format_version={version}; this code reads up to {MODEL_FORMAT_VERSION}"
        )
    if version < MODEL_FORMAT_VERSION:
        raise FingersMarlError(
            f"{where} has format_version={version}, whose classifier is a pickle (loading one can run "
            "code); retrain it with `fingers-marl train`"
        )
    body = memoryview(raw)[end + 1 :]
    blobs: dict[str, bytes] = {}
    for entry in entries:
        start, size = int(entry["offset"]), int(entry["size"])
        if start + size > len(body):
            raise FingersMarlError(
                f"{where} is truncated: payload {entry['name']!r} needs {start + size} bytes, "
                f"the file has {len(body)}"
            )
        data = bytes(body[start : start + size])
        if _sha256(data) != entry["sha256"]:
            raise FingersMarlError(f"{where} is damaged: payload {entry['name']!r} fails its SHA-256 check")
        blobs[entry["name"]] = data
    total = sum(int(e["size"]) for e in entries)
    if len(body) != total:
        raise FingersMarlError(f"{where} is damaged: {len(body)} payload bytes, the header lists {total}")
    model_sensor = str(meta["sensor"])
    if sensor is not None and str(resolve_spec(sensor).name) != model_sensor:
        raise FingersMarlError(
            f"{where} was trained for sensor {model_sensor!r}; it cannot run on sensor "
            f"{str(resolve_spec(sensor).name)!r} (train one for that sensor)"
        )
    spec = resolve_spec(model_sensor)
    if int(meta["frame_len"]) != int(spec.frame_len):
        raise FingersMarlError(
            f"{where} expects frames of {meta['frame_len']} values; "
            f"sensor {model_sensor!r} now has {spec.frame_len}"
        )
    if "classifier" not in blobs:
        raise FingersMarlError(f"{where} is damaged: it has no classifier payload")
    classifier = _load_classifier(blobs["classifier"], where)
    return SlipPredictor(
        features=FeatureConfig.from_dict(meta["features"]),
        sensor=model_sensor,
        tau_f_frames=int(meta["tau_f_frames"]),
        classifier=classifier,
        grounding=meta["grounding"],
        training_digest=str(meta["training_digest"]),
        code_version=str(meta["code_version"]),
        frame_len=int(meta["frame_len"]),
        extra=dict(meta.get("extra", {})),
        _onnx=blobs.get("onnx"),
    )


def train_slip_predictor(
    trials: Iterable[TrialArrays],
    sensor: str,
    *,
    features: FeatureConfig = RAW_DELTA,
    tau_f_frames: int = 0,
    classifier: str = "random_forest",
    classifier_params: dict[str, Any] | None = None,
    seed: int = 0,
    grounding: Any = None,
    max_rows: int | None = None,
    extra: dict[str, Any] | None = None,
) -> SlipPredictor:
    """Fit one predictor on trials of one sensor; ``max_rows`` subsamples rows (seeded) for speed."""
    extractor = FeatureExtractor(sensor, features)
    x, y, digest = build_training_set(trials, extractor, tau_f_frames)
    n_all = int(x.shape[0])
    if max_rows is not None and x.shape[0] > max_rows:
        keep = np.sort(np.random.default_rng(seed).choice(x.shape[0], size=max_rows, replace=False))
        x, y = x[keep], y[keep]
    params = dict(classifier_params or {})
    if classifier == "spectral":
        if features.kind != "pac_band":
            raise FingersMarlError(
                f"classifier='spectral' needs features kind='pac_band'; got kind={features.kind!r}"
            )
        params = spectral_parameters(extractor) | params
    model = make_classifier(classifier, seed=seed, **params).fit(x, y)
    info = {
        "n_rows": n_all,
        "n_rows_used": int(x.shape[0]),
        "class_counts": np.bincount(y, minlength=3).tolist(),
    }
    return SlipPredictor(
        features=features,
        sensor=extractor.sensor_name,
        tau_f_frames=int(tau_f_frames),
        classifier=model,
        grounding=grounding_metadata(features, grounding),
        training_digest=digest,
        frame_len=extractor.frame_len,
        extra=info | (extra or {}),
    )
