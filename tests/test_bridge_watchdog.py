"""The hand-side watchdog: a finger without a fresh, valid command holds still, and says why."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.slip_control import ControlLaw
from fingers_marl.agents.tip_control import TipSpeedFinger
from fingers_marl.bridge import GuardedHand, SimHandDriver, Watchdog
from fingers_marl.bridge.watchdog import CLIENT_LOST, INVALID, NO_COMMAND, SENSOR_SILENT, STALE
from fingers_marl.errors import FingersMarlError
from fingers_marl.spec.hands import get_hand_spec

LIMITS = {"index": np.array([1.0, 1.0]), "thumb": np.array([1.0, 1.0])}
MOVE = np.array([0.5, -0.5])
#: half a second of Allegro frames (100 Hz): the stall of the issue's 1.18 N -> 4.18 N press
STALL_FRAMES = 50


def watchdog(deadline_frames=3):
    return Watchdog({"index": 2, "thumb": 2}, LIMITS, deadline_frames)


def test_a_fresh_valid_command_runs_and_goes_stale_after_the_deadline():
    w = watchdog()
    assert w.holding == {"index": NO_COMMAND, "thumb": NO_COMMAND}
    assert w.submit("index", MOVE, tick=0) is None
    for tick in range(3):
        assert np.array_equal(w.commands(tick)["index"], MOVE) and not w.commands(tick)["thumb"].any()
    assert not w.commands(3)["index"].any() and w.holding["index"] == STALE
    assert [(e.tick, e.finger, e.action, e.reason) for e in w.events] == [(3, "index", "hold", STALE)]
    assert not w.commands(4)["index"].any()  # still holding: the old command does not come back
    w.submit("index", MOVE, tick=4)
    assert np.array_equal(w.commands(4)["index"], MOVE) and w.holding["index"] is None
    assert (w.events[-1].action, w.events[-1].reason) == ("resume", STALE)


@pytest.mark.parametrize(("command", "problem"), [
    ([0.0, float("nan")], "not 2 finite"), ([0.1, 0.2, 0.3], "not 2 finite"), ([0.0, 1.5], "exceeds"),
])
def test_a_nan_wrong_or_out_of_range_command_holds_the_finger_until_a_valid_one(command, problem):
    w = watchdog()
    w.submit("index", MOVE, tick=0)
    assert problem in w.submit("index", command, tick=1)
    assert not w.commands(1)["index"].any()
    assert (w.holding["index"], w.events[-1].reason) == (INVALID, INVALID) and problem in w.events[-1].detail
    w.submit("index", MOVE, tick=2)
    assert np.array_equal(w.commands(2)["index"], MOVE)


def test_a_lost_client_and_a_silent_sensor_hold_the_finger():
    w = watchdog()
    w.submit("index", MOVE, 0)
    w.submit("thumb", MOVE, 0)
    w.release(["thumb"], 1, CLIENT_LOST)
    for tick in range(1, 4):
        w.sensor_delivered("index", False)
        out = w.commands(tick)
        assert not out["thumb"].any()
        w.submit("index", MOVE, tick)
    assert not out["index"].any() and w.holding == {"index": SENSOR_SILENT, "thumb": CLIENT_LOST}
    w.sensor_delivered("index", True)
    assert not w.commands(4)["index"].any()  # the command given while silent does not count
    w.submit("index", MOVE, 4)
    assert np.array_equal(w.commands(4)["index"], MOVE)


def test_a_deadline_must_be_a_count_of_ticks():
    with pytest.raises(FingersMarlError, match="deadline_frames=0 is not allowed"):
        watchdog(0)


class Press(TipSpeedFinger):
    """Presses along its contact normal at the law's top speed, whatever it reads."""

    def __init__(self, finger):
        law = ControlLaw()
        super().__init__(finger, damping_m=law.damping_m, contact_pdc_counts=law.contact_pdc_counts)
        self.speed = law.speed_mps(law.l_max)

    def tip_speed_mps(self, frame_counts, grounded_counts):
        return self.speed


def stalled_press(deadline_frames, zeros_from=None):
    """One press command, then half a second with no other (or, from tick ``zeros_from``, explicit zero
    commands): the finger's normal force before and after, and the watchdog's events."""
    driver = SimHandDriver(task="pin", hand="allegro", fingers=1, object="box")
    hand = GuardedHand(driver, deadline_frames)
    r = hand.start(seed=0)["index"]
    agent = Press(get_hand_spec("allegro").finger("index"))
    agent.reset(driver.baseline_counts()["index"])
    before = driver.ground_truth()["index"]["normal_force_n"]
    command = agent.act(driver.info.layout("index").compose(r.frame_counts, r.joint_positions_rad,
                                                            r.joint_velocities_rad_s))
    assert hand.submit("index", command) is None and np.abs(command).max() > 0
    for tick in range(STALL_FRAMES):
        if zeros_from is not None and tick >= zeros_from:
            hand.submit("index", np.zeros_like(command))
        hand.tick()
    after = driver.ground_truth()["index"]["normal_force_n"]
    driver.close()
    return before, after, hand.events


def test_a_stalled_client_no_longer_raises_its_fingers_force():
    before, unguarded, _ = stalled_press(deadline_frames=STALL_FRAMES + 1)  # the old hand: the press runs on
    same_before, guarded, events = stalled_press(deadline_frames=5)
    _, stopped, _ = stalled_press(deadline_frames=STALL_FRAMES + 1, zeros_from=5)  # a client that stops
    assert before == same_before
    assert guarded == stopped  # held exactly still from the deadline on, as if told to
    assert unguarded - before > 2 * (guarded - before)  # the press ran on without the watchdog
    assert [(e.tick, e.action, e.reason) for e in events] == [(5, "hold", STALE)]
