"""Real tactile recordings in: a CSV of frames becomes the project's HDF5 dataset (docs/real_data.md).

A recording is a CSV with a header row and one row per frame, in time order:

- channel columns named as the sensor spec's ``channel_names`` (case-insensitive): ``pdc``,
  ``pac_0`` .. (oldest sample first), ``e1`` .. ``e19`` (BioTac) or ``e1`` .. ``e24`` (SP),
  ``tdc``, ``tac``; raw 12-bit counts 0..4095. Any subset of the channels may be present, but a
  channel is all of its columns or none (24 electrodes, not 23);
- optional ``sequence`` (or ``trial``): rows with one value form one sequence, contiguous;
- optional object column (``--objects-column``, default ``object``), ``finger``;
- optional ``label``: ``slip``, ``stable`` or ``contact``, ``no_contact`` (or 0/1/2); a label
  constant over each sequence is stored as a per-sequence label, else per frame; none: unlabelled;
- optional ``true_slip`` (1 slipping, 0 not, empty unknown) and ``x_m``, ``y_m``, ``z_m`` (the
  fingertip's position in metres, ``nan`` or empty unknown): ground truth where a recording has it,
  as :func:`~fingers_marl.evaluation.datasets.export_csv` writes it.

Grounding (the baseline subtracted from every frame before features): the mean of a separately
recorded rest file in the same format (``rest_path``: the sensor untouched), or, said so in the file's
``grounding`` metadata, the mean of each sequence's first ``baseline_frames`` frames. A sequence that
starts in contact is then grounded on that contact: its grounded values are changes from its start.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.agents.features import ALL_CHANNELS, resolve_spec
from fingers_marl.errors import FingersMarlError, check_positive
from fingers_marl.evaluation.datasets import (
    TRUE_SLIP_UNKNOWN,
    UNLABELLED,
    DatasetWriter,
    Trial,
    TrialMeta,
)
from fingers_marl.evaluation.labels import CONTACT, NO_CONTACT, SLIP
from fingers_marl.spec.sensors import COUNT_MAX, COUNT_MIN

#: label words a recording may use, and their codes; "stable" is a grasp in contact that holds
LABEL_WORDS: dict[str, int] = {
    "0": NO_CONTACT, "no_contact": NO_CONTACT, "none": NO_CONTACT,
    "1": CONTACT, "contact": CONTACT, "stable": CONTACT,
    "2": SLIP, "slip": SLIP,
}
#: what a sequence column may be called (the first one found is used)
SEQUENCE_COLUMNS: tuple[str, ...] = ("sequence", "trial")
#: the fingertip position's columns, metres (optional ground truth)
POSITION_COLUMNS: tuple[str, str, str] = ("x_m", "y_m", "z_m")
DEFAULT_OBJECTS_COLUMN = "object"
#: a column named like an electrode or a Pac sample (of any sensor)
_CHANNEL_LIKE = re.compile(r"e[0-9]+|pac_[0-9]+")
#: frames averaged for grounding on a sequence's start: about 50 ms at 100 Hz (assumption: short
#: enough that a held grasp has not changed, long enough to average the electrodes' rest noise)
DEFAULT_BASELINE_FRAMES = 5


@dataclass
class ImportSummary:
    """What an import wrote: the file, its trials, channels, rate, grounding and labels."""

    path: str
    n_trials: int
    n_frames: int
    channels: list[str]
    frame_rate_hz: float
    grounding: dict[str, Any]
    label_kind: str
    objects: dict[str, int] = field(default_factory=dict)  # object -> sequences

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class _Columns:
    """Where the header puts each thing (lower-cased names)."""

    channels: list[str]  # channel groups present, frame order
    frame_columns: dict[int, str]  # frame index -> column name
    sequence: str | None
    objects: str | None
    finger: str | None
    label: str | None
    true_slip: str | None = None
    position: tuple[str, str, str] | None = None  # the x_m, y_m, z_m columns


def _read_columns(header: list[str], spec: Any, path: Path, objects_column: str) -> _Columns:
    """Map a header onto the spec's frame layout; a partly present channel is an error."""
    have = {h.strip().lower(): h for h in header}
    names = [n.lower() for n in spec.channel_names]
    foreign = [h for h in have if _CHANNEL_LIKE.fullmatch(h) and h not in names]
    if foreign:
        raise FingersMarlError(
            f"{str(path)!r} row 1 (header): column {have[foreign[0]]!r} is not a channel of sensor "
            f"{spec.name!r} (it has {spec.n_electrodes} electrodes e1..e{spec.n_electrodes} and "
            f"{spec.pac_slots} Pac samples pac_0..pac_{spec.pac_slots - 1}); is --sensor right?"
        )
    channels, frame_columns = [], {}
    for ch in ALL_CHANNELS:
        sl = spec.channel_slices[ch]
        wanted = names[sl]
        present = [n for n in wanted if n in have]
        if not present:
            continue
        missing = [n for n in wanted if n not in have]
        if missing:
            raise FingersMarlError(
                f"{str(path)!r} row 1 (header): channel {ch!r} is only partly present; columns "
                f"{missing[:6]}{'...' if len(missing) > 6 else ''} are missing "
                f"(it needs {wanted[0]}..{wanted[-1]})"
            )
        channels.append(ch)
        frame_columns.update({sl.start + i: have[n] for i, n in enumerate(wanted)})
    if not channels:
        raise FingersMarlError(
            f"{str(path)!r} row 1 (header): no channel column of sensor {spec.name!r} "
            f"(expected some of {spec.channel_names[0]}, {spec.channel_names[-3]}, ..., named as in "
            "docs/real_data.md); "
            f"the header has {header[:8]}"
        )
    sequence = next((have[c] for c in SEQUENCE_COLUMNS if c in have), None)
    objects = have.get(objects_column.strip().lower())
    if objects_column != DEFAULT_OBJECTS_COLUMN and objects is None:
        raise FingersMarlError(
            f"{str(path)!r} row 1 (header): --objects-column {objects_column!r} is not a column; "
            f"the header has {header[:12]}"
        )
    position = [have.get(c) for c in POSITION_COLUMNS]
    if any(position) and not all(position):
        raise FingersMarlError(
            f"{str(path)!r} row 1 (header): the fingertip position is only partly present; it needs all of "
            f"{list(POSITION_COLUMNS)} (metres) or none"
        )
    return _Columns(channels, frame_columns, sequence, objects, have.get("finger"), have.get("label"),
                    have.get("true_slip"), tuple(position) if all(position) else None)


def _count(value: str | None, row: int, column: str, path: Path) -> int:
    try:
        number = float(value) if value is not None else float("nan")
    except ValueError:
        number = float("nan")
    if not (np.isfinite(number) and number == int(number) and COUNT_MIN <= number <= COUNT_MAX):
        raise FingersMarlError(
            f"{str(path)!r} row {row}, column {column!r}: value {value!r} is not allowed; "
            f"a count is an integer {COUNT_MIN}..{COUNT_MAX}"
        )
    return int(number)


def _label(value: str | None, row: int, column: str, path: Path) -> int:
    v = (value or "").strip().lower()
    if v == "":
        return UNLABELLED
    if v not in LABEL_WORDS:
        raise FingersMarlError(
            f"{str(path)!r} row {row}, column {column!r}: label {value!r} is not allowed; "
            f"use one of {sorted(set(LABEL_WORDS))} (or leave it empty: unlabelled)"
        )
    return LABEL_WORDS[v]


def _true_slip(value: str | None, row: int, column: str, path: Path) -> int:
    v = (value or "").strip()
    if v == "":
        return TRUE_SLIP_UNKNOWN
    if v not in ("0", "1"):
        raise FingersMarlError(
            f"{str(path)!r} row {row}, column {column!r}: value {value!r} is not allowed; "
            "true_slip is 1 (slipping), 0 (not) or empty (unknown)"
        )
    return int(v)


def _metres(value: str | None, row: int, column: str, path: Path) -> float:
    v = (value or "").strip()
    try:
        number = float(v) if v else float("nan")
    except ValueError:
        number = float("inf")
    if np.isinf(number):
        raise FingersMarlError(
            f"{str(path)!r} row {row}, column {column!r}: value {value!r} is not allowed; "
            "a position is a finite number of metres, or nan or empty (unknown)"
        )
    return number


@dataclass
class _Sequence:
    key: str
    first_row: int
    object_name: str
    finger: str
    frames: list[list[int]] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    true_slip: list[int] = field(default_factory=list)
    positions_m: list[list[float]] = field(default_factory=list)

    def read(self, row: dict[str, str], row_no: int, cols: _Columns, spec: Any, path: Path) -> None:
        """Append one CSV row: its frame, label and what ground truth it has."""
        frame = [0] * spec.frame_len
        for i, column in cols.frame_columns.items():
            frame[i] = _count(row.get(column), row_no, column, path)
        self.frames.append(frame)
        self.labels.append(_label(row.get(cols.label), row_no, cols.label, path)
                           if cols.label else UNLABELLED)
        self.true_slip.append(_true_slip(row.get(cols.true_slip), row_no, cols.true_slip, path)
                              if cols.true_slip else TRUE_SLIP_UNKNOWN)
        self.positions_m.append([_metres(row.get(c), row_no, c, path) for c in cols.position]
                                if cols.position else [float("nan")] * 3)


def _open(path: Path, what: str) -> Any:
    try:
        return open(path, newline="")
    except OSError as e:
        raise FingersMarlError(f"{what}={str(path)!r} cannot be read ({e})") from e


def _sequences(path: Path, spec: Any, objects_column: str, what: str) -> tuple[_Columns, Iterator[_Sequence]]:
    """The header's columns and the file's sequences (read one at a time)."""
    handle = _open(path, what)
    reader = csv.DictReader(handle)
    cols = _read_columns(list(reader.fieldnames or []), spec, path, objects_column)

    def generate() -> Iterator[_Sequence]:
        with handle:
            seen: set[str] = set()
            current: _Sequence | None = None
            for row_no, row in enumerate(reader, start=2):
                key = (row.get(cols.sequence) or "").strip() if cols.sequence else ""
                if current is None or key != current.key:
                    if current is not None:
                        yield current
                    if key in seen:
                        raise FingersMarlError(
                            f"{str(path)!r} row {row_no}, column {cols.sequence!r}: sequence {key!r} "
                            "appeared before; a sequence's rows must be contiguous"
                        )
                    seen.add(key)
                    obj = (row.get(cols.objects) or "").strip() if cols.objects else ""
                    fin = (row.get(cols.finger) or "").strip() if cols.finger else ""
                    current = _Sequence(key, row_no, obj or "unknown", fin or "unknown")
                current.read(row, row_no, cols, spec, path)
            if current is None:
                raise FingersMarlError(f"{what}={str(path)!r} has a header but no frame rows")
            yield current

    return cols, generate()


def rest_baseline(rest_path: str | Path, sensor: str, channels: list[str]) -> np.ndarray:
    """The mean frame of a rest recording (the sensor untouched), in the sensor's layout; it must
    hold every channel in ``channels``."""
    spec = resolve_spec(sensor)
    path = Path(rest_path)
    cols, seqs = _sequences(path, spec, DEFAULT_OBJECTS_COLUMN, "rest_path")
    lacking = [c for c in channels if c not in cols.channels]
    if lacking:
        raise FingersMarlError(
            f"rest_path={str(path)!r} lacks channels {lacking} that the recording has; "
            "a rest file needs every channel it grounds"
        )
    frames = np.array([f for s in seqs for f in s.frames], dtype=np.float64)
    return frames.mean(axis=0)


def import_recording(
    csv_path: str | Path,
    out_path: str | Path,
    *,
    sensor: str,
    rate_hz: float,
    rest_path: str | Path | None = None,
    objects_column: str = DEFAULT_OBJECTS_COLUMN,
    baseline_frames: int = DEFAULT_BASELINE_FRAMES,
    hand: str = "real",
) -> ImportSummary:
    """Import a recording (module docstring) into ``out_path``; returns what was written."""
    spec = resolve_spec(sensor)
    check_positive("rate_hz", rate_hz)
    check_positive("baseline_frames", baseline_frames)
    path = Path(csv_path)
    cols, seqs = _sequences(path, spec, objects_column, "csv_path")
    rest = None if rest_path is None else rest_baseline(rest_path, spec.name, cols.channels)
    grounding = _grounding(rest_path, baseline_frames)
    sequences = list(seqs)
    label_kind = _label_kind(sequences)
    out = Path(out_path)
    summary = ImportSummary(str(out), 0, 0, cols.channels, float(rate_hz), grounding, label_kind)
    with DatasetWriter(out, hand=hand, sensor=spec.name, channels=cols.channels, frame_rate_hz=rate_hz,
                       grounding=grounding, label_kind=label_kind) as writer:
        for seq in sequences:
            counts = np.asarray(seq.frames, dtype=np.int16)
            baseline = rest if rest is not None else counts[:baseline_frames].mean(axis=0)
            meta = TrialMeta(hand=hand, sensor=str(spec.name), finger=seq.finger, object_name=seq.object_name,
                             frame_rate_hz=float(rate_hz), source="csv", trial_id=seq.key)
            writer.append(Trial(meta, counts, np.asarray(baseline, dtype=np.float64),
                                np.asarray(seq.labels, dtype=np.int8),
                                np.asarray(seq.true_slip, dtype=np.int8),
                                np.asarray(seq.positions_m, dtype=np.float64)))
            summary.n_trials += 1
            summary.n_frames += counts.shape[0]
            summary.objects[seq.object_name] = summary.objects.get(seq.object_name, 0) + 1
    return summary


def import_csv(
    csv_path: str | Path,
    out_path: str | Path,
    *,
    sensor: str,
    hand: str = "real",
    frame_rate_hz: float | None = None,
    baseline_frames: int = DEFAULT_BASELINE_FRAMES,
) -> int:
    """The old name of :func:`import_recording`, kept as a thin call of it: the recording's frames
    at ``frame_rate_hz`` (default the sensor's own rate), each sequence grounded on its first
    ``baseline_frames`` frames; returns the number of trials written."""
    rate_hz = resolve_spec(sensor).frame_rate_hz if frame_rate_hz is None else frame_rate_hz
    return import_recording(csv_path, out_path, sensor=sensor, rate_hz=rate_hz, hand=hand,
                            baseline_frames=baseline_frames).n_trials


def _grounding(rest_path: str | Path | None, baseline_frames: int) -> dict[str, Any]:
    if rest_path is not None:
        return {"method": "rest_recording", "file": Path(rest_path).name,
                "note": "the mean frame of a separate recording of the sensor untouched"}
    return first_frames_grounding(baseline_frames)


def first_frames_grounding(baseline_frames: int) -> dict[str, Any]:
    """The ``grounding`` metadata of sequences grounded on their own first frames."""
    return {"method": "first_frames", "frames": int(baseline_frames),
            "note": "the mean of each sequence's first frames: a sequence that starts in contact is "
                    "grounded on that contact, so its grounded values are changes from its start"}


def _label_kind(sequences: list[_Sequence]) -> str:
    if all(lab == UNLABELLED for s in sequences for lab in s.labels):
        return "none"
    if all(len(set(s.labels)) == 1 for s in sequences):
        return "per_sequence"
    return "per_frame"


def describe(summary: ImportSummary) -> str:
    """One JSON line for the command line."""
    return json.dumps(summary.to_dict())


# ----------------------------------------------------------------------------------------------
# Electrode statistics of slip / stable sequences (the figures a simulated sensor is matched to)


def _sequence_kind(trial: Trial) -> int | None:
    """SLIP or CONTACT when a sequence is labelled so throughout (one label per sequence), else None."""
    kinds = set(np.unique(trial.labels).tolist())
    return kinds.pop() if len(kinds) == 1 and kinds <= {CONTACT, SLIP} else None


def electrode_statistics(trials: list[Trial], sensor: str) -> dict[str, float]:
    """The electrode figures of docs/sources.md section 2 ("a real slip recording"), of sequences
    labelled stable or slip throughout:

    - ``level_mean``, ``level_min``, ``level_max``: per-electrode mean levels (counts) over the
      sequences: their mean, lowest and highest;
    - ``pattern_correlation``: each sequence's levels across the electrodes against each live sensor
      of the shipped rest recording, correlation averaged (BioTac SP only);
    - ``frame_noise``: in stable sequences, the mean absolute frame-to-frame change per electrode,
      median over electrodes and sequences (counts);
    - ``max_change_stable``, ``max_change_slip``: the largest change of any electrode from the
      sequence's first frame, median over the sequences of each kind (counts).
    A figure with no sequence to measure it on is left out.
    """
    from fingers_marl.spec.sensors import load_real_rest_frames

    spec = resolve_spec(sensor)
    sl = spec.channel_slices["electrodes"]
    levels, noise, change = [], [], {CONTACT: [], SLIP: []}
    for t in trials:
        kind = _sequence_kind(t)
        if kind is None or t.n_frames < 2:
            continue
        e = t.counts[:, sl].astype(np.float64)
        levels.append(e.mean(axis=0))
        change[kind].append(float(np.abs(e - e[0]).max()))
        if kind == CONTACT:
            noise.append(float(np.median(np.abs(np.diff(e, axis=0)).mean(axis=0))))
    out: dict[str, float] = {}
    if levels:
        lv = np.array(levels)
        out |= {"level_mean": float(lv.mean()), "level_min": float(lv.mean(axis=0).min()),
                "level_max": float(lv.mean(axis=0).max())}
        if spec.name == "biotac_sp":
            rest = load_real_rest_frames()["electrodes"].mean(axis=0)
            out["pattern_correlation"] = float(np.mean([np.corrcoef(a, b)[0, 1] for a in lv for b in rest]))
    if noise:
        out["frame_noise"] = float(np.median(noise))
    for kind, key in ((CONTACT, "max_change_stable"), (SLIP, "max_change_slip")):
        if change[kind]:
            out[key] = float(np.median(change[kind]))
    return out


def stat_factors(simulated: dict[str, float], real: dict[str, float]) -> dict[str, float]:
    """Per figure both have: max(sim / real, real / sim), 1 a perfect match."""
    out = {}
    for key in sorted(set(simulated) & set(real)):
        a, b = abs(simulated[key]), abs(real[key])
        out[key] = float(max(a / b, b / a)) if a > 0 and b > 0 else float("inf")
    return out
