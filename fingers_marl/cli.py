"""The ``fingers-marl`` command: one sub-command per job, each a thin layer over the Python API."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

from fingers_marl.agents.baselines import CONTROLLERS, PREDICTIVE_CONTROLLERS
from fingers_marl.agents.features import FEATURE_KINDS
from fingers_marl.agents.humans import DISTURBANCE_PROFILES
from fingers_marl.agents.predictors import CLASSIFIERS
from fingers_marl.constants import SWEEP_BACKENDS, TASKS
from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import HANDS
from fingers_marl.spec.objects import OBJECTS

#: finger counts a sweep runs by default: 1 up to the most fingers a hand has
FINGER_COUNTS = tuple(range(1, max(len(spec.fingers) for spec in HANDS.values()) + 1))
#: the sensors a recording can come from
SENSOR_NAMES = ("biotac", "biotac_sp")
#: ``train --sim-to-real`` unless told: the BioTac SP, its electrodes only (the public recording's)
SIM_TO_REAL_SENSOR, SIM_TO_REAL_CHANNELS = "biotac_sp", ("electrodes",)
#: the highest TCP port
PORT_MAX = 65535
#: how a Ray client address may start (``ray://HOST:PORT``); ``auto`` is the cluster this machine is in
RAY_CLIENT_PREFIX = "ray://"
RAY_AUTO_ADDRESS = "auto"


# ------------------------------------------------------------------------------------------------
# Argument checks: argparse types name the flag and the value in their message; the checks that need
# several flags (``_check_*``) raise a FingersMarlError naming them. Both run before any work.


def _finite_positive(text: str) -> float:
    """A finite number > 0 (seconds): not 0, -1, nan or inf."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be a finite number > 0")
    return value


def _integer_at_least(minimum: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be an integer >= {minimum}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


_count = _integer_at_least(1)  # steps, frames, seeds, workers, clients, tau_h
_non_negative = _integer_at_least(0)  # seeds (numpy's generators take none below 0), tau_f


def _host_port(text: str, lowest_port: int) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not lowest_port <= int(port) <= PORT_MAX:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be HOST:PORT with a port in "
                                         f"{lowest_port}..{PORT_MAX}")
    return host, int(port)


def _serve_address(text: str) -> tuple[str, int]:
    """HOST:PORT to serve on; port 0 takes a free one."""
    return _host_port(text, 0)


def _server_address(text: str) -> tuple[str, int]:
    """HOST:PORT of a server to connect to."""
    return _host_port(text, 1)


def _ray_address(text: str) -> str:
    """A Ray cluster: ``auto``, HOST:PORT or ray://HOST:PORT."""
    if text != RAY_AUTO_ADDRESS:
        try:
            _server_address(text.removeprefix(RAY_CLIENT_PREFIX))
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be {RAY_AUTO_ADDRESS}, "
                                             f"HOST:PORT or {RAY_CLIENT_PREFIX}HOST:PORT with a port in "
                                             f"1..{PORT_MAX}") from None
    return text


def _check_scene(args: argparse.Namespace):
    """The scene's configuration (no scene built), or an error naming the flags that do not fit."""
    from fingers_marl.config import EnvConfig

    human = getattr(args, "human", "none")
    try:
        return EnvConfig(task=args.task, hand=args.hand, fingers=args.fingers, object=args.object,
                         human=human)
    except FingersMarlError as error:
        raise FingersMarlError(f"arguments --task {args.task} --hand {args.hand} --fingers {args.fingers} "
                               f"--object {args.object}: {error}") from None


def _check_model(controller: str, sensor: str, data_dir: str) -> None:
    """A controller that runs a slip predictor finds its trained model (read once to check it)."""
    from pathlib import Path

    from fingers_marl.evaluation.sweep import ModelError, check_model

    if controller in PREDICTIVE_CONTROLLERS:
        try:
            check_model(sensor, controller, Path(data_dir) / "models")
        except ModelError as error:
            raise _model_usage(error, data_dir) from None


def _model_usage(error, data_dir: str) -> FingersMarlError:
    """A missing model as the command line's fault: the flags that chose the controller and the models."""
    return FingersMarlError(f"argument --controller {error.controller} (with --data-dir {data_dir}): {error}")


def _names(names: Sequence[str] | dict) -> str:
    """A table's names as a help text lists them: "a, b or c"."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


def _describe_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("hand", choices=tuple(HANDS), help=_names(HANDS))
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _describe_run(args: argparse.Namespace) -> int:
    from fingers_marl.spec.hands import get_hand_spec
    from fingers_marl.urdf import describe_hand

    info = describe_hand(get_hand_spec(args.hand))
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(_format_description(info))
    return 0


def _format_description(info: dict) -> str:
    lines = [f"hand {info['name']}: {info.get('description', '')}".rstrip()]
    for key in ("n_fingers", "n_joints", "n_actuated", "total_mass_kg", "solver_iterations"):
        if key in info:
            lines.append(f"  {key}: {info[key]}")
    for finger in info["fingers"]:
        lines.append(f"  finger {finger['name']}: sensor {finger.get('sensor', '?')}, "
                     f"reach at zero {1000 * finger['reach_at_zero_m']:.1f} mm")
        for joint in finger["joints"]:
            kind = "actuated" if joint["actuated"] else f"coupled to {joint['coupled_to']}"
            lines.append(f"    {joint['name']:<14} {kind:<22} [{joint['lower_rad']:+.3f}, "
                         f"{joint['upper_rad']:+.3f}] rad  link {joint['link_mass_kg']:.4f} kg")
    return "\n".join(lines)


def _demo_configure(parser: argparse.ArgumentParser) -> None:
    _scene_arguments(parser, "the demo's scene", **SMALL_SCENE, human=False)
    parser.add_argument("--seconds", type=_finite_positive, default=1.0,
                        help="simulated time after the grasp")
    parser.add_argument("--out", default="runs/demo", help="directory for forces.png and summary.json")


def _demo_run(args: argparse.Namespace) -> int:
    from fingers_marl.demo import run_demo

    _check_scene(args)
    summary = run_demo(task=args.task, hand=args.hand, n_fingers=args.fingers, object_name=args.object,
                       seconds=args.seconds, out_dir=args.out)
    print(json.dumps(summary))
    return 0


#: where collect, train and evaluate-predictor read and write unless told otherwise
DEFAULT_DATA_DIR = "runs"
#: the hands with a grasp table (``fingers_marl.scenes.grasps.GRASPS``, which the protocol's three
#: surveying fingers need); named here because the planner's module loads PyBullet and scipy
COLLECTION_HANDS = ("allegro", "wessling")


def _collect_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hand", action="append", choices=COLLECTION_HANDS,
                        help="a hand to collect with (repeatable; default both)")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR, help="writes DATA_DIR/collect/HAND.h5")
    parser.add_argument("--quick", action="store_true", help="one trial per pressure, short surveys")
    parser.add_argument("--seed", type=_non_negative, default=0)
    parser.add_argument("--restart", action="store_true", help="start the files anew instead of resuming")


def _collect_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fingers_marl.evaluation.collection import CollectionProtocol, collect, summarize_collection

    protocol = CollectionProtocol().quick() if args.quick else CollectionProtocol()
    summary = {}
    for hand in args.hand or COLLECTION_HANDS:
        path = collect(hand, Path(args.data_dir) / "collect" / f"{hand}.h5", protocol=protocol,
                       seed=args.seed, resume=not args.restart)
        summary[hand] = summarize_collection(path)
    print(json.dumps(summary))
    return 0


def _object_list(text: str) -> tuple[str, ...]:
    """Comma-separated object names, none empty."""
    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; give object names separated by commas")
    return names


def _folds(text: str) -> str | int:
    """``loo`` (leave one object out) or a number of folds >= 2 grouped by object."""
    if text == "loo":
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 2:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; use 'loo' or an integer >= 2")
    return value


def _channel_list(text: str) -> tuple[str, ...]:
    from fingers_marl.agents.features import ALL_CHANNELS

    names = tuple(n.strip() for n in text.split(","))
    bad = [n for n in names if n not in ALL_CHANNELS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; name channels of "
                                         f"{', '.join(ALL_CHANNELS)} separated by commas")
    return names


#: the data and object flags unset (``reproduce`` runs train and evaluate-predictor with them)
OBJECT_DEFAULTS = {"dataset": None, "train_objects": None, "test_objects": None, "folds": None}
#: train's flags beyond those unset: the model file and the sim-to-real group
TRAIN_DATA_DEFAULTS = {**OBJECT_DEFAULTS, "out": None, "sim_to_real": False, "sensor": None, "rate_hz": None,
                       "channels": None, "sequences": None}


def _object_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags that choose the data and the objects trained and tested on."""
    parser.add_argument("--dataset", action="append", default=None,
                        help="a dataset file (.h5, e.g. from `fingers-marl import`; repeatable); "
                             "default DATA_DIR/collect/*.h5")
    parser.add_argument("--train-objects", type=_object_list, default=None,
                        help="comma-separated (default: ball,box when the data has them, else every object "
                             "not in --test-objects)")
    parser.add_argument("--test-objects", type=_object_list, default=None,
                        help="comma-separated objects only tested on (default can,cup where present)")
    parser.add_argument("--folds", type=_folds, default=None,
                        help="'loo' (leave one training object out, the default) or K folds grouped "
                             "by object")


def _evaluation_objects(args: argparse.Namespace, base):
    """``base`` (an EvaluationConfig) with the data and object flags applied. Unless told, data of
    the paper's objects only is split as the paper does (ball, box train; can, cup test), any other
    data trains on every object, held out by folds."""
    from dataclasses import replace

    from fingers_marl.evaluation.datasets import DatasetReader
    from fingers_marl.evaluation.predictor_eval import TEST_OBJECTS, TRAIN_OBJECTS

    objects: set[str] = set()
    for path in _data_files(args):
        with DatasetReader(path) as reader:
            objects |= set(reader.objects())
    paper = objects <= set(TRAIN_OBJECTS + TEST_OBJECTS)
    test = args.test_objects if args.test_objects is not None else TEST_OBJECTS if paper else ()
    train = args.train_objects if args.train_objects is not None else TRAIN_OBJECTS if paper else None
    return replace(base, train_objects=train, test_objects=tuple(test), folds=args.folds or "loo")


def _data_files(args: argparse.Namespace) -> list:
    from pathlib import Path

    if args.dataset:
        missing = [p for p in args.dataset if not Path(p).is_file()]
        if missing:
            raise FingersMarlError(f"argument --dataset: {missing[0]!r} is not a file")
        return [Path(p) for p in args.dataset]
    return _collection_files(args.data_dir)


def _object_usage(error: FingersMarlError) -> FingersMarlError:
    """An error about the objects or folds as the fault of the flags that chose them."""
    text = str(error)
    for flag, key in (("--train-objects", "train_objects"), ("--folds", "folds=")):
        if key in text:
            return FingersMarlError(f"argument {flag}: {text}")
    return error


def _collection_files(data_dir: str) -> list:
    from pathlib import Path

    files = sorted((Path(data_dir) / "collect").glob("*.h5"))
    if not files:
        raise FingersMarlError(f"no collections in {Path(data_dir) / 'collect'}; "
                               "run `fingers-marl collect` first")
    return files


#: the control loop's default predictor: the paper's online features (raw plus deltas) and the lab's
#: best classifier (random forest), predicting two frames ahead
DEFAULT_TAU_F_FRAMES = 2
#: the spectral baseline reads the Pac band energy, so only the ``pac_band`` features
SPECTRAL_CLASSIFIER, SPECTRAL_FEATURES = "spectral", "pac_band"


def _train_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR,
                        help="reads DATA_DIR/collect/*.h5, writes DATA_DIR/models/SENSOR.model")
    parser.add_argument("--features", default="raw_delta", choices=FEATURE_KINDS, help=_names(FEATURE_KINDS))
    parser.add_argument("--tau-h", type=_count, default=None,
                        help="feature window in frames (default: the kind's)")
    parser.add_argument("--tau-f", type=_non_negative, default=DEFAULT_TAU_F_FRAMES,
                        help="prediction horizon, frames")
    parser.add_argument("--classifier", default="random_forest", choices=CLASSIFIERS,
                        help=_names(CLASSIFIERS))
    parser.add_argument("--seed", type=_non_negative, default=0)
    parser.add_argument("--out", default=None, help="the model file (default DATA_DIR/models/SENSOR.model)")
    _object_arguments(parser)
    sim = parser.add_argument_group("sim-to-real", "a predictor for a real sensor from simulated data only")
    sim.add_argument("--sim-to-real", action="store_true",
                     help="train on simulated sequences shaped like a real recording (docs/real_data.md)")
    sim.add_argument("--sensor", choices=SENSOR_NAMES, default=None,
                     help="the real sensor (default biotac_sp)")
    sim.add_argument("--rate-hz", type=_finite_positive, default=None, help="its frame rate (required)")
    sim.add_argument("--channels", type=_channel_list, default=None,
                     help="the channels it records, comma-separated (default electrodes)")
    sim.add_argument("--sequences", type=_count, default=None,
                     help="simulated sequences per class (default the module's, 60)")


def _train_run(args: argparse.Namespace) -> int:
    from fingers_marl.agents.features import FeatureConfig

    try:
        features = FeatureConfig(args.features, args.tau_h)
    except FingersMarlError as error:
        raise FingersMarlError(f"arguments --features {args.features} --tau-h {args.tau_h}: "
                               f"{error}") from None
    if args.classifier == SPECTRAL_CLASSIFIER and args.features != SPECTRAL_FEATURES:
        raise FingersMarlError(f"argument --classifier: {SPECTRAL_CLASSIFIER!r} needs --features "
                               f"{SPECTRAL_FEATURES}, not {args.features!r}")
    if args.sim_to_real:
        return _train_sim_to_real(args, features)
    for flag, value in (("--sensor", args.sensor), ("--rate-hz", args.rate_hz), ("--channels", args.channels),
                        ("--sequences", args.sequences)):
        if value is not None:
            raise FingersMarlError(f"argument {flag}: only with --sim-to-real (a dataset keeps its own "
                                   "sensor, rate and channels)")
    trained = {}
    for path in _data_files(args):
        trained.update(_train_file(args, path, features))
    print(json.dumps(trained))
    return 0


def _train_file(args: argparse.Namespace, path, features) -> dict:
    """Train one file's sensor on its training objects; scored on held-out objects when asked."""
    from dataclasses import replace
    from pathlib import Path

    from fingers_marl.evaluation.datasets import DatasetReader
    from fingers_marl.evaluation.predictor_eval import (
        EvaluationConfig,
        evaluate_predictors,
        for_recorded_data,
        object_folds,
        train_from_datasets,
        training_objects,
    )

    config = _evaluation_objects(args, EvaluationConfig(progress=False))
    with DatasetReader(path) as reader:
        sensor, have = str(reader.sensor), reader.objects()
    try:
        objects = training_objects(have, config)
        if args.test_objects is not None or args.folds is not None:
            object_folds(have, config)  # checked before the fit
    except FingersMarlError as error:
        raise _object_usage(error) from None
    out = Path(args.out) if args.out else Path(args.data_dir) / "models" / f"{sensor}.model"
    out.parent.mkdir(parents=True, exist_ok=True)
    predictor = train_from_datasets([path], sensor, out, features=features, tau_f_frames=args.tau_f,
                                    classifier=args.classifier, seed=args.seed,
                                    objects=objects, progress=True)
    info = {"model": str(out), "dataset": str(path), **predictor.extra}
    if args.test_objects is not None or args.folds is not None:  # score this configuration held out
        chosen = replace(config, feature_sets=(for_recorded_data(features, [path], sensor),),
                         classifiers=(args.classifier,), tau_f_frames=(args.tau_f,),
                         classifier_params={args.classifier: {}}, seed=args.seed)  # as trained
        try:
            result = evaluate_predictors([path], out.with_suffix(".eval"), chosen)
        except FingersMarlError as error:
            raise _object_usage(error) from None
        info["held_out"] = result.summary[sensor]
    return {sensor: info}


def _train_sim_to_real(args: argparse.Namespace, features) -> int:
    from dataclasses import replace
    from pathlib import Path

    from fingers_marl.evaluation.sim_to_real import SimToRealConfig, train_sim_to_real

    if args.rate_hz is None:
        raise FingersMarlError("argument --rate-hz: --sim-to-real needs the real sensor's frame rate")
    if args.dataset or args.train_objects or args.test_objects or args.folds:
        raise FingersMarlError("argument --sim-to-real: trains on simulated data only; leave out --dataset, "
                               "--train-objects, --test-objects and --folds")
    args.sensor = args.sensor or SIM_TO_REAL_SENSOR
    args.channels = args.channels or SIM_TO_REAL_CHANNELS
    try:
        config = SimToRealConfig(sensor=args.sensor, frame_rate_hz=args.rate_hz, channels=args.channels,
                                 seed=args.seed)
        if args.sequences is not None:
            config = replace(config, sequences_per_class=args.sequences)
    except FingersMarlError as error:
        raise FingersMarlError(f"arguments --sensor {args.sensor} --rate-hz {args.rate_hz:g} "
                               f"--channels {','.join(args.channels)}: {error}") from None
    name = f"{args.sensor}_sim_to_real_{args.rate_hz:g}hz.model"
    out = Path(args.out) if args.out else Path(args.data_dir) / "models" / name
    try:
        predictor = train_sim_to_real(out, config, features=features, tau_f_frames=args.tau_f,
                                      classifier=args.classifier)
    except FingersMarlError as error:
        raise FingersMarlError(f"arguments --features {args.features} --channels "
                               f"{','.join(args.channels)} --rate-hz {args.rate_hz:g}: {error}") from None
    print(json.dumps({args.sensor: {"model": str(out), "sim_to_real": True,
                                    "n_rows": predictor.extra["n_rows"],
                                    "class_counts": predictor.extra["class_counts"]}}))
    return 0


def _import_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="the recording: a CSV, one row per frame (docs/real_data.md)")
    parser.add_argument("--sensor", choices=SENSOR_NAMES, required=True)
    parser.add_argument("--rate-hz", type=_finite_positive, required=True, help="the recording's frame rate")
    parser.add_argument("--rest", default=None,
                        help="a rest recording of the sensor (same columns) to ground on; default: each "
                             "sequence's first frames")
    parser.add_argument("--objects-column", default="object",
                        help="the column naming the object (default object)")
    parser.add_argument("--baseline-frames", type=_count, default=None,
                        help="frames averaged when grounding on a sequence's start (default 5)")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR, help="writes DATA_DIR/real/NAME.h5")
    parser.add_argument("--out", default=None, help="the dataset file to write instead")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing dataset file")


def _import_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fingers_marl.evaluation.real_data import DEFAULT_BASELINE_FRAMES, import_recording

    if not Path(args.file).is_file():
        raise FingersMarlError(f"argument file: {args.file!r} is not a file")
    if args.rest is not None and not Path(args.rest).is_file():
        raise FingersMarlError(f"argument --rest: {args.rest!r} is not a file")
    out = Path(args.out) if args.out else Path(args.data_dir) / "real" / f"{Path(args.file).stem}.h5"
    if out.exists() and not args.overwrite:
        flag = "--out" if args.out else "--data-dir"
        raise FingersMarlError(f"argument {flag}: {str(out)!r} exists; give another {flag} or pass "
                               "--overwrite to replace it")
    summary = import_recording(args.file, out, sensor=args.sensor, rate_hz=args.rate_hz, rest_path=args.rest,
                               objects_column=args.objects_column,
                               baseline_frames=args.baseline_frames or DEFAULT_BASELINE_FRAMES)
    print(json.dumps(summary.to_dict()))
    return 0


def _evaluate_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR,
                        help="reads DATA_DIR/collect/*.h5, writes DATA_DIR/predictor_eval/")
    parser.add_argument("--quick", action="store_true", help="small models, fewer rows")
    parser.add_argument("--json", action="store_true", help="print only the summary JSON")
    parser.add_argument("--workers", type=_count, default=None,
                        help="processes fitting the grid, one feature set each (default: every core)")
    _object_arguments(parser)


def _evaluate_run(args: argparse.Namespace, tau_f_frames: tuple[int, ...] | None = None,
                  classifiers: tuple[str, ...] | None = None) -> int:
    """The command; ``tau_f_frames`` and ``classifiers`` (reproduce's presets) narrow its grid."""
    from dataclasses import replace
    from pathlib import Path

    from fingers_marl.evaluation.predictor_eval import EvaluationConfig, evaluate_predictors

    config = _evaluation_objects(args, EvaluationConfig.quick() if args.quick else EvaluationConfig())
    if tau_f_frames is not None:
        config = replace(config, tau_f_frames=tau_f_frames)
    if classifiers is not None:
        config = replace(config, classifiers=classifiers)
    try:
        result = evaluate_predictors(_data_files(args), Path(args.data_dir) / "predictor_eval", config,
                                     workers=args.workers)
    except FingersMarlError as error:
        raise _object_usage(error) from None
    if not args.json:
        print((result.out_dir / "predictor_results.md").read_text())
        print(f"label agreement (automatic slip vs true slip): {json.dumps(result.label_agreement)}")
        print("label persistence (slip F1 of 'the label at t + tau_f is the label at t', a reference "
              f"for how predictable the protocol's labels are): {json.dumps(result.label_persistence)}")
        print(f"table, plots and summary in {result.out_dir}")
    print(json.dumps(result.summary))
    return 0


#: what ``stabilize`` sweeps unless told: the paper's law beside holding still, no hand and a push
DEFAULT_SWEEP_CONTROLLERS = ("slip", "hold")
DEFAULT_SWEEP_HUMANS = ("none", "push")
DEFAULT_SWEEP_SEEDS = 3
DEFAULT_SWEEP_SECONDS = 3.0
#: ``stabilize --quick``: one seed, short episodes
QUICK_SWEEP_SEEDS = 1
QUICK_SWEEP_SECONDS = 1.5


def _stabilize_configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--hand", action="append", choices=tuple(HANDS), help="repeatable; default all")
    parser.add_argument("--fingers", type=int, action="append", choices=FINGER_COUNTS,
                        help=f"finger counts (repeatable; default {FINGER_COUNTS[0]}..{FINGER_COUNTS[-1]})")
    parser.add_argument("--object", action="append", choices=tuple(OBJECTS), help="repeatable; default all")
    parser.add_argument("--human", action="append", choices=tuple(DISTURBANCE_PROFILES),
                        help=f"disturbance profiles, {_names(DISTURBANCE_PROFILES)} (repeatable; default "
                        f"{', '.join(DEFAULT_SWEEP_HUMANS)})")
    parser.add_argument("--controller", action="append", choices=CONTROLLERS,
                        help=f"repeatable; default {', '.join(DEFAULT_SWEEP_CONTROLLERS)}")
    parser.add_argument("--seeds", type=_count, default=DEFAULT_SWEEP_SEEDS,
                        help="episodes per configuration")
    parser.add_argument("--seconds", type=_finite_positive, default=DEFAULT_SWEEP_SECONDS,
                        help="episode length")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR,
                        help="reads DATA_DIR/models, writes DATA_DIR/stabilize/")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_SWEEP_SEEDS} seed, {QUICK_SWEEP_SECONDS:g} s episodes")
    parser.add_argument("--workers", type=_count, default=None,
                        help="processes running trials (default: every core; with Ray the cluster's CPUs)")
    parser.add_argument("--backend", choices=SWEEP_BACKENDS, default="pool",
                        help="pool: processes on this machine (default); ray: a Ray cluster")
    parser.add_argument("--address", type=_ray_address, default=None,
                        help="with --backend ray: the cluster, auto or HOST:PORT "
                        "(default: a Ray started here)")


def _check_backend(args: argparse.Namespace) -> None:
    import importlib.util

    if args.address is not None and args.backend != "ray":
        raise FingersMarlError(f"argument --address: {args.address!r} is not allowed with --backend "
                               f"{args.backend}; a Ray cluster's address needs --backend ray")
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise FingersMarlError("argument --backend: 'ray' needs Ray, which is not installed; "
                               "pip install 'fingers-marl[ray]'")


def _stabilize_specs(args: argparse.Namespace) -> list:
    """The sweep's trials; an error naming the flags if no hand of --hand grips with --fingers."""
    from fingers_marl.evaluation.sweep import sweep_specs
    from fingers_marl.scenes.builders import sweep_task

    hands, counts = args.hand or list(HANDS), args.fingers or list(FINGER_COUNTS)
    specs = sweep_specs(hands=hands, finger_counts=counts, objects=args.object or list(OBJECTS),
                        humans=args.human or list(DEFAULT_SWEEP_HUMANS),
                        seeds=range(QUICK_SWEEP_SEEDS if args.quick else args.seeds),
                        controllers=args.controller or list(DEFAULT_SWEEP_CONTROLLERS),
                        seconds=QUICK_SWEEP_SECONDS if args.quick else args.seconds)
    if not specs:
        grips = "; ".join(f"{hand}: {', '.join(str(n) for n in FINGER_COUNTS if sweep_task(hand, n))}"
                          for hand in hands)
        raise FingersMarlError(f"arguments --hand {' '.join(hands)} --fingers {' '.join(map(str, counts))}: "
                               f"no trial to run; the finger counts each hand sweeps are {grips}")
    return specs


def _stabilize_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fingers_marl.evaluation.report import summarize, write_report
    from fingers_marl.evaluation.sweep import NOT_BUILT, ModelError, sweep

    _check_backend(args)
    specs = _stabilize_specs(args)
    out = Path(args.data_dir) / "stabilize"
    try:  # the models are checked before any trial runs
        rows = sweep(specs, out / "results.jsonl", Path(args.data_dir) / "models", workers=args.workers,
                     backend=args.backend, address=args.address)
    except ModelError as error:
        raise _model_usage(error, args.data_dir) from None
    report = write_report(rows, out)
    print(report.read_text())
    not_built = sum(row["status"] == NOT_BUILT for row in rows)
    if not_built:
        print(f"{not_built} of {len(rows)} trials could not be built (their errors are in "
              f"{out / 'results.jsonl'}); a rerun tries them again", file=sys.stderr)
    print(json.dumps({"results": str(out / "results.jsonl"), "report": str(report),
                      "success_matrix": str(out / "success_matrix.png"), "summary": summarize(rows)}))
    return 0


def _reproduce_configure(parser: argparse.ArgumentParser) -> None:
    from fingers_marl.evaluation.reproduce import PRESETS

    parser.add_argument("--preset", choices=tuple(PRESETS), default="quick",
                        help="quick: every learning step quick and a small sweep (minutes); paper: the full "
                        "evaluation (fingers_marl.evaluation.reproduce lists both)")
    parser.add_argument("--json", action="store_true", help="end with one line of the summary's JSON")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR, help="everything goes below DATA_DIR")
    parser.add_argument("--seed", type=_non_negative, default=0, help="the collection's and training's seed")
    parser.add_argument("--workers", type=_count, default=None,
                        help="processes running the predictor evaluation's fits and the sweep's trials "
                             "(default: every core)")
    parser.add_argument("--skip-evaluation", action="store_true",
                        help="leave out the predictor evaluation (the longest step)")


def _preset_specs(preset) -> list:
    """The preset's trials, each grid built as `stabilize` builds its flags' (``_stabilize_specs``)."""
    specs = []
    for grid in preset.grids:
        specs += _stabilize_specs(argparse.Namespace(
            hand=list(grid.hands), fingers=list(grid.finger_counts), object=list(grid.objects),
            human=list(preset.humans), controller=list(preset.controllers), seeds=preset.seeds,
            seconds=preset.seconds, quick=False))
    return specs


def _reproduce_sweep(specs: list, args: argparse.Namespace) -> list:
    """The preset's sweep into DATA_DIR/stabilize/results.jsonl (resuming), its rows in order."""
    from pathlib import Path

    from fingers_marl.evaluation.sweep import ModelError, sweep

    data = Path(args.data_dir)
    try:
        return sweep(specs, data / "stabilize" / "results.jsonl", data / "models", workers=args.workers)
    except ModelError as error:
        raise _model_usage(error, args.data_dir) from None


def _reproduce_steps(args: argparse.Namespace, preset, specs: list, done: dict) -> list:
    """The steps as (name, run): the learning commands with the namespaces their own command lines
    give, the sweep and the report (which put their rows and page into ``done``)."""
    from pathlib import Path

    from fingers_marl.evaluation import report
    from fingers_marl.evaluation.reproduce import summarize_run

    collect = argparse.Namespace(hand=None, seed=args.seed, restart=False, data_dir=args.data_dir,
                                 quick=preset.quick_collection)
    train = argparse.Namespace(features="raw_delta", tau_h=None, tau_f=DEFAULT_TAU_F_FRAMES,
                               classifier="random_forest", seed=args.seed, data_dir=args.data_dir,
                               **TRAIN_DATA_DEFAULTS)
    evaluate = argparse.Namespace(json=True, data_dir=args.data_dir, quick=preset.quick_evaluation,
                                  workers=args.workers, **OBJECT_DEFAULTS)

    def write_report() -> None:
        rows = done["rows"]
        done["report"] = report.write_run_report(
            rows, Path(args.data_dir) / "stabilize", models_dir=Path(args.data_dir) / "models",
            summary=summarize_run(rows, None), note=f"the {preset.name} preset's sweep")

    steps = [("collect", lambda: _collect_run(collect)), ("train", lambda: _train_run(train)),
             ("evaluate-predictor", lambda: _evaluate_run(evaluate, preset.evaluation_tau_f_frames,
                                                          preset.evaluation_classifiers)),
             (f"stabilize ({len(specs)} trials)", lambda: done.update(rows=_reproduce_sweep(specs, args))),
             ("report", write_report)]
    return [step for step in steps if not (step[0] == "evaluate-predictor" and args.skip_evaluation)]


def _reproduce_run(args: argparse.Namespace) -> int:
    """collect -> train -> evaluate-predictor -> the sweep -> the report, each resuming what it finds
    done; each step shows its own progress bars, and the step's number and time are printed around
    it. With --json the last line is :func:`~fingers_marl.evaluation.reproduce.summarize_run`'s."""
    from fingers_marl.evaluation.reproduce import get_preset, summarize_run

    preset = get_preset(args.preset)
    specs = _preset_specs(preset)  # checked before any work
    done: dict = {}
    steps = _reproduce_steps(args, preset, specs, done)
    started = time.monotonic()
    for number, (name, run) in enumerate(steps, start=1):
        print(f"== fingers-marl {name} (step {number} of {len(steps)})", flush=True)
        step_started = time.monotonic()
        run()
        print(f"== {name} done in {time.monotonic() - step_started:.0f} s "
              f"({time.monotonic() - started:.0f} s in all)", flush=True)
    print(f"report: {done['report']}", flush=True)
    if args.json:
        print(json.dumps(summarize_run(done["rows"], time.monotonic() - started)))
    return 0


def _report_configure(parser: argparse.ArgumentParser) -> None:
    from fingers_marl.evaluation.report import DEFAULT_TRACED_TRIALS

    parser.add_argument("run_dir", metavar="RUN_DIR",
                        help="a sweep's directory (DATA_DIR/stabilize, with results.jsonl) or DATA_DIR")
    parser.add_argument("--models", default=None, help="the models traced trials re-run with "
                        "(default: the models directory beside the sweep's, DATA_DIR/models)")
    parser.add_argument("--trials", type=_non_negative, default=DEFAULT_TRACED_TRIALS,
                        help="trials re-run for their pressure traces (0: none; default %(default)s)")
    parser.add_argument("--no-video", action="store_true", help="no GIF of the first traced trial")


def _report_run(args: argparse.Namespace) -> int:
    """report.md and its figures beside the sweep's results."""
    from pathlib import Path

    from fingers_marl.evaluation.report import find_results, load_rows, write_run_report

    if args.models is not None and not Path(args.models).is_dir():
        raise FingersMarlError(f"argument --models: {args.models!r} is not a directory; it must hold the "
                               "SENSOR.model files `fingers-marl train` wrote")
    try:
        results = find_results(args.run_dir)
        rows, note = load_rows(results)
    except FingersMarlError as error:
        raise FingersMarlError(f"argument RUN_DIR: {error}") from None
    models = args.models or results.parent.parent / "models"
    path = write_run_report(rows, results.parent, models_dir=models, traced=args.trials,
                            video=not args.no_video, note=note)
    print(json.dumps({"report": str(path), "rows": len(rows)}))
    return 0


def _env_configure(parser: argparse.ArgumentParser) -> None:
    _scene_arguments(parser, "the env's scene", **SMALL_SCENE)
    parser.add_argument("--steps", type=_count, default=100, help="env steps to run")
    parser.add_argument("--policy", choices=("still", "random"), default="still",
                        help="what the finger agents do: hold still or act at random")
    parser.add_argument("--seed", type=_non_negative, default=0)


def _env_run(args: argparse.Namespace) -> int:
    """Make the env, print its agents and spaces, run some steps, summarise what happened."""
    import numpy as np

    from fingers_marl.fingers_env import FingersEnv

    env = FingersEnv(_check_scene(args))
    try:
        observations, infos = env.reset(seed=args.seed)
        summary = {"agents": {a: {"observation": list(env.observation_space(a).shape),
                                  "action": list(env.action_space(a).shape)} for a in env.possible_agents},
                   "dt_s": env.dt_s, "physics_steps_per_step": env.physics_steps_per_step}
        for agent in env.possible_agents:
            env.action_space(agent).seed(args.seed)
        returns = dict.fromkeys(env.finger_agents, 0.0)
        steps = 0
        while env.agents and steps < args.steps:
            actions = {a: (env.action_space(a).sample() if args.policy == "random"
                           else np.zeros(env.action_space(a).shape, dtype=np.float32))
                       for a in env.finger_agents if a in env.agents}
            observations, rewards, terminations, truncations, infos = env.step(actions)
            for agent in env.finger_agents:
                returns[agent] += float(rewards.get(agent, 0.0))
            steps += 1
        last = infos[env.finger_agents[0]] if infos else {}
        summary.update(steps=steps, dropped=bool(last.get("dropped", False)), returns=returns,
                       least_holding_force_n=last.get("least_holding_force_n"),
                       normal_force_n={a: infos[a]["normal_force_n"] for a in env.finger_agents
                                       if a in infos})
    finally:
        env.close()
    print(json.dumps(summary, indent=2, default=float))
    return 0


def _trial_configure(parser: argparse.ArgumentParser) -> None:
    _scene_arguments(parser, "the trial's scene")
    parser.add_argument("--controller", choices=CONTROLLERS, default="slip")
    parser.add_argument("--seed", type=_non_negative, default=0)
    parser.add_argument("--seconds", type=_finite_positive, default=2.0, help="episode length (default 2)")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR,
                        help="reads DATA_DIR/models; writes DATA_DIR/trial/ unless --out")
    parser.add_argument("--out", default=None, help="output folder")
    parser.add_argument("--no-video", action="store_true", help="traces only")


def _trial_run(args: argparse.Namespace) -> int:
    """One stabilisation trial to look at: pressure traces per finger and a video."""
    from pathlib import Path

    from fingers_marl.evaluation.stabilize import TrialSpec, load_predictors
    from fingers_marl.evaluation.sweep import settle_window_for
    from fingers_marl.evaluation.trial_media import record_trial

    _check_model(args.controller, _check_scene(args).sensor, args.data_dir)
    spec = TrialSpec(args.task, args.hand, args.fingers, args.object, args.human, seed=args.seed,
                     controller=args.controller, seconds=args.seconds,
                     settle_window_s=settle_window_for(args.seconds))
    predictors = (load_predictors(Path(args.data_dir) / "models") if args.controller in PREDICTIVE_CONTROLLERS
                  else None)
    out = args.out or str(Path(args.data_dir) / "trial" / spec.key.replace("/", "_"))
    row = record_trial(spec, out, predictors, video=not args.no_video, progress=True)
    print(json.dumps(row))
    return 0


#: the demo's and the env command's default scene: quick to build; the others default to the paper's
#: five-finger cup (``_scene_arguments``' defaults)
SMALL_SCENE = {"hand": "allegro", "fingers": 3, "obj": "ball"}


def _scene_arguments(parser: argparse.ArgumentParser, what: str, *, hand: str = "wessling", fingers: int = 5,
                     obj: str = "cup", human: bool = True) -> None:
    """--task, --hand, --fingers, --object and (``human``) --human, choices from the tables."""
    parser.add_argument("--task", default="grip", choices=TASKS,
                        help=f"{what}: {_names(TASKS)} (default %(default)s)")
    parser.add_argument("--hand", default=hand, choices=tuple(HANDS),
                        help=f"{_names(HANDS)} (default %(default)s)")
    parser.add_argument("--fingers", type=int, default=fingers, choices=FINGER_COUNTS,
                        help="finger count (default %(default)s)")
    parser.add_argument("--object", default=obj, choices=tuple(OBJECTS),
                        help=f"{_names(OBJECTS)} (default %(default)s)")
    if human:
        parser.add_argument("--human", default="none", choices=tuple(DISTURBANCE_PROFILES),
                            help=_names(DISTURBANCE_PROFILES))


def _sim_driver(args: argparse.Namespace):
    from fingers_marl.bridge import SimHandDriver

    return SimHandDriver(task=args.task, hand=args.hand, fingers=args.fingers, object=args.object,
                         human=args.human)


#: the hand server's address unless told another: loopback only
DEFAULT_SERVE_ADDRESS = ("127.0.0.1", 6000)


def _finger_value(text: str) -> tuple[str, str]:
    """FINGER:VALUE (a sensor fault's finger and its probability or channel)."""
    finger, _, value = text.partition(":")
    if not finger or not value:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be FINGER:VALUE")
    return finger, value


def _key_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--key-file", default=None,
                        help="the shared key (at least 16 bytes; default: the FINGERS_MARL_BRIDGE_KEY "
                        "variable, or on loopback a built-in key)")


def _read_key(args: argparse.Namespace) -> bytes | None:
    from fingers_marl.bridge.wire import read_key

    try:
        return read_key(args.key_file)
    except FingersMarlError as error:
        raise FingersMarlError(f"argument --key-file: {error}") from None


def _serve_hand_configure(parser: argparse.ArgumentParser) -> None:
    _scene_arguments(parser, "the simulated hand's scene")
    parser.add_argument("--address", type=_serve_address, default=DEFAULT_SERVE_ADDRESS,
                        help="HOST:PORT to serve on (default 127.0.0.1:6000; port 0 takes a free one; a "
                        "non-loopback host needs --allow-remote and a key)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="serve on an address other machines reach (needs a key; warns)")
    _key_arguments(parser)
    parser.add_argument("--realtime", action="store_true",
                        help="run the hand on its own frame clock, stepping with the newest commands")
    parser.add_argument("--clients", type=_count, default=None, help="stop after this many clients "
                        "(default: serve until killed)")
    parser.add_argument("--deadline-frames", type=_count, default=None,
                        help="the watchdog: a finger whose newest command is this many frames old holds "
                        "still (default 5)")
    parser.add_argument("--lost-after", type=_finite_positive, default=None,
                        help="a client silent this many seconds is lost, its fingers hold (default 2)")
    parser.add_argument("--drop-frames", type=_finger_value, action="append", default=[],
                        metavar="FINGER:P", help="that finger's sensor loses each frame with probability P")
    parser.add_argument("--stick-channel", type=_finger_value, action="append", default=[],
                        metavar="FINGER:CHANNEL", help="that finger's sensor channel (index or name) sticks")
    parser.add_argument("--log-file", default=None, help="also write the server's log here")


def _check_serve(args: argparse.Namespace):
    """Scene, key, address and sensor faults, all before the scene takes seconds to build."""
    from fingers_marl.bridge.drivers import sensor_fault_value
    from fingers_marl.bridge.wire import check_can_bind, session_key
    from fingers_marl.fingers_env import check_sensor_fault
    from fingers_marl.sensors import get_sensor_spec

    config = _check_scene(args)
    host, port = args.address
    try:
        check_can_bind(host, port)
    except FingersMarlError as error:
        raise FingersMarlError(f"argument --address: {error}") from None
    try:
        key = session_key(host, _read_key(args), allow_remote=args.allow_remote, serving=True)
    except FingersMarlError as error:
        raise FingersMarlError(f"argument --address {host}:{port}: {error}") from None
    faults = [(f, "drop", v) for f, v in args.drop_frames] + [(f, "stick", v) for f, v in args.stick_channel]
    sensor = get_sensor_spec(config.sensor)
    for finger, fault, value in faults:
        try:
            check_sensor_fault(sensor, config.fingers, finger, fault, sensor_fault_value(fault, value))
        except FingersMarlError as error:
            flag = "--drop-frames" if fault == "drop" else "--stick-channel"
            raise FingersMarlError(f"argument {flag} {finger}:{value}: {error}") from None
    return key, faults


@contextmanager
def _bridge_log(path: str | None) -> Iterator[None]:
    """The bridge's log (connections, refused messages, watchdog holds) on stderr and in ``path``
    while the block runs; its handlers taken off and the file closed after (a command run twice
    from Python would otherwise log every line twice and keep the file open)."""
    import logging

    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if path is not None:
        handlers.append(logging.FileHandler(path))
    log = logging.getLogger("fingers_marl.bridge")
    level = log.level
    log.setLevel(logging.INFO)
    for handler in handlers:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        log.addHandler(handler)
    try:
        yield
    finally:
        for handler in handlers:
            log.removeHandler(handler)
            handler.close()
        log.setLevel(level)


#: the signals a command may take for itself while it runs (:func:`_on_signals`; :func:`main` gives
#: the caller's handlers back when the command returns)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _on_signals(handler: Callable) -> None:
    """SIGINT and SIGTERM call ``handler`` until the command returns (the main thread only:
    elsewhere signals stay as they are)."""
    if threading.current_thread() is threading.main_thread():
        for sig in STOP_SIGNALS:
            signal.signal(sig, handler)


def _serve_hand_run(args: argparse.Namespace) -> int:
    key, faults = _check_serve(args)
    with _bridge_log(args.log_file):
        return _serve_hand(args, key, faults)


def _serve_hand(args: argparse.Namespace, key: bytes, faults: list) -> int:
    from fingers_marl.bridge import HandServer

    _on_signals(_interrupt)  # while the scene builds; the server's own stop once it serves
    try:
        driver = _sim_driver(args)
    except KeyboardInterrupt:
        print("fingers-marl serve-hand: interrupted while building the scene", file=sys.stderr)
        return INTERRUPTED_EXIT
    try:
        for fault in faults:
            driver.set_sensor_fault(*fault)
        options = {k: v for k, v in (("deadline_frames", args.deadline_frames),
                                     ("lost_after_s", args.lost_after)) if v is not None}
        server = HandServer(driver, args.address, key=key, allow_remote=args.allow_remote,
                            realtime=args.realtime, clients=args.clients, **options)
        _on_signals(lambda signum, frame: server.stop())
        fingers = ", ".join(driver.info.fingers)

        def ready(address: tuple[str, int]) -> None:
            print(f"serving {driver.info.hand} ({fingers}) on {address[0]}:{address[1]}", flush=True)

        server.serve(on_ready=ready)
    finally:
        driver.close()
    return 0


def _bridge_configure(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--connect", type=_server_address,
                        help="drive the hand a `serve-hand` serves at HOST:PORT")
    source.add_argument("--replay", help="play a bridge log (.h5) back to the agents")
    source.add_argument("--map", help="a TOML file assigning agents to drivers (addresses) and fingers")
    _scene_arguments(parser, "without --connect, --replay or --map, a simulated hand in this process")
    parser.add_argument("--controller", choices=CONTROLLERS, default="slip",
                        help="every finger's agent: the paper's law (default), release, pressure or hold "
                        "(oracle and centralised use ground truth: refused)")
    parser.add_argument("--data-dir", default=DEFAULT_DATA_DIR,
                        help="reads the slip predictors in DATA_DIR/models")
    parser.add_argument("--frames", type=_count, default=2000, help="sensor frames to run (default 2000)")
    parser.add_argument("--seed", type=_non_negative, default=0)
    parser.add_argument("--realtime", action="store_true",
                        help="keep the frames on the wall clock (with --processes: the hand on its clock)")
    parser.add_argument("--processes", action="store_true",
                        help="one OS process per finger agent, each talking only to its own finger")
    _key_arguments(parser)
    parser.add_argument("--timeout", type=_finite_positive, default=None,
                        help="seconds a call to a hand server waits for its answer (default 5)")
    parser.add_argument("--log", default=None,
                        help="the run's HDF5 log (default DATA_DIR/bridge/run-SEED.h5; with --processes a "
                        "folder of one log per agent)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing log")


def _check_bridge(args: argparse.Namespace, log: str) -> None:
    """The log, the replayed file and, for a hand simulated here, its scene and model."""
    from pathlib import Path

    if Path(log).exists() and not args.overwrite:
        raise FingersMarlError(f"argument --log: {log!r} exists; give another --log or pass --overwrite")
    if args.replay and not Path(args.replay).is_file():
        raise FingersMarlError(f"argument --replay: {args.replay!r} is not a file; it must be a bridge "
                               "log (.h5) that `fingers-marl bridge --log` wrote")
    if args.replay and args.processes:
        raise FingersMarlError("argument --processes: not with --replay (a log has no fingers to run apart)")
    if not args.connect and not args.replay and not args.map:
        _check_model(args.controller, _check_scene(args).sensor, args.data_dir)


def _remote(address: tuple[str, int], args: argparse.Namespace, key: bytes | None, flag: str = "--connect"):
    from fingers_marl.bridge import RemoteHandDriver

    try:
        return RemoteHandDriver(address, key=key, **({"timeout_s": args.timeout} if args.timeout else {}))
    except FingersMarlError as error:
        raise FingersMarlError(f"argument {flag}: {error}; start `fingers-marl serve-hand` there "
                               "first") from None


def _bridge_map(args: argparse.Namespace):
    """The run's map: the --map file, or one driver (the served or simulated hand) with every finger."""
    from fingers_marl.bridge.processes import load_bridge_map

    try:
        return load_bridge_map(args.map)
    except FingersMarlError as error:
        raise FingersMarlError(f"argument --map: {error}") from None


def _bridge_run(args: argparse.Namespace) -> int:
    """Every finger of one hand on its own agent, through a driver; prints the run's report."""
    from pathlib import Path

    from fingers_marl.bridge.runner import check_bridge_controller

    check_bridge_controller(args.controller)  # before a simulated hand takes seconds to build
    log = args.log or str(Path(args.data_dir) / "bridge" / (f"run-{args.seed}" if args.processes else
                                                             f"run-{args.seed}.h5"))
    _check_bridge(args, log)
    key = _read_key(args)
    _on_signals(_interrupt)
    try:
        if args.processes:
            return _bridge_processes(args, log, key)
        report = _bridge_in_process(args, log, key)
    except KeyboardInterrupt:  # before the run began (a scene building, a server answering)
        print("fingers-marl bridge: interrupted before the run began", file=sys.stderr)
        return INTERRUPTED_EXIT
    print(json.dumps(report.as_dict()))
    return INTERRUPTED_EXIT if report.stopped_by == "interrupted" else 0


#: the exit code of a command ended by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it)
INTERRUPTED_EXIT = 130


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # the runner ends between frames, its log closed and readable


def _bridge_in_process(args: argparse.Namespace, log: str, key: bytes | None):
    from fingers_marl.bridge import BridgeRunner, FingerMap, ReplayHandDriver

    if args.map:
        bridge_map = _bridge_map(args)
        drivers = {name: _remote(address, args, key, "--map")
                   for name, (address, _) in bridge_map.drivers.items()}
        finger_map = FingerMap({a: (d, f) for a, (d, f, _) in bridge_map.agents.items()})
        controllers = {a: c or args.controller for a, (_, _, c) in bridge_map.agents.items()}
    else:
        driver = (_remote(args.connect, args, key) if args.connect else
                  ReplayHandDriver(args.replay) if args.replay else _sim_driver(args))
        drivers = {"hand": driver}
        finger_map = FingerMap.every_finger(drivers)
        controllers = dict.fromkeys(finger_map.assignments, args.controller)
    try:
        agents = _agents(drivers, finger_map, controllers, args.data_dir)
        return BridgeRunner(drivers, agents, finger_map).run(
            args.frames, seed=args.seed, realtime=args.realtime, log_path=log, overwrite=args.overwrite,
            progress=True)
    finally:
        for driver in drivers.values():
            driver.close()


def _agents(drivers: dict, finger_map, controllers: dict[str, str], data_dir: str) -> dict:
    """Each mapped agent: its controller on its finger, with its sensor's predictor if it needs one."""
    from pathlib import Path

    from fingers_marl.bridge import finger_agents
    from fingers_marl.bridge.runner import check_bridge_controller
    from fingers_marl.evaluation.stabilize import load_predictors

    for agent, controller in controllers.items():
        try:
            check_bridge_controller(controller)
        except FingersMarlError as error:
            raise FingersMarlError(f"argument --map: agent {agent!r}: {error}") from None
    predictors = (load_predictors(Path(data_dir) / "models")
                  if set(controllers.values()) & set(PREDICTIVE_CONTROLLERS) else {})
    agents = {}
    for agent, (name, finger) in finger_map.assignments.items():
        info = drivers[name].info.only((finger,))
        (made,) = finger_agents(name, info, controllers[agent], predictors.get(info.sensor)).values()
        agents[agent] = made
    return agents


def _bridge_processes(args: argparse.Namespace, log_dir: str, key: bytes | None) -> int:
    """One process per finger agent; a hand simulated here is served to them from a thread."""
    from pathlib import Path

    from fingers_marl.bridge import HandServer
    from fingers_marl.bridge.processes import BridgeMap, run_finger_processes
    from fingers_marl.bridge.remote import hand_info

    server = driver = None
    if args.map:
        bridge_map = _bridge_map(args)
    else:
        if args.connect:
            address = args.connect
        else:
            driver = _sim_driver(args)
            server = HandServer(driver, ("127.0.0.1", 0), key=key, realtime=args.realtime)
            threading.Thread(target=server.serve, name="hand server", daemon=True).start()
            address = server.address
        try:
            info = hand_info(address, key=key)
        except FingersMarlError as error:
            raise FingersMarlError(f"argument --connect: {error}") from None
        bridge_map = BridgeMap({"hand": (address, None)},
                               {f"hand/{f}": ("hand", f, None) for f in info.fingers})
    try:
        results = run_finger_processes(bridge_map, controller=args.controller,
                                       models_dir=str(Path(args.data_dir) / "models"), frames=args.frames,
                                       seed=args.seed, log_dir=log_dir, key_file=args.key_file)
    finally:
        if server is not None:
            server.stop()
            driver.close()
    print(json.dumps(results))
    failed = {agent: r["error"] for agent, r in results.items() if "error" in r}
    if failed:
        raise FingersMarlError(f"finger processes failed: {failed}")
    return 0


Configure = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]

#: name -> (help, add its arguments, run it and return the exit code)
COMMANDS: dict[str, tuple[str, Configure, Run]] = {
    "demo": ("build a scene, hold the grasp and plot each fingertip's forces", _demo_configure, _demo_run),
    "collect": ("collect tactile training data with the paper's protocol", _collect_configure, _collect_run),
    "import": ("import a real tactile recording (CSV) into the dataset format", _import_configure,
               _import_run),
    "train": ("train each sensor's slip predictor on the training objects", _train_configure, _train_run),
    "evaluate-predictor": ("evaluate slip predictors per horizon on held-out objects", _evaluate_configure,
                           _evaluate_run),
    "stabilize": ("run every finger's slip-predictive controller: grips of 1..5 fingers, human pushes",
                  _stabilize_configure, _stabilize_run),
    "reproduce": ("the paper end to end: collect, train, evaluate-predictor, the stabilisation sweep, "
                  "the report", _reproduce_configure, _reproduce_run),
    "report": ("one Markdown page of a sweep: success matrices, margins, latencies, traces, a GIF",
               _report_configure, _report_run),
    "env": ("make a PettingZoo env, print its agents and spaces, run a few steps", _env_configure, _env_run),
    "describe": ("print a hand's fingers, joints, limits, masses and reach",
                 _describe_configure, _describe_run),
    "trial": ("one stabilisation trial to look at: pressure traces per finger and a video",
              _trial_configure, _trial_run),
    "serve-hand": ("serve a simulated hand to bridge clients (as a real hand's server would)",
                   _serve_hand_configure, _serve_hand_run),
    "bridge": ("run every finger's agent through a hand driver: simulated, served or replayed; logged",
               _bridge_configure, _bridge_run),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fingers-marl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, configure, _run) in COMMANDS.items():
        configure(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns its exit code: 2 for bad input (the message on stderr names the
    flag, the value and what is allowed), checked before any work."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as done:  # argparse: --help (0) or a bad argument (2, its message printed)
        return done.code if isinstance(done.code, int) else 0 if done.code is None else 2
    # a command run from Python (a test, a notebook) leaves the caller's handlers as it found them: a
    # handler left behind that does not end the process would outlive the command, and a pool's
    # workers forked later could no longer be terminated
    previous = ({sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
                if threading.current_thread() is threading.main_thread() else {})
    try:
        return COMMANDS[args.command][2](args)
    except FingersMarlError as error:
        print(f"fingers-marl {args.command}: error: {error}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    raise SystemExit(main())
