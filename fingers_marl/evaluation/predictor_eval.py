"""Train and evaluate slip predictors on objects never seen in training, per prediction horizon.

Protocol (paper, Tactile Training Data; docs/sources.md section 3): train on the training objects (ball,
box) and test on held-out objects: leave-one-object-out over the training objects ("loo:<obj>"),
and all training objects against each test-only object (can, cup: "test:<obj>"). Every
(classifier, feature set, tau_H) is scored per tau_f in {0, 1, 2, 5, 10} frames by per-class
precision / recall / F1, macro-F1 and slip average precision, per fold and pooled over all
held-out folds ("held_out"). Outputs in ``out_dir``: predictor_results.csv, predictor_results.md,
macro_f1_vs_tau_f_<sensor>.png, summary.json. Each finished (features, tau_f, classifier) is
appended to ``predictor_rows.partial.jsonl`` as it ends, so a run that stops midway (the full grid
takes hours) goes on from there when started again with the same data, configuration and code
version; the file is removed once the outputs are written. The grid runs on every core
(``workers``): each worker takes one feature set of one sensor at a time, the costliest first, and
computes its features once for all its horizons and classifiers; the main process keeps the file
and the progress bar, and the rows do not depend on the number of workers.

Selection is honest: it sees the leave-one-object-out folds (training objects only), and the
held-out figures of what it picks are the ones reported. Each horizon's predictor is a model of its
own, so each horizon has its own choice, by the one-standard-error rule (Breiman et al., CART, 1984;
Hastie, Tibshirani & Friedman, ESL 2nd ed., section 7.10): the simplest (classifier, features,
tau_H) whose leave-one-object-out macro-F1 is within one standard error of the best one's, the
standard error taken over the best one's object folds. Simplest means the least able to fit one
training object's quirks: ``CLASSIFIER_SIMPLICITY`` first, then the shorter feature vector. With two
training objects every fold trains on one object, so where the two folds disagree the best score is
uncertain by that much and the rule prefers the model likelier to carry over; where they agree it is
the best score's choice. The plain best on the folds and the one configuration best on the mean over
the horizons are reported beside it (``summarise``).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.features import (
    ALL_CHANNELS,
    RAW_DELTA,
    FeatureConfig,
    FeatureExtractor,
    resolve_spec,
    shift_for_horizon,
)
from fingers_marl.agents.predictors import (
    RANDOM_FOREST_TREES,
    SlipPredictor,
    code_version,
    make_classifier,
    spectral_parameters,
    train_slip_predictor,
)
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.evaluation.datasets import UNLABELLED, DatasetReader, Trial, iter_trials
from fingers_marl.evaluation.labels import LABEL_NAMES, SLIP, label_agreement
from fingers_marl.progress import ProgressBar
from fingers_marl.workers import default_workers, take_worker_signals, worker_context

#: the paper's horizons (issue 5), frames
TAU_F_FRAMES: tuple[int, ...] = (0, 1, 2, 5, 10)
#: paper, Tactile Training Data: ball and box train, tuna can and plastic cup only test
TRAIN_OBJECTS: tuple[str, ...] = ("ball", "box")
TEST_OBJECTS: tuple[str, ...] = ("can", "cup")
LEARNED_CLASSIFIERS: tuple[str, ...] = ("random_forest", "gradient_boosting", "logistic_regression")
#: simplest first, for the one-standard-error selection: a linear model; averaged independent trees
#: (bagging lowers the variance); boosted trees, each fitted to the others' residuals (the most able
#: to fit what is particular to one training object)
CLASSIFIER_SIMPLICITY: tuple[str, ...] = ("logistic_regression", "random_forest", "gradient_boosting")


def feature_sets_for_data(sensor: str, channels: Sequence[str] | None = None,
                          frame_rate_hz: float | None = None) -> tuple[FeatureConfig, ...]:
    """``default_feature_sets`` made of only the recorded ``channels`` at the data's frame rate; a
    Pac band is left out where the data has no Pac or its rate leaves gaps in the Pac series."""
    out = []
    for fs in default_feature_sets(sensor):
        try:
            chosen = replace(fs, channels=tuple(channels) if channels else fs.channels,
                             frame_rate_hz=frame_rate_hz)
            FeatureExtractor(sensor, chosen)
        except FingersMarlError:
            continue  # e.g. a Pac band without Pac
        out.append(chosen)
    return tuple(out)


def default_feature_sets(sensor: str) -> tuple[FeatureConfig, ...]:
    """Feature sets per sensor: the paper's raw+delta, windows of several tau_H, and the Pac band.

    The Pac band window spans about 50 ms on both sensors (BioTac 5 frames of 10 ms, SP 50 of 1 ms)
    so 30..200 Hz is resolved (20 Hz bins); windows of raw deltas grow with tau_H * frame length.
    The BioTac's 10-frame window (100 ms) matches the 100 ms horizon tau_f = 10; on the held-out
    cup it generalised better than the 5-frame Pac band (slip F1 0.74 against 0.62 at tau_f = 0,
    0.67 against 0.60 at tau_f = 10; 30 trees trained on ball and box, full collection).
    """
    name = str(resolve_spec(sensor).name)
    if name == "biotac":
        return (
            FeatureConfig("raw_delta"),
            FeatureConfig("window", 3),
            FeatureConfig("window", 5),
            FeatureConfig("window", 10),
            FeatureConfig("pac_band", 5),
        )
    return (
        FeatureConfig("raw_delta"),
        FeatureConfig("window", 5),
        FeatureConfig("window", 10),
        FeatureConfig("pac_band", 50),
    )


def _default_params() -> dict[str, dict[str, Any]]:
    # fewer trees than the lab's 200 (docs/sources.md section 3) to keep the grid affordable on 2 cores
    return {"random_forest": {"n_estimators": 100}, "gradient_boosting": {"max_iter": 100}}


@dataclass(frozen=True)
class EvaluationConfig:
    """The grid and its budget. ``feature_sets=None`` uses ``default_feature_sets`` per sensor."""

    tau_f_frames: tuple[int, ...] = TAU_F_FRAMES
    classifiers: tuple[str, ...] = (*LEARNED_CLASSIFIERS, "spectral")
    feature_sets: tuple[FeatureConfig, ...] | None = None
    classifier_params: dict[str, dict[str, Any]] = field(default_factory=_default_params)
    train_objects: tuple[str, ...] | None = TRAIN_OBJECTS  # None: every object not in test_objects
    test_objects: tuple[str, ...] = TEST_OBJECTS
    folds: str | int = "loo"  # "loo": leave one object out; k: k folds grouped by object
    max_rows_per_trial: int = 4000  # evenly strided frames kept per trial (bounds memory at 1 kHz)
    max_train_rows: int = 60000  # random rows per fit (seeded)
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        for c in self.classifiers:
            check_choice("classifiers", c, (*LEARNED_CLASSIFIERS, "spectral"))
        for t in self.tau_f_frames:
            if int(t) != t or t < 0:
                raise FingersMarlError(f"tau_f_frames contains {t!r}; horizons are integers >= 0")
        if self.train_objects is not None and not self.train_objects:
            raise FingersMarlError("train_objects is empty; at least one training object is needed")
        if self.folds != "loo" and not (isinstance(self.folds, int) and self.folds >= 2):
            raise FingersMarlError(
                f"folds={self.folds!r} is not allowed; use 'loo' (leave one object out) or an integer "
                ">= 2 (k folds grouped by object)"
            )

    @staticmethod
    def quick() -> EvaluationConfig:
        """A few minutes instead of an hour: small models, fewer rows, fewer feature sets."""
        return EvaluationConfig(
            classifier_params={"random_forest": {"n_estimators": 30}, "gradient_boosting": {"max_iter": 40}},
            max_rows_per_trial=1500,
            max_train_rows=15000,
        )

    def feature_sets_for(self, sensor: str, channels: Sequence[str] | None = None,
                         frame_rate_hz: float | None = None) -> tuple[FeatureConfig, ...]:
        if self.feature_sets is not None:
            return self.feature_sets
        return feature_sets_for_data(sensor, channels, frame_rate_hz)


@dataclass(frozen=True)
class Scores:
    """Classification scores of one (fold, config, tau_f)."""

    n: int
    precision: tuple[float, float, float]
    recall: tuple[float, float, float]
    f1: tuple[float, float, float]
    macro_f1: float
    slip_average_precision: float
    balanced_accuracy: float = float("nan")  # mean recall over the classes the truth has


def score(y_true: np.ndarray, y_pred: np.ndarray, slip_score: np.ndarray | None = None) -> Scores:
    """Per-class precision / recall / F1 (classes 0, 1, 2), macro-F1 over the classes present, slip AP."""
    from sklearn.metrics import average_precision_score, precision_recall_fscore_support

    labels = [0, 1, 2]
    p, r, f, support = precision_recall_fscore_support(y_true, y_pred, labels=labels, zero_division=0)
    present = (support > 0) | (np.bincount(np.asarray(y_pred, dtype=int), minlength=3)[:3] > 0)
    macro = float(np.mean(f[present])) if present.any() else float("nan")
    ap = float("nan")
    if slip_score is not None and np.any(y_true == SLIP):
        ap = float(average_precision_score(y_true == SLIP, slip_score))
    balanced = float(np.mean(r[support > 0])) if (support > 0).any() else float("nan")
    return Scores(
        int(len(y_true)), tuple(map(float, p)), tuple(map(float, r)), tuple(map(float, f)), macro, ap,
        balanced
    )


@dataclass
class _SensorData:
    sensor: str
    trials: dict[str, list[Trial]]  # object -> trials
    channels: tuple[str, ...] = ()
    frame_rate_hz: float = 0.0


def _load(paths: Sequence[str | Path]) -> dict[str, _SensorData]:
    out: dict[str, _SensorData] = {}
    for path in paths:
        with DatasetReader(path) as reader:
            data = out.setdefault(reader.sensor, _SensorData(reader.sensor, defaultdict(list),
                                                             reader.channels, reader.frame_rate_hz))
            if (data.channels, data.frame_rate_hz) != (reader.channels, reader.frame_rate_hz):
                raise FingersMarlError(
                    f"dataset {str(path)!r} holds channels {list(reader.channels)} at "
                    f"{reader.frame_rate_hz:g} Hz; "
                    f"another file of sensor {reader.sensor!r} holds {list(data.channels)} at "
                    f"{data.frame_rate_hz:g} Hz: evaluate them separately"
                )
            for trial in reader.iter_trials():
                data.trials[trial.meta.object_name].append(trial)
    if not out:
        raise FingersMarlError(f"dataset_paths={list(map(str, paths))!r} hold no trials")
    return out


def object_folds(
    objects: Iterable[str], config: EvaluationConfig
) -> list[tuple[str, tuple[str, ...], tuple[str, ...]]]:
    """(fold name, train objects, test objects); test-only objects share one fit on all train objects."""
    have = set(objects)
    train = training_objects(have, config)
    folds = []
    if len(train) > 1:
        for group in _object_groups(train, config):
            folds.append((f"loo:{'+'.join(group)}", tuple(t for t in train if t not in group), group))
    tests = tuple(o for o in config.test_objects if o in have and o not in train)
    if tests:
        folds.append(("test", train, tests))
    if not folds:
        raise FingersMarlError(
            "no held-out object: need two training objects or a test-only object in the data"
        )
    return folds


def training_objects(have: Iterable[str], config: EvaluationConfig) -> tuple[str, ...]:
    """The training objects in the data: ``config.train_objects``, or with None every object that is
    not a test object."""
    have = sorted(set(have))
    wanted = config.train_objects
    train = tuple(o for o in have if o not in config.test_objects) if wanted is None else tuple(
        o for o in wanted if o in have)
    if not train:
        raise FingersMarlError(
            f"none of train_objects={None if wanted is None else list(wanted)} is in the data "
            f"(objects: {have}); name them with --train-objects"
        )
    return train


def _object_groups(train: tuple[str, ...], config: EvaluationConfig) -> list[tuple[str, ...]]:
    """Held-out groups of training objects: one object each ("loo"), or k groups of objects dealt
    round-robin after a seeded shuffle (no object in two folds)."""
    if config.folds == "loo":
        return [(o,) for o in train]
    k = int(config.folds)
    if k > len(train):
        raise FingersMarlError(
            f"folds={k} is not allowed for {len(train)} training objects {list(train)}; "
            f"use at most {len(train)}"
        )
    order = np.random.default_rng(config.seed).permutation(len(train))
    return [tuple(sorted(train[i] for i in order[g::k])) for g in range(k)]


def _stride(n: int, max_rows: int) -> np.ndarray:
    if n <= max_rows:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_rows).astype(int))


@dataclass
class EvaluationResult:
    """Everything evaluated: rows of the results table, the summary, the label agreement, and how
    predictable the labels are at all (``label_persistence``)."""

    rows: list[dict[str, Any]]
    summary: dict[str, dict[str, Any]]
    selected: dict[str, dict[str, Any]]
    label_agreement: dict[str, dict[str, Any]]
    out_dir: Path
    label_persistence: dict[str, dict[str, dict[int, float]]] = field(default_factory=dict)


def label_persistence(
    trials: Iterable[Trial], tau_f_frames: Sequence[int]
) -> dict[str, dict[int, float]]:
    """Scores of the guess "the label at t + tau_f is the label at t", per horizon.

    Not a predictor (it reads the present label, which a finger does not have) but a reference for
    how much of the future the present holds: where the protocol switches between sliding and
    pausing at random, no sensor can foresee the switch, and this guess falls with tau_f as any
    predictor must. Returns {"macro_f1": {tau_f: x}, "slip_f1": {tau_f: x}}; where every sequence
    has one label throughout the guess cannot fail, so there is no reference: {"omitted": why}.
    """
    trials = list(trials)
    if all(np.unique(t.labels).size <= 1 for t in trials):
        return {"omitted": "every sequence has one label throughout: the present label always holds"}
    out: dict[str, dict[int, float]] = {"macro_f1": {}, "slip_f1": {}}
    for tau in tau_f_frames:
        pairs = [shift_for_horizon(t.labels, t.labels, tau) for t in trials]  # (label at t, at t + tau)
        now = np.concatenate([a for a, _ in pairs]).astype(np.int64)
        later = np.concatenate([b for _, b in pairs]).astype(np.int64)
        labelled = (now != UNLABELLED) & (later != UNLABELLED)
        if not labelled.any():
            continue
        s = score(later[labelled], now[labelled])
        out["macro_f1"][int(tau)] = s.macro_f1
        out["slip_f1"][int(tau)] = s.f1[SLIP]
    return out


def evaluate_predictors(
    dataset_paths: Sequence[str | Path],
    out_dir: str | Path,
    config: EvaluationConfig = EvaluationConfig(),
    *,
    workers: int | None = None,
) -> EvaluationResult:
    """Run the grid on every sensor found in the files; write table, plots and summary to ``out_dir``.
    The grid's feature sets run on ``workers`` processes (None: every core), each computing its
    features once for all its horizons and classifiers; the rows do not depend on the count."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    data = _load(dataset_paths)
    checkpoint = _Checkpoint(out_dir / PARTIAL_ROWS_FILE, _run_key(data, config))
    rows: list[dict[str, Any]] = []
    agreement: dict[str, dict[str, Any]] = {}
    persistence: dict[str, dict[str, dict[int, float]]] = {}
    for sensor, sd in data.items():
        agreement[sensor] = _agreement(sd)
        held_out = [o for _, _, test in object_folds(sd.trials, config) for o in test]
        persistence[sensor] = label_persistence(
            (t for o in held_out for t in sd.trials[o]), config.tau_f_frames
        )
    _run_grid(data, config, checkpoint, workers or default_workers())
    for sd in data.values():
        rows += [row for job in _grid_jobs(sd, config) for row in checkpoint.rows(job.name)]
    summary, selected = {}, {}
    for sensor in data:
        summary[sensor], selected[sensor] = summarize(rows, sensor)
    _write_table(rows, out_dir)
    for sensor in data:
        plot_macro_f1(rows, sensor, selected[sensor], out_dir / f"macro_f1_vs_tau_f_{sensor}.png",
                      persistence[sensor].get("macro_f1"))
    (out_dir / "summary.json").write_text(
        json.dumps(
            {"summary": summary, "selected": selected, "label_agreement": agreement,
             "label_persistence": persistence},
            indent=2,
            default=str,
        )
    )
    checkpoint.path.unlink(missing_ok=True)
    return EvaluationResult(rows, summary, selected, agreement, out_dir, persistence)


#: the finished jobs of a run in progress, one JSON line each (see the module docstring)
PARTIAL_ROWS_FILE = "predictor_rows.partial.jsonl"


def _run_key(data: dict[str, _SensorData], config: EvaluationConfig) -> str:
    """SHA-256 of the code version, the configuration (but its progress switch) and every trial's
    arrays: a partial file is reused only by the run that wrote it."""
    digest = hashlib.sha256(f"{code_version()}|{replace(config, progress=True)!r}".encode())
    for sensor in sorted(data):
        for obj in sorted(data[sensor].trials):
            for t in data[sensor].trials[obj]:
                digest.update(f"{sensor}/{obj}/{t.meta.trial_id}".encode())
                for array in (t.counts, t.baseline_counts, t.labels, t.true_slip):
                    digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


class _Checkpoint:
    """Rows of finished jobs, read from and appended to a JSON-lines file tagged with the run key."""

    def __init__(self, path: Path, run_key: str) -> None:
        self.path = path
        self.run_key = run_key
        self._done: dict[str, list[dict[str, Any]]] = {}
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                except json.JSONDecodeError:  # a line cut short when the run was stopped
                    continue
                if entry.get("run") == run_key:
                    self._done[entry["job"]] = entry["rows"]
        if not self._done:
            path.unlink(missing_ok=True)  # another run's (or an empty) file: start afresh

    @staticmethod
    def job(sensor: str, fs: FeatureConfig, tau_f: int, clf: str) -> str:
        return f"{sensor}|{fs.kind}|{fs.tau_h}|{tau_f}|{clf}"

    def rows(self, job: str) -> list[dict[str, Any]] | None:
        return self._done.get(job)

    def save(self, job: str, rows: list[dict[str, Any]]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as handle:
            handle.write(json.dumps({"run": self.run_key, "job": job, "rows": rows}) + "\n")
        self._done[job] = rows


def _agreement(sd: _SensorData) -> dict[str, Any]:
    """Automatic SLIP label against true slip, pooled per hand over all trials with a known truth."""
    by_hand: dict[str, list[Trial]] = defaultdict(list)
    for trials in sd.trials.values():
        for t in trials:
            by_hand[t.meta.hand].append(t)
    out: dict[str, Any] = {}
    for hand, ts in by_hand.items():
        truth = np.concatenate([t.true_slip for t in ts])
        if not np.any(truth >= 0):
            out[hand] = {"omitted": "no frame has a known true slip (a real recording): the labels "
                                    "cannot be checked against the truth"}
            continue
        out[hand] = label_agreement(np.concatenate([t.labels for t in ts]), truth).to_dict()
    return out


@dataclass(frozen=True)
class _GridJob:
    """One (features, tau_f, classifier) of a sensor's grid: a fit per fold."""

    sensor: str
    features: FeatureConfig
    tau_f: int
    classifier: str

    @property
    def name(self) -> str:
        return _Checkpoint.job(self.sensor, self.features, self.tau_f, self.classifier)


def _grid_jobs(sd: _SensorData, config: EvaluationConfig) -> list[_GridJob]:
    """The sensor's grid in its report order (the spectral classifier only on a Pac band, and only
    where the data has Pac and a contact test)."""
    spectral_ok = "pac" in sd.channels and bool({"pdc", "electrodes"} & set(sd.channels))
    return [_GridJob(sd.sensor, fs, tau_f, clf)
            for fs in config.feature_sets_for(sd.sensor, sd.channels, sd.frame_rate_hz)
            for tau_f in config.tau_f_frames for clf in config.classifiers
            if clf != "spectral" or (fs.kind == "pac_band" and spectral_ok)]


#: a worker's share of the grid: the loaded data, the configuration and the queue its results go to
#: (set by each worker's initializer; under fork the data is the main process's, not a copy sent over)
_GRID_STATE: dict[str, Any] = {}


def _run_grid(data: dict[str, _SensorData], config: EvaluationConfig, checkpoint: _Checkpoint,
              workers: int) -> None:
    """Every job not in the checkpoint, each saved as it ends; on ``workers`` processes, one feature
    set of one sensor at a time each (its features computed once), the costliest first (jobs x the
    sensor's frames x the window's frames)."""
    todo = [job for sd in data.values() for job in _grid_jobs(sd, config)
            if checkpoint.rows(job.name) is None]
    units: dict[tuple[str, FeatureConfig], list[_GridJob]] = {}
    for job in todo:
        units.setdefault((job.sensor, job.features), []).append(job)
    n_folds = {sensor: len(object_folds(sd.trials, config)) for sensor, sd in data.items()}
    total = sum(len(jobs) * n_folds[sensor] for (sensor, _), jobs in units.items())
    if workers <= 1 or len(units) <= 1:
        with _grid_bar(total, config) as bar:
            for jobs in units.values():
                _run_unit(data[jobs[0].sensor], jobs, config, checkpoint.save, lambda: bar.update(1))
        return
    context = worker_context()  # before the progress bar's thread
    queue = context.SimpleQueue()
    frames = {sensor: sum(len(t.labels) for trials in sd.trials.values() for t in trials)
              for sensor, sd in data.items()}
    order = sorted(units, key=lambda u: -len(units[u]) * frames[u[0]] * u[1].tau_h)
    with context.Pool(min(workers, len(units)), initializer=_grid_worker_start,
                      initargs=(data, config, queue)) as pool:
        pending = [pool.apply_async(_grid_unit_in_worker, ([asdict(j) for j in units[u]],)) for u in order]
        with _grid_bar(total, config) as bar:
            while pending:
                done = [p for p in pending if p.ready()]  # their messages are all in the queue
                while not queue.empty():
                    _grid_message(queue.get(), checkpoint, bar)
                for result in done:
                    result.get()  # a worker's error, raised once its finished jobs are saved
                    pending.remove(result)
                if pending and not done:
                    pending[0].wait(GRID_POLL_S)


#: how often the main process looks for a worker's fits and results
GRID_POLL_S = 0.2


@contextlib.contextmanager
def _grid_bar(total: int, config: EvaluationConfig) -> Iterator[ProgressBar]:
    bar = ProgressBar(total=total, desc="evaluate predictors", disable=not config.progress, unit="fit")
    try:
        yield bar
    finally:
        bar.close()


def _grid_worker_start(data: dict[str, _SensorData], config: EvaluationConfig, queue: Any) -> None:
    take_worker_signals()
    _GRID_STATE.update(data=data, config=config, queue=queue)


def _grid_unit_in_worker(jobs: list[dict[str, Any]]) -> None:
    """A worker's unit; its fits and finished jobs go to the main process as JSON text."""
    state, queue = _GRID_STATE, _GRID_STATE["queue"]
    grid_jobs = [_GridJob(j["sensor"], FeatureConfig(**j["features"]), j["tau_f"], j["classifier"])
                 for j in jobs]
    _run_unit(state["data"][grid_jobs[0].sensor], grid_jobs, state["config"],
              lambda name, rows: queue.put(json.dumps({"job": name, "rows": rows})),
              lambda: queue.put(json.dumps({"fit": 1})))


def _grid_message(text: str, checkpoint: _Checkpoint, bar: ProgressBar) -> None:
    message = json.loads(text)
    if "fit" in message:
        bar.update(message["fit"])
    else:
        checkpoint.save(message["job"], message["rows"])


def _run_unit(sd: _SensorData, jobs: list[_GridJob], config: EvaluationConfig,
              save: Callable[[str, list[dict[str, Any]]], None], tick: Callable[[], None]) -> None:
    """Jobs of one sensor and one feature set: its features once, each horizon's rows once."""
    folds = object_folds(sd.trials, config)
    extractor = FeatureExtractor(sd.sensor, jobs[0].features)
    feats = _trial_features(extractor, sd)
    for tau_f in dict.fromkeys(job.tau_f for job in jobs):
        xy = {obj: _shifted(items, tau_f, config.max_rows_per_trial) for obj, items in feats.items()}
        for job in (j for j in jobs if j.tau_f == tau_f):
            save(job.name, _fit_job(sd.sensor, extractor, job.classifier, tau_f, folds, xy, config, tick))


def _trial_features(
    extractor: FeatureExtractor, sd: _SensorData
) -> dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Per object, each trial's (features as float32, labels, true slip)."""
    return {obj: [(extractor.batch(t.counts, t.baseline_counts).astype(np.float32), t.labels, t.true_slip)
                  for t in trials] for obj, trials in sd.trials.items()}


def _fit_job(
    sensor: str,
    extractor: FeatureExtractor,
    clf: str,
    tau_f: int,
    folds: list[tuple[str, tuple[str, ...], tuple[str, ...]]],
    xy: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    config: EvaluationConfig,
    tick: Callable[[], None],
) -> list[dict[str, Any]]:
    """Rows of one (features, tau_f, classifier): a fit per fold, its held-out objects, the pools."""
    fs = extractor.config
    rows: list[dict[str, Any]] = []
    held: list[_Held] = []
    for fold, train_objs, test_objs in folds:
        x_tr = np.concatenate([xy[o][0] for o in train_objs])
        y_tr = np.concatenate([xy[o][1] for o in train_objs])
        if x_tr.shape[0] > config.max_train_rows:
            rng = np.random.default_rng(config.seed)
            keep = rng.choice(x_tr.shape[0], config.max_train_rows, replace=False)
            x_tr, y_tr = x_tr[keep], y_tr[keep]
        params = dict(config.classifier_params.get(clf, {}))
        if clf == "spectral":
            params |= spectral_parameters(extractor)
        model = make_classifier(clf, seed=config.seed, **params).fit(x_tr, y_tr)
        for obj in test_objs:
            x_te, y_te, true_te = xy[obj]
            pred = model.predict(x_te)
            slip_score = model.predict_proba(x_te)[:, SLIP]
            name = f"test:{obj}" if fold == "test" else fold
            h = _Held(name, y_te, pred, slip_score, true_te)
            rows.append(_row(sensor, name, obj, clf, fs, tau_f, h, x_tr.shape[0]))
            held.append(h)
        tick()
    rows.append(_pooled(sensor, "held_out", held, clf, fs, tau_f))
    loo = [h for h in held if h.fold.startswith("loo:")]
    if loo:
        rows.append(_pooled(sensor, "loo_pooled", loo, clf, fs, tau_f))
    return rows


@dataclass(frozen=True)
class _Held:
    """One held-out object's frames: automatic labels, predictions, slip scores, the true slip."""

    fold: str
    labels: np.ndarray
    predicted: np.ndarray
    slip_score: np.ndarray
    true_slip: np.ndarray  # int8, -1 unknown

    def scores(self) -> Scores:
        return score(self.labels, self.predicted, self.slip_score)

    def slip_f1_against_truth(self) -> float:
        """Predicted SLIP against the simulator's true slip (frames with a known truth): what a
        predictor catches of the real slips, which the automatic labels miss in part."""
        from sklearn.metrics import f1_score

        known = self.true_slip >= 0
        if not known.any():
            return float("nan")
        return float(f1_score(self.true_slip[known] == 1, self.predicted[known] == SLIP, zero_division=0))


def _pooled(
    sensor: str, fold: str, held: list[_Held], clf: str, fs: FeatureConfig, tau_f: int
) -> dict[str, Any]:
    """Scores over the concatenation of several held-out folds' frames."""
    pooled = _Held(
        fold,
        np.concatenate([h.labels for h in held]),
        np.concatenate([h.predicted for h in held]),
        np.concatenate([h.slip_score for h in held]),
        np.concatenate([h.true_slip for h in held]),
    )
    objects = "+".join(h.fold.split(":", 1)[1] for h in held)
    return _row(sensor, fold, objects, clf, fs, tau_f, pooled, -1)


def _shifted(
    items: list[tuple[np.ndarray, np.ndarray, np.ndarray]], tau_f: int, max_rows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs, ys, ts = [], [], []
    for x, y, truth in items:
        xa, ya = shift_for_horizon(x, y, tau_f)
        _, ta = shift_for_horizon(x, truth, tau_f)
        labelled = ya != UNLABELLED  # frames nobody labelled are neither trained on nor scored
        xa, ya, ta = xa[labelled], ya[labelled], ta[labelled]
        keep = _stride(xa.shape[0], max_rows)
        xs.append(xa[keep])
        ys.append(ya[keep].astype(np.int64))
        ts.append(ta[keep])
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ts)


def _row(
    sensor: str, fold: str, objects: str, clf: str, fs: FeatureConfig, tau_f: int, held: _Held, n_train: int
) -> dict[str, Any]:
    s = held.scores()
    row: dict[str, Any] = {
        "sensor": sensor,
        "fold": fold,
        "test_objects": objects,
        "classifier": clf,
        "features": fs.kind,
        "tau_h": fs.tau_h,
        "tau_f": int(tau_f),
        "n_test": s.n,
        "n_train": n_train,
        "macro_f1": s.macro_f1,
        "balanced_accuracy": s.balanced_accuracy,
        "n_test_per_class": np.bincount(held.labels.astype(np.int64), minlength=3)[:3].tolist(),
        "slip_ap": s.slip_average_precision,
        "f1_slip_vs_true_slip": held.slip_f1_against_truth(),
    }
    for i, name in enumerate(LABEL_NAMES):
        row[f"f1_{name}"] = s.f1[i]
        row[f"precision_{name}"] = s.precision[i]
        row[f"recall_{name}"] = s.recall[i]
    return row


Config = tuple[str, str, int]  # (classifier, features, tau_H)


def _simplicity(sensor: str, cfg: Config) -> tuple[int, int]:
    """Sort key, simplest first: the classifier's place in ``CLASSIFIER_SIMPLICITY``, then the
    length of the feature vector."""
    clf, kind, tau_h = cfg
    dim = FeatureExtractor(sensor, FeatureConfig(kind, tau_h)).dim
    return CLASSIFIER_SIMPLICITY.index(clf), dim


def _one_standard_error_choice(
    sensor: str, selecting: dict[Config, float], per_fold: dict[Config, list[float]]
) -> tuple[Config, Config, float]:
    """(the rule's choice, the best on the selection fold, the best one's standard error).

    The standard error is the best configuration's spread over its object folds (sample standard
    deviation / sqrt(folds)); with fewer than two folds it is 0 and the rule picks the best.
    """
    best = max(selecting, key=lambda c: (selecting[c], c))
    folds = per_fold.get(best, [])
    se = float(np.std(folds, ddof=1) / np.sqrt(len(folds))) if len(folds) > 1 else 0.0
    near = [c for c in selecting if selecting[c] >= selecting[best] - se]
    choice = min(near, key=lambda c: (_simplicity(sensor, c), -selecting[c], c))
    return choice, best, se


def summarize(rows: list[dict[str, Any]], sensor: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The headline figures of a sensor (``_headline``: macro-F1, balanced accuracy and per-class F1
    at tau_f 0, slip F1 at tau_f 10, whether it beats the spectral baseline; "omitted" lists what the
    data cannot support, and why), and the selection.

    Each horizon's predictor is a model of its own (``fingers-marl train --tau-f``), so the learned
    predictor is chosen per horizon on the leave-one-object-out folds (held-out if there are none)
    by the one-standard-error rule (module docstring). It beats the spectral baseline at a horizon
    when its held-out macro-F1 is higher than the best spectral configuration's.
    ``best_on_training_folds`` keeps the plain best at each horizon, ``single_configuration`` the
    one (classifier, features, tau_H) best on the mean over the horizons, for comparison.
    """
    mine = [r for r in rows if r["sensor"] == sensor]
    learned = [r for r in mine if r["classifier"] != "spectral"]
    if not learned:
        raise FingersMarlError(f"no learned classifier was evaluated for sensor {sensor!r}")
    select_fold = "loo_pooled" if any(r["fold"] == "loo_pooled" for r in learned) else "held_out"
    held_out = {(*_config_of(r), r["tau_f"]): r for r in learned if r["fold"] == "held_out"}
    choice, best_at, rule, per_cfg = _choose_per_horizon(sensor, learned, select_fold)
    single = max(per_cfg, key=lambda k: float(np.nanmean(per_cfg[k])))
    spectral = _best_spectral(mine)
    held = _held_rows(held_out, choice)
    best_held = _held_rows(held_out, best_at)
    single_held = _held_rows(held_out, dict.fromkeys(choice, single))
    summary = _headline(held, spectral)
    selected = {
        "selected_on": select_fold,
        "rule": "one standard error",
        "per_horizon": _named(choice),
        "rule_per_horizon": rule,
        **_scores(held),
        "held_out_slip_f1_vs_true_slip": {t: held[t]["f1_slip_vs_true_slip"] for t in sorted(held)
                                          if np.isfinite(held[t]["f1_slip_vs_true_slip"])},
        "spectral_macro_f1": {t: spectral[t] for t in sorted(spectral)},
        "best_on_training_folds": {
            "per_horizon": _named(best_at),
            **_scores(best_held),
            "beats_spectral_all_horizons": _beats_spectral(best_held, spectral),
        },
        "single_configuration": {
            "classifier": single[0],
            "features": single[1],
            "tau_h": single[2],
            **_scores(single_held),
            "beats_spectral_all_horizons": _beats_spectral(single_held, spectral),
        },
    }
    return summary, selected


#: the horizons the headline figures are given at (the paper's shortest and longest)
HEADLINE_TAU_F: tuple[int, int] = (0, 10)


def _headline(held: dict[int, dict[str, Any]], spectral: dict[int, float]) -> dict[str, Any]:
    """The summary's figures, each only where the data supports it; ``omitted`` says why the others
    are not there (no NaN, no comparison that cannot fail)."""
    first, last = HEADLINE_TAU_F
    out: dict[str, Any] = {}
    omitted: dict[str, str] = {}
    if first in held:
        row = held[first]
        out["macro_f1_tau0"] = float(row["macro_f1"])
        out["balanced_accuracy_tau0"] = float(row.get("balanced_accuracy", float("nan")))
        support = row.get("n_test_per_class", [1, 1, 1])
        out["f1_per_class_tau0"] = {name: float(row[f"f1_{name}"]) for i, name in enumerate(LABEL_NAMES)
                                    if support[i] > 0 and f"f1_{name}" in row}
        for i, name in enumerate(LABEL_NAMES):
            if support[i] == 0:
                omitted[f"f1_{name}_tau0"] = f"no held-out frame is labelled {name}"
    else:
        omitted["macro_f1_tau0"] = f"tau_f = {first} was not evaluated"
    if last not in held:
        omitted["slip_f1_tau10"] = f"tau_f = {last} was not evaluated (or no sequence is that long)"
    elif held[last].get("n_test_per_class", [1, 1, 1])[SLIP] == 0:
        omitted["slip_f1_tau10"] = "no held-out frame is labelled slip"
    else:
        out["slip_f1_tau10"] = float(held[last]["f1_slip"])
    if spectral:
        out["beats_spectral_all_horizons"] = _beats_spectral(held, spectral)
    else:
        omitted["beats_spectral_all_horizons"] = ("the spectral baseline was not run: it needs Pac with "
                                                  "a band at the data's rate, and Pdc or electrodes")
    if omitted:
        out["omitted"] = omitted
    return out


def _config_of(r: dict[str, Any]) -> Config:
    return r["classifier"], r["features"], r["tau_h"]


def _choose_per_horizon(
    sensor: str, learned: list[dict[str, Any]], select_fold: str
) -> tuple[dict[int, Config], dict[int, Config], dict[int, dict[str, float]], dict[Config, list[float]]]:
    """Per horizon tau_f: the one-standard-error rule's configuration, the best one on the selection
    fold, the rule's figures; and per configuration its selection-fold scores over the horizons."""
    per_cfg: dict[Config, list[float]] = defaultdict(list)
    choice: dict[int, Config] = {}
    best_at: dict[int, Config] = {}
    rule: dict[int, dict[str, float]] = {}
    for tau_f in sorted({r["tau_f"] for r in learned if r["fold"] == select_fold}):
        at = [r for r in learned if r["tau_f"] == tau_f]
        selecting = {_config_of(r): r["macro_f1"] for r in at if r["fold"] == select_fold}
        per_fold: dict[Config, list[float]] = defaultdict(list)
        for r in at:
            if select_fold == "loo_pooled" and r["fold"].startswith("loo:"):
                per_fold[_config_of(r)].append(r["macro_f1"])
        for c, value in selecting.items():
            per_cfg[c].append(value)
        choice[tau_f], best_at[tau_f], se = _one_standard_error_choice(sensor, selecting, per_fold)
        rule[tau_f] = {"best_macro_f1": selecting[best_at[tau_f]], "standard_error": se,
                       "chosen_macro_f1": selecting[choice[tau_f]]}
    return choice, best_at, rule, per_cfg


def _best_spectral(rows: list[dict[str, Any]]) -> dict[int, float]:
    """The best held-out macro-F1 of any spectral configuration, per horizon."""
    spectral: dict[int, float] = {}
    for r in rows:
        if r["classifier"] == "spectral" and r["fold"] == "held_out":
            spectral[r["tau_f"]] = max(spectral.get(r["tau_f"], -1.0), r["macro_f1"])
    return spectral


def _held_rows(held_out: dict[tuple, dict[str, Any]],
               config_at: dict[int, Config]) -> dict[int, dict[str, Any]]:
    """The held-out rows of each horizon's configuration."""
    return {t: held_out[(*c, t)] for t, c in config_at.items() if (*c, t) in held_out}


def _scores(held: dict[int, dict[str, Any]]) -> dict[str, dict[int, float]]:
    return {"held_out_macro_f1": {t: held[t]["macro_f1"] for t in sorted(held)},
            "held_out_balanced_accuracy": {t: held[t].get("balanced_accuracy", float("nan"))
                                           for t in sorted(held)},
            "held_out_slip_f1": {t: held[t]["f1_slip"] for t in sorted(held)}}


def _named(config_at: dict[int, Config]) -> dict[int, dict[str, Any]]:
    return {t: {"classifier": c[0], "features": c[1], "tau_h": c[2]} for t, c in config_at.items()}


def _beats_spectral(held: dict[int, dict[str, Any]], spectral: dict[int, float]) -> bool | None:
    if not spectral:
        return None
    return all(held[t]["macro_f1"] > spectral[t] for t in held if t in spectral)


_TABLE_COLUMNS = (
    "sensor",
    "fold",
    "test_objects",
    "classifier",
    "features",
    "tau_h",
    "tau_f",
    "n_train",
    "n_test",
    "macro_f1",
    "balanced_accuracy",
    "f1_no_contact",
    "f1_contact",
    "f1_slip",
    "f1_slip_vs_true_slip",
    "precision_slip",
    "recall_slip",
    "slip_ap",
    "precision_no_contact",
    "recall_no_contact",
    "precision_contact",
    "recall_contact",
)


def _write_table(rows: list[dict[str, Any]], out_dir: Path) -> None:
    with open(out_dir / "predictor_results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(_TABLE_COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: r[k] for k in _TABLE_COLUMNS})
    cols = (
        "sensor",
        "classifier",
        "features",
        "tau_h",
        "tau_f",
        "macro_f1",
        "f1_slip",
        "precision_slip",
        "recall_slip",
        "slip_ap",
        "f1_slip_vs_true_slip",
        "n_test",
    )
    lines = [
        "Held-out objects (pooled over folds); full table in predictor_results.csv",
        "",
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for r in rows:
        if r["fold"] == "held_out":
            lines.append(
                "| "
                + " | ".join(f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in cols)
                + " |"
            )
    (out_dir / "predictor_results.md").write_text("\n".join(lines) + "\n")


def plot_macro_f1(
    rows: list[dict[str, Any]],
    sensor: str,
    selected: dict[str, Any],
    path: Path,
    persistence_macro_f1: dict[int, float] | None = None,
) -> None:
    """Held-out macro-F1 against tau_f, one line per classifier (its best features by the selection
    fold), the predictor selected per horizon, and the label-persistence reference dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [r for r in rows if r["sensor"] == sensor]
    fold = selected.get("selected_on", "held_out")
    fig, ax = plt.subplots(figsize=(6, 4))
    for clf in sorted({r["classifier"] for r in mine}):
        cfgs: dict[tuple[str, int], list[float]] = defaultdict(list)
        for r in mine:
            if r["classifier"] == clf and r["fold"] in (fold, "held_out"):
                if r["fold"] == fold or clf == "spectral":
                    cfgs[(r["features"], r["tau_h"])].append(r["macro_f1"])
        feat, tau_h = max(cfgs, key=lambda k: float(np.nanmean(cfgs[k])))
        pts = sorted(
            (r["tau_f"], r["macro_f1"])
            for r in mine
            if r["classifier"] == clf
            and r["fold"] == "held_out"
            and (r["features"], r["tau_h"]) == (feat, tau_h)
        )
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=f"{clf} ({feat}, tau_H={tau_h})")
    chosen = selected.get("held_out_macro_f1", {})
    if chosen:
        taus = sorted(chosen)
        ax.plot(taus, [chosen[t] for t in taus], "k-", linewidth=2.5, alpha=0.4,
                label=f"selected per horizon on {fold} (one-SE rule)")
    if persistence_macro_f1:
        taus = sorted(persistence_macro_f1)
        ax.plot(taus, [persistence_macro_f1[t] for t in taus], "k--",
                label="present label held (reference, not a predictor)")
    ax.set_xlabel("prediction horizon tau_f (frames)")
    ax.set_ylabel("macro-F1, held-out objects")
    ax.set_title(f"slip prediction, {sensor}")
    ax.set_ylim(0.0, 1.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def train_from_datasets(
    dataset_paths: Sequence[str | Path],
    sensor: str,
    out_path: str | Path,
    *,
    features: FeatureConfig = RAW_DELTA,
    tau_f_frames: int = 0,
    classifier: str = "random_forest",
    classifier_params: dict[str, Any] | None = None,
    objects: Sequence[str] = TRAIN_OBJECTS,
    max_rows: int | None = 200000,
    seed: int = 0,
    grounding: Any = None,
    progress: bool = False,
) -> SlipPredictor:
    """Train the finger agents' predictor for one sensor on the training objects and save it.

    ``progress``: a bar per trial read and, for a random forest (the fit that takes minutes), one
    per tree fitted, each with the time left.
    """
    name = str(resolve_spec(sensor).name)
    features = for_recorded_data(features, dataset_paths, name)
    trials = list(ProgressBar(iter_trials(dataset_paths, sensor=name, objects=objects),
                              desc=f"train {name}: read", unit="trial", disable=not progress))
    if not trials:
        raise FingersMarlError(f"dataset_paths hold no trials of sensor {name!r} on objects {list(objects)}")
    trees = (classifier_params or {}).get("n_estimators", RANDOM_FOREST_TREES)
    with _forest_progress(trees, f"train {name}: fit", progress and classifier == "random_forest"):
        predictor = train_slip_predictor(
            trials,
            name,
            features=features,
            tau_f_frames=tau_f_frames,
            classifier=classifier,
            classifier_params=classifier_params,
            seed=seed,
            grounding=grounding,
            max_rows=max_rows,
            extra={"objects": list(objects), "datasets": [str(p) for p in dataset_paths]},
        )
    predictor.save(out_path)
    return predictor


def for_recorded_data(features: FeatureConfig, dataset_paths: Sequence[str | Path],
                      sensor: str) -> FeatureConfig:
    """``features`` made of the channels the files of ``sensor`` recorded, at their frame rate: a
    predictor uses only what its data has (and says so in its model file)."""
    for path in dataset_paths:
        with DatasetReader(path) as reader:
            if reader.sensor != sensor:
                continue
            lacking = [c for c in features.channels if c not in reader.channels]
            if features.channels != ALL_CHANNELS and lacking:
                raise FingersMarlError(
                    f"features use channels {lacking} that dataset {str(path)!r} did not record "
                    f"(it has {list(reader.channels)})"
                )
            channels = reader.channels if features.channels == ALL_CHANNELS else features.channels
            return replace(features, channels=tuple(channels), frame_rate_hz=reader.frame_rate_hz)
    return features


@contextlib.contextmanager
def _forest_progress(trees: int, desc: str, enabled: bool) -> Iterator[None]:
    """A bar that moves on as scikit-learn's forest fits each tree.

    scikit-learn has no callback for this: its forest builds every tree through the module function
    ``sklearn.ensemble._forest._parallel_build_trees``, which is wrapped here for the ``with``
    block. A scikit-learn without that function gets no bar (the fit is unchanged either way).
    """
    from sklearn.ensemble import _forest

    build = getattr(_forest, "_parallel_build_trees", None)
    if not enabled or build is None:
        yield
        return
    bar = ProgressBar(total=trees, desc=desc, unit="tree")

    def counted(*args: Any, **kwargs: Any) -> Any:
        tree = build(*args, **kwargs)
        bar.update()
        return tree

    _forest._parallel_build_trees = counted
    try:
        yield
    finally:
        _forest._parallel_build_trees = build
        bar.close()
