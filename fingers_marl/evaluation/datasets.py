"""Tactile datasets: one HDF5 file per collection, one group per single-finger trial.

File layout (h5py)::

    /                       attrs: format="fingers-marl-tactile", format_version, hand, sensor,
                                   frame_len, frame_rate_hz, code_version, label_config (JSON),
                                   channels (JSON list: the channels recorded; absent ones read 0),
                                   grounding (JSON: how baseline_counts were made), labels
                                   ("per_frame" | "per_sequence" | "none")
    /trials/trial_00000     attrs: hand, sensor, finger, object, p_target_counts, seed,
                                   code_version, frame_rate_hz, source ("sim" | "csv"), trial_id
        counts              (T, frame_len) int16   raw sensor counts, the sensor's frame layout
        baseline_counts     (frame_len,)  float64  rest values of this finger (grounding)
        labels              (T,)          int8     labels (fingers_marl.evaluation.labels), -1 unlabelled
        true_slip           (T,)          int8     simulator truth: 1 slip, 0 no slip, -1 unknown
        fingertip_pos_m     (T, 3)        float64  fingertip position, m (NaN when unknown)

``frame_rate_hz`` is a float: a real recording keeps its own rate (93 Hz, say), and everything after
the import counts frames at it. Files of format_version 1 (all channels, the sensor's rate, grounded
on rest frames) read with those defaults.

A run interrupted midway keeps every finished trial: a trial is written under a temporary name,
renamed to ``trial_NNNNN`` when complete and the file flushed; readers list only complete trials.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fingers_marl.agents.features import resolve_spec
from fingers_marl.agents.predictors import code_version as _code_version
from fingers_marl.errors import FingersMarlError, check_choice, check_positive
from fingers_marl.evaluation.labels import (
    CONTACT,
    LABEL_NAMES,
    NO_CONTACT,
    SLIP,
    LabelConfig,
    automatic_labels,
)

FORMAT_NAME = "fingers-marl-tactile"
FORMAT_VERSION = 2
_TRIALS = "trials"
_PARTIAL = "_partial_trial"
TRUE_SLIP_UNKNOWN = -1
#: the label of a frame nobody labelled (a recording imported without labels); never trained on
UNLABELLED = -1
#: how a file's labels were given
LABEL_KINDS: tuple[str, ...] = ("per_frame", "per_sequence", "none")
#: the grounding of simulated and synthetic trials: each finger's rest frames before contact
REST_GROUNDING: dict[str, Any] = {"method": "rest_frames", "note": "each finger's own frames at rest"}


@dataclass(frozen=True)
class TrialMeta:
    """What a single-finger trial was: stored as the trial group's attrs."""

    hand: str
    sensor: str
    finger: str
    object_name: str
    p_target_counts: float = float("nan")  # P*, grounded Pdc counts (NaN: unknown)
    seed: int = -1  # -1: unknown / not simulated
    code_version: str = ""
    frame_rate_hz: float = 0.0
    source: str = "sim"
    trial_id: str = ""

    def to_attrs(self) -> dict[str, Any]:
        return {
            "hand": self.hand,
            "sensor": self.sensor,
            "finger": self.finger,
            "object": self.object_name,
            "p_target_counts": float(self.p_target_counts),
            "seed": int(self.seed),
            "code_version": self.code_version,
            "frame_rate_hz": float(self.frame_rate_hz),
            "source": self.source,
            "trial_id": self.trial_id,
        }

    @staticmethod
    def from_attrs(attrs: Any) -> TrialMeta:
        def s(key: str) -> str:
            v = attrs[key]
            return v.decode() if isinstance(v, bytes) else str(v)

        return TrialMeta(
            hand=s("hand"),
            sensor=s("sensor"),
            finger=s("finger"),
            object_name=s("object"),
            p_target_counts=float(attrs["p_target_counts"]),
            seed=int(attrs["seed"]),
            code_version=s("code_version"),
            frame_rate_hz=float(attrs["frame_rate_hz"]),
            source=s("source"),
            trial_id=s("trial_id"),
        )


@dataclass(frozen=True, eq=False)
class Trial:
    """One finger's recording: raw counts, its grounding baseline, labels and (simulated) truth."""

    meta: TrialMeta
    counts: np.ndarray  # (T, frame_len) int16
    baseline_counts: np.ndarray  # (frame_len,) float64
    labels: np.ndarray  # (T,) int8
    true_slip: np.ndarray  # (T,) int8, 1 / 0 / -1 unknown
    fingertip_pos_m: np.ndarray  # (T, 3) float64
    name: str = ""  # group name in its file ("" before writing)

    @property
    def n_frames(self) -> int:
        return int(self.counts.shape[0])

    def validate(self, frame_len: int) -> None:
        """Raise a FingersMarlError naming the first inconsistent array."""
        n_t = self.counts.shape[0] if self.counts.ndim == 2 else -1
        checks = (
            ("counts", self.counts.shape, (n_t, frame_len)),
            ("baseline_counts", self.baseline_counts.shape, (frame_len,)),
            ("labels", self.labels.shape, (n_t,)),
            ("true_slip", self.true_slip.shape, (n_t,)),
            ("fingertip_pos_m", self.fingertip_pos_m.shape, (n_t, 3)),
        )
        for name, got, want in checks:
            if n_t < 0 or got != want:
                raise FingersMarlError(
                    f"trial {name} has shape {got}; expected {want} (frame_len={frame_len})"
                )
        bad = np.setdiff1d(np.unique(self.labels), (UNLABELLED, NO_CONTACT, CONTACT, SLIP))
        if bad.size:
            raise FingersMarlError(
                f"trial labels contain {bad.tolist()}; allowed codes are 0, 1, 2 ({LABEL_NAMES}) "
                f"and {UNLABELLED} (unlabelled)"
            )


def _open_h5(path: Path, mode: str) -> h5py.File:
    try:
        return h5py.File(path, mode)
    except FileNotFoundError as e:
        raise FingersMarlError(f"dataset file {str(path)!r} does not exist") from e
    except OSError as e:
        raise FingersMarlError(f"dataset file {str(path)!r} cannot be opened as HDF5 ({e})") from e


class DatasetWriter:
    """Appends trials to one collection file, flushing each finished trial.

    ``mode="w"`` creates (or overwrites) the file, ``"a"`` resumes an existing one of the same hand
    and sensor (left-over partial trials of an interrupted run are dropped).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        hand: str,
        sensor: str,
        mode: str = "w",
        code_version: str | None = None,
        label_config: LabelConfig | None = None,
        channels: Sequence[str] | None = None,
        frame_rate_hz: float | None = None,
        grounding: dict[str, Any] | None = None,
        label_kind: str = "per_frame",
    ) -> None:
        """``channels`` (default all), ``frame_rate_hz`` (default the sensor's), ``grounding`` (how
        the baselines were made) and ``label_kind`` describe a real recording; new files only."""
        if mode not in ("w", "a"):
            raise FingersMarlError(f"mode={mode!r} is not allowed; choose 'w' (new file) or 'a' (append)")
        self.path = Path(path)
        self.spec = resolve_spec(sensor)
        self.sensor = str(self.spec.name)
        self.hand = hand
        self.code_version = code_version if code_version is not None else _code_version()
        label_config = label_config or LabelConfig()
        existed = self.path.exists()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _open_h5(self.path, mode)
        f = self._file
        if mode == "a" and existed and "format" in f.attrs:
            _check_format(f, self.path)
            for key, want in (("hand", hand), ("sensor", self.sensor)):
                got = str(f.attrs[key])
                if got != want:
                    self._file.close()
                    raise FingersMarlError(
                        f"dataset file {str(self.path)!r} holds {key}={got!r}; cannot append {key}={want!r}"
                    )
            for name in [n for n in f[_TRIALS] if n.startswith(_PARTIAL)]:
                del f[_TRIALS][name]
        else:
            f.attrs.update(
                {
                    "format": FORMAT_NAME,
                    "format_version": FORMAT_VERSION,
                    "hand": hand,
                    "sensor": self.sensor,
                    "frame_len": int(self.spec.frame_len),
                    "code_version": self.code_version,
                    **_recording_attrs(self.spec, channels, frame_rate_hz, grounding, label_kind),
                    "label_config": json.dumps(
                        {
                            "contact_threshold_counts": label_config.contact_threshold_counts,
                            "slip_displacement_m": label_config.slip_displacement_m,
                        }
                    ),
                }
            )
            f.require_group(_TRIALS)
        f.flush()
        self._next = _next_index(f[_TRIALS])

    def append(self, trial: Trial) -> str:
        """Write one finished trial; it is on disk when this returns. Returns its group name."""
        if self._file is None or not self._file.id.valid:
            raise FingersMarlError(f"dataset file {str(self.path)!r} is closed; open a new DatasetWriter")
        if trial.meta.sensor != self.sensor:
            raise FingersMarlError(
                f"trial sensor={trial.meta.sensor!r} does not match the file's {self.sensor!r}"
            )
        trial.validate(int(self.spec.frame_len))
        trials = self._file[_TRIALS]
        tmp = f"{_PARTIAL}_{self._next:05d}"
        if tmp in trials:
            del trials[tmp]
        g = trials.create_group(tmp)
        n_t = trial.n_frames
        chunk = (max(1, min(n_t, 4096)),)
        g.create_dataset(
            "counts",
            data=np.asarray(trial.counts, dtype=np.int16),
            chunks=chunk + (int(self.spec.frame_len),),
        )
        g.create_dataset("baseline_counts", data=np.asarray(trial.baseline_counts, dtype=np.float64))
        g.create_dataset("labels", data=np.asarray(trial.labels, dtype=np.int8))
        g.create_dataset("true_slip", data=np.asarray(trial.true_slip, dtype=np.int8))
        g.create_dataset("fingertip_pos_m", data=np.asarray(trial.fingertip_pos_m, dtype=np.float64))
        meta = trial.meta
        if not meta.code_version:
            meta = TrialMeta(**{**meta.__dict__, "code_version": self.code_version})
        g.attrs.update(meta.to_attrs())
        name = f"trial_{self._next:05d}"
        trials.move(tmp, name)
        self._file.flush()
        self._next += 1
        return name

    def close(self) -> None:
        if self._file is not None and self._file.id.valid:
            self._file.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _recording_attrs(spec: Any, channels: Sequence[str] | None, frame_rate_hz: float | None,
                     grounding: dict[str, Any] | None, label_kind: str) -> dict[str, Any]:
    """The root attributes saying what a file's frames are: channels, rate, grounding, labels."""
    from fingers_marl.agents.features import ALL_CHANNELS

    chosen = list(ALL_CHANNELS) if channels is None else [c for c in ALL_CHANNELS if c in channels]
    for ch in channels or ():
        check_choice("channels", ch, ALL_CHANNELS)
    if not chosen:
        raise FingersMarlError(f"channels={list(channels or [])!r} is empty; name at least one channel")
    rate = float(spec.frame_rate_hz if frame_rate_hz is None else frame_rate_hz)
    check_positive("frame_rate_hz", rate)
    check_choice("label_kind", label_kind, LABEL_KINDS)
    return {
        "channels": json.dumps(chosen),
        "frame_rate_hz": rate,
        "grounding": json.dumps(grounding or REST_GROUNDING),
        "labels": label_kind,
    }


def _next_index(trials: h5py.Group) -> int:
    idx = [int(n.split("_")[-1]) for n in trials if n.startswith("trial_")]
    return max(idx) + 1 if idx else 0


def _check_format(f: h5py.File, path: Path) -> None:
    fmt = f.attrs.get("format")
    if fmt != FORMAT_NAME or _TRIALS not in f:
        raise FingersMarlError(f"file {str(path)!r} is not a fingers-marl tactile dataset (format={fmt!r})")
    version = int(f.attrs.get("format_version", -1))
    if version > FORMAT_VERSION:
        raise FingersMarlError(
            f"dataset file {str(path)!r} has format_version={version}; this code reads up to {FORMAT_VERSION}"
        )


class DatasetReader:
    """Reads one collection file trial by trial: only the trial being read is in memory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = _open_h5(self.path, "r")
        try:
            _check_format(self._file, self.path)
        except FingersMarlError:
            self._file.close()
            raise
        self.attrs: dict[str, Any] = {
            k: (v.decode() if isinstance(v, bytes) else v.item() if hasattr(v, "item") else v)
            for k, v in self._file.attrs.items()
        }
        self.sensor = str(self.attrs["sensor"])
        self.hand = str(self.attrs["hand"])
        spec = resolve_spec(self.sensor)
        # format_version 1 files: every channel, the sensor's rate, grounded on rest frames
        self.channels: tuple[str, ...] = tuple(json.loads(self.attrs.get("channels", "null"))
                                               or spec.channel_slices)
        self.frame_rate_hz = float(self.attrs.get("frame_rate_hz", spec.frame_rate_hz))
        self.grounding: dict[str, Any] = json.loads(self.attrs.get("grounding", "null")) or REST_GROUNDING
        self.label_kind = str(self.attrs.get("labels", "per_frame"))

    def trial_names(self) -> list[str]:
        """Names of the complete trials, in writing order."""
        return sorted(n for n in self._file[_TRIALS] if n.startswith("trial_"))

    def __len__(self) -> int:
        return len(self.trial_names())

    def meta(self, name: str) -> TrialMeta:
        return TrialMeta.from_attrs(self._group(name).attrs)

    def _group(self, name: str) -> h5py.Group:
        if name not in self._file[_TRIALS] or not name.startswith("trial_"):
            raise FingersMarlError(
                f"trial {name!r} is not in {str(self.path)!r}; it has {self.trial_names()}"
            )
        return self._file[_TRIALS][name]

    def read(self, name: str) -> Trial:
        g = self._group(name)
        return Trial(
            meta=TrialMeta.from_attrs(g.attrs),
            counts=g["counts"][()],
            baseline_counts=g["baseline_counts"][()],
            labels=g["labels"][()],
            true_slip=g["true_slip"][()],
            fingertip_pos_m=g["fingertip_pos_m"][()],
            name=name,
        )

    def iter_trials(
        self, *, objects: Sequence[str] | None = None, fingers: Sequence[str] | None = None
    ) -> Iterator[Trial]:
        """Yield trials one at a time, optionally only of some objects / fingers."""
        for name in self.trial_names():
            meta = self.meta(name)
            if objects is not None and meta.object_name not in objects:
                continue
            if fingers is not None and meta.finger not in fingers:
                continue
            yield self.read(name)

    def objects(self) -> list[str]:
        return sorted({self.meta(n).object_name for n in self.trial_names()})

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __enter__(self) -> DatasetReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iter_trials(
    paths: Iterable[str | Path], *, sensor: str | None = None, objects: Sequence[str] | None = None
) -> Iterator[Trial]:
    """Stream trials from several collection files (e.g. one per hand), filtered by sensor / object."""
    for path in paths:
        with DatasetReader(path) as reader:
            if sensor is not None and reader.sensor != sensor:
                continue
            yield from reader.iter_trials(objects=objects)


# ----------------------------------------------------------------------------------------------
# CSV export (``fingers_marl.evaluation.real_data.import_recording`` reads it back)


def export_csv(trial: Trial, csv_path: str | Path) -> None:
    """Write one trial in the CSV format ``real_data.import_recording`` reads (docs/real_data.md),
    with its ground truth (for round trips and for sharing recordings); unlabelled frames empty."""
    spec = resolve_spec(trial.meta.sensor)
    names = list(spec.channel_names)
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "object", "finger", *names, "label", "true_slip", "x_m", "y_m", "z_m"])
        for t in range(trial.n_frames):
            slip = "" if trial.true_slip[t] == TRUE_SLIP_UNKNOWN else int(trial.true_slip[t])
            w.writerow(
                [
                    trial.meta.trial_id,
                    trial.meta.object_name,
                    trial.meta.finger,
                    *trial.counts[t].tolist(),
                    "" if trial.labels[t] == UNLABELLED else int(trial.labels[t]),
                    slip,
                    *(repr(float(v)) for v in trial.fingertip_pos_m[t]),
                ]
            )


# ----------------------------------------------------------------------------------------------
# Synthetic trials: for tests and benchmarks only, not a physics model


@dataclass(frozen=True)
class SyntheticConfig:
    """Shape of a synthetic single-finger trial (counts from docs/sources.md section 2 where cited)."""

    duration_s: float = 4.0
    no_contact_s: float = 0.4  # before touching, sensor at rest
    p_target_counts: float = 50.0  # P*, paper: {20, 50, 80} grounded units
    slip_speed_mps: tuple[float, float] = (0.008, 0.04)  # surveying speeds while sliding
    stick_s: tuple[float, float] = (0.15, 0.5)
    slip_s: tuple[float, float] = (0.08, 0.3)
    precursor_s: float = 0.12  # shear builds up before a slip starts (incipient slip)
    pac_slide_rms_counts: float = 110.0  # docs/sources.md section 2: median Pac RMS while sliding
    pac_rest_std_counts: float = 10.0  # docs/sources.md section 2: Pac rest noise 9..12
    electrode_drop_counts: float = 600.0  # docs/sources.md section 2: drops by several hundred counts
    texture_hz: float = 90.0  # dominant vibration frequency while sliding (per object)


#: synthetic per-object texture: the dominant sliding vibration frequency (assumption, for tests)
SYNTHETIC_TEXTURE_HZ: dict[str, float] = {"ball": 70.0, "box": 120.0, "can": 95.0, "cup": 60.0}


def synthetic_trial(
    sensor: str | Any,
    rng: np.random.Generator,
    *,
    object_name: str = "ball",
    finger: str = "index",
    hand: str = "synthetic",
    config: SyntheticConfig = SyntheticConfig(),
    label_config: LabelConfig | None = None,
) -> Trial:
    """A plausible single-finger trial (rest, press to P*, stick/slip surveying) with labels and truth.

    Used by tests and benchmarks where the simulator is not wanted: slip raises Pac vibration in
    30..200 Hz and shifts the electrode pattern; a shear precursor precedes each slip so horizons
    tau_f > 0 are learnable. Every draw comes from ``rng``.
    """
    spec = resolve_spec(sensor)
    sl = spec.channel_slices
    fr = int(spec.frame_rate_hz)
    dt = 1.0 / fr
    n_t = int(round(config.duration_s * fr))
    n_e = sl["electrodes"].stop - sl["electrodes"].start
    # the draws are made in this order: rest, timeline, motion, Pdc and electrodes, Pac, temperatures
    rest = _synthetic_rest(spec, rng, n_e)
    n0 = int(config.no_contact_s * fr)  # contact from here
    n_press = max(1, int(0.1 * fr))
    slip, contact, shear = _synthetic_timeline(rng, n_t, n0, n_press, fr, config)
    speed, pos = _synthetic_motion(rng, slip, n_t, dt, config)
    press = np.clip((np.arange(n_t) - n0) / n_press, 0.0, 1.0) * contact
    pdc, elec = _synthetic_pressure_and_electrodes(rng, press, shear, slip, speed, dt, n_e, config)
    pac = _synthetic_pac(rng, spec, shear, slip, n_t, n0, n_press, object_name, config)

    counts = np.empty((n_t, spec.frame_len))
    counts[:, sl["pdc"]] = rest[sl["pdc"]] + pdc[:, None]
    counts[:, sl["pac"]] = rest[sl["pac"]][None, :] + pac
    counts[:, sl["electrodes"]] = rest[sl["electrodes"]][None, :] + elec
    counts[:, sl["tdc"]] = rest[sl["tdc"]] + np.linspace(0, 3, n_t)[:, None] + rng.normal(0, 2.5, (n_t, 1))
    counts[:, sl["tac"]] = rest[sl["tac"]] - 40.0 * press[:, None] + rng.normal(0, 1.3, (n_t, 1))
    counts = np.clip(np.rint(counts), 0, 4095).astype(np.int16)
    baseline = counts[: max(1, n0 // 2)].mean(axis=0)
    pdc_grounded = counts[:, sl["pdc"].start] - baseline[sl["pdc"].start]
    labels = automatic_labels(pdc_grounded, pos, dt, label_config)
    meta = TrialMeta(
        hand=hand,
        sensor=str(spec.name),
        finger=finger,
        object_name=object_name,
        p_target_counts=config.p_target_counts,
        seed=-1,
        code_version="synthetic",
        frame_rate_hz=fr,
        source="synthetic",
    )
    return Trial(meta, counts, baseline, labels, slip.astype(np.int8), pos)


def _synthetic_rest(spec: Any, rng: np.random.Generator, n_e: int) -> np.ndarray:
    """Rest counts of every frame index, drawn from the real sensors' ranges."""
    sl = spec.channel_slices
    rest = np.empty(spec.frame_len)
    rest[sl["pdc"]] = rng.uniform(1676, 2812)
    rest[sl["pac"]] = rng.uniform(2037, 2051)
    rest[sl["electrodes"]] = rng.uniform(1760, 3476, n_e)
    rest[sl["tdc"]] = rng.uniform(2250, 2316)
    rest[sl["tac"]] = rng.uniform(1987, 2009)
    return rest


def _synthetic_timeline(rng: np.random.Generator, n_t: int, n0: int, n_press: int, fr: int,
                        config: SyntheticConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: slipping, in contact, and the shear (0..1) that ramps up over the precursor window
    before each slip and is held while slipping: stick / slip segments after the press."""
    slip = np.zeros(n_t, dtype=bool)
    t = n0 + n_press
    while t < n_t:
        t += int(rng.uniform(*config.stick_s) * fr)
        n_slip = max(1, int(rng.uniform(*config.slip_s) * fr))
        slip[t : min(n_t, t + n_slip)] = True
        t += n_slip
    contact = np.arange(n_t) >= n0
    n_pre = max(1, int(config.precursor_s * fr))
    onset = np.nonzero(slip & ~np.roll(slip, 1))[0]
    shear = slip.astype(float)
    for o in onset:
        a = max(0, o - n_pre)
        shear[a:o] = np.maximum(shear[a:o], np.linspace(0.0, 1.0, o - a, endpoint=False))
    return slip, contact, shear


def _synthetic_motion(rng: np.random.Generator, slip: np.ndarray, n_t: int, dt: float,
                      config: SyntheticConfig) -> tuple[np.ndarray, np.ndarray]:
    """Fingertip speed and position per frame: still when sticking (skin creep), surveying speed
    while slipping, along one random direction."""
    speed = np.where(slip, rng.uniform(*config.slip_speed_mps), rng.uniform(0.0, 0.0015, n_t))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    pos = np.cumsum(speed[:, None] * dt * direction[None, :], axis=0) + rng.normal(size=3) * 0.01
    return speed, pos


def _synthetic_pressure_and_electrodes(rng: np.random.Generator, press: np.ndarray, shear: np.ndarray,
                                       slip: np.ndarray, speed: np.ndarray, dt: float, n_e: int,
                                       config: SyntheticConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pdc above rest (the press, raised by shear) and the electrodes' change (the press pattern,
    shifted by shear, rippled by the texture under a sliding tip)."""
    n_t = len(press)
    pdc = press * config.p_target_counts * (1.0 + 0.15 * shear) + rng.normal(0, 1.0, n_t)
    pattern = rng.uniform(0.2, 1.0, n_e)
    shear_pattern = rng.normal(0.0, 1.0, n_e)
    wobble = np.sin(np.cumsum(speed) * dt * 2 * np.pi / 0.002)  # texture under the moving tip
    elec = (
        -config.electrode_drop_counts * press[:, None] * pattern[None, :] * (config.p_target_counts / 50.0)
        + 150.0 * shear[:, None] * shear_pattern[None, :]
        + 25.0 * (slip * wobble)[:, None] * shear_pattern[None, ::-1]
        + rng.normal(0, 5.0, (n_t, n_e))
    )
    return pdc, elec


def _synthetic_pac(rng: np.random.Generator, spec: Any, shear: np.ndarray, slip: np.ndarray, n_t: int,
                   n0: int, n_press: int, object_name: str, config: SyntheticConfig) -> np.ndarray:
    """Each frame's Pac slots (zero-mean): a continuous stream at the sensor's Pac rate (texture
    vibration while slipping and before a slip, a swing at the contact's make, rest noise), each
    frame carrying its newest samples."""
    sl = spec.channel_slices
    fr = int(spec.frame_rate_hz)
    pac_rate = float(spec.pac_rate_hz)
    n_slots = sl["pac"].stop - sl["pac"].start
    n_pac = int(math.ceil(n_t * pac_rate / fr)) + n_slots
    tp = np.arange(n_pac) / pac_rate
    frame_of = np.minimum((tp * fr).astype(int), n_t - 1)
    env = shear[frame_of] * 0.3 + slip[frame_of] * 1.0
    tex = SYNTHETIC_TEXTURE_HZ.get(object_name, config.texture_hz)
    vib = (
        np.sqrt(2)
        * config.pac_slide_rms_counts
        * env
        * (
            0.7 * np.sin(2 * np.pi * tex * tp + rng.uniform(0, 6.3))
            + 0.5 * np.sin(2 * np.pi * 1.7 * tex * tp + rng.uniform(0, 6.3))
        )
    )
    contact_edge = np.zeros(n_pac)
    contact_edge[(frame_of >= n0) & (frame_of < n0 + n_press)] = 300.0
    pac_stream = (
        vib + contact_edge * np.sin(2 * np.pi * 15 * tp) + rng.normal(0, config.pac_rest_std_counts, n_pac)
    )
    frame_end = ((np.arange(n_t) + 1) * pac_rate / fr).astype(int)  # samples taken before frame end
    idx = np.clip(frame_end[:, None] - n_slots + np.arange(n_slots)[None, :], 0, n_pac - 1)
    return pac_stream[idx]
