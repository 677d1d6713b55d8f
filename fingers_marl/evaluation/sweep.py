"""Sweeps of stabilisation trials: on every core of this machine or on a Ray cluster, resumable exactly.

A sweep runs those of its :class:`~fingers_marl.evaluation.stabilize.TrialSpec` s whose results file
does not hold them yet, each in a worker, and appends one JSON line per trial as the trial ends. Only
this process writes the file (each line written whole, flushed and fsynced), so a sweep killed at any
moment, SIGKILL included, loses the trials in flight and nothing else; a torn last line is dropped
and its trial runs again. One sweep at a time may write a results file (an advisory lock).

Backends (the results file is the same either way):

* ``pool`` (default): ``workers`` processes here (default: every core this process may use), each
  kept on one scene's trials while it has any (:mod:`~fingers_marl.evaluation.scene_pool`: a worker
  builds a scene once and restores it after). Workers are forked when this process runs no other
  thread (they start in milliseconds, with its imports), else spawned; each loads the predictors once
  and is torch-free. ``workers=1`` runs the trials in this process.
* ``ray``: ``ray.util.multiprocessing.Pool`` on the cluster at ``address`` (None: a Ray started
  here; ``"auto"``: the cluster this machine belongs to), ``workers`` processes (default: the
  cluster's CPUs). Ray is the optional extra ``fingers-marl[ray]``, imported only then. Every node
  needs the same fingers-marl and the models directory at the same path: a worker whose model file
  differs from the one the key names refuses its trials.

The key of a trial (:func:`trial_key`) is the SHA-256 of its full specification: every field of its
TrialSpec (controller, start force, duration, ...), the SHA-256 of the model file its controller runs
(None for controllers that run none), every controller's parameters
(:class:`~fingers_marl.evaluation.stabilize.ControllerParameters`: the law's, the release's, the
pressure PID's and the centralised controller's) and the code version
(:func:`fingers_marl.agents.predictors.code_version`: the package version and the git commit, so
edits not yet committed do not change it). A rerun skips exactly the trials whose key has a finished
row. A trial that cannot be built (a grasp that does not close, say) gets a row with
``status`` ``"not_built"`` and its error, which a rerun runs again; a sweep whose controllers need a
trained model that is missing or damaged refuses to start.

A row: :func:`~fingers_marl.evaluation.stabilize.run_trial`'s figures, with ``key`` (the digest),
``name`` (the TrialSpec's readable key), ``status``, ``predictor``, ``params`` and ``code_version``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fingers_marl.agents.baselines import PREDICTIVE_CONTROLLERS
from fingers_marl.agents.predictors import code_version, load_predictor
from fingers_marl.config import EnvConfig
from fingers_marl.constants import SWEEP_BACKENDS
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.evaluation.scene_pool import SceneTask, scene_results
from fingers_marl.evaluation.stabilize import ControllerParameters, TrialSpec, run_trial
from fingers_marl.scenes.builders import sweep_task
from fingers_marl.workers import default_workers, worker_context

try:  # POSIX: one sweep at a time per results file
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None

#: where a sweep's trials run
BACKENDS = SWEEP_BACKENDS
#: a row's status: the trial ran (a rerun skips it), or it could not be built (a rerun tries again)
DONE, NOT_BUILT = "done", "not_built"
#: bumped whenever what goes into a key changes, so old keys never match new ones
KEY_VERSION = 2
#: a model file's name in the models directory: ``SENSOR.model``
MODEL_SUFFIX = ".model"
#: an episode shorter than twice TrialSpec's settle window settles over this fraction of itself
SHORT_EPISODE_SETTLE_FRACTION = 0.5
#: a new results file is readable by all, writable by its owner
RESULTS_FILE_MODE = 0o644
_DIGEST_CHUNK_BYTES = 1 << 20


def settle_window_for(seconds: float) -> float:
    """The window a trial of ``seconds`` takes its settled margin over: TrialSpec's default, or a
    fraction of a shorter episode."""
    return min(TrialSpec.settle_window_s, SHORT_EPISODE_SETTLE_FRACTION * seconds)


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (a model's identity)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for chunk in iter(lambda: f.read(_DIGEST_CHUNK_BYTES), b""):
            digest.update(chunk)
    return digest.hexdigest()


def trial_sensor(spec: TrialSpec) -> str | None:
    """The sensor on the trial's fingertips; None for a scene that cannot be configured."""
    try:
        return EnvConfig(task=spec.task, hand=spec.hand, fingers=spec.n_fingers, object=spec.object_name,
                         human=spec.human).sensor
    except FingersMarlError:
        return None


def trial_key(spec: TrialSpec, *, predictor: str | None, params: ControllerParameters | None = None) -> str:
    """SHA-256 of the trial's full specification: the TrialSpec's fields, the digest of the model its
    controller runs (``predictor``, None for none), every controller's parameters and the code
    version."""
    payload = {"key_version": KEY_VERSION, "trial": asdict(spec), "predictor": predictor,
               "params": asdict(params or ControllerParameters()), "code_version": code_version()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()


class ModelError(FingersMarlError):
    """A controller's trained model is missing or damaged (so the sweep does not start)."""

    def __init__(self, message: str, controller: str) -> None:
        super().__init__(message)
        self.controller = controller


def check_model(sensor: str, controller: str, models_dir: str | Path | None) -> tuple[str, str]:
    """The path and SHA-256 of the model ``controller`` runs on ``sensor``'s fingers.

    Raises :class:`ModelError` naming the controller, the sensor and the file when it is missing or
    damaged (it is read once here to find out).
    """
    if models_dir is None:
        raise ModelError(f"controller {controller!r} needs a trained model for sensor {sensor!r} "
                         "and models_dir is None; run `fingers-marl train` first", controller)
    path = Path(models_dir) / f"{sensor}{MODEL_SUFFIX}"
    if not path.is_file():
        raise ModelError(f"controller {controller!r} needs a trained model for sensor {sensor!r}: "
                         f"{str(path)!r} does not exist; run `fingers-marl train` first", controller)
    try:
        load_predictor(path, sensor=sensor)
    except FingersMarlError as error:
        raise ModelError(f"controller {controller!r}: {error}", controller) from None
    return str(path), file_digest(path)


def check_models(specs: Iterable[TrialSpec], models_dir: str | Path | None) -> dict[str, tuple[str, str]]:
    """The models the specs' predictor controllers need, as sensor -> (path, SHA-256); raises
    FingersMarlError, before anything runs, if one is missing or damaged (:func:`check_model`)."""
    needed: dict[str, str] = {}
    for spec in specs:
        sensor = trial_sensor(spec) if spec.controller in PREDICTIVE_CONTROLLERS else None
        if sensor is not None:
            needed.setdefault(sensor, spec.controller)
    return {sensor: check_model(sensor, controller, models_dir)
            for sensor, controller in sorted(needed.items())}


def read_results(path: str | Path) -> tuple[dict[str, dict[str, Any]], int]:
    """The rows of a results file by key (a finished row wins over a not-built one, else the last
    one) and the length in bytes of its complete lines: a torn last line (no newline: a run killed
    while writing it) is left out. A complete line that is not a row raises FingersMarlError."""
    path = Path(path)
    data = path.read_bytes() if path.exists() else b""
    end = data.rfind(b"\n") + 1
    rows: dict[str, dict[str, Any]] = {}
    for number, line in enumerate(data[:end].split(b"\n"), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            key = row["key"]
        except (ValueError, KeyError, TypeError) as error:
            raise FingersMarlError(f"results file {str(path)!r}: line {number} is not a results row "
                                   f"({error}); move the file away or delete that line") from None
        if rows.get(key, {}).get("status") != DONE or row.get("status") == DONE:
            rows[key] = row
    return rows, end


#: the descriptors of the results files open in this process: a forked worker closes its copies, so
#: that a worker left behind by a killed sweep holds no file open (nor its lock)
_OPEN_RESULTS_FDS: set[int] = set()


def _close_results_in_child() -> None:
    for fd in _OPEN_RESULTS_FDS:
        os.close(fd)
    _OPEN_RESULTS_FDS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_results_in_child)


class ResultsFile:
    """A results file open for appending by this sweep alone; a torn last line cut off on opening."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.rows: dict[str, dict[str, Any]] = {}
        self._fd: int | None = None

    def __enter__(self) -> ResultsFile:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, RESULTS_FILE_MODE)
        _OPEN_RESULTS_FDS.add(self._fd)
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    raise FingersMarlError(f"results_path={str(self.path)!r} is being written by another "
                                           "sweep; wait for it or give another path") from None
            self.rows, end = read_results(self.path)
            os.ftruncate(self._fd, end)
        except BaseException:
            self.close()
            raise
        return self

    def done(self, key: str) -> bool:
        return self.rows.get(key, {}).get("status") == DONE

    def append(self, line: str) -> dict[str, Any]:
        """One row's JSON line (no newline in it), on disk when this returns; returns the row."""
        row = json.loads(line)
        data = memoryview((line + "\n").encode())
        while data:
            data = data[os.write(self._fd, data):]
        os.fsync(self._fd)
        if not self.done(row["key"]):
            self.rows[row["key"]] = row
        return row

    def close(self) -> None:
        if self._fd is not None:
            _OPEN_RESULTS_FDS.discard(self._fd)
            os.close(self._fd)  # releases the lock
            self._fd = None

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------
# Workers: module-level functions and state, so that ``spawn`` and Ray can start them by name


@dataclass(frozen=True)
class _Job:
    key: str
    spec: TrialSpec
    predictor: str | None  # the SHA-256 of the model the trial's controller runs


#: a worker's predictors by sensor and its controller parameters (or the error that keeps it from
#: running trials)
_WORKER: dict[str, Any] = {}


def _start_worker(models: dict[str, tuple[str, str]], params: ControllerParameters | None, version: str,
                  remote: bool) -> None:
    """Load each model once, after checking it is the file the keys name; on another node (``remote``),
    check first that it runs the sweep's code version. (A local worker imports the code the sweep
    does when it starts: a commit made meanwhile changes the version, not the code.)"""
    _WORKER.clear()
    _WORKER["version"] = version
    try:
        if remote and code_version() != version:
            raise FingersMarlError(f"this worker runs fingers-marl {code_version()}, the sweep "
                                   f"{version}; install the same code on every node")
        predictors = {}
        for sensor, (path, digest) in models.items():
            if file_digest(path) != digest:
                raise FingersMarlError(f"model file {path!r} is not the one this sweep started with "
                                       "(changed since, or another file on this node)")
            predictors[sensor] = load_predictor(path, sensor=sensor)
        _WORKER.update(predictors=predictors, params=params or ControllerParameters())
    except FingersMarlError as error:  # reported by each trial: an initializer's error breaks a pool
        _WORKER["error"] = str(error)


def _run_job(job: _Job) -> str:
    """One trial's row as its JSON line: its figures, or, if it cannot be built, its error."""
    spec = job.spec
    try:
        if "error" in _WORKER:
            raise FingersMarlError(_WORKER["error"])
        predictors = _WORKER["predictors"] if spec.controller in PREDICTIVE_CONTROLLERS else None
        row = {**run_trial(spec, predictors, params=_WORKER["params"]), "status": DONE}
    except FingersMarlError as error:
        row = {**asdict(spec), "success": None, "status": NOT_BUILT, "error": str(error)}
    return json.dumps({**row, "key": job.key, "name": spec.key, "predictor": job.predictor,
                       "params": asdict(_WORKER.get("params") or ControllerParameters()),
                       "code_version": _WORKER["version"]})


def _run_task(arguments: dict[str, Any]) -> str:
    """:func:`_run_job` of a job sent as JSON (:mod:`~fingers_marl.evaluation.scene_pool`)."""
    return _run_job(_Job(arguments["key"], TrialSpec(**arguments["spec"]), arguments["predictor"]))


def _scene_of(spec: TrialSpec) -> tuple:
    """What a worker builds once and restores for every later trial of it (``Task.scene_key``)."""
    return (spec.task, spec.hand, spec.n_fingers, spec.object_name, spec.initial_force_ratio,
            spec.min_initial_force_n)


def _local_rows(jobs: list[_Job], init: tuple, workers: int) -> Iterator[str]:
    """The rows of ``jobs`` as they end, a scene's trials kept on one worker where they can be
    (:mod:`~fingers_marl.evaluation.scene_pool`). The workers start here, before the caller's
    progress bar starts a thread (:func:`worker_context`)."""
    init = (*init, False)
    if workers == 1 or len(jobs) <= 1:
        return _rows_here(jobs, init)
    tasks = [SceneTask(_scene_of(job.spec), {"key": job.key, "spec": asdict(job.spec),
                                             "predictor": job.predictor}, job.spec.key) for job in jobs]
    return scene_results(tasks, workers=workers, start=_start_worker, start_args=init, run=_run_task,
                         context=worker_context())


def _rows_here(jobs: list[_Job], init: tuple) -> Iterator[str]:
    if jobs:
        _start_worker(*init)
    for job in jobs:
        yield _run_job(job)


def _ray_rows(jobs: list[_Job], init: tuple, workers: int | None,
              address: str | None) -> Iterator[str]:
    from ray.util.multiprocessing import Pool

    pool = Pool(processes=workers, initializer=_start_worker, initargs=(*init, True), ray_address=address)
    try:
        yield from pool.imap_unordered(_run_job, jobs)
    finally:
        pool.terminate()


def check_run(workers: int | None = None, backend: str = "pool", address: str | None = None) -> None:
    """Raise FingersMarlError naming the argument if a sweep cannot run so (Ray missing included)."""
    check_choice("backend", backend, BACKENDS)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise FingersMarlError(f"workers={workers!r} is not allowed; it must be None or an integer >= 1")
    if address is not None and backend != "ray":
        raise FingersMarlError(f"address={address!r} is not allowed with backend={backend!r}; "
                               "an address is a Ray cluster's (backend='ray')")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise FingersMarlError("backend='ray' needs Ray, which is not installed; "
                               "pip install 'fingers-marl[ray]'")


def plan(specs: Iterable[TrialSpec], models_dir: str | Path | None = None,
         params: ControllerParameters | None = None) -> tuple[list[_Job], dict[str, tuple[str, str]]]:
    """The sweep's jobs (key, spec, model digest; duplicates dropped) and the models it needs
    (:func:`check_models`)."""
    specs = list(specs)
    models = check_models(specs, models_dir)
    jobs: dict[str, _Job] = {}
    for spec in specs:
        model = models.get(trial_sensor(spec)) if spec.controller in PREDICTIVE_CONTROLLERS else None
        predictor = model[1] if model else None
        key = trial_key(spec, predictor=predictor, params=params)
        jobs.setdefault(key, _Job(key, spec, predictor))
    return list(jobs.values()), models


def sweep(specs: Iterable[TrialSpec], results_path: str | Path, models_dir: str | Path | None = None,
          params: ControllerParameters | None = None, *, workers: int | None = None, backend: str = "pool",
          address: str | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """Run every trial of ``specs`` that ``results_path`` has no finished row of; returns one row per
    trial of ``specs``, in their order (rows of other trials in the file stay there, untouched).

    ``models_dir`` holds ``SENSOR.model`` for the controllers that need one (``PREDICTIVE_CONTROLLERS``);
    ``workers``, ``backend`` and ``address`` say where the trials run (the module docstring). A
    trial's FingersMarlError makes a not-built row; any other exception (a bug) stops the sweep, the
    rows written so far kept.
    """
    from fingers_marl.progress import ProgressBar

    check_run(workers, backend, address)
    if models_dir is not None and not isinstance(models_dir, str | os.PathLike):
        raise FingersMarlError(f"models_dir={type(models_dir).__name__} is not allowed; it must be the "
                               "directory of the SENSOR.model files (each worker loads them itself)")
    jobs, models = plan(specs, models_dir, params)
    with ResultsFile(results_path) as results:
        todo = [job for job in jobs if not results.done(job.key)]
        init = (models, params, code_version())
        lines = (_ray_rows(todo, init, workers, address) if backend == "ray"
                 else _local_rows(todo, init, workers or default_workers()))
        counts = {"skipped": len(jobs) - len(todo), "not_built": 0}
        with ProgressBar(total=len(todo), desc="sweep", unit="trial", disable=not progress or not todo,
                  postfix=counts) as bar:
            for line in lines:
                row = results.append(line)
                counts["not_built"] += row["status"] == NOT_BUILT
                bar.set_postfix(counts, refresh=False)
                bar.update()
        return [results.rows[job.key] for job in jobs if job.key in results.rows]


def sweep_specs(*, hands: Iterable[str], finger_counts: Iterable[int], objects: Iterable[str],
                humans: Iterable[str], seeds: Iterable[int], controllers: Iterable[str],
                seconds: float) -> list[TrialSpec]:
    """Every combination the hands allow: one finger pins (the PA-10 holds jointly with a human);
    counts a hand cannot grip with are left out; the settle window is :func:`settle_window_for`'s."""
    specs = []
    for hand in hands:
        for n in finger_counts:
            task = sweep_task(hand, n)
            if task is None:
                continue
            for object_name in objects:
                for human in humans:
                    for controller in controllers:
                        for seed in seeds:
                            specs.append(TrialSpec(task, hand, n, object_name, human, seed, controller,
                                                   seconds, settle_window_s=settle_window_for(seconds)))
    return specs
