"""Stabilisation trials: figures per trial, the slip controller on every finger, a trial to look at."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.stabilize import TrialSpec, TrialTrace, run_trial


@pytest.fixture(scope="module")
def predictors():
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    return {"biotac": train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 10})}


def test_a_held_pin_succeeds_with_a_margin_above_one():
    row = run_trial(TrialSpec("pin", "allegro", 1, "box", "none", seed=0, controller="hold", seconds=0.6,
                              settle_window_s=0.2))
    assert row["success"] and row["steps"] == 60
    assert row["safety_margin"][0] > 1.0
    json.dumps(row)  # a results line


def test_a_disturbed_trial_reports_its_schedule_and_per_finger_figures():
    """A push on the compliant cup: the event the human hand drew is in the row with the force's
    settling and overshoot, beside each finger's slip distance, reaction latencies and indentation."""
    row = run_trial(TrialSpec("pin", "allegro", 1, "cup", "push", seed=0, controller="hold", seconds=1.0,
                              settle_window_s=0.2))
    (event,) = row["disturbances"]
    assert 0 < event["start_s"] < event["end_s"] and len(event["force_n"]) == 3
    assert set(event) >= {"settling_s", "overshoot"}
    assert len(row["slip_distance_mm"]) == len(row["reaction_latency_ms"]) == 1
    assert row["slip_distance_mm"][0] >= 0
    assert 0 < row["indentation_mm"][0] < 50  # force / 300 N/m: a few millimetres
    json.dumps(row)


def test_the_slip_controller_drives_every_finger_and_only_presses(predictors):
    trace = TrialTrace()
    row = run_trial(TrialSpec("grip", "allegro", 3, "ball", "none", seed=1, seconds=0.6, settle_window_s=0.2),
                    predictors, trace=trace)
    assert row["fingers"] == ["thumb_0", "index_1", "middle_2"]
    forces = np.array(trace.normal_force_n)
    assert forces.shape == (row["steps"], 3)
    # the law never pulls back: forces move between fingers as the object shifts, their sum does not fall
    assert forces[-1].sum() >= 0.95 * forces[0].sum()
    # each finger's force over the whole episode and over the settle window, the trace's own
    window = round(0.2 / (0.6 / row["steps"]))
    assert np.allclose(row["mean_normal_force_n"], forces.mean(axis=0), atol=1e-4)
    assert np.allclose(row["settled_normal_force_n"], forces[-window:].mean(axis=0), atol=1e-4)


def test_the_joint_hold_traces_its_human_finger_and_a_lone_grip_does_not():
    trace = TrialTrace()
    row = run_trial(TrialSpec("joint_hold", "pa10", 1, "box", "none", seed=0, controller="hold", seconds=0.3,
                              settle_window_s=0.1), trace=trace)
    assert len(trace.human_force_n) == row["steps"] and max(trace.human_force_n) > 0  # it presses too
    lone = TrialTrace()
    run_trial(TrialSpec("pin", "allegro", 1, "box", "none", seed=0, controller="hold", seconds=0.2,
                        settle_window_s=0.1), trace=lone)
    assert lone.human_force_n == []


def test_slip_control_without_a_predictor_says_what_to_run():
    with pytest.raises(FingersMarlError, match="fingers-marl train"):
        run_trial(TrialSpec("pin", "allegro", 1, "box", "none", seed=0, seconds=0.3, settle_window_s=0.1))


def test_a_recorded_trial_has_its_traces_and_a_real_time_video(tmp_path):
    from PIL import Image

    from fingers_marl.evaluation.trial_media import VIDEO_FPS, record_trial

    spec = TrialSpec("pin", "allegro", 1, "box", "push", seed=0, controller="hold", seconds=0.4,
                     settle_window_s=0.1)
    row = record_trial(spec, tmp_path, progress=True)  # the bar reads the trace's times as they come
    assert row["success"] and json.loads((tmp_path / "trial.json").read_text())["key"] == spec.key
    assert Image.open(row["traces"]).size[0] > 0
    video = Image.open(row["video"])
    assert video.n_frames == round(spec.seconds * VIDEO_FPS) and video.info["duration"] == 1000 / VIDEO_FPS
    assert video.size == (320, 240)
    with pytest.raises(FingersMarlError, match="video_fps=0 is not allowed"):
        TrialTrace(video_fps=0)


@pytest.mark.parametrize(("changes", "message"), [
    ({"seconds": float("inf")}, "seconds=inf is not allowed"),
    ({"seconds": float("nan")}, "seconds=nan is not allowed"),
    ({"human": "stampede"}, "human='stampede' is not allowed"),
    ({"controller": "telepathy"}, "controller='telepathy' is not allowed"),
])
def test_a_trial_spec_refuses_what_no_trial_can_run(changes, message):
    """Before any scene is built: an endless episode, an unknown disturbance or controller."""
    fields = {"task": "pin", "hand": "allegro", "n_fingers": 1, "object_name": "box", "human": "none",
              "seed": 0, "controller": "hold"} | changes
    with pytest.raises(FingersMarlError, match=message):
        TrialSpec(**fields)
