"""Faults injected: lost and late packets, a killed finger process, a killed hand server, a stalled
client, a sensor that drops or freezes. Each time the other fingers go on, nothing hangs, the
affected finger holds still and the log says why."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
from bridge_cases import GRIP, PIN, QUICK_TIMEOUT_S, hold_runner, serving

from fingers_marl.bridge import GuardedHand, LinkFaults, RemoteHandDriver, SimHandDriver, read_log
from fingers_marl.bridge.processes import BridgeMap, collect, start_finger_processes
from fingers_marl.bridge.watchdog import CLIENT_LOST, SENSOR_SILENT, STALE
from fingers_marl.errors import FingersMarlError

FRAMES = 40
#: a process budget for the tests: generous against a loaded machine, finite so nothing hangs
BUDGET_S = 120


def pin_run(tmp_path, name, faults=None):
    with serving(PIN) as server:
        driver = RemoteHandDriver(server.address, faults=faults)
        report = hold_runner(driver).run(FRAMES, seed=2, log_path=tmp_path / f"{name}.h5")
        driver.close()
    return report, read_log(tmp_path / f"{name}.h5")


def test_ten_percent_packet_loss_costs_retries_not_frames_in_lockstep(tmp_path):
    faults = LinkFaults(loss_probability=0.1, seed=3)
    _, clean = pin_run(tmp_path, "clean")
    report, lossy = pin_run(tmp_path, "lossy", faults)
    assert faults.lost > 0 and report.frames == FRAMES
    for key, values in clean["drivers"]["hand"]["index"].items():
        assert np.array_equal(values, lossy["drivers"]["hand"]["index"][key]), key  # no step doubled or lost


def test_late_packets_on_a_clocked_hand_hold_the_finger_and_the_log_says_so(tmp_path):
    # a 2-frame deadline (20 ms at 100 Hz): the 50 ms delay is past it unless the simulated hand's
    # stepping stretches each frame by 15 ms, ten times what the pin scene takes (docs/bridge.md)
    with serving(PIN, realtime=True, deadline_frames=2) as server:
        driver = RemoteHandDriver(server.address, faults=LinkFaults(delay_s=0.05))
        report = hold_runner(driver).run(10, seed=0, log_path=tmp_path / "late.h5")
        driver.close()
    events = read_log(tmp_path / "late.h5")["watchdog_events"]["hand"]
    assert report.frames == 10 and report.skipped_frames > 0  # the hand kept its clock
    assert ("index", "hold", STALE) in {(e["finger"], e["action"], e["reason"]) for e in events}


def test_a_stalled_client_on_a_clocked_hand_holds_and_resumes_on_its_next_command():
    with serving(PIN, realtime=True) as server:
        driver = RemoteHandDriver(server.address)
        driver.start(seed=0)
        driver.exchange({"index": np.full(4, 0.01)})
        time.sleep(0.3)  # a stall of 30 frames against a deadline of 5
        driver.exchange({"index": np.full(4, 0.01)})
        driver.exchange({"index": np.full(4, 0.01)})
        events = [(e["action"], e["reason"]) for e in driver.events()]
        driver.close()
    assert events[:2] == [("hold", STALE), ("resume", STALE)]


@pytest.mark.parametrize(("fault", "value"), [("drop", 1.0), ("stick", "all")])
def test_a_sensor_that_drops_or_freezes_holds_its_finger_the_others_go_on(fault, value):
    driver = SimHandDriver(**GRIP)
    driver.set_sensor_fault("index", fault, value)
    hand = GuardedHand(driver, deadline_frames=3)
    hand.start(seed=0)
    for _ in range(8):
        for finger in driver.info.fingers:
            hand.submit(finger, np.full(4, 0.01))
        hand.tick()
    driver.close()
    assert hand.watchdog.holding == {"thumb": None, "index": SENSOR_SILENT, "middle": None}
    assert [(e.finger, e.reason) for e in hand.events] == [("index", SENSOR_SILENT)]


def test_a_sensor_fault_is_checked_when_set_and_text_values_are_read_as_on_a_command_line():
    driver = SimHandDriver(**GRIP)
    with pytest.raises(FingersMarlError, match="value='e20' is not allowed for fault 'stick'"):
        driver.set_sensor_fault("index", "stick", "e20")  # before start: no episode needed to refuse it
    with pytest.raises(FingersMarlError, match="finger='ring'"):
        driver.set_sensor_fault("ring", "drop", 0.5)
    driver.set_sensor_fault("index", "drop", "0.25")
    driver.set_sensor_fault("thumb", "stick", "23")
    assert driver.sensor_faults == [("index", "drop", 0.25), ("thumb", "stick", 23)]
    driver.close()


def test_a_killed_finger_process_is_lost_and_the_other_fingers_finish(tmp_path):
    with serving(GRIP, lost_after_s=0.5) as server:
        agents = {f"hand/{f}": ("hand", f, None) for f in ("thumb", "index", "middle")}
        bridge_map = BridgeMap({"hand": (server.address, None)}, agents)
        started = start_finger_processes(bridge_map, controller="hold", models_dir=str(tmp_path), frames=300,
                                         seed=0, log_dir=tmp_path)
        victim = started["hand/index"]
        deadline = time.monotonic() + BUDGET_S
        logs = [tmp_path / f"{agent.replace('/', '_')}.h5" for agent in agents]
        while not all(log.exists() for log in logs) and time.monotonic() < deadline:
            time.sleep(0.05)  # every run has begun
        victim.send_signal(signal.SIGKILL)
        results = collect(started, BUDGET_S)
        events = server.hand.events
    assert results["hand/index"]["returncode"] == -signal.SIGKILL
    for agent in ("hand/thumb", "hand/middle"):
        assert results[agent]["report"]["frames"] == 300, results[agent]
    assert ("index", "hold", CLIENT_LOST) in {(e.finger, e.action, e.reason) for e in events}


def test_a_killed_hand_server_is_a_clear_error_for_its_client():
    scene = [f"--{k}={v}" for k, v in PIN.items()]
    server = subprocess.Popen([sys.executable, "-m", "fingers_marl.cli", "serve-hand", *scene, "--address",
                               "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = server.stdout.readline()
        host, port = line.split(" on ")[-1].strip().rsplit(":", 1)
        driver = RemoteHandDriver((host, int(port)), timeout_s=QUICK_TIMEOUT_S)
        driver.start(seed=0)
        driver.exchange({"index": np.zeros(4)})
        server.kill()
        server.wait(timeout=BUDGET_S)
        with pytest.raises(FingersMarlError, match="no hand server answers"):
            driver.exchange({"index": np.zeros(4)})
        driver.close()
    finally:
        server.kill()


def test_a_sigterm_mid_run_ends_it_between_frames_its_log_as_long_as_its_report(tmp_path):
    """The signal comes inside a frame (from an agent's decision); that frame ends and is logged,
    the next one does not begin, and the handlers the run took are given back."""
    driver = SimHandDriver(**PIN)
    try:
        runner = hold_runner(driver)
        (finger,) = runner.agents
        hold, decisions = runner.agents[finger], []

        def act(observation):
            decisions.append(len(decisions))
            if len(decisions) == 3:
                os.kill(os.getpid(), signal.SIGTERM)
            return hold.act(observation)

        runner.agents[finger] = SimpleNamespace(reset=hold.reset, act=act)
        before = signal.getsignal(signal.SIGTERM)
        report = runner.run(50, seed=0, log_path=tmp_path / "run.h5")
    finally:
        driver.close()
    assert report.stopped_by == "interrupted" and report.frames == 3 == len(decisions)
    assert len(read_log(tmp_path / "run.h5")["time_s"]) == 3
    assert signal.getsignal(signal.SIGTERM) is before
