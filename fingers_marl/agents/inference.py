"""The control loop's slip decision: one frame in, one label out, within a 1 kHz budget.

scikit-learn's ``predict`` on one sample costs milliseconds (docs/sources.md section 7: 2.4 ms for a
50-tree forest, the whole 1 kHz budget); the same forest through onnxruntime with one thread takes
about 11 us median. So the feature window is updated in place (``IncrementalFeatures``) and the
classifier runs as an ONNX graph (``predictors.classifier_to_onnx``, skl2onnx) in a single-threaded,
sequential session; a scikit-learn forest (what ``fingers-marl train`` makes) runs faster still as
its own trees walked in compiled code (:class:`ForestClassifier`, numba: 8 us against ONNX's 12 at
the median, and 10 against 19 inside the whole decision, whose normal estimate evicts onnxruntime's
tables from the cache).

Labels equal scikit-learn's: features are multiples of 1/16 count, exact in float32, so the float32
tree ensemble takes the same branches; linear models run in double precision; the compiled forest
does scikit-learn's own arithmetic, so its probabilities are ``predict_proba``'s bit for bit.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from fingers_marl.agents.predictors import SlipPredictor, SpectralBaseline
from fingers_marl.errors import FingersMarlError, check_choice

BACKENDS: tuple[str, ...] = ("fast", "forest", "onnx", "sklearn", "auto")
#: scikit-learn forests whose trees the compiled walk (:class:`ForestClassifier`) runs
FOREST_TYPES: tuple[str, ...] = ("RandomForestClassifier", "ExtraTreesClassifier")


def session_options() -> Any:
    """onnxruntime options for single-sample latency: one thread, sequential, fully optimised."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.log_severity_level = 3
    return so


class OnnxClassifier:
    """An ONNX session that labels one feature vector at a time, its input and output bound once.

    The single-row path runs through an IO binding on a preallocated input row and label: against
    ``session.run`` with a feed dict it saves the output's allocation and conversion on every call
    (about a fifth of a call's time at the median and at the 99th percentile).
    """

    def __init__(self, onnx_bytes: bytes, n_features: int) -> None:
        import onnxruntime as ort

        self.session = ort.InferenceSession(onnx_bytes, session_options(), providers=["CPUExecutionProvider"])
        inp = self.session.get_inputs()[0]
        dtype = np.float64 if inp.type == "tensor(double)" else np.float32
        self._x = np.zeros((1, int(n_features)), dtype=dtype)
        self._feed = {inp.name: self._x}
        label_output = self.session.get_outputs()[0]  # the label only
        if label_output.type != "tensor(int64)":
            raise FingersMarlError(f"the ONNX model's label output is {label_output.type}; expected "
                                   "tensor(int64) (class codes 0, 1, 2)")
        self._outputs = [label_output.name]
        self._row = self._x[0]
        # the label is written straight into this array (no OrtValue to convert per call)
        self._label = np.zeros(1, dtype=np.int64)
        self._binding = self.session.io_binding()
        self._binding.bind_cpu_input(inp.name, self._x)
        self._binding.bind_output(label_output.name, "cpu", element_type=np.int64, shape=[1],
                                  buffer_ptr=self._label.ctypes.data)

    def predict_one(self, feature_vector: np.ndarray) -> int:
        np.copyto(self._row, feature_vector, casting="same_kind")
        self.session.run_with_iobinding(self._binding)
        return self._label.item(0)

    def predict(self, features: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(features, dtype=self._x.dtype)
        return np.asarray(self.session.run(self._outputs, {next(iter(self._feed)): x})[0], dtype=np.int64)


_FOREST_WALK: Any = None  # the compiled walk, made on first use (numba compiles it in this process)


def _forest_walk() -> Any:
    """The forest's probabilities for one feature vector, and the first largest one's index (as
    ``np.argmax``), compiled once per process.

    scikit-learn's own arithmetic (``ForestClassifier.predict_proba``, ``n_jobs=1``): the vector in
    float32 (numpy's rounding), a node sends it left when ``x[feature] <= threshold`` (float32
    against float64) or, for NaN, where the tree sends missing values; the leaves' class fractions
    are summed in float64 in the trees' order from zero and divided by the number of trees. No
    on-disk cache: compiled code is never loaded from a file."""
    global _FOREST_WALK
    if _FOREST_WALK is None:
        import numba

        @numba.njit(cache=False, nogil=True)
        def walk(x, roots, feature, threshold, left, right, missing_left, values, out):
            for k in range(out.shape[0]):  # element by element: numba compiles a slice fill for seconds
                out[k] = 0.0
            for root in roots:
                node = root
                while left[node] >= 0:
                    v = np.float32(x[feature[node]])
                    if v != v:
                        node = left[node] if missing_left[node] else right[node]
                    elif v <= threshold[node]:
                        node = left[node]
                    else:
                        node = right[node]
                for k in range(out.shape[0]):
                    out[k] += values[node, k]
            best = 0
            for k in range(out.shape[0]):
                out[k] /= roots.shape[0]
                if out[k] > out[best]:
                    best = k
            return best

        _FOREST_WALK = walk
    return _FOREST_WALK


class ForestClassifier:
    """A scikit-learn random forest (or extra trees) labelling one feature vector at a time in
    compiled code (numba): its trees' arrays laid end to end, the walk of :func:`_forest_walk`.

    Its probabilities are ``predict_proba``'s bit for bit (the same comparisons, the same float64
    sums in the same order), so its label is ``predict``'s (the first largest probability's class).
    Against onnxruntime's forest (float32 sums) it saves the session's per-call work (6 us against 12
    at the median, ``benchmarks/decision_latency.py``), and inside the whole decision it loses less
    to the normal estimate's templates passing through the cache (10 us against 19).
    """

    def __init__(self, forest: Any, n_features: int) -> None:
        if type(forest).__name__ not in FOREST_TYPES or getattr(forest, "n_outputs_", 1) != 1:
            raise FingersMarlError(f"the compiled forest runs {', '.join(FOREST_TYPES)} with one output; "
                                   f"got {type(forest).__name__}")
        trees = [e.tree_ for e in forest.estimators_]
        starts = np.cumsum([0] + [t.node_count for t in trees[:-1]])
        n_classes = int(forest.n_classes_)

        def joined(part: str, dtype: type) -> np.ndarray:
            return np.ascontiguousarray(np.concatenate([getattr(t, part) for t in trees]), dtype=dtype)

        def children(part: str) -> np.ndarray:
            return np.concatenate([np.where(getattr(t, part) >= 0, getattr(t, part) + start, -1)
                                   for t, start in zip(trees, starts, strict=True)]).astype(np.int32)

        values = np.ascontiguousarray(np.concatenate([t.value[:, 0, :n_classes] for t in trees]))
        self._arrays = (np.asarray(starts, dtype=np.int32), joined("feature", np.int32),
                        joined("threshold", np.float64), children("children_left"),
                        children("children_right"), joined("missing_go_to_left", np.bool_), values)
        self._classes = [int(c) for c in forest.classes_]
        self._proba = np.zeros(n_classes)
        self._walk = _forest_walk()
        self.predict_one(np.zeros(int(n_features)))  # numba compiles on the first call: here, not live

    def predict_proba_one(self, feature_vector: np.ndarray) -> np.ndarray:
        """The class probabilities (n_classes,) in ``classes_`` order (an internal buffer)."""
        self.predict_one(feature_vector)
        return self._proba

    def predict_one(self, feature_vector: np.ndarray) -> int:
        """The label of one float64 feature vector (float32 vectors are taken too)."""
        return self._classes[self._walk(feature_vector, *self._arrays, self._proba)]


class FastSlipInference:
    """One finger's slip decision per frame: ``step(frame_counts) -> label`` (0, 1, 2).

    ``baseline`` is this finger's own rest frame (frame_len,) counts, or a
    ``fingers_marl.sensors.Grounding`` whose row ``sensor_index`` is used. ``backend``: "fast" (a
    scikit-learn forest through :class:`ForestClassifier`, any other classifier through ONNX),
    "forest" (the compiled forest, raises for another classifier), "onnx" (raises if the classifier
    cannot be converted), "sklearn" (reference, slow), "auto" ("fast", else scikit-learn with a
    warning). The spectral baseline always runs its own allocation-free rule.
    """

    def __init__(
        self, predictor: SlipPredictor, baseline: Any, *, sensor_index: int = 0, backend: str = "fast"
    ) -> None:
        check_choice("backend", backend, BACKENDS)
        self.predictor = predictor
        self.extractor = predictor.extractor()
        if hasattr(baseline, "baseline_counts"):  # a Grounding of one or more sensors
            baseline = np.atleast_2d(baseline.baseline_counts)[sensor_index]
        self.features = self.extractor.incremental(np.asarray(baseline, dtype=np.float64))
        self._classify: Any
        clf = predictor.classifier
        if isinstance(clf, SpectralBaseline):
            self.backend = "native"
            self._classify = clf.predict_one
            return
        estimator = getattr(clf, "estimator", None)
        if backend == "forest" or (backend in ("fast", "auto") and type(estimator).__name__ in FOREST_TYPES):
            self._forest = ForestClassifier(estimator, self.extractor.dim)
            self.backend = "forest"
            self._classify = self._forest.predict_one
            return
        if backend in ("fast", "onnx", "auto"):
            try:
                self._onnx = OnnxClassifier(predictor.onnx_bytes(), self.extractor.dim)
                self.backend = "onnx"
                self._classify = self._onnx.predict_one
                return
            except FingersMarlError as e:
                if backend != "auto":
                    raise
                warnings.warn(f"falling back to scikit-learn predict (slow): {e}", stacklevel=2)
        self.backend = "sklearn"
        self._x = np.zeros((1, self.extractor.dim), dtype=np.float32)

        def sk(v: np.ndarray) -> int:
            np.copyto(self._x[0], v, casting="same_kind")
            return int(clf.predict(self._x)[0])

        self._classify = sk

    def step(self, frame_counts: np.ndarray) -> int:
        """Push one raw frame; returns the label predicted for tau_f frames ahead."""
        return self._classify(self.features.update(frame_counts))

    def reset(self) -> None:
        """Start a new episode: the feature window forgets its history."""
        self.features.reset()
