"""Real recordings in (issue 20): import of any channel subset at the real rate, grounding, labels,
bad files named by row and column; evaluation on any objects; predictors of only the recorded
channels; the simulated sensor for a real one; the benchmark on a real-like file."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fingers_marl.agents.features import FeatureConfig, FeatureExtractor
from fingers_marl.agents.inference import FastSlipInference
from fingers_marl.agents.predictors import load_predictor, make_classifier, spectral_parameters
from fingers_marl.cli import main
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import DatasetReader, synthetic_trial
from fingers_marl.evaluation.labels import CONTACT, NO_CONTACT, SLIP
from fingers_marl.evaluation.predictor_eval import EvaluationConfig, evaluate_predictors, train_from_datasets
from fingers_marl.evaluation.real_data import (
    DEFAULT_BASELINE_FRAMES,
    electrode_statistics,
    import_recording,
    stat_factors,
)
from fingers_marl.evaluation.real_like import RealLikeConfig, write_real_like_recording
from fingers_marl.evaluation.sim_to_real import SimToRealConfig, simulate_sequences
from fingers_marl.sensors.model import BioTacArray, ModelParameters
from fingers_marl.sensors.scripted import make_contact
from fingers_marl.spec.sensors import electrode_rest_pattern, get_sensor_spec

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "real_data.py"
#: the converter of the public BioTac SP direction-of-slip recording's layout (docs/real_data.md)
DOS_CONVERTER = Path(__file__).resolve().parents[1] / "examples" / "biotacsp_dos_to_csv.py"
#: a small real-like file: six objects, one stable and one slipping sequence each, short
SMALL = RealLikeConfig(objects=("bottle", "box", "can", "cup", "mug", "sponge"), stable_per_object=1,
                       slip_per_object=1, duration_s=(0.8, 1.2))
SP = get_sensor_spec("biotac_sp")


@pytest.fixture(scope="module")
def real_like(tmp_path_factory) -> tuple[Path, Path]:
    """(recording, rest recording) CSVs made from the shipped rest frames."""
    folder = tmp_path_factory.mktemp("real_like")
    rec, rest = folder / "rec.csv", folder / "rest.csv"
    write_real_like_recording(rec, np.random.default_rng(0), SMALL, rest_path=rest)
    return rec, rest


# ------------------------------------------------------------------------------------------ import


def test_an_electrodes_only_recording_keeps_its_rate_labels_and_grounding(real_like, tmp_path):
    rec, _ = real_like
    summary = import_recording(rec, tmp_path / "r.h5", sensor="biotac_sp", rate_hz=93)
    assert (summary.channels, summary.frame_rate_hz) == (["electrodes"], 93.0)
    assert summary.label_kind == "per_sequence"
    assert summary.n_trials == 12 and summary.objects == dict.fromkeys(SMALL.objects, 2)
    assert summary.grounding["method"] == "first_frames"
    el = SP.channel_slices["electrodes"]
    with DatasetReader(tmp_path / "r.h5") as reader:
        assert (reader.channels, reader.frame_rate_hz) == (("electrodes",), 93.0)
        assert reader.label_kind == "per_sequence"
        trials = list(reader.iter_trials())
    for t in trials:
        assert t.meta.frame_rate_hz == 93.0 and t.meta.source == "csv"
        assert not t.counts[:, :el.start].any() and not t.counts[:, el.stop:].any()  # absent channels read 0
        assert np.allclose(t.baseline_counts, t.counts[:DEFAULT_BASELINE_FRAMES].mean(axis=0))
        assert len(set(t.labels.tolist())) == 1 and t.labels[0] in (CONTACT, SLIP)
        assert np.all(t.true_slip == -1)


def test_grounding_on_a_rest_recording_is_its_mean_and_is_said(real_like, tmp_path):
    rec, rest = real_like
    summary = import_recording(rec, tmp_path / "r.h5", sensor="biotac_sp", rate_hz=93, rest_path=rest)
    assert summary.grounding["method"] == "rest_recording" and summary.grounding["file"] == "rest.csv"
    rest_mean = np.loadtxt(rest, delimiter=",", skiprows=1).mean(axis=0)
    with DatasetReader(tmp_path / "r.h5") as reader:
        assert reader.grounding["method"] == "rest_recording"
        for t in reader.iter_trials():
            assert np.allclose(t.baseline_counts[SP.channel_slices["electrodes"]], rest_mean)


def write_pdc_pac(path: Path, labels: list[str], sequences: list[str]) -> None:
    names = ["pdc"] + [f"PAC_{i}" for i in range(22)]  # names are case-insensitive
    rows = ["trial,object," + ",".join(names) + ",label"]
    for k, (lab, seq) in enumerate(zip(labels, sequences, strict=True)):
        rows.append(f"{seq},mug," + ",".join([str(2000 + k)] * len(names)) + f",{lab}")
    path.write_text("\n".join(rows) + "\n")


def test_pdc_and_pac_only_with_per_frame_labels_or_none(tmp_path):
    csv = tmp_path / "p.csv"
    write_pdc_pac(csv, ["no_contact", "stable", "slip", "2"], ["a", "a", "a", "b"])
    summary = import_recording(csv, tmp_path / "p.h5", sensor="biotac", rate_hz=50)
    assert (summary.channels, summary.label_kind, summary.n_trials) == (["pdc", "pac"], "per_frame", 2)
    with DatasetReader(tmp_path / "p.h5") as reader:
        a, b = list(reader.iter_trials())
    assert a.labels.tolist() == [NO_CONTACT, CONTACT, SLIP] and b.labels.tolist() == [SLIP]
    assert a.counts[0, 0] == 2000 and not a.counts[:, 23:].any()
    write_pdc_pac(csv, ["", "", "", ""], ["a", "a", "b", "b"])
    summary = import_recording(csv, tmp_path / "n.h5", sensor="biotac", rate_hz=50)
    assert summary.label_kind == "none"
    with DatasetReader(tmp_path / "n.h5") as reader:
        assert all(np.all(t.labels == -1) for t in reader.iter_trials())


@pytest.mark.parametrize("edit, message", [
    (lambda rows: rows[:2] + [rows[2].replace(",2001,", ",abc,", 1)] + rows[3:],
     r"row 3, column 'pdc': value 'abc' is not allowed; a count is an integer 0..4095"),
    (lambda rows: rows[:1] + [rows[1].replace(",2000,", ",5000,", 1)] + rows[2:],
     r"row 2, column 'pdc': value '5000' is not allowed"),
    (lambda rows: rows[:3] + [rows[3].replace(",slip", ",sliding")],
     r"row 4, column 'label': label 'sliding' is not allowed"),
    (lambda rows: rows + [rows[1]],
     r"row 6, column 'trial': sequence 'a' appeared before"),
    (lambda rows: [rows[0].replace(",PAC_21", "")] + [r.rsplit(",", 2)[0] + "," + r.rsplit(",", 1)[1]
                                                     for r in rows[1:]],
     r"row 1 \(header\): channel 'pac' is only partly present; columns \['pac_21'\] are missing"),
])
def test_a_bad_file_is_refused_naming_the_row_and_column(tmp_path, edit, message):
    csv = tmp_path / "p.csv"
    write_pdc_pac(csv, ["stable", "stable", "slip", "slip"], ["a", "a", "b", "b"])
    csv.write_text("\n".join(edit(csv.read_text().splitlines())) + "\n")
    with pytest.raises(FingersMarlError, match=message):
        import_recording(csv, tmp_path / "p.h5", sensor="biotac", rate_hz=50)


def test_a_recording_of_the_other_sensor_is_named(real_like, tmp_path):
    with pytest.raises(FingersMarlError, match=r"column 'e20' is not a channel of sensor 'biotac'"):
        import_recording(real_like[0], tmp_path / "r.h5", sensor="biotac", rate_hz=93)


# ------------------------------------------------------------------------ features and predictors


def test_features_of_a_channel_subset_at_the_real_rate_are_exact_per_frame():
    trial = synthetic_trial("biotac_sp", np.random.default_rng(1))
    for config in (FeatureConfig("window", 5, channels=("electrodes",), frame_rate_hz=93.0),
                   FeatureConfig("pac_band", 50, channels=("pdc", "pac"))):
        ex = FeatureExtractor("biotac_sp", config)
        batch = ex.batch(trial.counts, trial.baseline_counts)
        inc = ex.incremental(trial.baseline_counts)
        assert np.array_equal(np.array([inc.update(f).copy() for f in trial.counts]), batch)
        assert batch.shape[1] == ex.dim == len(ex.names)
    electrodes = FeatureExtractor("biotac_sp", FeatureConfig("window", 5, channels=("electrodes",)))
    assert electrodes.dim == 5 * 24 and all(n.split("_")[-1].startswith("e") for n in electrodes.names)
    # a frame of 5 Pac slots at 93 Hz misses most of the 4.5 kHz samples: no band, said so
    with pytest.raises(FingersMarlError, match="Pac series has gaps"):
        FeatureExtractor("biotac_sp", FeatureConfig("pac_band", 50, frame_rate_hz=93.0))
    # the band is in hertz at the data's rate: a BioTac at 200 Hz gets 11 new Pac samples a frame
    fast = FeatureExtractor("biotac", FeatureConfig("pac_band", 10, frame_rate_hz=200.0))
    assert fast.metadata()["pac_sample_rate_hz"] == 11 * 200.0
    with pytest.raises(FingersMarlError, match="Pac series has gaps"):  # at 50 Hz 44 arrive, 22 fit
        FeatureExtractor("biotac", FeatureConfig("pac_band", 5, frame_rate_hz=50.0))


def test_the_electrodes_contact_test_runs_without_pdc():
    rng = np.random.default_rng(2)
    trials = [synthetic_trial("biotac_sp", rng) for _ in range(2)]
    ex = FeatureExtractor("biotac_sp", FeatureConfig("pac_band", 50, channels=("pac", "electrodes")))
    x = np.concatenate([ex.batch(t.counts, t.baseline_counts) for t in trials])
    y = np.concatenate([t.labels for t in trials]).astype(np.int64)
    params = spectral_parameters(ex)
    assert params["contact_sign"] == -1.0 and params["contact_stop"] - params["pdc_column"] == 24
    predicted = make_classifier("spectral", **params).fit(x, y).predict(x)
    assert np.mean(predicted[y == NO_CONTACT] == NO_CONTACT) > 0.9
    assert np.mean(predicted[y != NO_CONTACT] != NO_CONTACT) > 0.9


def test_train_and_evaluate_use_only_the_recorded_channels_and_folds_by_object(real_like, tmp_path):
    rec, _ = real_like
    import_recording(rec, tmp_path / "r.h5", sensor="biotac_sp", rate_hz=93)
    train_from_datasets([tmp_path / "r.h5"], "biotac_sp", tmp_path / "m.model",
                                features=FeatureConfig("window", 3), objects=SMALL.objects,
                                classifier_params={"n_estimators": 5})
    back = load_predictor(tmp_path / "m.model", sensor="biotac_sp")
    assert back.features.channels == ("electrodes",) and back.features.frame_rate_hz == 93.0
    assert back.extractor().dim == 3 * 24
    back.check_recording(("electrodes",), 92.5)  # within the tolerance
    with pytest.raises(FingersMarlError, match="counts frames at 93 Hz; the recording runs at 1000 Hz"):
        back.check_recording(("pdc", "pac", "electrodes"), 1000.0)
    with pytest.raises(FingersMarlError, match=r"reads channels \['electrodes'\] that the recording lacks"):
        back.check_recording(("pdc", "pac"), 93.0)
    with DatasetReader(tmp_path / "r.h5") as reader:
        trial = next(reader.iter_trials())
    fast = FastSlipInference(back, trial.baseline_counts)  # the control loop's ONNX path, 72 features
    expected = back.predict_trial(trial.counts, trial.baseline_counts).tolist()
    assert [fast.step(f) for f in trial.counts] == expected
    config = EvaluationConfig(tau_f_frames=(0, 10), classifiers=("logistic_regression",),
                              feature_sets=None, train_objects=None, test_objects=(), folds=3, progress=False)
    result = evaluate_predictors([tmp_path / "r.h5"], tmp_path / "eval", config)
    folds = sorted({r["fold"] for r in result.rows if r["fold"].startswith("loo:")})
    held = [o for f in folds for o in f.split(":")[1].split("+")]
    assert len(folds) == 3 and sorted(held) == sorted(SMALL.objects)  # every object held out once
    summary = result.summary["biotac_sp"]
    assert set(summary["f1_per_class_tau0"]) == {"contact", "slip"}
    assert set(summary["omitted"]) == {"f1_no_contact_tau0", "beats_spectral_all_horizons"}
    assert "no_contact" in summary["omitted"]["f1_no_contact_tau0"]
    for key in ("macro_f1_tau0", "balanced_accuracy_tau0", "slip_f1_tau10"):
        assert 0.0 <= summary[key] <= 1.0  # present and a number, never NaN
    assert "omitted" in result.label_agreement["biotac_sp"]["real"]  # no true slip to check against
    assert "omitted" in result.label_persistence["biotac_sp"]  # one label a sequence: it always holds
    assert {fs.kind for fs in config.feature_sets_for("biotac_sp", ("electrodes",), 93.0)} == {
        "raw_delta", "window"}  # no Pac band without Pac


# ------------------------------------------------------------------------ the simulated real sensor


def test_shared_pattern_rest_levels_correlate_as_real_sensors_do():
    pattern = electrode_rest_pattern().pattern_counts
    rng = np.random.default_rng(3)
    shared = BioTacArray("biotac_sp", 8, rng, params=ModelParameters(electrode_rest="shared_pattern"))
    independent = BioTacArray("biotac_sp", 8, np.random.default_rng(3))
    el = SP.channel_slices["electrodes"]
    corr = [np.corrcoef(shared.rest_counts[i, el], pattern)[0, 1] for i in range(8)]
    corr_ind = [np.corrcoef(independent.rest_counts[i, el], pattern)[0, 1] for i in range(8)]
    assert min(corr) > 0.6 and np.mean(corr_ind) < 0.4
    with pytest.raises(FingersMarlError, match="no recording of it ships"):
        BioTacArray("biotac", 1, rng, params=ModelParameters(electrode_rest="shared_pattern"))
    quiet = BioTacArray("biotac_sp", 8, np.random.default_rng(3),
                        params=ModelParameters(electrode_noise_scale=0.5))
    at_rest = make_contact(np.zeros(8), SP.electrode_positions_m[0], (0.0, 0.0, -1.0))
    loud = np.stack([independent.step(at_rest) for _ in range(400)])[:, :, el].std(axis=0)
    soft = np.stack([quiet.step(at_rest) for _ in range(400)])[:, :, el].std(axis=0)
    assert 0.4 < np.median(soft / loud) < 0.6  # the same draws, half the noise


def test_simulated_sequences_come_as_a_real_recording_and_match_its_figures(real_like, tmp_path):
    config = SimToRealConfig(sequences_per_class=6, batch=12, duration_s=(1.0, 1.5))
    sim = simulate_sequences(config)
    assert len(sim) == 12 and sorted({int(t.labels[0]) for t in sim}) == [CONTACT, SLIP]
    el = SP.channel_slices["electrodes"]
    for t in sim:
        assert 93 <= t.n_frames <= 1.5 * 93 and t.meta.frame_rate_hz == 93.0
        assert not t.counts[:, :el.start].any() and not t.counts[:, el.stop:].any()
        assert np.allclose(t.baseline_counts, t.counts[:config.baseline_frames].mean(axis=0))
    import_recording(real_like[0], tmp_path / "r.h5", sensor="biotac_sp", rate_hz=93)
    with DatasetReader(tmp_path / "r.h5") as reader:
        real = electrode_statistics(list(reader.iter_trials()), "biotac_sp")
    factors = stat_factors(electrode_statistics(sim, "biotac_sp"), real)
    assert set(factors) == {"level_mean", "level_min", "level_max", "pattern_correlation", "frame_noise",
                            "max_change_stable", "max_change_slip"}
    slack = {k: v for k, v in factors.items() if not v <= 1.5}
    assert not slack, slack
    assert stat_factors({"a": 2.0}, {"a": 4.0}) == {"a": 2.0}


# ------------------------------------------------------------------------ command line and benchmark


def test_import_train_sim_to_real_and_evaluate_from_the_command_line(real_like, tmp_path, capsys):
    rec, rest = real_like
    assert main(["import", str(rec), "--sensor", "biotac_sp", "--rate-hz", "93", "--rest", str(rest),
                 "--data-dir", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["path"] == str(tmp_path / "real" / "rec.h5") and out["grounding"]["method"] == "rest_recording"
    assert main(["train", "--sim-to-real", "--rate-hz", "93", "--sequences", "4",
                 "--data-dir", str(tmp_path)]) == 0
    model = load_predictor(json.loads(capsys.readouterr().out)["biotac_sp"]["model"], sensor="biotac_sp")
    assert model.features.channels == ("electrodes",) and model.features.frame_rate_hz == 93.0
    assert main(["train", "--dataset", out["path"], "--train-objects", "bottle,box,can",
                 "--data-dir", str(tmp_path), "--out", str(tmp_path / "r.model")]) == 0
    assert json.loads(capsys.readouterr().out)["biotac_sp"]["objects"] == ["bottle", "box", "can"]


def test_import_refuses_to_overwrite_a_dataset_unless_told(real_like, tmp_path, capsys):
    rec, _ = real_like
    argv = ["import", str(rec), "--sensor", "biotac_sp", "--rate-hz", "93", "--data-dir", str(tmp_path)]
    assert main(argv) == 0
    written = tmp_path / "real" / "rec.h5"
    before = written.read_bytes()
    capsys.readouterr()
    assert main([*argv, "--rate-hz", "50"]) == 2
    err = capsys.readouterr().err
    assert "argument --data-dir" in err and str(written) in err and "--overwrite" in err
    assert written.read_bytes() == before  # untouched
    other = tmp_path / "other.h5"
    other.write_bytes(b"mine")
    assert main([*argv, "--out", str(other)]) == 2
    err = capsys.readouterr().err
    assert "argument --out" in err and str(other) in err and "--overwrite" in err
    assert other.read_bytes() == b"mine"
    assert main([*argv, "--rate-hz", "50", "--overwrite"]) == 0
    assert json.loads(capsys.readouterr().out)["frame_rate_hz"] == 50.0
    with DatasetReader(written) as reader:
        assert reader.frame_rate_hz == 50.0


@pytest.mark.parametrize("argv, expected", [
    (["import", "{rec}", "--sensor", "biotac_sp", "--rate-hz", "0"],
     "argument --rate-hz: '0' is not allowed"),
    (["import", "{rec}", "--sensor", "biotac_sp", "--rate-hz", "93", "--objects-column", "thing"],
     "--objects-column 'thing' is not a column"),
    (["train", "--rate-hz", "93"], "argument --rate-hz: only with --sim-to-real"),
    (["train", "--sim-to-real"], "argument --rate-hz: --sim-to-real needs"),
    (["train", "--sim-to-real", "--rate-hz", "93", "--channels", "skin"], "argument --channels: 'skin'"),
    (["evaluate-predictor", "--dataset", "{h5}", "--folds", "1"], "argument --folds: '1' is not allowed"),
    (["evaluate-predictor", "--dataset", "{h5}", "--folds", "99"], "argument --folds: folds=99"),
    (["evaluate-predictor", "--dataset", "{h5}", "--train-objects", "piano"], "argument --train-objects"),
])
def test_bad_flags_are_refused_by_name(real_like, tmp_path, capsys, argv, expected):
    import_recording(real_like[0], tmp_path / "r.h5", sensor="biotac_sp", rate_hz=93)
    argv = [a.format(rec=real_like[0], h5=tmp_path / "r.h5") for a in argv]
    assert main([*argv, "--data-dir", str(tmp_path)]) == 2
    assert expected in capsys.readouterr().err


def test_the_benchmark_prints_its_figures_on_a_real_like_file(real_like, tmp_path):
    done = subprocess.run([sys.executable, str(BENCHMARK), str(real_like[0]), "--sensor", "biotac_sp",
                           "--rate-hz", "93", "--folds", "2", "--sequences", "6", "--trees", "5"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    for key in ("sim_to_real_macro_f1", "real_heldout_macro_f1"):
        assert 0.0 <= result[key] <= 1.0
    assert set(result["stat_factors"]) >= {"frame_noise", "max_change_stable", "max_change_slip"}
    assert all(v >= 1.0 for v in result["stat_factors"].values())
    assert result["real_objects"] == len(SMALL.objects)


def _write_dos_sequence(path: Path, rng: np.random.Generator, frames: int) -> np.ndarray:
    """One sequence file in the public recording's layout (three sensors' electrodes a row);
    returns the middle finger's counts."""
    counts = rng.integers(1900, 3700, size=(frames, 72))
    path.parent.mkdir(parents=True, exist_ok=True)
    header = [f"{finger}_e{k}" for finger in ("ff", "mf", "th") for k in range(1, 25)]
    np.savetxt(path, counts, fmt="%d", delimiter=",", header=",".join(header), comments="")
    return counts[:, 24:48]


def test_the_public_recordings_layout_converts_to_an_import_file(tmp_path):
    rng = np.random.default_rng(3)
    stable = _write_dos_sequence(tmp_path / "csvs" / "t" / "bottle20.csv", rng, 12)
    slip = _write_dos_sequence(tmp_path / "csvs" / "cw" / "sponge254.csv", rng, 9)
    out = tmp_path / "dos.csv"
    done = subprocess.run([sys.executable, str(DOS_CONVERTER), str(tmp_path / "csvs"), str(out),
                           "--max-frames", "10"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    imported = import_recording(out, tmp_path / "dos.h5", sensor="biotac_sp", rate_hz=93.0)
    assert imported.objects == {"sponge": 1, "bottle": 1}
    assert imported.channels == ["electrodes"] and imported.label_kind == "per_sequence"
    with DatasetReader(tmp_path / "dos.h5") as reader:
        trials = {t.meta.trial_id: t for t in reader.iter_trials()}
    by_object = {t.meta.object_name: t for t in trials.values()}
    electrodes = SP.channel_slices["electrodes"]
    np.testing.assert_array_equal(by_object["bottle"].counts[:, electrodes], stable[:10])
    np.testing.assert_array_equal(by_object["sponge"].counts[:, electrodes], slip)
    assert set(by_object["bottle"].labels) == {CONTACT} and set(by_object["sponge"].labels) == {SLIP}


def test_the_public_recordings_converter_names_a_file_it_cannot_read(tmp_path):
    (tmp_path / "csvs" / "t").mkdir(parents=True)
    (tmp_path / "csvs" / "t" / "bottle1.csv").write_text("ff_e1,ff_e2\n1,2\n")
    argv = [sys.executable, str(DOS_CONVERTER), str(tmp_path / "csvs"), str(tmp_path / "o.csv")]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "bottle1.csv" in done.stderr and "'mf_e1'" in done.stderr


def test_a_sim_to_real_config_refuses_a_rate_the_model_cannot_make():
    with pytest.raises(FingersMarlError, match="frame_rate_hz=200 is not allowed for sensor 'biotac'"):
        SimToRealConfig(sensor="biotac", frame_rate_hz=200.0)
    assert replace(SimToRealConfig(), frame_rate_hz=50.0).frame_rate_hz == 50.0
