"""The env's public sensor faults (issue 18): one finger's sensor drops frames or sticks a channel,
until the next reset; the other fingers' frames are untouched."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import FingersEnv

GRIP = {"task": "grip", "hand": "allegro", "fingers": 3, "object": "ball"}
STEPS = 12


def _frames(env, steps=STEPS):
    """Each finger agent's frames over ``steps`` steps of zero commands, and the delivered flags."""
    zero = {a: np.zeros(env.action_space(a).shape) for a in env.finger_agents}
    frames, delivered = [], []
    for _ in range(steps):
        observations, *_ = env.step(zero)
        frames.append(np.stack([env.layout.frame_counts(observations[a]) for a in env.finger_agents]))
        delivered.append(env.sensor_delivered)
    return np.array(frames), np.array(delivered)


@pytest.fixture(scope="module")
def clean():
    env = FingersEnv(**GRIP)
    env.reset(seed=0)
    frames, delivered = _frames(env)
    env.close()
    return frames, delivered


def test_a_stuck_electrode_holds_its_value_and_nothing_else_changes(clean):
    env = FingersEnv(**GRIP)
    env.reset(seed=0)
    channel = env.sensor_spec.channel_names.index("e7")
    env.inject_sensor_fault("index", "stick", "e7")
    frames, delivered = _frames(env)
    index = env.fingers.index("index")
    assert (frames[:, index, channel] == frames[0, index, channel]).all()
    assert not (clean[0][:, index, channel] == clean[0][0, index, channel]).all()  # it moves unstuck
    others = np.ones(frames.shape[2], dtype=bool)
    others[channel] = False
    assert np.array_equal(frames[:, index][:, others], clean[0][:, index][:, others])
    assert np.array_equal(np.delete(frames, index, axis=1), np.delete(clean[0], index, axis=1))
    assert delivered.all()
    env.reset(seed=0)  # a reset makes new sensors: the fault is gone
    again, _ = _frames(env)
    assert np.array_equal(again, clean[0])
    env.close()


def test_dropped_frames_repeat_the_last_one_and_are_not_delivered(clean):
    env = FingersEnv(**GRIP)
    env.reset(seed=0)
    env.inject_sensor_fault("middle", "drop", 1.0)
    frames, delivered = _frames(env)
    middle = env.fingers.index("middle")
    assert not delivered[:, middle].any() and delivered[:, [i for i in range(3) if i != middle]].all()
    assert (frames[:, middle] == frames[0, middle]).all()
    env.close()


def test_a_frozen_sensor_repeats_its_whole_frame():
    env = FingersEnv(**GRIP)
    env.reset(seed=0)
    env.inject_sensor_fault("thumb", "stick", "all")
    frames, _ = _frames(env, 4)
    thumb = env.fingers.index("thumb")
    assert (frames[:, thumb] == frames[0, thumb]).all()
    env.close()


@pytest.mark.parametrize(("finger", "fault", "value", "message"), [
    ("pinky", "drop", 0.5, "finger='pinky'"),
    ("index", "melt", 0.5, "fault='melt'"),
    ("index", "drop", 1.5, "value=1.5 is not allowed for fault 'drop'"),
    ("index", "drop", "often", "value='often' is not allowed for fault 'drop'"),
    ("index", "stick", "e20", "value='e20' is not allowed for fault 'stick'"),  # the BioTac has 19
    ("index", "stick", 44, "channel index 0..43"),
])
def test_bad_faults_are_refused_by_name(finger, fault, value, message):
    env = FingersEnv(**GRIP)
    with pytest.raises(FingersMarlError, match="before reset"):
        env.inject_sensor_fault("index", "drop", 0.5)
    with pytest.raises(FingersMarlError, match=message):
        env.check_sensor_fault(finger, fault, value)
