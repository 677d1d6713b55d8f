"""The real-time runner: finger agents against hand drivers, one exchange per sensor frame.

Each frame, every agent gets its own finger's reading (frame and joint angles, nothing else),
returns its joint velocities, and every driver gets its fingers' commands and answers with the
next frame. With ``realtime=True`` the runner keeps the frame clock on the wall clock (sleeping the
rest of each period). It counts the frames whose agents' decision took longer than a frame period
(overruns: the agents' own deadline, whatever the hand does) and the frames a clocked hand made that no
agent saw (skipped). Every frame is logged
to an HDF5 file in chunks as the run goes (:class:`RunLog`), so a run that fails midway keeps what
it did; :class:`~fingers_marl.bridge.drivers.ReplayHandDriver` plays such a log back.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fingers_marl.agents.baselines import (
    BRIDGE_CONTROLLERS,
    CONTROLLERS,
    GROUND_TRUTH_CONTROLLERS,
    FingerAgent,
    HoldFinger,
)
from fingers_marl.agents.predictors import SlipPredictor
from fingers_marl.agents.pressure import PressureFinger
from fingers_marl.agents.slip_control import ReleaseFinger, SlipPredictiveFinger
from fingers_marl.bridge.drivers import FingerReading, HandDriver, HandInfo
from fingers_marl.errors import FingersMarlError, check_choice
from fingers_marl.spec.hands import get_hand_spec

#: frames kept in memory between writes to the log (1 s of BioTac SP frames)
LOG_CHUNK_FRAMES = 1000


@dataclass(frozen=True)
class FingerMap:
    """Which agent drives which finger of which driver: every agent exactly one finger, no finger
    two agents (fingers no agent drives hold still)."""

    assignments: Mapping[str, tuple[str, str]]  # agent -> (driver name, finger name)

    def check(self, drivers: Mapping[str, HandDriver]) -> None:
        taken: dict[tuple[str, str], str] = {}
        for agent, (driver, finger) in self.assignments.items():
            if driver not in drivers:
                raise FingersMarlError(f"agent {agent!r} is mapped to driver {driver!r}; the drivers are "
                                       f"{sorted(drivers)}")
            fingers = drivers[driver].info.fingers
            if finger not in fingers:
                raise FingersMarlError(f"agent {agent!r} is mapped to finger {finger!r} of driver "
                                       f"{driver!r}, which drives {list(fingers)}")
            if (driver, finger) in taken:
                raise FingersMarlError(f"agents {taken[(driver, finger)]!r} and {agent!r} are both mapped "
                                       f"to finger {finger!r} of driver {driver!r}; a finger takes one agent")
            taken[(driver, finger)] = agent

    @staticmethod
    def every_finger(drivers: Mapping[str, HandDriver]) -> FingerMap:
        """One agent per finger of every driver, named ``driver/finger``."""
        return FingerMap({f"{d}/{f}": (d, f) for d, driver in drivers.items() for f in driver.info.fingers})


@dataclass(frozen=True)
class RunReport:
    """What a run did and how well it kept time (times in ms)."""

    frames: int
    stopped_by: str  # "frames" (all done), "driver" (a driver could go on no longer) or "interrupted"
    frame_period_ms: float
    realtime: bool
    overruns: int  # frames whose agents' decision (all act() calls) took longer than the frame period
    skipped_frames: int  # frames the hands made that no agent saw (a clocked hand and slow agents)
    compute_ms_p50: float  # all agents' act() in one frame
    compute_ms_p99: float
    exchange_ms_p50: float  # all drivers' exchange() in one frame
    exchange_ms_p99: float
    realtime_factor: float  # the hands' seconds (frames seen and skipped) per wall-clock second
    cpu_ms_per_frame: float  # this process's CPU time (every thread: agents, drivers, log) per frame
    log_path: str | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _frame_time(readings: Mapping[str, Mapping[str, FingerReading]]) -> float:
    """A frame's time: the first driver's first finger's (the runner's drivers share one clock)."""
    return next(iter(next(iter(readings.values())).values())).time_s


class _Column:
    """One logged quantity's rows of the current chunk, in an array made once (its row shape and
    dtype are the first value's)."""

    def __init__(self, first: Any) -> None:
        first = np.asarray(first)
        self.rows = np.empty((LOG_CHUNK_FRAMES, *first.shape), dtype=first.dtype)
        self.count = 0

    @property
    def full(self) -> bool:
        return self.count == len(self.rows)

    def append(self, value: Any) -> None:
        self.rows[self.count] = value
        self.count += 1

    def append_zeros(self) -> None:
        self.rows[self.count] = 0
        self.count += 1

    def take(self) -> np.ndarray:
        """The rows so far; the next rows go into a new chunk."""
        block, self.count = self.rows[:self.count], 0
        self.rows = np.empty_like(self.rows)
        return block


class _FingerColumns:
    """A finger's columns in the log, found once (the log registers each under its name)."""

    def __init__(self, log: RunLog, base: str) -> None:
        self._log, self.base = log, base
        self.frame_counts: _Column | None = None  # made from the first frame's values
        self.joint_positions_rad: _Column | None = None
        self.joint_velocities_rad_s: _Column | None = None
        self.command_rad_s: _Column | None = None
        self.truth: dict[str, _Column] = {}

    def append(self, reading: FingerReading, command: np.ndarray | None,
               truth: Mapping[str, float]) -> None:
        if self.frame_counts is None:
            self._make(reading)
        self.frame_counts.append(reading.frame_counts)
        self.joint_positions_rad.append(reading.joint_positions_rad)
        self.joint_velocities_rad_s.append(reading.joint_velocities_rad_s)
        if command is None:
            self.command_rad_s.append_zeros()
        else:
            self.command_rad_s.append(command)
        for key, value in truth.items():
            column = self.truth.get(key)
            if column is None:
                column = self.truth[key] = self._log.new_column(self.base + "truth_" + key, value)
            column.append(value)

    def _make(self, reading: FingerReading) -> None:
        column, base = self._log.new_column, self.base
        self.frame_counts = column(base + "frame_counts", reading.frame_counts)
        self.joint_positions_rad = column(base + "joint_positions_rad", reading.joint_positions_rad)
        self.joint_velocities_rad_s = column(base + "joint_velocities_rad_s", reading.joint_velocities_rad_s)
        self.command_rad_s = column(base + "command_rad_s", np.zeros_like(reading.joint_positions_rad))


class RunLog:
    """An HDF5 log of a run, written in chunks (readable with :func:`read_log`): a full chunk's
    columns are written one per frame over the next frames (all of them take a few milliseconds,
    several frame periods at 1 kHz)."""

    def __init__(self, path: str | Path, drivers: Mapping[str, HandDriver], finger_map: FingerMap,
                 baselines: Mapping[str, Mapping[str, np.ndarray]], *, seed: int | None,
                 overwrite: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FingersMarlError(f"log_path={str(self.path)!r} exists; pass another path "
                                   "(or overwrite=True)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # written under a partial name and moved into place once made: a log under its own name is a
        # run that has begun (a run interrupted while its log is made leaves no log behind)
        partial = self.path.with_name(self.path.name + ".partial")
        self._columns: dict[str, _Column] = {}
        self._fingers: dict[tuple[str, str], _FingerColumns] = {}
        self._times: _Column | None = None  # time_s, compute_s and exchange_s, made at the first frame
        self._computes: _Column | None = None
        self._exchanges: _Column | None = None
        self._pending: list[tuple[str, np.ndarray]] = []  # full chunks' columns not yet written
        self._datasets: dict[str, h5py.Dataset] = {}
        self._file = h5py.File(partial, "w")
        try:
            self._write_header(drivers, finger_map, baselines, seed)
        except BaseException:
            self._file.close()
            partial.unlink(missing_ok=True)
            raise
        os.replace(partial, self.path)

    def _write_header(self, drivers: Mapping[str, HandDriver], finger_map: FingerMap,
                      baselines: Mapping[str, Mapping[str, np.ndarray]], seed: int | None) -> None:
        f = self._file
        first = next(iter(drivers.values())).info
        f.attrs["frame_period_s"] = first.frame_period_s
        f.attrs["seed"] = -1 if seed is None else seed
        f.attrs["finger_map"] = json.dumps({a: list(df) for a, df in finger_map.assignments.items()})
        agent_of = {df: a for a, df in finger_map.assignments.items()}
        for name, driver in drivers.items():
            g = f.create_group(f"drivers/{name}")
            g.attrs["hand"] = driver.info.hand
            g.attrs["sensor"] = driver.info.sensor
            g.attrs["fingers"] = list(driver.info.fingers)
            for finger in driver.info.fingers:
                fg = g.create_group(finger)
                fg.attrs["baseline_counts"] = baselines[name][finger]
                fg.attrs["agent"] = agent_of.get((name, finger), "")

    def new_column(self, key: str, first: Any) -> _Column:
        """The column ``key``, made (its rows shaped as ``first``) and registered for writing."""
        column = self._columns[key] = _Column(first)
        return column

    def record(self, time_s: float, readings: Mapping[str, Mapping[str, FingerReading]],
               commands: Mapping[str, Mapping[str, np.ndarray]], truth: Mapping[str, Any],
               compute_s: float) -> None:
        """One frame at ``time_s``: every finger's reading and the command it got (zeros if none),
        the simulator's truth if any; its exchange time NaN until :meth:`exchanged` gives it (a
        frame whose exchange never ended keeps NaN). Rows go into chunks made once, each finger's
        columns found once: a frame costs the copies."""
        times = self._times
        if times is None:
            times = self._times = self.new_column("time_s", time_s)
            self._computes = self.new_column("compute_s", compute_s)
            self._exchanges = self.new_column("exchange_s", 0.0)
        elif times.full:  # the chunk is done: its columns are written from now on
            self._pending += [(key, column.take()) for key, column in self._columns.items() if column.count]
        times.append(time_s)
        self._computes.append(compute_s)
        self._exchanges.append(np.nan)
        for name, by_finger in readings.items():
            mine, told = commands[name], truth.get(name) or {}
            for finger, r in by_finger.items():
                columns = self._fingers.get((name, finger))
                if columns is None:
                    columns = _FingerColumns(self, f"drivers/{name}/{finger}/")
                    self._fingers[(name, finger)] = columns
                columns.append(r, mine.get(finger), told.get(finger, {}))
        if self._pending:  # one column of the last full chunk written per frame: no frame waits for all
            self._write(*self._pending.pop(0))

    def exchanged(self, exchange_s: float) -> None:
        """The exchange time (s) of the frame :meth:`record` took in last."""
        exchanges = self._exchanges
        exchanges.rows[exchanges.count - 1] = exchange_s

    def _write(self, key: str, block: np.ndarray) -> None:
        ds = self._datasets.get(key)
        if ds is None:
            ds = self._file.create_dataset(key, data=block, maxshape=(None, *block.shape[1:]), chunks=True)
            self._datasets[key] = ds
        else:
            n = ds.shape[0]
            ds.resize(n + len(block), axis=0)
            ds[n:] = block
        if not self._pending:
            self._file.flush()

    def flush(self) -> None:
        """Everything recorded, written now."""
        self._pending += [(key, column.take()) for key, column in self._columns.items() if column.count]
        while self._pending:
            self._write(*self._pending.pop(0))

    def close(self, report: RunReport | None = None, events: Mapping[str, list] | None = None) -> None:
        """Write what is left, the report (None: the run failed) and each driver's watchdog events."""
        self.flush()
        if report is not None:
            self._file.attrs["report"] = json.dumps(report.as_dict())
        self._file.attrs["watchdog_events"] = json.dumps(dict(events or {}))
        self._file.close()


def read_log(path: str | Path) -> dict[str, Any]:
    """A run's log as arrays: ``{"time_s", "compute_s", "exchange_s", "report", "watchdog_events",
    "drivers": {driver:
    {finger: {"frame_counts", "joint_positions_rad", "joint_velocities_rad_s", "command_rad_s",
    "truth_*", "baseline_counts", "agent"}}}}``."""
    with h5py.File(path, "r") as f:
        # a run that ended before its first frame has none of them: empty arrays
        out: dict[str, Any] = {k: f[k][()] if k in f else np.zeros(0) for k in ("time_s", "compute_s",
                                                                                "exchange_s")}
        out["report"] = json.loads(f.attrs["report"]) if "report" in f.attrs else None
        out["finger_map"] = json.loads(f.attrs["finger_map"])
        out["watchdog_events"] = json.loads(f.attrs.get("watchdog_events", "{}"))
        out["drivers"] = {}
        for name, g in f["drivers"].items():
            out["drivers"][name] = {finger: {**{k: fg[k][()] for k in fg},
                                             "baseline_counts": fg.attrs["baseline_counts"],
                                             "agent": str(fg.attrs["agent"])}
                                    for finger, fg in g.items()}
    return out


def check_bridge_controller(controller: str) -> str:
    """``controller`` if the bridge can run it, else an error that says why: the ground-truth
    controllers (``oracle``, ``centralised``) exist only in the simulator."""
    check_choice("controller", controller, CONTROLLERS)
    if controller in GROUND_TRUTH_CONTROLLERS:
        raise FingersMarlError(f"controller={controller!r} is not allowed: {controller} uses the simulator's "
                               "ground truth; it cannot drive a hand through the bridge (choose one of "
                               f"{list(BRIDGE_CONTROLLERS)})")
    return controller


def finger_agents(driver_name: str, info: HandInfo, controller: str,
                  predictor: SlipPredictor | None = None) -> dict[str, FingerAgent]:
    """One agent per finger of a driver, named ``driver/finger``: the paper's law (``slip``) or the
    law with a release (``release``), each with the predictor of the hand's sensor, the pressure PID
    (``pressure``) or ``hold``. The ground-truth controllers are refused."""
    check_bridge_controller(controller)
    names = [f"{driver_name}/{f}" for f in info.fingers]
    if controller == "hold":
        return {name: HoldFinger(info.n_joints[f]) for name, f in zip(names, info.fingers, strict=True)}
    hand = get_hand_spec(info.hand)
    fingers = [hand.finger(f) for f in info.fingers]
    if controller == "pressure":
        return {name: PressureFinger(f) for name, f in zip(names, fingers, strict=True)}
    if predictor is None:
        raise FingersMarlError(f"controller {controller!r} needs a predictor for sensor {info.sensor!r}; "
                               "run `fingers-marl train`")
    make = ReleaseFinger if controller == "release" else SlipPredictiveFinger
    return {name: make(f, predictor) for name, f in zip(names, fingers, strict=True)}


class BridgeRunner:
    """Runs finger agents against hand drivers through a :class:`FingerMap`."""

    def __init__(self, drivers: Mapping[str, HandDriver], agents: Mapping[str, FingerAgent],
                 finger_map: FingerMap | None = None) -> None:
        if not drivers:
            raise FingersMarlError("drivers is empty; pass at least one hand driver")
        self.drivers = dict(drivers)
        self.finger_map = finger_map or FingerMap.every_finger(self.drivers)
        self.finger_map.check(self.drivers)
        mapped, given = set(self.finger_map.assignments), set(agents)
        if mapped != given:
            raise FingersMarlError(f"agents {sorted(given)} do not match the finger map's agents "
                                   f"{sorted(mapped)}: every mapped agent needs an agent object and no other")
        periods = {name: d.info.frame_period_s for name, d in self.drivers.items()}
        if len(set(periods.values())) > 1:
            raise FingersMarlError(f"the drivers frame at different periods {periods}; one runner runs one "
                                   "frame clock")
        self.agents = dict(agents)
        self.frame_period_s = next(iter(periods.values()))

    def run(self, frames: int, *, seed: int | None = None, realtime: bool = False,
            log_path: str | Path | None = None, overwrite: bool = False, progress: bool = False) -> RunReport:
        """Start every driver, reset every agent with its finger's baseline, run ``frames`` frames.

        ``realtime`` paces the frames on the wall clock here, for drivers that answer at once (a
        simulated hand in this process, a replay, an unclocked server); a clocked hand paces itself.
        SIGINT (Ctrl-C) or SIGTERM while the frames run ends the run between two frames with
        ``stopped_by="interrupted"``, its log closed, readable and as long as the report says (in
        the main thread the run takes both signals for its frames, and gives them back after); a
        KeyboardInterrupt raised in it otherwise ends it the same way, at that point of its frame.
        """
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise FingersMarlError(f"frames={frames!r} is not allowed; it must be an integer >= 1")
        readings = {name: d.start(seed) for name, d in self.drivers.items()}
        baselines = {name: d.baseline_counts() for name, d in self.drivers.items()}
        layouts = {}
        for agent, (name, finger) in self.finger_map.assignments.items():
            self.agents[agent].reset(baselines[name][finger])
            layouts[agent] = self.drivers[name].info.layout(finger)
        state, report, log = _Progress(frames), None, None
        try:
            try:
                with _stop_on_signals() as stop:
                    if log_path is not None:
                        log = RunLog(log_path, self.drivers, self.finger_map, baselines, seed=seed,
                                     overwrite=overwrite)
                    self._loop(state, readings, layouts, log, realtime, progress, stop)
            except KeyboardInterrupt:
                state.stopped_by = "interrupted"
            report = state.report(self.frame_period_s, realtime, log)
        finally:
            if log is not None:
                log.close(report, {name: d.events() for name, d in self.drivers.items()})
        return report

    def _loop(self, state: _Progress, readings: dict, layouts: dict, log: RunLog | None, realtime: bool,
              progress: bool, stop: threading.Event) -> None:
        from fingers_marl.progress import ProgressBar

        period = self.frame_period_s
        previous_time = 0.0
        for k in ProgressBar(range(len(state.compute)), desc="bridge", unit="frame", disable=not progress):
            if stop.is_set():
                state.stopped_by = "interrupted"
                return
            t0 = time.perf_counter()
            frame_time = _frame_time(readings)
            if k:
                state.skipped += max(0, round((frame_time - previous_time) / period) - 1)
            previous_time = frame_time
            commands: dict[str, dict[str, np.ndarray]] = {name: {} for name in self.drivers}
            for agent, (name, finger) in self.finger_map.assignments.items():
                r = readings[name][finger]
                observation = layouts[agent].compose(r.frame_counts, r.joint_positions_rad,
                                                     r.joint_velocities_rad_s)
                commands[name][finger] = self.agents[agent].act(observation)
            t1 = time.perf_counter()
            ending = any(d.done for d in self.drivers.values())  # nothing more to exchange
            if not ending:
                for name, d in self.drivers.items():
                    d.send(commands[name])
            t2 = time.perf_counter()
            if log is not None:  # while the hand steps: not in the agents' next period
                log.record(frame_time, readings, commands,
                           {name: d.ground_truth() for name, d in self.drivers.items()}, t1 - t0)
            t3 = time.perf_counter()
            if not ending:
                readings = {name: d.receive() for name, d in self.drivers.items()}
            exchange_s = t2 - t1 + time.perf_counter() - t3
            if log is not None:
                log.exchanged(exchange_s)
            state.compute[k], state.exchange[k] = t1 - t0, exchange_s
            state.done = k + 1
            state.overruns += t1 - t0 > period
            if ending:
                state.stopped_by = "driver"
                return
            if realtime:
                wait = state.started + state.done * period - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)


@contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """An event that SIGINT and SIGTERM set while the block runs (the main thread only: elsewhere
    signals cannot be taken, and the event is never set); the previous handlers come back after."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, lambda signum, frame: stop.set())
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class _Progress:
    """A run's counts as it goes (so an interrupted run reports the frames it did)."""

    def __init__(self, frames: int) -> None:
        self.compute, self.exchange = np.zeros(frames), np.zeros(frames)
        self.done, self.overruns, self.skipped, self.stopped_by = 0, 0, 0, "frames"
        self.started, self.cpu_started = time.perf_counter(), time.process_time()

    def report(self, period: float, realtime: bool, log: RunLog | None) -> RunReport:
        wall, cpu = time.perf_counter() - self.started, time.process_time() - self.cpu_started
        done = self.done
        empty = np.zeros(1)  # an interrupted run before its first frame: times of zero
        compute, exchange = (self.compute[:done], self.exchange[:done]) if done else (empty, empty)
        return RunReport(
            frames=done, stopped_by=self.stopped_by, frame_period_ms=period * 1e3, realtime=realtime,
            overruns=int(self.overruns), skipped_frames=self.skipped,
            compute_ms_p50=float(np.median(compute) * 1e3),
            compute_ms_p99=float(np.percentile(compute, 99) * 1e3),
            exchange_ms_p50=float(np.median(exchange) * 1e3),
            exchange_ms_p99=float(np.percentile(exchange, 99) * 1e3),
            realtime_factor=(done + self.skipped) * period / wall if wall > 0 else float("inf"),
            cpu_ms_per_frame=cpu / done * 1e3 if done else 0.0,
            log_path=str(log.path) if log is not None else None)
