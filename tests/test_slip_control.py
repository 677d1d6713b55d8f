"""The paper's control law: the statistic l, the press along the estimated normal, sensor checks."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.agents.slip_control import ControlLaw, LawFinger, SlipPredictiveFinger
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.labels import CONTACT, NO_CONTACT, SLIP
from fingers_marl.spec.hands import get_hand_spec


@pytest.fixture(scope="module")
def biotac_predictor():
    rng = np.random.default_rng(2)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    return train_slip_predictor(trials, "biotac", classifier="random_forest",
                                classifier_params={"n_estimators": 10}, seed=0), trials


def test_l_rises_on_slip_falls_on_contact_and_holds_without_contact():
    law = ControlLaw(s_slip=1.0, s_noslip=0.25, l_min=-3.0, l_max=2.0)
    assert law.update(0.0, SLIP) == 1.0
    assert law.update(0.0, CONTACT) == -0.25
    assert law.update(0.5, NO_CONTACT) == 0.5
    assert law.update(1.5, SLIP) == 2.0 and law.update(-2.9, CONTACT) == -3.0  # clipped
    assert law.speed_mps(1.0) == pytest.approx(law.beta_mps * np.e)
    assert law.speed_mps(-3.0) < law.speed_mps(0.0) < law.speed_mps(1.0)  # never negative


def test_l_moves_at_the_same_rate_per_second_at_any_frame_rate():
    """Ten BioTac SP frames (1 kHz) of a label move l as far as one BioTac frame (100 Hz)."""
    law = ControlLaw()
    fast = law.for_frame_rate(1000.0)
    for label in (SLIP, CONTACT):
        l_fast = 0.0
        for _ in range(10):
            l_fast = fast.update(l_fast, label)
        assert l_fast == pytest.approx(law.update(0.0, label))
    assert law.for_frame_rate(law.frame_rate_hz) == law
    with pytest.raises(FingersMarlError, match="frame_rate_hz=0"):
        ControlLaw(frame_rate_hz=0)


def test_the_speed_kept_while_l_holds_is_the_laws_speed_at_every_frame():
    """l held (no contact, or at a bound) keeps the last speed instead of a new exp: it must be the
    speed the law gives at that l, frame by frame, through slips, contacts, holds and both bounds."""
    finger = LawFinger(get_hand_spec("wessling").finger("index"))
    finger.reset(np.zeros(finger.spec.frame_len))
    labels = [SLIP] * 40 + [NO_CONTACT] * 5 + [CONTACT] * 900 + [NO_CONTACT] * 5 + [SLIP, CONTACT] * 20
    finger.label = lambda *_: labels[len(seen)]  # scripted labels in the predictor's place
    seen = []
    for _ in labels:
        speed = finger.tip_speed_mps(finger._frame_counts, finger._grounded)
        seen.append(finger.l_value)
        assert speed == finger.law.speed_mps(finger.l_value)
    assert max(seen) == finger.law.l_max and min(seen) == finger.law.l_min


@pytest.mark.parametrize("lost_contact_is_slip", [True, False])
def test_a_lost_contact_presses_back_toward_the_object(lost_contact_is_slip):
    """No contact before the first contact holds l (a finger still closing); after it, a lost
    contact rises l as slip does, unless the law is the paper's form, where l holds."""
    law = ControlLaw(lost_contact_is_slip=lost_contact_is_slip)
    finger = LawFinger(get_hand_spec("allegro").finger("index"), law)
    finger.reset(np.zeros(finger.spec.frame_len))
    labels = [NO_CONTACT] * 3 + [CONTACT] * 10 + [NO_CONTACT] * 3
    finger.label = lambda *_: labels[len(seen)]
    seen = []
    for _ in labels:
        finger.tip_speed_mps(finger._frame_counts, finger._grounded)
        seen.append(finger.l_value)
    assert seen[:3] == [0.0] * 3  # untouched: held
    assert seen[12] == law.l_min  # ten contact frames take l to its floor
    rising = [min(law.l_min + k * law.s_slip, law.l_max) for k in (1, 2, 3)]
    expected = rising if lost_contact_is_slip else [law.l_min] * 3
    assert seen[13:] == pytest.approx(expected)
    assert finger.last_label == NO_CONTACT  # the label itself is kept: the release sees no contact


def test_the_finger_presses_along_its_pad_and_harder_after_predicted_slip(biotac_predictor):
    predictor, trials = biotac_predictor
    finger = get_hand_spec("allegro").finger("index")
    controller = SlipPredictiveFinger(finger, predictor, backend="sklearn")
    trial = trials[0]
    controller.reset(trial.baseline_counts)
    q = np.array([0.0, 0.5, 0.5, 0.5])
    lay = controller.layout
    speeds, labels = [], []
    for frame in trial.counts:
        qdot = controller.act(lay.compose(frame, q, np.zeros(4)))
        linear, rotation = controller.kinematics.jacobian(q)
        tip_velocity = rotation.T @ (linear @ qdot)
        q = q + qdot * controller.frame_period_s  # the joints follow (a finger its servos keep up with)
        speeds.append(np.linalg.norm(tip_velocity))
        labels.append(controller.last_label)
        assert tip_velocity[2] <= 1e-9  # toward the pad side: the law only presses
    speeds, labels = np.array(speeds), np.array(labels)
    assert (labels == SLIP).any() and (labels == CONTACT).any()
    after_slip = speeds[1:][labels[:-1] == SLIP]
    after_contact = speeds[1:][labels[:-1] == CONTACT]
    assert np.median(after_slip) > np.median(after_contact)


def test_a_predictor_for_another_sensor_is_refused(biotac_predictor):
    predictor, _ = biotac_predictor
    with pytest.raises(FingersMarlError, match="biotac_sp"):
        SlipPredictiveFinger(get_hand_spec("wessling").finger("index"), predictor)


def test_acting_before_reset_is_refused(biotac_predictor):
    predictor, trials = biotac_predictor
    controller = SlipPredictiveFinger(get_hand_spec("allegro").finger("index"), predictor, backend="sklearn")
    with pytest.raises(FingersMarlError, match="reset"):
        controller.act(controller.layout.compose(trials[0].counts[0], np.zeros(4), np.zeros(4)))


def test_the_fast_backend_names_the_path_it_resolved_to(biotac_predictor):
    predictor, trials = biotac_predictor
    controller = SlipPredictiveFinger(get_hand_spec("allegro").finger("index"), predictor)
    assert controller.backend == "fast" and controller.backend_in_use is None
    controller.reset(trials[0].counts[0])
    assert controller.backend_in_use == "forest"  # a random forest is walked in compiled code
