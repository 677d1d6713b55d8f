"""The controllers beside the paper's law: release, pressure, oracle, centralised; every name in a trial."""

from __future__ import annotations

import numpy as np
import pytest

from fingers_marl.agents.baselines import CONTROLLERS, GROUND_TRUTH_CONTROLLERS
from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.agents.pressure import PID, PIDGains, PressureFinger, PressureParameters
from fingers_marl.agents.slip_control import ControlLaw, OracleFinger, ReleaseFinger, ReleaseParameters
from fingers_marl.agents.tip_control import MAX_SERVO_LEAD_RAD, NOISE_COMMAND_RAD_S
from fingers_marl.bridge import HandInfo, check_bridge_controller, finger_agents
from fingers_marl.cli import main
from fingers_marl.constants import CONTACT, CONTACT_THRESHOLD_COUNTS, SLIP
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.evaluation.stabilize import TrialSpec, TrialTrace, run_trial
from fingers_marl.spec.hands import get_hand_spec

#: a synthetic plant for the loops: grounded Pdc rises G counts per metre the tip presses in
#: (75 counts/N at light contact on a 1e4 N/m tip, agents.pressure)
PLANT_COUNTS_PER_M = 7.5e5
INDEX = get_hand_spec("allegro").finger("index")
Q = np.array([0.0, 0.5, 0.5, 0.5])  # a bent Allegro index finger


@pytest.fixture(scope="module")
def predictors():
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    return {"biotac": train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 10})}


def _frame(finger, baseline: np.ndarray, grounded_pdc: float, q: np.ndarray = Q) -> np.ndarray:
    """An observation whose grounded Pdc is ``grounded_pdc`` (no electrode drop: the pad normal)."""
    frame = baseline.copy()
    frame[finger.spec.channel_slices["pdc"].start] += grounded_pdc
    return finger.layout.compose(frame, q, np.zeros(len(q)))


def _pressing_speed(finger, qdot: np.ndarray) -> float:
    """The tip's speed along its pad normal (0, 0, -1) from joint velocities: > 0 presses."""
    linear, rotation = finger.kinematics.jacobian(getattr(finger, "test_q", Q))
    return -float((rotation.T @ (linear @ qdot))[2])


def _run_plant(finger, baseline: np.ndarray, pdc: float, seconds: float, labels=None) -> list[float]:
    """The finger on the synthetic plant for ``seconds``, its joints following its commands (the
    motion is microns: the Jacobian stays Q's; the joints are kept in ``finger.test_q``); its
    grounded Pdc each frame."""
    trace = []
    q = finger.__dict__.setdefault("test_q", Q.copy())
    for _ in range(int(round(seconds / finger.frame_period_s))):
        if labels is not None:
            finger.label = lambda *_: labels()  # the predictor's place: scripted labels
        qdot = finger.act(_frame(finger, baseline, pdc, q))
        q += qdot * finger.frame_period_s
        pdc += PLANT_COUNTS_PER_M * _pressing_speed(finger, qdot) * finger.frame_period_s
        trace.append(pdc)
    return trace


def test_release_backs_off_after_a_quiet_spell_stops_on_predicted_slip_and_never_below_the_floor(predictors):
    release = ReleaseParameters()
    finger = ReleaseFinger(INDEX, predictors["biotac"], backend="sklearn")
    baseline = np.full(finger.spec.frame_len, 2000.0)
    finger.reset(baseline)
    frames_quiet = int(round(release.quiet_s / finger.frame_period_s))
    start = 200.0
    quiet = release.quiet_s - finger.frame_period_s  # a frame short of the quiet spell
    trace = _run_plant(finger, baseline, start, quiet, labels=lambda: CONTACT)
    assert not finger.releasing and min(trace) >= start - 1.0  # the quiet spell: no back-off yet
    trace = _run_plant(finger, baseline, trace[-1], 1.0, labels=lambda: CONTACT)
    assert finger.releasing and trace[-1] < start - 30.0  # then it backs off
    # a predicted slip stops the release at once: the very frame presses
    qdot = _plant_step(finger, baseline, trace[-1], SLIP)
    assert not finger.releasing and _pressing_speed(finger, qdot) > 0
    # a long quiet spell: down to the floor, never below it (the finger never lets go)
    finger.reset(baseline)
    finger.test_q = Q.copy()
    trace = _run_plant(finger, baseline, 60.0, 6.0, labels=lambda: CONTACT)
    assert len(trace) > frames_quiet
    assert min(trace) >= release.floor_pdc_counts - 1.0 > CONTACT_THRESHOLD_COUNTS
    assert trace[-1] == pytest.approx(release.floor_pdc_counts, abs=2.0)
    with pytest.raises(FingersMarlError, match="floor_pdc_counts=8.0 is not allowed"):
        ReleaseParameters(floor_pdc_counts=CONTACT_THRESHOLD_COUNTS)


def test_on_the_1_khz_biotac_sp_a_stray_slip_label_leaves_the_release_running_a_held_slip_stops_it():
    """The quiet spell counts on l, not on single labels: at 1 kHz one slip label is 1 ms of
    evidence, and a stray one every 20 frames must neither hold off nor stop the back-off, while
    predicted slip held for a BioTac frame (10 SP frames) stops it at once."""
    rng = np.random.default_rng(4)
    trials = [synthetic_trial("biotac_sp", rng, object_name=o) for o in ("ball", "box")]
    predictor = train_slip_predictor(trials, "biotac_sp", classifier_params={"n_estimators": 5})
    finger = ReleaseFinger(get_hand_spec("wessling").finger("index"), predictor, backend="sklearn")
    baseline = np.full(finger.spec.frame_len, 2000.0)
    finger.reset(baseline)
    finger.test_q = np.array([0.0, 0.5, 0.5])
    frames = iter(range(10**6))

    def stray() -> int:
        return SLIP if next(frames) % 20 == 19 else CONTACT

    start = 200.0
    trace = _run_plant(finger, baseline, start, 2 * finger.release.quiet_s, labels=stray)
    assert finger.releasing and trace[-1] < start - 10.0
    held = int(round(finger.law.frame_rate_hz / 100.0))  # one BioTac frame of SP frames
    for _ in range(held):
        _plant_step(finger, baseline, trace[-1], SLIP)
    assert not finger.releasing and finger.l_value > finger.quiet_l


def _plant_step(finger, baseline: np.ndarray, pdc: float, label: int) -> np.ndarray:
    finger.label = lambda *_: label
    return finger.act(_frame(finger, baseline, pdc, finger.test_q))


def test_the_pid_converges_on_an_integrating_plant_and_does_not_wind_up():
    gains = PIDGains()
    dt = 0.01
    pid, y, target = PID(gains, dt), 50.0, 150.0
    for _ in range(300):  # 3 s
        y += PLANT_COUNTS_PER_M * pid.step(target - y) * dt
    assert y == pytest.approx(target, abs=0.5)
    # blocked for 2 s against an unreachable target: the output saturates, the integral stays bounded
    pid = PID(gains, dt)
    for _ in range(200):
        assert abs(pid.step(1e4)) <= gains.max_speed_mps
    assert abs(pid.integral) <= gains.max_speed_mps
    y = 100.0  # then the plant follows again, the target 20 counts away: a small overshoot only
    peak = y
    for _ in range(300):
        y += PLANT_COUNTS_PER_M * pid.step(120.0 - y) * dt
        peak = max(peak, y)
    assert peak < 120.0 + 20.0 and y == pytest.approx(120.0, abs=1.0)


def test_the_pressure_finger_holds_its_start_pressure_or_a_given_target():
    finger = PressureFinger(INDEX)
    baseline = np.full(finger.spec.frame_len, 2000.0)
    finger.reset(baseline)
    trace = _run_plant(finger, baseline, 120.0, 0.3)
    assert finger.target_pdc == pytest.approx(120.0) and trace[-1] == pytest.approx(120.0, abs=0.5)
    finger = PressureFinger(INDEX, PressureParameters(target_pdc_counts=80.0))
    finger.reset(baseline)
    assert _run_plant(finger, baseline, 120.0, 2.0)[-1] == pytest.approx(80.0, abs=1.0)
    with pytest.raises(FingersMarlError, match="target_pdc_counts=5"):
        PressureParameters(target_pdc_counts=5)


@pytest.mark.slow
def test_the_pressure_finger_holds_its_target_in_the_env():
    trace = TrialTrace()
    row = run_trial(TrialSpec("pin", "allegro", 1, "box", "none", seed=0, controller="pressure", seconds=1.0,
                              settle_window_s=0.2), trace=trace)
    pdc = np.array(trace.grounded_pdc)[:, 0]
    assert row["success"]
    start = pdc[:5].mean()  # the start window, 50 ms of BioTac frames
    assert abs(pdc[-20:].mean() - start) < 5.0  # within a few counts of Pdc's noise


def test_the_oracle_acts_on_the_truth_only():
    baseline = np.full(OracleFinger(INDEX).spec.frame_len, 2000.0)
    actions = {}
    for truth in (False, True):
        finger = OracleFinger(INDEX)
        finger.reset(baseline)
        q = Q.copy()
        for _ in range(3):  # the same frames, a different truth
            finger.observe_truth(truth)
            actions[truth] = finger.act(_frame(finger, baseline, 100.0, q))
            q = q + actions[truth] * finger.frame_period_s
    assert _pressing_speed(finger, actions[True]) > 10 * _pressing_speed(finger, actions[False]) > 0
    assert OracleFinger.uses_ground_truth
    with pytest.raises(FingersMarlError, match="observe_truth"):
        finger.act(_frame(finger, baseline, 100.0))  # no truth given for this frame


def test_the_bridge_refuses_the_ground_truth_controllers(tmp_path, capsys):
    info = HandInfo("allegro", "biotac", ("index",), {"index": 4}, 0.01)
    for name in GROUND_TRUTH_CONTROLLERS:
        with pytest.raises(FingersMarlError, match=f"{name} uses the simulator's ground truth; it cannot "
                                                   "drive a hand through the bridge"):
            finger_agents("hand", info, name)
    assert check_bridge_controller("pressure") == "pressure"
    assert isinstance(finger_agents("hand", info, "pressure")["hand/index"], PressureFinger)
    # the command line refuses it at once, before a simulated hand is built
    assert main(["bridge", "--controller", "oracle", "--data-dir", str(tmp_path)]) == 2
    assert "oracle uses the simulator's ground truth" in capsys.readouterr().err


@pytest.mark.slow
def test_every_controller_runs_a_trial(predictors):
    for controller in CONTROLLERS:
        row = run_trial(TrialSpec("pin", "allegro", 1, "box", "push", seed=0, controller=controller,
                                  seconds=0.3, settle_window_s=0.1), predictors)
        assert row["success"] and row["controller"] == controller and row["steps"] == 30


@pytest.mark.slow
def test_the_centralised_controller_holds_a_pin_under_a_pull_where_hold_drops_it():
    """The pull adds load along gravity: keeping the start grip drops the box, pressing to the
    present load holds it."""
    rows = {c: run_trial(TrialSpec("pin", "allegro", 1, "box", "pull", seed=0, controller=c, seconds=2.0,
                                   settle_window_s=0.5))
            for c in ("hold", "centralised")}
    hold, centralised = rows["hold"], rows["centralised"]
    assert centralised["success"] and not hold["success"]
    assert centralised["slip_fraction"][0] < hold["slip_fraction"][0]
    # settled at its target, (1 + margin) x the least force under the weight alone once the pull ends
    assert centralised["safety_margin"][0] >= 1.0


def test_a_blocked_finger_stops_pressing_instead_of_winding_up_its_servos():
    """Joints that do not follow (a finger at its torque limit): the set-point's lead stays bounded,
    so a back-off acts at once rather than after unwinding a lead the presses ran up."""
    finger = OracleFinger(INDEX)
    baseline = np.full(finger.spec.frame_len, 2000.0)
    finger.reset(baseline)
    speeds = []
    for _ in range(20):  # true slip throughout: the law presses at its cap
        finger.observe_truth(True)
        speeds.append(_pressing_speed(finger, finger.act(_frame(finger, baseline, 100.0))))
    assert speeds[0] > 0 and max(speeds[-5:]) <= 0  # pressing stopped once the lead reached the bound
    assert np.abs(finger.lead_rad).max() <= MAX_SERVO_LEAD_RAD + 1e-9
    assert finger.tip_speed > 0  # the law still asks for a press; the servos get none


def _numpy_windup(state: dict, qdot, q, speed: float, period: float, bound: float, limits) -> np.ndarray:
    """The anti-windup written the straightforward way, in numpy (``state``: lead, command, q, stalled)."""
    qdot = np.clip(np.asarray(qdot), -limits, limits)
    if state["q"] is not None:
        state["lead"] = state["lead"] + (state["command"] * period - (q - state["q"]))
    state["q"] = q.copy()
    lead = state["lead"]
    pressing = np.where(np.abs(qdot) <= NOISE_COMMAND_RAD_S, 0.0, np.sign(qdot)) * np.sign(speed)
    ahead = lead * pressing
    over = ahead > bound
    if over.any():
        state["stalled"] = True
    elif state["stalled"] and ahead.max() < bound / 2:
        state["stalled"] = False
    if state["stalled"] and speed > 0:
        qdot = np.zeros_like(qdot)
    qdot = np.where(over, np.clip(-(lead - pressing * bound) / period, -limits, limits), qdot)
    state["lead"] = np.where(ahead < -bound, -pressing * bound, lead)
    state["command"] = qdot
    return qdot


def test_the_anti_windup_on_floats_equals_a_numpy_reference_bit_for_bit():
    """Joints that follow, lag or stall, commands of rounding noise, near the threshold and beyond
    the limits, speeds of either sign and zero: commands, leads and stalls as numpy's."""
    finger = OracleFinger(INDEX)
    finger.reset(np.full(finger.spec.frame_len, 2000.0))
    rng = np.random.default_rng(3)
    limits, n = np.array(finger._limits), len(finger._limits)
    state = {"lead": np.zeros(n), "command": np.zeros(n), "q": None, "stalled": False}
    q = Q.copy()
    tiny = (0.0, -0.0, 1e-20, -1e-20, NOISE_COMMAND_RAD_S, -NOISE_COMMAND_RAD_S, 2 * NOISE_COMMAND_RAD_S)
    stalls = 0
    for _ in range(3000):
        qdot = rng.normal(0.0, 0.3, n) * rng.choice([1e-3, 1.0, 20.0], n)
        qdot = np.where(rng.random(n) < 0.3, rng.choice(tiny, n), qdot)
        speed = float(rng.choice([-1e-3, 0.0, 1e-3, 2e-3]))
        expected = _numpy_windup(state, qdot, q, speed, finger.frame_period_s, finger.max_lead_rad, limits)
        got = finger._without_windup(qdot.tolist(), q.tolist(), speed)
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(finger.lead_rad, state["lead"])
        assert finger.stalled == state["stalled"]
        stalls += finger.stalled
        q = q + np.array(got) * finger.frame_period_s * rng.choice([0.0, 0.5, 1.0], n)  # some do not follow
    assert 0 < stalls < 3000  # the run went through stalls and out of them


@pytest.mark.parametrize("noise_rad_s", [1e-20, -1e-20, 0.0])
def test_a_noise_level_command_presses_neither_way_whatever_its_sign(noise_rad_s):
    """A joint whose exact command is zero gets rounding noise of either sign; with its lead past the
    bound, its sign once decided a stall. Now it stalls nothing and keeps its lead, either sign;
    a command above NOISE_COMMAND_RAD_S still reads as a press (it stalls) or a back-off."""
    finger = OracleFinger(INDEX)
    lead = 5 * MAX_SERVO_LEAD_RAD
    outcomes = {}
    for command in (noise_rad_s, 10 * NOISE_COMMAND_RAD_S, -10 * NOISE_COMMAND_RAD_S):
        finger.reset(np.full(finger.spec.frame_len, 2000.0))
        q = Q.tolist()
        finger._without_windup([lead / finger.frame_period_s, 0.0, 0.0, 0.0], q, 1e-3)  # joint 0 ...
        qdot = finger._without_windup([command, 1e-3, 1e-3, 1e-3], q, 1e-3)  # ... did not follow
        outcomes[command] = (finger.stalled, qdot, finger.lead_rad[0])
    stalled, qdot, kept = outcomes[noise_rad_s]
    assert not stalled and qdot == [noise_rad_s, 1e-3, 1e-3, 1e-3] and kept == pytest.approx(lead)
    stalled, qdot, _ = outcomes[10 * NOISE_COMMAND_RAD_S]  # a press: stalled, its set-point drawn back
    assert stalled and qdot[1:] == [0.0, 0.0, 0.0] and qdot[0] < 0
    stalled, qdot, clipped = outcomes[-10 * NOISE_COMMAND_RAD_S]  # a back-off: goes on, its lead clipped
    assert not stalled and qdot[0] == -10 * NOISE_COMMAND_RAD_S and clipped == MAX_SERVO_LEAD_RAD


def test_the_pressure_baseline_moves_no_faster_than_the_law():
    law = ControlLaw()
    assert PIDGains().max_speed_mps == pytest.approx(law.speed_mps(law.l_max))
