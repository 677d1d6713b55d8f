"""Hand drivers: what the bridge's finger agents read and command, hand by hand.

A driver speaks for one hand, finger by finger, in the terms a real hand's controller has: each
finger's raw sensor frame and joint state in, each finger's joint velocity command out, one exchange
per sensor frame. :class:`SimHandDriver` puts a simulated hand behind that interface (a
:class:`~fingers_marl.fingers_env.FingersEnv`), :class:`ReplayHandDriver` plays a logged run back, and
:class:`~fingers_marl.bridge.remote.RemoteHandDriver` talks to a hand server on another process
or machine. A real hand's driver implements :class:`HandDriver` the same way.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from fingers_marl.bridge.reading import FingerReading
from fingers_marl.errors import FingersMarlError
from fingers_marl.fingers_env import EnvConfig, FingersEnv
from fingers_marl.layout import ObservationLayout
from fingers_marl.sensors import get_sensor_spec
from fingers_marl.spec.hands import get_hand_spec


def sensor_fault_value(fault: str, value: float | int | str) -> float | int | str:
    """A fault's value given as text on a command line: a drop's probability as a number, a stuck
    channel's index if it is a number, else as given (a channel name, ``all``)."""
    if not isinstance(value, str):
        return value
    if fault == "drop":
        try:
            return float(value)
        except ValueError:
            return value  # the env names it
    return int(value) if value.isdigit() else value


@dataclass(frozen=True)
class HandInfo:
    """What a driver drives: fixed for the driver's life."""

    hand: str  # hand spec name (its kinematics are the agents' model of the fingers)
    sensor: str  # sensor spec name ("biotac", "biotac_sp")
    fingers: tuple[str, ...]  # finger names, in the hand's order
    n_joints: dict[str, int]  # actuated joints per finger (the length of its command)
    frame_period_s: float  # one exchange per sensor frame

    def layout(self, finger: str) -> ObservationLayout:
        """How ``finger``'s reading reads as a finger agent's observation (raw counts, as the env's)."""
        return ObservationLayout(get_sensor_spec(self.sensor), self.n_joints[finger])

    def velocity_limits_rad_s(self, finger: str) -> np.ndarray:
        """Each actuated joint's velocity limit (the hand spec's): a command beyond it is refused."""
        joints = get_hand_spec(self.hand).finger(finger).actuated_joints
        return np.array([j.max_velocity_rad_s for j in joints])

    def as_dict(self) -> dict:
        """Plain numbers and strings, for the wire."""
        return {"hand": self.hand, "sensor": self.sensor, "fingers": list(self.fingers),
                "n_joints": dict(self.n_joints), "frame_period_s": self.frame_period_s}

    @staticmethod
    def from_dict(d: dict) -> HandInfo:
        try:
            info = HandInfo(hand=str(d["hand"]), sensor=str(d["sensor"]),
                            fingers=tuple(map(str, d["fingers"])),
                            n_joints={str(f): int(n) for f, n in d["n_joints"].items()},
                            frame_period_s=float(d["frame_period_s"]))
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise FingersMarlError(f"hand info {d!r} is not a hand's description ({error})") from None
        get_hand_spec(info.hand)  # names this version knows, else a clear error
        get_sensor_spec(info.sensor)
        return info

    def only(self, fingers: tuple[str, ...]) -> HandInfo:
        """The same hand seen through ``fingers`` alone."""
        return HandInfo(self.hand, self.sensor, fingers, {f: self.n_joints[f] for f in fingers},
                        self.frame_period_s)


def nothing_sent() -> FingersMarlError:
    """The error of a :meth:`HandDriver.receive` with no :meth:`HandDriver.send` before it."""
    return FingersMarlError("receive() before send(); send this frame's commands first")


class HandDriver(ABC):
    """One hand, finger by finger. Fingers left out of a command hold still (zero velocity)."""

    info: HandInfo

    @abstractmethod
    def start(self, seed: int | None = None) -> dict[str, FingerReading]:
        """Begin a session (a simulated hand builds its scene); the first frame of every finger."""

    @abstractmethod
    def baseline_counts(self) -> dict[str, np.ndarray]:
        """Each finger's rest frame (grounding baseline), known once :meth:`start` returned."""

    @abstractmethod
    def exchange(self, commands: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        """Send joint velocity commands (rad/s) and return the next frame of every finger."""

    def send(self, commands: dict[str, np.ndarray]) -> None:
        """The first half of :meth:`exchange`: hand the commands over; :meth:`receive` returns the
        frame they lead to. A driver whose hand steps on its own (a served hand) sends at once, so
        the runner's bookkeeping runs while the hand steps, not inside the agents' next period;
        by default the commands wait for :meth:`receive`."""
        self._sent_commands = commands

    def receive(self) -> dict[str, FingerReading]:
        """The second half of :meth:`exchange`: the next frame of every finger."""
        commands = getattr(self, "_sent_commands", None)
        if commands is None:
            raise nothing_sent()
        self._sent_commands = None
        return self.exchange(commands)

    @property
    def done(self) -> bool:
        """True when the hand can go on no longer (a simulated object dropped, a log ran out)."""
        return False

    def ground_truth(self) -> dict[str, dict[str, float]] | None:
        """Per finger, what only a simulator knows (true normal force, true slip), for the log;
        never handed to an agent. None for a real hand."""
        return None

    @abstractmethod
    def close(self) -> None:
        """Release the hand."""

    def events(self) -> list[dict]:
        """The hand-side watchdog's holds and resumes so far (a served hand's), for the log."""
        return []

    def check_commands(self, commands: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Known fingers, the right lengths, finite values: else a FingersMarlError naming them."""
        checked = {}
        for finger, qdot in commands.items():
            if finger not in self.info.n_joints:
                raise FingersMarlError(f"command for finger {finger!r}, which this hand does not drive; "
                                       f"its fingers are {list(self.info.fingers)}")
            a = np.asarray(qdot, dtype=float)
            n = self.info.n_joints[finger]
            if a.shape != (n,) or not np.isfinite(a).all():
                raise FingersMarlError(f"command for finger {finger!r} is {a.tolist()!r}; it needs {n} "
                                       "finite joint velocities (rad/s)")
            checked[finger] = a
        return checked


class SimHandDriver(HandDriver):
    """A simulated hand behind the driver interface: one env step per exchange.

    The readings are cut from the env's observations (raw counts, so ``ground_observations`` must
    be off); human agents, if the scene has them, run their scripted policies.
    """

    def __init__(self, config: EnvConfig | None = None, **overrides: Any) -> None:
        self.env = FingersEnv(config, **overrides)
        if self.env.config.ground_observations:
            raise FingersMarlError("ground_observations=True is not allowed for a hand driver; a hand "
                                   "reports raw counts and the agents ground them")
        env = self.env
        self._agent = {finger: agent for agent, finger in env.agent_finger.items()}
        self.info = HandInfo(hand=env.config.hand, sensor=env.sensor_spec.name, fingers=env.fingers,
                             n_joints={f: env.action_space(a).shape[0] for f, a in self._agent.items()},
                             frame_period_s=env.dt_s)
        self._dtype = env.sensor_spec.dtype
        self._infos: dict[str, dict] = {}
        self._started = False
        self.sensor_faults: list[tuple[str, str, float | int | str]] = []  # (finger, fault, value)

    def _readings(self, observations: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        lay = self.env.layout
        delivered = dict(zip(self.env.fingers, self.env.sensor_delivered, strict=True))
        return {finger: FingerReading(time_s=self._infos[agent]["time_s"],
                                      frame_counts=lay.frame_counts(observations[agent]).astype(self._dtype),
                                      joint_positions_rad=lay.joint_positions_rad(observations[agent]).astype(float),
                                      joint_velocities_rad_s=lay.joint_velocities_rad_s(observations[agent])
                                      .astype(float), delivered=bool(delivered[finger]))
                for finger, agent in self._agent.items()}

    def set_sensor_fault(self, finger: str, fault: str, value: float | int | str) -> None:
        """Switch a sensor fault on for ``finger``, now (if started) and at every later start
        (``FingersEnv.inject_sensor_fault``: ``drop`` loses each frame with probability ``value``,
        ``stick`` holds frame channel ``value``, an index or a channel name, at the value it has
        next; ``all``: the whole sensor freezes). Values may be text, as on a command line."""
        value = sensor_fault_value(fault, value)
        self.env.check_sensor_fault(finger, fault, value)
        if self._started:
            self.env.inject_sensor_fault(finger, fault, value)
        self.sensor_faults.append((finger, fault, value))

    def start(self, seed: int | None = None) -> dict[str, FingerReading]:
        observations, self._infos = self.env.reset(seed=seed)
        for fault in self.sensor_faults:
            self.env.inject_sensor_fault(*fault)
        self._baselines = {finger: self._infos[agent]["baseline_counts"].copy()
                           for finger, agent in self._agent.items()}
        self._started = True
        return self._readings(observations)

    def baseline_counts(self) -> dict[str, np.ndarray]:
        self._require_started("baseline_counts")
        return {finger: baseline.copy() for finger, baseline in self._baselines.items()}

    def _require_started(self, call: str) -> None:
        if not self._started:
            raise FingersMarlError(f"{call}() before start(); call start() first")

    def exchange(self, commands: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        self._require_started("exchange")
        if self.done:
            raise FingersMarlError("the simulated episode has ended (object dropped or max_cycles); "
                                   "call start() for a new one")
        commands = self.check_commands(commands)
        actions = {agent: commands.get(finger, np.zeros(self.info.n_joints[finger]))
                   for finger, agent in self._agent.items()}
        observations, _, _, _, self._infos = self.env.step(actions)
        return self._readings(observations)

    @property
    def done(self) -> bool:
        return not self.env.agents

    def ground_truth(self) -> dict[str, dict[str, float]]:
        return {finger: {"normal_force_n": self._infos[agent]["normal_force_n"],
                         "slip": float(self._infos[agent]["slip"]),
                         "object_displacement_m": self._infos[agent]["object_displacement_m"]}
                for finger, agent in self._agent.items()}

    def close(self) -> None:
        self.env.close()


class ReplayHandDriver(HandDriver):
    """A logged bridge run played back frame by frame, whatever the agents command (and whatever
    seed ``start`` gets: the log is what it is).

    For trying an agent offline on frames a real hand recorded: the agent's new commands go to the
    new run's log beside the old ones (:func:`fingers_marl.bridge.runner.read_log`).
    """

    def __init__(self, log_path: str | Path, driver: str | None = None) -> None:
        path = Path(log_path)
        if not path.is_file():
            raise FingersMarlError(f"log_path={str(path)!r} is not a file; pass a bridge run's log (.h5)")
        try:
            with h5py.File(path, "r") as f:
                self._read(f, str(path), driver)
        except FingersMarlError:
            raise
        except (OSError, KeyError, ValueError, TypeError, AttributeError) as error:
            raise FingersMarlError(f"log_path={str(path)!r} is not a readable bridge log: corrupt or "
                                   f"truncated ({error})") from None
        get_sensor_spec(self.info.sensor)  # a log of a sensor this version does not know fails here
        self._next = 0

    def _read(self, f: h5py.File, path: str, driver: str | None) -> None:
        if "drivers" not in f or "frame_period_s" not in f.attrs:
            raise FingersMarlError(f"log_path={path!r} is an HDF5 file but not a bridge log (no drivers, "
                                   "no frame period); pass a log that `fingers-marl bridge --log` wrote")
        if "time_s" not in f:
            raise FingersMarlError(f"log_path={path!r} holds no frames (its run ended before its first "
                                   "frame)")
        drivers = sorted(f["drivers"])
        if driver is None and len(drivers) == 1:
            driver = drivers[0]
        if driver not in drivers:
            raise FingersMarlError(f"driver={driver!r} is not allowed; the log holds drivers {drivers}")
        g = f["drivers"][driver]
        fingers = tuple(g.attrs["fingers"].tolist())
        self.info = HandInfo(hand=str(g.attrs["hand"]), sensor=str(g.attrs["sensor"]), fingers=fingers,
                             n_joints={fi: int(g[fi]["joint_positions_rad"].shape[1]) for fi in fingers},
                             frame_period_s=float(f.attrs["frame_period_s"]))
        self._time = f["time_s"][()]
        self._frames = {fi: g[fi]["frame_counts"][()] for fi in fingers}
        self._q = {fi: g[fi]["joint_positions_rad"][()] for fi in fingers}
        self._qd = {fi: g[fi]["joint_velocities_rad_s"][()] for fi in fingers}
        self._baselines = {fi: g[fi].attrs["baseline_counts"] for fi in fingers}
        lengths = {len(self._time), *(len(v) for v in (*self._frames.values(), *self._q.values()))}
        if len(lengths) != 1:
            raise FingersMarlError(f"log_path={path!r} is truncated: its columns hold {sorted(lengths)} "
                                   "frames")

    def _reading(self, k: int) -> dict[str, FingerReading]:
        return {fi: FingerReading(float(self._time[k]), self._frames[fi][k], self._q[fi][k], self._qd[fi][k])
                for fi in self.info.fingers}

    def start(self, seed: int | None = None) -> dict[str, FingerReading]:
        self._next = 1
        return self._reading(0)

    def baseline_counts(self) -> dict[str, np.ndarray]:
        return {fi: b.copy() for fi, b in self._baselines.items()}

    def exchange(self, commands: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        self.check_commands(commands)
        if self.done:
            raise FingersMarlError(f"the log ends after {len(self._time)} frames")
        k = self._next
        self._next += 1
        return self._reading(k)

    @property
    def done(self) -> bool:
        return self._next >= len(self._time)

    def close(self) -> None:
        pass  # the log was read whole when the driver was made
