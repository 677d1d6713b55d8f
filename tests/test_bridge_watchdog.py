"""The hand-side watchdog: a finger without a fresh, valid command holds still, and says why."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.slip_control import ControlLaw
from fingers_marl.agents.tip_control import TipSpeedFinger
from fingers_marl.bridge import GuardedHand, SimHandDriver, Watchdog
from fingers_marl.bridge.watchdog import (
    CLIENT_LOST,
    INVALID,
    NO_COMMAND,
    SENSOR_SILENT,
    SENSOR_STUCK,
    STALE,
    STUCK_CHANNEL_FRAMES,
    STUCK_CHANNEL_RULE,
)
from fingers_marl.contact import ContactState
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import BioTacArray, get_sensor_spec
from fingers_marl.sensors.scripted import load_ramp, press
from fingers_marl.spec.hands import get_hand_spec
from fingers_marl.spec.sensors import load_real_rest_frames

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


# --------------------------------------------------------------------------------- a stuck channel


def longest_unchanged(frames: np.ndarray) -> int:
    """The most frames in a row in which any one column kept its value."""
    longest = 0
    run = np.zeros(frames.shape[1], dtype=int)
    for same in frames[1:] == frames[:-1]:
        run = np.where(same, run + 1, 0)
        longest = max(longest, int(run.max()))
    return longest


def model_frames(sensor: str, seed: int, contacts) -> np.ndarray:
    """The sensor model's frames, one sensor, on the given contact states (one a millisecond)."""
    array = BioTacArray(get_sensor_spec(sensor), 1, np.random.default_rng(seed))
    frames = [array.step(c, 1e-3) for c in contacts]
    return np.array([f[0] for f in frames if f is not None])


def watched(sensor: str, frames: np.ndarray) -> np.ndarray:
    spec = get_sensor_spec(sensor)
    return np.concatenate([frames[:, spec.channel_slices[c]] for c in STUCK_CHANNEL_RULE.channels], axis=1)


def test_the_stuck_channel_rule_is_what_the_shipped_recording_and_the_sensor_model_show():
    rule = STUCK_CHANNEL_RULE
    assert STUCK_CHANNEL_FRAMES == 21 and rule.repeat_probability ** STUCK_CHANNEL_FRAMES < 1e-9
    real = load_real_rest_frames()
    for s in range(real["electrodes"].shape[1]):
        electrodes, pac = real["electrodes"][:, s], real["pac0"][:, s:s + 1]
        assert (electrodes[1:] == electrodes[:-1]).mean() <= rule.repeat_probability
        assert longest_unchanged(electrodes) == [5, 8, 6][s] and longest_unchanged(pac) <= 2
    assert longest_unchanged(real["pdc"]) == 864  # why Pdc is not watched
    for sensor in ("biotac", "biotac_sp"):
        rest = watched(sensor, model_frames(sensor, 0, [ContactState.empty(1)] * 20000))
        assert (rest[1:] == rest[:-1]).mean() <= rule.repeat_probability
        assert longest_unchanged(rest) < STUCK_CHANNEL_FRAMES


def feed(w: Watchdog, frames: np.ndarray, finger: str = "index", stuck_from: int | None = None,
         channel: int = 0) -> list:
    """Each frame to ``w`` as ``finger``'s, a command every tick; from ``stuck_from`` on ``channel``
    keeps the value it had then. Returns ``finger``'s holding reason at every tick."""
    holding = []
    for tick, frame in enumerate(frames):
        frame = frame.copy()
        if stuck_from is not None and tick >= stuck_from:
            frame[channel] = frames[stuck_from][channel]
        w.sensor_frame(finger, frame)
        w.submit(finger, MOVE, tick)
        w.commands(tick)
        holding.append(w.holding[finger])
    return holding


def test_one_stuck_electrode_holds_its_finger_and_it_resumes_when_the_channel_moves():
    spec = get_sensor_spec("biotac")
    frames = model_frames("biotac", 1, press(spec, 1, 2.0, 1.0))
    e7 = spec.channel_names.index("e7")
    w = Watchdog({"index": 2, "thumb": 2}, LIMITS, sensor="biotac")
    stuck_from, moves_at = 20, 20 + STUCK_CHANNEL_FRAMES + 10
    holding = feed(w, frames[:moves_at], stuck_from=stuck_from, channel=e7)
    trips = stuck_from + STUCK_CHANNEL_FRAMES
    assert holding[:trips] == [None] * trips and set(holding[trips:]) == {SENSOR_STUCK}
    (event,) = w.events
    assert (event.tick, event.finger, event.action, event.reason) == (trips, "index", "hold", SENSOR_STUCK)
    assert event.detail == f"channel e7 (frame index {e7}) unchanged for {STUCK_CHANNEL_FRAMES} new frames"
    assert "e7" in w.submit("index", MOVE, moves_at)  # refused while it is stuck
    assert w.holding["thumb"] == NO_COMMAND  # the other finger is not touched by it
    w.sensor_frame("index", frames[moves_at])  # e7 moves again
    assert w.submit("index", MOVE, moves_at) is None
    assert np.array_equal(w.commands(moves_at)["index"], MOVE)
    assert (w.events[-1].action, w.events[-1].reason) == ("resume", SENSOR_STUCK)


def test_a_frozen_frame_is_a_silent_sensor_not_a_stuck_channel():
    frames = model_frames("biotac", 2, [ContactState.empty(1)] * 500)
    w = Watchdog({"index": 2}, {"index": LIMITS["index"]}, sensor="biotac")
    holding = feed(w, np.concatenate([frames[:10], np.repeat(frames[10:11], 40, axis=0)]))
    silent_from = 10 + w.deadline_frames  # frame 10 is the last new one
    assert holding[:silent_from] == [None] * silent_from and set(holding[silent_from:]) == {SENSOR_SILENT}
    assert [e.reason for e in w.events] == [SENSOR_SILENT]


@pytest.mark.parametrize("sensor", ["biotac", "biotac_sp"])
def test_ordinary_noise_never_trips_the_stuck_channel_check(sensor):
    spec = get_sensor_spec(sensor)
    runs = [[ContactState.empty(1)] * 20000, press(spec, 1, 3.0, 10.0), load_ramp(spec, 1, 2.0, 5.0)]
    for seed, contacts in enumerate(runs):
        w = Watchdog({"index": 2}, {"index": LIMITS["index"]}, sensor=sensor)
        assert set(feed(w, model_frames(sensor, seed, contacts))) == {None}, (seed, w.events)


def test_the_real_recordings_noise_never_trips_it():
    """The shipped recording's live sensors as BioTac SP frames: its electrodes, and its two Pac
    samples a frame in the frame's Pac slots in turn (it has no more)."""
    real, spec = load_real_rest_frames(), get_sensor_spec("biotac_sp")
    sl = spec.channel_slices
    for s in range(real["electrodes"].shape[1]):
        frames = np.zeros((real["electrodes"].shape[0], spec.frame_len), dtype=int)
        frames[:, sl["electrodes"]] = real["electrodes"][:, s]
        pac = np.stack([real["pac0"][:, s], real["pac1"][:, s]], axis=1)
        frames[:, sl["pac"]] = pac[:, np.arange(sl["pac"].stop - sl["pac"].start) % 2]
        for name in ("pdc", "tdc", "tac"):
            frames[:, sl[name]] = real[name][:, s:s + 1]
        w = Watchdog({"index": 2}, {"index": LIMITS["index"]}, sensor="biotac_sp")
        assert set(feed(w, frames)) == {None}, w.events


def test_a_stuck_electrode_on_the_simulated_hand_holds_that_finger_the_others_go_on():
    driver = SimHandDriver(task="grip", hand="allegro", fingers=3, object="ball")
    driver.set_sensor_fault("index", "stick", "e7")
    hand = GuardedHand(driver)
    hand.start(seed=0)
    for _ in range(STUCK_CHANNEL_FRAMES + 3):
        for finger in driver.info.fingers:
            hand.submit(finger, np.zeros(4))
        hand.tick()
    driver.close()
    assert hand.watchdog.holding == {"thumb": None, "index": SENSOR_STUCK, "middle": None}
    assert [(e.finger, e.reason) for e in hand.events] == [("index", SENSOR_STUCK)]
    assert "channel e7" in hand.events[0].detail


def test_a_held_grip_never_trips_it():
    driver = SimHandDriver(task="grip", hand="allegro", fingers=3, object="ball")
    hand = GuardedHand(driver)
    hand.start(seed=3)
    for _ in range(200):  # 2 s of frames
        for finger in driver.info.fingers:
            hand.submit(finger, np.zeros(4))
        hand.tick()
    driver.close()
    assert hand.events == [] and set(hand.watchdog.holding.values()) == {None}


def test_a_stuck_frame_count_must_be_a_count():
    with pytest.raises(FingersMarlError, match="stuck_frames=0 is not allowed"):
        Watchdog({"index": 2}, {"index": LIMITS["index"]}, sensor="biotac", stuck_frames=0)
