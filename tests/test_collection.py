"""The paper's data collection protocol: trials on disk, pressure reached, labels, resume after a crash."""

from __future__ import annotations

import numpy as np
import pytest

import fingers_marl.evaluation.collection as collection
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.collection import CollectionProtocol, collect, run_trial, trial_plans
from fingers_marl.evaluation.datasets import DatasetReader
from fingers_marl.evaluation.labels import CONTACT, NO_CONTACT, SLIP

TINY = CollectionProtocol(pressures_counts=(50.0,), trials_per_pressure=2, objects=("ball",), test_objects=(),
                          survey_s=0.8, rest_s=0.1)


@pytest.fixture(scope="module")
def allegro_trials():
    plan = trial_plans("allegro", TINY, seed=3)[0]
    return plan, list(run_trial(plan, TINY))


def test_a_trial_records_three_fingers_with_every_label(allegro_trials):
    plan, trials = allegro_trials
    assert [t.meta.finger for t in trials] == ["thumb", "index", "middle"]
    labels = np.concatenate([t.labels for t in trials])
    assert {NO_CONTACT, CONTACT, SLIP} <= set(np.unique(labels).tolist())
    for trial in trials:
        assert trial.meta.p_target_counts == plan.pressure_counts
        assert trial.counts.dtype == np.int16 and trial.counts.shape[0] == trial.labels.shape[0]


def test_the_pid_brings_every_finger_to_the_target_pressure(allegro_trials):
    plan, trials = allegro_trials
    window = round(TINY.settle_s / 0.01)  # BioTac frames are 10 ms
    for trial in trials:
        grounded_pdc = trial.counts[:, 0] - trial.baseline_counts[0]
        near = np.abs(grounded_pdc - plan.pressure_counts) < TINY.pressure_tolerance_counts
        runs = np.convolve(near.astype(int), np.ones(window, dtype=int), mode="valid")
        assert runs.max() == window, f"{trial.meta.finger} never held P* for {TINY.settle_s} s"


def test_true_slip_is_recorded_beside_the_automatic_labels(allegro_trials):
    _, trials = allegro_trials
    truth = np.concatenate([t.true_slip for t in trials])
    labels = np.concatenate([t.labels for t in trials])
    assert truth.any()
    # an automatic SLIP is nearly always a true slip (the fingertip moves over the fixed object)
    assert np.mean(truth[labels == SLIP]) > 0.9


def test_same_seed_same_counts():
    protocol = CollectionProtocol(pressures_counts=(20.0,), trials_per_pressure=1, objects=("box",),
                                  test_objects=(), survey_s=0.2, rest_s=0.05)
    plan = trial_plans("allegro", protocol, seed=11)[0]
    first = [t.counts for t in run_trial(plan, protocol)]
    second = [t.counts for t in run_trial(plan, protocol)]
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_interrupted_run_keeps_finished_trials_and_resumes(tmp_path, monkeypatch):
    path = tmp_path / "allegro.h5"
    protocol = CollectionProtocol(pressures_counts=(20.0, 50.0), trials_per_pressure=1, objects=("box",),
                                  test_objects=(), survey_s=0.2, rest_s=0.05)
    real_run_trial = collection.run_trial
    calls = []

    def crash_on_second(plan, protocol):
        calls.append(plan.trial_id)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_run_trial(plan, protocol)

    monkeypatch.setattr(collection, "run_trial", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        collect("allegro", path, protocol=protocol, seed=0, progress=False)
    with DatasetReader(path) as reader:
        assert len(reader) == 3  # the first trial's three fingers
    monkeypatch.setattr(collection, "run_trial", real_run_trial)
    collect("allegro", path, protocol=protocol, seed=0, progress=False)
    with DatasetReader(path) as reader:
        ids = sorted(reader.meta(n).trial_id for n in reader.trial_names())
    assert len(ids) == 6 and len(set(ids)) == 6


def test_the_paper_protocol_has_18_training_trials_and_test_objects_apart():
    protocol = CollectionProtocol()
    plans = trial_plans("wessling", protocol, seed=0)
    training = [plan for plan in plans if plan.object_name in ("ball", "box")]
    assert len(training) == 18 and 3 * len(training) == 54  # three fingers per trial
    assert {plan.object_name for plan in plans} == {"ball", "box", "can", "cup"}
    assert len({plan.seed for plan in plans}) == len(plans)


def test_bad_protocol_values_are_refused():
    with pytest.raises(FingersMarlError, match="trials_per_pressure=0"):
        CollectionProtocol(trials_per_pressure=0)
    with pytest.raises(FingersMarlError, match="object='mug'"):
        CollectionProtocol(objects=("mug",))
    with pytest.raises(FingersMarlError, match="pa10"):
        collect("pa10", "unused.h5")


def test_survey_speeds_and_pid_motion_lie_clear_of_the_slip_label_threshold():
    """A moving survey segment is a slip segment by label, a PID correction is not: the default
    speeds sit on either side of the automatic label's 0.05 mm per 10 ms (5 mm/s)."""
    from fingers_marl.evaluation.labels import REFERENCE_FRAME_PERIOD_S, LabelConfig

    threshold_mps = LabelConfig().slip_displacement_m / REFERENCE_FRAME_PERIOD_S
    protocol = CollectionProtocol()
    assert protocol.survey_speed_mps[0] > 1.5 * threshold_mps
    assert protocol.pid_max_speed_mps < threshold_mps
    assert protocol.approach_speed_mps < threshold_mps


def test_the_pressure_pid_does_not_wind_up_while_saturated():
    """After a long saturated push the PID retracts as soon as the pressure overshoots."""
    pid = collection._PressurePid(CollectionProtocol(), 1, 0.01)
    for _ in range(200):
        assert pid.update(np.array([1000.0]))[0] == pytest.approx(CollectionProtocol().pid_max_speed_mps)
    assert pid.update(np.array([-10.0]))[0] < 0.0


def test_surveying_fingers_stay_on_the_surface(allegro_trials):
    """Moving survey frames are frames in contact: the motion follows the surface near the pressed
    point instead of leaving it (the lift-off at the end excluded)."""
    _, trials = allegro_trials
    moving_in_contact, moving = 0, 0
    lift_frames = round(TINY.lift_s / 0.01)
    for trial in trials:
        step_m = np.linalg.norm(np.diff(trial.fingertip_pos_m, axis=0), axis=1)
        fast = step_m > 0.05e-3  # the slip label's 0.05 mm per 10 ms frame
        fast[-lift_frames:] = False
        moving += int(fast.sum())
        moving_in_contact += int(np.sum(fast & (trial.labels[1:] != NO_CONTACT)))
    assert moving > 0
    assert moving_in_contact / moving >= 0.8, f"{moving_in_contact} of {moving} moving frames in contact"


def test_fingers_the_grasp_puts_on_the_object_back_off_before_the_baseline():
    """The Allegro can grasp starts with tips on the can: the rest frames must still touch nothing,
    or the baseline hides the press and the labels lose the contact."""
    protocol = CollectionProtocol(pressures_counts=(50.0,), trials_per_pressure=1, objects=("can",),
                                  test_objects=(), survey_s=0.2, rest_s=0.1)
    plan = trial_plans("allegro", protocol, seed=0)[0]
    rest_frames = round(protocol.rest_s / 0.01)
    for trial in run_trial(plan, protocol):
        assert np.all(trial.labels[:rest_frames] == NO_CONTACT), trial.meta.finger
        grounded_pdc = trial.counts[:, 0] - trial.baseline_counts[0]
        reached = plan.pressure_counts - protocol.pressure_tolerance_counts
        assert grounded_pdc.max() > reached, trial.meta.finger


def test_survey_slides_are_slips_by_label(allegro_trials):
    """A finger the survey slides moves its fingertip past the label's threshold: segment
    directions are ones the finger can follow (drawn anywhere in the tangent plane, 15 % of this
    trial's truly sliding frames crept below the threshold and were labelled contact)."""
    _, trials = allegro_trials
    sliding = np.concatenate([t.true_slip == 1 for t in trials])
    labels = np.concatenate([t.labels for t in trials])
    assert sliding.sum() > 100
    assert np.mean(labels[sliding] == SLIP) >= 0.9
