"""The hand-side watchdog: a finger without a fresh, valid command holds still.

It sits next to the hand (the server wraps every served driver in a :class:`GuardedHand`; a real
hand's own loop can use one the same way), so it holds whatever happens to the agents or the
network. Per finger, each hand tick:

- a command older than ``deadline_frames`` ticks (a stalled or slow client, lost packets),
- a command that is not finite, has the wrong length or exceeds a joint's velocity limit,
- a lost or closed client,
- a sensor that has delivered no new frame for ``deadline_frames`` ticks (dropped frames, unplugged,
  or frozen: a frame equal to the last in every channel is no new frame, as a live sensor's noise
  never repeats a whole frame),

makes that finger hold still (zero joint velocity) and records why (:class:`WatchdogEvent`, also on
the ``fingers_marl.bridge`` logger). The finger resumes only on a fresh valid command given after
the cause went away.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np

from fingers_marl.bridge.drivers import FingerReading, HandDriver
from fingers_marl.errors import FingersMarlError

LOG = logging.getLogger("fingers_marl.bridge")

#: a command this many hand ticks old is stale: a few sensor periods (5 ms at the BioTac SP's 1 kHz,
#: 50 ms at the BioTac's 100 Hz), so a client that misses a frame or two keeps its finger moving and
#: one that stalls stops it within a few frames
DEFAULT_DEADLINE_FRAMES = 5

NO_COMMAND = "no command yet"
STALE = "stale command"
INVALID = "invalid command"
CLIENT_LOST = "client lost"
CLIENT_CLOSED = "client closed"
SENSOR_SILENT = "sensor silent"


@dataclass(frozen=True)
class WatchdogEvent:
    """A finger starting (``hold``) or ending (``resume``) a hold, at a hand tick."""

    tick: int
    finger: str
    action: str  # "hold" or "resume"
    reason: str  # why it holds (for a resume, why it held)
    detail: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


class Watchdog:
    """Per finger, the newest valid command and the tick it came at; what each finger runs now."""

    def __init__(self, n_joints: dict[str, int], velocity_limits_rad_s: dict[str, np.ndarray],
                 deadline_frames: int = DEFAULT_DEADLINE_FRAMES) -> None:
        if isinstance(deadline_frames, bool) or not isinstance(deadline_frames, int) or deadline_frames < 1:
            raise FingersMarlError(f"deadline_frames={deadline_frames!r} is not allowed; it must be an "
                                   "integer >= 1 (hand ticks)")
        self.deadline_frames = deadline_frames
        self.n_joints = dict(n_joints)
        self._limits = {f: np.asarray(v, dtype=float) for f, v in velocity_limits_rad_s.items()}
        self._command: dict[str, np.ndarray | None] = dict.fromkeys(self.n_joints)
        self._stamp = dict.fromkeys(self.n_joints, 0)
        self.holding: dict[str, str | None] = dict.fromkeys(self.n_joints, NO_COMMAND)
        self._silent_ticks = dict.fromkeys(self.n_joints, 0)
        self.events: list[WatchdogEvent] = []

    def _hold(self, tick: int, finger: str, reason: str, detail: str = "") -> None:
        self._command[finger] = None
        if self.holding[finger] != reason:
            self.holding[finger] = reason
            self._record(WatchdogEvent(tick, finger, "hold", reason, detail))

    def _record(self, event: WatchdogEvent) -> None:
        self.events.append(event)
        level = logging.INFO if event.action == "resume" or event.reason == CLIENT_CLOSED else logging.WARNING
        LOG.log(level, "tick %d: finger %s %s (%s)%s", event.tick, event.finger, event.action, event.reason,
                f": {event.detail}" if event.detail else "")

    def submit(self, finger: str, qdot: np.ndarray, tick: int) -> str | None:
        """Take ``finger``'s command at hand tick ``tick``; returns why it was refused, else None."""
        a = np.asarray(qdot, dtype=float)
        n = self.n_joints[finger]
        if self.holding[finger] == SENSOR_SILENT and self._silent_ticks[finger]:
            return "its sensor is silent: the finger holds until a command after the sensor's next frame"
        if a.shape != (n,) or not np.isfinite(a).all():
            problem = f"{a.tolist()!r} is not {n} finite joint velocities (rad/s)"
        elif (np.abs(a) > self._limits[finger]).any():
            problem = f"{a.tolist()!r} exceeds the joints' limits {self._limits[finger].tolist()} rad/s"
        else:
            self._command[finger], self._stamp[finger] = a, tick
            return None
        self._hold(tick, finger, INVALID, problem)
        return problem

    def release(self, fingers, tick: int, reason: str) -> None:
        """``fingers``' client is gone (``CLIENT_LOST`` or ``CLIENT_CLOSED``): they hold still."""
        for finger in fingers:
            self._hold(tick, finger, reason)

    def sensor_delivered(self, finger: str, delivered: bool) -> None:
        self._silent_ticks[finger] = 0 if delivered else self._silent_ticks[finger] + 1

    def commands(self, tick: int) -> dict[str, np.ndarray]:
        """What each finger runs for the step from ``tick``: its command, or zeros while it holds."""
        out = {}
        for finger, n in self.n_joints.items():
            command = self._command[finger]
            if self._silent_ticks[finger] >= self.deadline_frames:
                self._hold(tick, finger, SENSOR_SILENT, f"no frame for {self._silent_ticks[finger]} ticks")
            elif command is not None and tick - self._stamp[finger] >= self.deadline_frames:
                self._hold(tick, finger, STALE, f"the newest came at tick {self._stamp[finger]}")
            elif command is not None and self.holding[finger] is not None:
                if self.holding[finger] != NO_COMMAND:
                    self._record(WatchdogEvent(tick, finger, "resume", self.holding[finger]))
                self.holding[finger] = None
            command = self._command[finger]
            out[finger] = command if command is not None and self.holding[finger] is None else np.zeros(n)
        return out


class GuardedHand:
    """A :class:`HandDriver` behind a :class:`Watchdog`: commands are submitted finger by finger
    whenever they come, and every :meth:`tick` steps the hand with what the watchdog lets through."""

    def __init__(self, driver: HandDriver, deadline_frames: int = DEFAULT_DEADLINE_FRAMES) -> None:
        self.driver = driver
        info = driver.info
        self._limits = {f: info.velocity_limits_rad_s(f) for f in info.fingers}
        self.deadline_frames = deadline_frames
        self.watchdog = Watchdog(info.n_joints, self._limits, deadline_frames)
        self.tick_count = 0
        self.readings: dict[str, FingerReading] = {}

    def start(self, seed: int | None) -> dict[str, FingerReading]:
        """Start the hand; every finger holds until its first command. The events of earlier starts
        are kept (their ticks count from their own start)."""
        events = self.watchdog.events
        self.watchdog = Watchdog(self.driver.info.n_joints, self._limits, self.deadline_frames)
        self.watchdog.events = events
        self.tick_count = 0
        self.readings = self.driver.start(seed)
        return self.readings

    def submit(self, finger: str, qdot: np.ndarray) -> str | None:
        return self.watchdog.submit(finger, qdot, self.tick_count)

    def release(self, fingers, reason: str) -> None:
        self.watchdog.release(fingers, self.tick_count, reason)

    def tick(self) -> dict[str, FingerReading]:
        """One hand step with the watchdog's commands; the new frame of every finger."""
        previous = self.readings
        self.readings = self.driver.exchange(self.watchdog.commands(self.tick_count))
        for finger, reading in self.readings.items():
            frozen = np.array_equal(reading.frame_counts, previous[finger].frame_counts)
            self.watchdog.sensor_delivered(finger, reading.delivered and not frozen)
        self.tick_count += 1
        return self.readings

    @property
    def events(self) -> list[WatchdogEvent]:
        return self.watchdog.events
