"""Automatic labels, the HDF5 collection format (interrupt-safe, streaming) and the CSV import."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from fingers_marl.agents.features import resolve_spec
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import (
    UNLABELLED,
    DatasetReader,
    DatasetWriter,
    SyntheticConfig,
    Trial,
    export_csv,
    iter_trials,
    synthetic_trial,
)
from fingers_marl.evaluation.labels import (
    CONTACT,
    NO_CONTACT,
    SLIP,
    LabelConfig,
    automatic_labels,
    label_agreement,
)
from fingers_marl.evaluation.real_data import DEFAULT_BASELINE_FRAMES, import_csv, import_recording

SHORT = SyntheticConfig(duration_s=1.0, no_contact_s=0.2)


def trial(sensor: str = "biotac", seed: int = 0, **kw: object) -> Trial:
    return synthetic_trial(sensor, np.random.default_rng(seed), config=SHORT, **kw)


# ---------------------------------------------------------------------------------------------- labels


def test_label_codes_and_thresholds() -> None:
    assert (NO_CONTACT, CONTACT, SLIP) == (0, 1, 2)
    pdc = np.array([0.0, 8.0, 8.5, 20.0, 20.0, 20.0])
    step = np.array([0.0, 1e-3, 1e-3, 0.04e-3, 0.06e-3, 0.0])  # m moved during each frame
    pos = np.zeros((6, 3))
    pos[:, 1] = np.cumsum(step)
    # BioTac, 10 ms frames: dx = 0.05 mm; Pdc must exceed 8 counts (docs/sources.md section 3)
    assert automatic_labels(pdc, pos, 0.010).tolist() == [0, 0, 2, 1, 2, 1]
    # SP, 1 ms frames: the same speed threshold, 0.005 mm per frame
    pos_sp = np.zeros((3, 3))
    pos_sp[:, 0] = np.cumsum([0.0, 0.004e-3, 0.006e-3])
    assert automatic_labels(np.full(3, 30.0), pos_sp, 0.001).tolist() == [1, 1, 2]
    strict = LabelConfig(contact_threshold_counts=25.0)
    assert automatic_labels(pdc, pos, 0.010, strict).tolist() == [0, 0, 0, 0, 0, 0]
    with pytest.raises(FingersMarlError, match="fingertip_pos_m has shape"):
        automatic_labels(pdc, pos[:3], 0.010)
    with pytest.raises(FingersMarlError, match="slip_displacement_m=-1"):
        LabelConfig(slip_displacement_m=-1)


def test_label_agreement_against_true_slip() -> None:
    auto = np.array([2, 2, 1, 1, 2, 0, 2])
    truth = np.array([1, 0, 1, 0, 1, 0, -1], dtype=np.int8)  # last frame unknown: left out
    a = label_agreement(auto, truth)
    assert a.n_frames == 6 and a.n_auto_slip == 3 and a.n_true_slip == 3
    assert a.precision == pytest.approx(2 / 3) and a.recall == pytest.approx(2 / 3)
    assert a.agreement == pytest.approx(4 / 6)
    assert set(a.to_dict()) >= {"agreement", "precision", "recall"}


# ---------------------------------------------------------------------------------------------- HDF5


def assert_same_trial(a: Trial, b: Trial) -> None:
    for name in ("counts", "baseline_counts", "labels", "true_slip", "fingertip_pos_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.meta.finger == b.meta.finger and a.meta.object_name == b.meta.object_name


@pytest.mark.parametrize("sensor", ["biotac", "biotac_sp"])
def test_write_read_round_trip(tmp_path: Path, sensor: str) -> None:
    trials = [
        trial(sensor, s, object_name=o, finger=f)
        for s, (o, f) in enumerate([("ball", "index"), ("box", "thumb")])
    ]
    path = tmp_path / "c.h5"
    with DatasetWriter(path, hand="h", sensor=sensor, code_version="test-1") as w:
        names = [w.append(t) for t in trials]
    assert names == ["trial_00000", "trial_00001"]
    with DatasetReader(path) as r:
        assert (r.sensor, r.hand, len(r)) == (sensor, "h", 2)
        assert r.attrs["frame_len"] == resolve_spec(sensor).frame_len and r.attrs["code_version"] == "test-1"
        back = list(r.iter_trials())
        assert back[0].counts.dtype == np.int16 and back[0].labels.dtype == np.int8
        for a, b in zip(trials, back, strict=True):
            assert_same_trial(a, b)
        meta = r.meta("trial_00001")
        assert (meta.hand, meta.sensor, meta.finger, meta.object_name) == (
            "synthetic",
            sensor,
            "thumb",
            "box",
        )
        assert meta.p_target_counts == SHORT.p_target_counts and meta.code_version == "synthetic"
        assert [t.meta.object_name for t in r.iter_trials(objects=["box"])] == ["box"]
        assert r.objects() == ["ball", "box"]
    assert [t.name for t in iter_trials([path], sensor=sensor)] == names
    assert list(iter_trials([path], sensor="other")) == []


def test_streaming_reads_one_trial_at_a_time(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    with DatasetWriter(path, hand="h", sensor="biotac") as w:
        for s in range(3):
            w.append(trial(seed=s))
    with DatasetReader(path) as r:
        it = r.iter_trials()
        assert isinstance(it, types.GeneratorType)  # nothing read until asked
        assert next(it).name == "trial_00000"


def test_append_mode_resumes_and_checks_the_file(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    with DatasetWriter(path, hand="h", sensor="biotac") as w:
        w.append(trial(seed=0))
    with DatasetWriter(path, hand="h", sensor="biotac", mode="a") as w:
        assert w.append(trial(seed=1)) == "trial_00001"
    with pytest.raises(FingersMarlError, match="holds sensor='biotac'; cannot append sensor='biotac_sp'"):
        DatasetWriter(path, hand="h", sensor="biotac_sp", mode="a")
    with (
        DatasetWriter(path, hand="h", sensor="biotac", mode="a") as w,
        pytest.raises(FingersMarlError, match="trial sensor='biotac_sp'"),
    ):
        w.append(trial("biotac_sp"))
    with DatasetReader(path) as r:
        assert len(r) == 2


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(FingersMarlError, match="does not exist"):
        DatasetReader(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(FingersMarlError, match="junk.h5.*cannot be opened as HDF5"):
        DatasetReader(junk)
    bad = trial()
    bad = Trial(
        bad.meta, bad.counts, bad.baseline_counts, bad.labels[:-1], bad.true_slip, bad.fingertip_pos_m
    )
    with (
        DatasetWriter(tmp_path / "c.h5", hand="h", sensor="biotac") as w,
        pytest.raises(FingersMarlError, match="trial labels has shape"),
    ):
        w.append(bad)


def test_exception_midway_keeps_finished_trials(tmp_path: Path) -> None:
    path = tmp_path / "c.h5"
    with pytest.raises(KeyboardInterrupt), DatasetWriter(path, hand="h", sensor="biotac") as w:
        w.append(trial(seed=0))
        w.append(trial(seed=1))
        raise KeyboardInterrupt  # Ctrl-C during the third trial's collection
    with DatasetReader(path) as r:
        assert r.trial_names() == ["trial_00000", "trial_00001"]


def test_killed_process_keeps_finished_trials(tmp_path: Path) -> None:
    """A collection killed (SIGKILL, no cleanup) while producing trial 3 leaves trials 1-2 readable."""
    path = tmp_path / "killed.h5"
    script = textwrap.dedent(
        f"""
        import sys, time
        import numpy as np
        from fingers_marl.evaluation.datasets import DatasetWriter, SyntheticConfig, synthetic_trial
        cfg = SyntheticConfig(duration_s=1.0, no_contact_s=0.2)
        w = DatasetWriter({str(path)!r}, hand="h", sensor="biotac")
        for s in range(2):
            w.append(synthetic_trial("biotac", np.random.default_rng(s), config=cfg))
        print("written", flush=True)
        time.sleep(60)  # "collecting" the next trial
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "written"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    with DatasetReader(path) as r:
        assert r.trial_names() == ["trial_00000", "trial_00001"]
        assert_same_trial(
            r.read("trial_00001"), synthetic_trial("biotac", np.random.default_rng(1), config=SHORT)
        )


# ---------------------------------------------------------------------------------------------- CSV


@pytest.mark.parametrize("sensor", ["biotac", "biotac_sp"])
def test_csv_round_trip(tmp_path: Path, sensor: str) -> None:
    t = trial(sensor, 3, object_name="cup", finger="ring")
    csv_path = tmp_path / "rec.csv"
    export_csv(t, csv_path)
    assert import_csv(csv_path, tmp_path / "rec.h5", sensor=sensor, hand="real") == 1
    with DatasetReader(tmp_path / "rec.h5") as r:
        (back,) = list(r.iter_trials())
    assert np.array_equal(back.counts, t.counts) and np.array_equal(back.labels, t.labels)
    assert np.array_equal(back.true_slip, t.true_slip)
    assert np.allclose(back.fingertip_pos_m, t.fingertip_pos_m, rtol=0, atol=0)
    assert (back.meta.source, back.meta.object_name, back.meta.finger, back.meta.hand) == (
        "csv",
        "cup",
        "ring",
        "real",
    )
    first = t.counts[:DEFAULT_BASELINE_FRAMES]
    assert (t.labels[:DEFAULT_BASELINE_FRAMES] == NO_CONTACT).all()  # its first frames are at rest
    assert np.allclose(back.baseline_counts, first.mean(axis=0))
    assert back.meta.frame_rate_hz == resolve_spec(sensor).frame_rate_hz  # the sensor's unless told
    assert import_csv(csv_path, tmp_path / "slow.h5", sensor=sensor, frame_rate_hz=93.0) == 1
    with DatasetReader(tmp_path / "slow.h5") as r:
        assert r.frame_rate_hz == 93.0 and next(r.iter_trials()).meta.frame_rate_hz == 93.0


def test_unlabelled_frames_export_empty_and_import_unlabelled(tmp_path: Path) -> None:
    t = trial("biotac", 4)
    t = Trial(t.meta, t.counts, t.baseline_counts, np.full(t.n_frames, UNLABELLED, dtype=np.int8),
              t.true_slip, t.fingertip_pos_m)
    export_csv(t, tmp_path / "none.csv")
    summary = import_recording(tmp_path / "none.csv", tmp_path / "none.h5", sensor="biotac", rate_hz=100.0)
    assert summary.label_kind == "none"
    with DatasetReader(tmp_path / "none.h5") as r:
        assert (next(r.iter_trials()).labels == UNLABELLED).all()


def test_csv_minimal_columns_names_and_trials(tmp_path: Path) -> None:
    names = resolve_spec("biotac").channel_names
    rows = ["trial," + ",".join(names) + ",label"]
    for k, lab in enumerate(["no_contact", "contact", "slip", "0", "1"]):
        rows.append(f"{'a' if k < 3 else 'b'}," + ",".join(["2000"] * len(names)) + f",{lab}")
    path = tmp_path / "min.csv"
    path.write_text("\n".join(rows) + "\n")
    assert import_csv(path, tmp_path / "min.h5", sensor="biotac") == 2
    with DatasetReader(tmp_path / "min.h5") as r:
        a, b = list(r.iter_trials())
    assert a.labels.tolist() == [0, 1, 2] and b.labels.tolist() == [0, 1]
    assert np.all(a.true_slip == -1) and np.isnan(a.fingertip_pos_m).all() and a.meta.object_name == "unknown"
    path.write_text(rows[0].replace(",e7", "") + "\n")
    with pytest.raises(FingersMarlError, match=r"partly present; columns \['e7'\] are missing"):
        import_csv(path, tmp_path / "bad.h5", sensor="biotac")
    path.write_text(rows[0] + "\n" + rows[1].replace("no_contact", "sliding") + "\n")
    with pytest.raises(FingersMarlError, match="row 2, column 'label': label 'sliding' is not allowed"):
        import_csv(path, tmp_path / "bad2.h5", sensor="biotac")


def test_csv_ground_truth_columns_are_checked_by_row_and_column(tmp_path: Path) -> None:
    names = resolve_spec("biotac_sp").channel_names
    header = ",".join([*names, "true_slip", "x_m", "y_m", "z_m"])
    good = ",".join(["2000"] * len(names))
    path = tmp_path / "truth.csv"
    path.write_text(f"{header}\n{good},1,0.01,nan,\n{good},,0.02,0.0,-1e-3\n")
    import_recording(path, tmp_path / "truth.h5", sensor="biotac_sp", rate_hz=1000.0)
    with DatasetReader(tmp_path / "truth.h5") as r:
        (t,) = list(r.iter_trials())
    assert t.true_slip.tolist() == [1, -1]
    assert np.array_equal(t.fingertip_pos_m, [[0.01, np.nan, np.nan], [0.02, 0.0, -1e-3]], equal_nan=True)
    for bad, message in ((f"{good},yes,0,0,0", "row 2, column 'true_slip': value 'yes'"),
                         (f"{good},0,inf,0,0", "row 2, column 'x_m': value 'inf'"),
                         (f"{good},0,0,far,0", "row 2, column 'y_m': value 'far'")):
        path.write_text(f"{header}\n{bad}\n")
        with pytest.raises(FingersMarlError, match=message):
            import_recording(path, tmp_path / "bad.h5", sensor="biotac_sp", rate_hz=1000.0)
    path.write_text(",".join([*names, "x_m", "y_m"]) + f"\n{good},0,0\n")
    with pytest.raises(FingersMarlError, match="position is only partly present"):
        import_recording(path, tmp_path / "bad.h5", sensor="biotac_sp", rate_hz=1000.0)
