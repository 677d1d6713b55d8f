"""The hardware bridge: the same agents behind a driver as in the env; remote and replayed hands."""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np
import pytest

from fingers_marl.agents.baselines import HoldFinger
from fingers_marl.agents.predictors import train_slip_predictor
from fingers_marl.agents.slip_control import SlipPredictiveFinger
from fingers_marl.bridge import (
    BridgeRunner,
    FingerMap,
    RemoteHandDriver,
    ReplayHandDriver,
    SimHandDriver,
    read_log,
    serve_hand,
)
from fingers_marl.errors import FingersMarlError
from fingers_marl.evaluation.datasets import synthetic_trial
from fingers_marl.fingers_env import FingersEnv
from fingers_marl.spec.hands import get_hand_spec

SCENE = {"task": "grip", "hand": "allegro", "fingers": 3, "object": "ball"}
FRAMES = 60
SEED = 4


@pytest.fixture(scope="module")
def predictor():
    rng = np.random.default_rng(9)
    trials = [synthetic_trial("biotac", rng, object_name=o) for o in ("ball", "box")]
    return train_slip_predictor(trials, "biotac", classifier_params={"n_estimators": 10})


def slip_agents(predictor, fingers=("thumb", "index", "middle"), prefix="hand/"):
    hand = get_hand_spec("allegro")
    return {prefix + f: SlipPredictiveFinger(hand.finger(f), predictor) for f in fingers}


def served(driver, realtime=False):
    """The driver served from a thread of this process, and a remote driver connected to it."""
    address = []
    server = threading.Thread(target=serve_hand, args=(driver,),
                              kwargs={"on_ready": address.append, "realtime": realtime}, daemon=True)
    server.start()
    deadline = time.monotonic() + 30
    while not address and time.monotonic() < deadline:
        time.sleep(0.01)
    return RemoteHandDriver(address[0]), server


@pytest.fixture(scope="module")
def sim_log(predictor, tmp_path_factory):
    """A logged bridge run of the slip law on the simulated Allegro 3-finger ball grip."""
    path = tmp_path_factory.mktemp("bridge") / "sim.h5"
    driver = SimHandDriver(**SCENE)
    try:
        report = BridgeRunner({"hand": driver}, slip_agents(predictor)).run(FRAMES, seed=SEED, log_path=path)
    finally:
        driver.close()
    return path, report


def test_the_bridge_runs_the_agents_exactly_as_the_env_does(predictor, sim_log):
    path, report = sim_log
    assert report.frames == FRAMES and report.stopped_by == "frames"
    log = read_log(path)["drivers"]["hand"]
    env = FingersEnv(**SCENE)
    observations, infos = env.reset(seed=SEED)
    agents = slip_agents(predictor, prefix="")
    for agent in env.finger_agents:
        agents[env.agent_finger[agent]].reset(infos[agent]["baseline_counts"])
    for k in range(FRAMES):
        actions = {}
        for agent in env.finger_agents:
            finger, obs = env.agent_finger[agent], observations[agent]
            assert np.array_equal(log[finger]["frame_counts"][k], env.layout.frame_counts(obs))
            actions[agent] = agents[finger].act(obs)
            assert np.array_equal(log[finger]["command_rad_s"][k], actions[agent])
        observations, *_ = env.step(actions)
    env.close()
    commands = np.concatenate([log[f]["command_rad_s"] for f in log])
    assert np.abs(commands).max() > 0  # the law moved the fingers: the comparison was not of zeros


def test_a_served_hand_gives_what_the_local_driver_gives(predictor, sim_log):
    path, _ = sim_log
    remote, server = served(SimHandDriver(**SCENE))
    assert remote.info.fingers == ("thumb", "index", "middle") and remote.info.sensor == "biotac"
    with pytest.raises(FingersMarlError, match="hand server: exchange\\(\\) before start"):
        remote.exchange({})
    remote_path = path.with_name("remote.h5")
    BridgeRunner({"hand": remote}, slip_agents(predictor)).run(FRAMES, seed=SEED, log_path=remote_path)
    remote.close()
    server.join(timeout=30)
    local, via_server = read_log(path)["drivers"]["hand"], read_log(remote_path)["drivers"]["hand"]
    for finger, columns in local.items():
        for key, values in columns.items():
            assert np.array_equal(values, via_server[finger][key]), (finger, key)


def test_a_replayed_log_gives_fresh_agents_the_same_frames_and_they_command_the_same(predictor, sim_log):
    path, _ = sim_log
    replay = ReplayHandDriver(path)
    report = BridgeRunner({"hand": replay}, slip_agents(predictor)).run(
        10 * FRAMES, log_path=path.with_name("replay.h5"))
    assert report.frames == FRAMES and report.stopped_by == "driver"  # the log ran out
    original = read_log(path)["drivers"]["hand"]
    again = read_log(path.with_name("replay.h5"))["drivers"]["hand"]
    for finger in original:
        for key in ("frame_counts", "joint_positions_rad", "command_rad_s", "baseline_counts"):
            assert np.array_equal(original[finger][key], again[finger][key]), (finger, key)


def test_a_run_that_fails_midway_keeps_its_log(tmp_path):
    class FailsAtFrame:
        def __init__(self, frame):
            self.frame, self.k = frame, 0

        def reset(self, baseline_counts):
            pass

        def act(self, observation):
            self.k += 1
            if self.k > self.frame:
                raise RuntimeError("agent failed")
            return np.zeros(4)

    driver = SimHandDriver(task="pin", hand="allegro", fingers=1, object="box")
    one_finger = FingerMap({"index": ("hand", "index")})
    path, empty = tmp_path / "failed.h5", tmp_path / "empty.h5"
    with pytest.raises(RuntimeError, match="agent failed"):
        BridgeRunner({"hand": driver}, {"index": FailsAtFrame(15)}, one_finger).run(50, seed=0, log_path=path)
    with pytest.raises(RuntimeError, match="agent failed"):
        BridgeRunner({"hand": driver}, {"index": FailsAtFrame(0)}, one_finger).run(5, seed=0, log_path=empty)
    driver.close()
    log = read_log(path)
    assert len(log["time_s"]) == 15 and log["drivers"]["hand"]["index"]["frame_counts"].shape == (15, 44)
    assert log["report"] is None  # the run did not finish
    with pytest.raises(FingersMarlError, match="holds no frames"):
        ReplayHandDriver(empty)
    with pytest.raises(FingersMarlError, match="exists"):
        BridgeRunner({"hand": ReplayHandDriver(path)}, {"index": HoldFinger(4)},
                     FingerMap({"index": ("hand", "index")})).run(5, log_path=path)


def test_a_log_of_many_chunks_holds_every_frame_in_order(tmp_path, monkeypatch):
    """Full chunks are written a column per frame over the next frames: the log of a run of several
    small chunks equals the log of the same run in one chunk, row for row."""
    import fingers_marl.bridge.runner as runner_module

    def run(name):
        driver = SimHandDriver(task="pin", hand="allegro", fingers=1, object="box")
        BridgeRunner({"hand": driver}, {"index": HoldFinger(4)}, FingerMap({"index": ("hand", "index")})).run(
            60, seed=0, log_path=tmp_path / name)
        driver.close()
        return read_log(tmp_path / name)

    one_chunk = run("one.h5")
    monkeypatch.setattr(runner_module, "LOG_CHUNK_FRAMES", 7)  # 8 full chunks and a part, 7 columns each
    chunks = run("chunks.h5")
    assert len(chunks["time_s"]) == 60 and np.array_equal(chunks["time_s"], one_chunk["time_s"])
    columns = chunks["drivers"]["hand"]["index"]
    assert set(columns) == set(one_chunk["drivers"]["hand"]["index"])
    for key, values in columns.items():
        assert np.array_equal(values, one_chunk["drivers"]["hand"]["index"][key]), key


def test_the_log_is_written_between_sending_the_commands_and_receiving_the_next_frame(sim_log, tmp_path,
                                                                                      monkeypatch):
    """A served hand steps as soon as the commands come: the frame's log goes in that time, not into
    the agents' next period. An exchange that never ends (the hand lost, Ctrl-C) logs its time NaN."""
    import fingers_marl.bridge.runner as runner_module

    path, _ = sim_log
    calls = []

    class Traced(ReplayHandDriver):
        def send(self, commands):
            calls.append("send")
            super().send(commands)

        def receive(self):
            calls.append("receive")
            if len(calls) > 3 * 4:
                raise KeyboardInterrupt  # the fifth frame's exchange never ends
            return super().receive()

    record = runner_module.RunLog.record
    monkeypatch.setattr(runner_module.RunLog, "record",
                        lambda self, *args: (calls.append("log"), record(self, *args))[1])
    runner = BridgeRunner({"hand": Traced(path)}, {"a": HoldFinger(4)}, FingerMap({"a": ("hand", "index")}))
    report = runner.run(10, log_path=tmp_path / "traced.h5")
    assert calls == ["send", "log", "receive"] * 5
    assert (report.frames, report.stopped_by) == (4, "interrupted")
    log = read_log(tmp_path / "traced.h5")
    assert len(log["time_s"]) == len(log["exchange_s"]) == 5  # the fifth frame was logged before its exchange
    assert np.isfinite(log["exchange_s"][:4]).all() and np.isnan(log["exchange_s"][4])
    with pytest.raises(FingersMarlError, match="before send"):
        ReplayHandDriver(path).receive()


def test_a_log_fed_without_exchange_times_keeps_every_frame_with_nan_times(sim_log, tmp_path, monkeypatch):
    import fingers_marl.bridge.runner as runner_module
    from fingers_marl.bridge import RunLog

    monkeypatch.setattr(runner_module, "LOG_CHUNK_FRAMES", 7)
    path, _ = sim_log
    driver = ReplayHandDriver(path)
    readings = {"hand": driver.start()}
    log = RunLog(tmp_path / "untimed.h5", {"hand": driver}, FingerMap({"a": ("hand", "index")}),
                 {"hand": driver.baseline_counts()}, seed=None)
    for _ in range(20):  # three chunks
        log.record(readings["hand"]["index"].time_s, readings, {"hand": {}}, {}, 0.001)
        readings = {"hand": driver.exchange({})}
    log.close()
    out = read_log(tmp_path / "untimed.h5")
    assert len(out["time_s"]) == len(out["exchange_s"]) == 20 and np.isnan(out["exchange_s"]).all()
    assert np.array_equal(out["drivers"]["hand"]["index"]["frame_counts"],
                          read_log(path)["drivers"]["hand"]["index"]["frame_counts"][:20])


def test_fingers_no_agent_drives_hold_still_and_the_scripted_human_acts(tmp_path):
    driver = SimHandDriver(task="joint_hold", hand="pa10", fingers=1, object="box")
    assert [human.role for human in driver.env.task.humans] == ["finger"]  # scripted, not an agent
    report = BridgeRunner({"pa10": driver}, {}, FingerMap({})).run(20, seed=1, log_path=tmp_path / "h.h5")
    driver.close()
    log = read_log(tmp_path / "h.h5")["drivers"]["pa10"]
    (finger,) = log
    assert report.frames == 20 and not log[finger]["command_rad_s"].any()
    assert log[finger]["truth_normal_force_n"].min() > 0  # still held between the robot and the human


def test_realtime_runs_keep_the_frame_clock(sim_log, monkeypatch):
    """With ``realtime`` the runner sleeps out each frame period: on a clock that moves only when the
    runner sleeps (no wall time in the test), 20 frames end exactly 20 periods after the start."""
    import fingers_marl.bridge.runner as runner_module

    class SleepClock:
        now, sleeps = 100.0, 0

        def perf_counter(self):
            return self.now

        def process_time(self):
            return 0.0

        def sleep(self, seconds):
            self.now += seconds
            self.sleeps += 1

    clock = SleepClock()
    monkeypatch.setattr(runner_module, "time", clock)
    path, _ = sim_log
    report = BridgeRunner({"hand": ReplayHandDriver(path)}, {"a": HoldFinger(4)},
                          FingerMap({"a": ("hand", "index")})).run(20, realtime=True)
    assert report.frames == 20 and report.realtime and clock.sleeps == 20
    assert clock.now - 100.0 == pytest.approx(20 * 0.01)  # every frame on its 10 ms tick


def test_overruns_count_the_agents_decision_not_a_slow_lockstep_hand(sim_log, monkeypatch):
    """On a clock that moves only when told: a hand whose exchange takes two frame periods is no
    overrun of the agents; agents whose decision takes two periods overrun every frame."""
    import fingers_marl.bridge.runner as runner_module

    class Clock:
        now = 0.0

        def perf_counter(self):
            return self.now

        def process_time(self):
            return 0.0

    clock = Clock()
    monkeypatch.setattr(runner_module, "time", clock)
    path, _ = sim_log
    period = 0.01

    class SlowHand(ReplayHandDriver):
        def exchange(self, commands):
            clock.now += 2 * period
            return super().exchange(commands)

    class SlowAgent(HoldFinger):
        def act(self, observation):
            clock.now += 2 * period
            return super().act(observation)

    one = FingerMap({"a": ("hand", "index")})
    slow_hand = BridgeRunner({"hand": SlowHand(path)}, {"a": HoldFinger(4)}, one).run(20)
    slow_agent = BridgeRunner({"hand": ReplayHandDriver(path)}, {"a": SlowAgent(4)}, one).run(20)
    assert (slow_hand.frames, slow_hand.overruns) == (20, 0)
    assert (slow_agent.frames, slow_agent.overruns) == (20, 20)


def test_bad_maps_agents_and_commands_are_refused_by_name():
    driver = SimHandDriver(task="pin", hand="allegro", fingers=1, object="box")
    drivers = {"hand": driver}
    with pytest.raises(FingersMarlError, match="driver 'arm'.*\\['hand'\\]"):
        BridgeRunner(drivers, {"a": HoldFinger(4)}, FingerMap({"a": ("arm", "index")}))
    with pytest.raises(FingersMarlError, match="finger 'ring' of driver 'hand', which drives \\['index'\\]"):
        BridgeRunner(drivers, {"a": HoldFinger(4)}, FingerMap({"a": ("hand", "ring")}))
    with pytest.raises(FingersMarlError, match="'a' and 'b' are both mapped to finger 'index'"):
        BridgeRunner(drivers, {"a": HoldFinger(4), "b": HoldFinger(4)},
                     FingerMap({"a": ("hand", "index"), "b": ("hand", "index")}))
    with pytest.raises(FingersMarlError, match="do not match the finger map's agents \\['hand/index'\\]"):
        BridgeRunner(drivers, {"index": HoldFinger(4)})
    with pytest.raises(FingersMarlError, match="frames=0 is not allowed"):
        BridgeRunner(drivers, {"hand/index": HoldFinger(4)}).run(0)
    with pytest.raises(FingersMarlError, match="baseline_counts\\(\\) before start\\(\\)"):
        driver.baseline_counts()
    driver.start(seed=0)
    with pytest.raises(FingersMarlError, match="finger 'index' is \\[0.0, nan, 0.0, 0.0\\].*4 finite"):
        driver.exchange({"index": [0.0, float("nan"), 0.0, 0.0]})
    with pytest.raises(FingersMarlError, match="finger 'thumb', which this hand does not drive"):
        driver.exchange({"thumb": np.zeros(4)})
    driver.close()
    with pytest.raises(FingersMarlError, match="ground_observations=True is not allowed"):
        SimHandDriver(task="pin", hand="allegro", fingers=1, object="box", ground_observations=True)
    with pytest.raises(FingersMarlError, match="no hand server answers"):
        RemoteHandDriver(("127.0.0.1", 1))


def test_the_bridge_command_runs_a_simulated_hand_and_replays_its_log(tmp_path, capsys):
    from fingers_marl.cli import main

    scene = ["--task", "pin", "--hand", "allegro", "--fingers", "1", "--object", "box"]
    hold = ["--controller", "hold"]
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    assert main(["bridge", *scene, *hold, "--frames", "20", "--data-dir", str(tmp_path)]) == 0
    # the command took Ctrl-C and SIGTERM while it ran; run from Python, it gives them back
    assert {sig: signal.getsignal(sig) for sig in before} == before
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["frames"] == 20 and report["log_path"] == str(tmp_path / "bridge" / "run-0.h5")
    assert main(["bridge", "--replay", report["log_path"], *hold, "--log", str(tmp_path / "again.h5")]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["frames"] == 20 and again["stopped_by"] == "driver"
    assert main(["bridge", *scene, "--frames", "5", "--data-dir", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err  # refused before the hand is built, naming the flag
    assert "--controller slip" in err and "needs a trained model for sensor 'biotac'" in err
    assert "fingers-marl train" in err


def test_a_clocked_hand_keeps_stepping_while_a_slow_agent_misses_frames():
    class Slow(HoldFinger):
        def act(self, observation):
            time.sleep(0.025)  # two and a half frame periods
            return super().act(observation)

    remote, server = served(SimHandDriver(task="pin", hand="allegro", fingers=1, object="box"), realtime=True)
    runner = BridgeRunner({"hand": remote}, {"a": Slow(4)}, FingerMap({"a": ("hand", "index")}))
    report = runner.run(8, seed=0)
    stats = remote.server_stats()
    remote.close()
    server.join(timeout=30)
    assert report.frames == 8 and report.skipped_frames > 0  # the hand did not wait for the agent
    assert stats["ticks"] >= report.frames - 1 + report.skipped_frames
    # every command came after the step it was due before: each one a missed deadline
    assert stats["frames_due"] >= stats["ticks"] and stats["frames_missed"] == stats["frames_due"]
