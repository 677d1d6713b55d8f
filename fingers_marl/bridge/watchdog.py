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
- one channel of a sensor that keeps its count through ``stuck_frames`` new frames in a row while
  frames come (a stuck ADC channel: :data:`STUCK_CHANNEL_RULE` says which channels and why that many),

makes that finger hold still (zero joint velocity) and records why (:class:`WatchdogEvent`, also on
the ``fingers_marl.bridge`` logger). The finger resumes only on a fresh valid command given after
the cause went away.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass

import numpy as np

from fingers_marl.bridge.drivers import FingerReading, HandDriver
from fingers_marl.errors import FingersMarlError
from fingers_marl.sensors import COUNT_MAX, COUNT_MIN, get_sensor_spec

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
SENSOR_STUCK = "sensor channel stuck"


@dataclass(frozen=True)
class StuckChannelRule:
    """When one channel of a live sensor counts as stuck: it kept its count through ``frames`` new
    frames in a row, which its noise alone does with a chance below ``false_alarm_per_channel_frame``
    (repeats taken as independent from frame to frame, each with ``repeat_probability``)."""

    channels: tuple[str, ...]  # the sensor's channel groups watched
    repeat_probability: float  # the most often a live channel repeats its count on the next frame
    false_alarm_per_channel_frame: float
    reason: str

    @property
    def frames(self) -> int:
        return math.ceil(math.log(self.false_alarm_per_channel_frame) / math.log(self.repeat_probability))


#: Electrodes and Pac carry noise on every frame (docs/sources.md section 2: rest noise 4..7 counts
#: per sensor's electrodes, 9..12 on Pac); Pdc (rest noise down to 0.06 counts), Tdc and Tac (200 Hz
#: on the SP) keep one count for hundreds of frames at rest (Pdc 864 frames in the shipped
#: recording), so they are not watched. ``tests/test_bridge_watchdog.py`` recomputes the figures.
STUCK_CHANNEL_RULE = StuckChannelRule(
    channels=("pac", "electrodes"),
    repeat_probability=0.36,
    false_alarm_per_channel_frame=1e-9,
    reason="the shipped BioTac SP rest recording (fingers_marl/data/biotacsp_rest_5sensors.csv, 3 live "
           "sensors, 977 frames at 100 Hz): a live electrode repeats its count from one frame to the "
           "next on 33..35 % of the frames (0.36 taken), its longest run 8 new frames unchanged; Pac "
           "repeats less (longest 2). The sensor model at its own rate: 4..6 %, longest 4. 1e-9 per "
           "channel and frame: 60 s of five BioTac SPs at 1 kHz, 7.2 million electrode frames, trips "
           "on noise with a chance below 1 %",
)
#: new frames a watched channel may keep its count before the finger holds (21: 0.36 ** 21 < 1e-9)
STUCK_CHANNEL_FRAMES = STUCK_CHANNEL_RULE.frames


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
                 deadline_frames: int = DEFAULT_DEADLINE_FRAMES, *, sensor: str | None = None,
                 stuck_frames: int = STUCK_CHANNEL_FRAMES) -> None:
        """``sensor`` (a sensor spec name) switches the stuck-channel check on for its
        :data:`STUCK_CHANNEL_RULE` channels; frames come through :meth:`sensor_frame`."""
        for name, value, unit in (("deadline_frames", deadline_frames, "hand ticks"),
                                  ("stuck_frames", stuck_frames, "new sensor frames")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise FingersMarlError(f"{name}={value!r} is not allowed; it must be an integer >= 1 "
                                       f"({unit})")
        self.deadline_frames, self.stuck_frames = deadline_frames, stuck_frames
        self.n_joints = dict(n_joints)
        self._limits = {f: np.asarray(v, dtype=float) for f, v in velocity_limits_rad_s.items()}
        self._command: dict[str, np.ndarray | None] = dict.fromkeys(self.n_joints)
        self._stamp = dict.fromkeys(self.n_joints, 0)
        self.holding: dict[str, str | None] = dict.fromkeys(self.n_joints, NO_COMMAND)
        self._silent_ticks = dict.fromkeys(self.n_joints, 0)
        self.events: list[WatchdogEvent] = []
        spec = None if sensor is None else get_sensor_spec(sensor)
        self._watched = np.array([], dtype=int) if spec is None else np.concatenate(
            [np.arange(spec.frame_len)[spec.channel_slices[c]] for c in STUCK_CHANNEL_RULE.channels])
        self._channel_names = () if spec is None else spec.channel_names
        self._last_frame: dict[str, np.ndarray | None] = dict.fromkeys(self.n_joints)
        self._unchanged = {f: np.zeros(self._watched.size, dtype=int) for f in self.n_joints}
        self._longest_run = dict.fromkeys(self.n_joints, 0)  # each finger's longest run now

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
        if self.holding[finger] == SENSOR_STUCK and (stuck := self._stuck_channel(finger)):
            return f"its sensor's {stuck}: the finger holds until a command after the channel moves again"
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
        """Whether ``finger``'s sensor gave a new frame this tick (for a driver that knows no more)."""
        self._silent_ticks[finger] = 0 if delivered else self._silent_ticks[finger] + 1

    def sensor_frame(self, finger: str, frame_counts: np.ndarray, delivered: bool = True) -> None:
        """``finger``'s reading of this tick (the first, at start, is only kept): a frame not
        delivered or equal to the last in every channel is no new frame; in a new frame, each watched
        channel that kept its count (not at a limit of the range, where a clipped channel stays)
        adds one to its run, any other starts it again."""
        frame = np.asarray(frame_counts)
        last = self._last_frame[finger]
        if last is None:
            self._last_frame[finger] = frame.copy()
            return
        new = bool(delivered) and not (frame.shape == last.shape and (frame == last).all())
        self.sensor_delivered(finger, new)
        if not new:
            return
        watched, last_watched = frame[self._watched], last[self._watched]
        kept = (watched == last_watched) & (watched > COUNT_MIN) & (watched < COUNT_MAX)
        runs = self._unchanged[finger]
        runs += 1
        runs *= kept
        self._longest_run[finger] = int(runs.max(initial=0))
        self._last_frame[finger] = frame.copy()

    def _stuck_channel(self, finger: str) -> str:
        """The first watched channel of ``finger`` stuck for ``stuck_frames`` new frames, said in
        words, or "" if none is."""
        if self._longest_run[finger] < self.stuck_frames:
            return ""
        runs = self._unchanged[finger]
        stuck = np.flatnonzero(runs >= self.stuck_frames)
        index = int(self._watched[stuck[0]])
        return (f"channel {self._channel_names[index]} (frame index {index}) unchanged for "
                f"{int(runs[stuck[0]])} new frames")

    def commands(self, tick: int) -> dict[str, np.ndarray]:
        """What each finger runs for the step from ``tick``: its command, or zeros while it holds."""
        out = {}
        for finger, n in self.n_joints.items():
            command = self._command[finger]
            stuck = self._stuck_channel(finger)
            if self._silent_ticks[finger] >= self.deadline_frames:
                self._hold(tick, finger, SENSOR_SILENT, f"no frame for {self._silent_ticks[finger]} ticks")
            elif stuck:
                self._hold(tick, finger, SENSOR_STUCK, stuck)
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

    def __init__(self, driver: HandDriver, deadline_frames: int = DEFAULT_DEADLINE_FRAMES,
                 stuck_frames: int = STUCK_CHANNEL_FRAMES) -> None:
        self.driver = driver
        info = driver.info
        self._limits = {f: info.velocity_limits_rad_s(f) for f in info.fingers}
        self.deadline_frames, self.stuck_frames = deadline_frames, stuck_frames
        self.watchdog = self._new_watchdog()
        self.tick_count = 0
        self.readings: dict[str, FingerReading] = {}

    def start(self, seed: int | None) -> dict[str, FingerReading]:
        """Start the hand; every finger holds until its first command. The events of earlier starts
        are kept (their ticks count from their own start)."""
        events = self.watchdog.events
        self.watchdog = self._new_watchdog()
        self.watchdog.events = events
        self.tick_count = 0
        self.readings = self.driver.start(seed)
        for finger, reading in self.readings.items():
            self.watchdog.sensor_frame(finger, reading.frame_counts)
        return self.readings

    def _new_watchdog(self) -> Watchdog:
        info = self.driver.info
        return Watchdog(info.n_joints, self._limits, self.deadline_frames, sensor=info.sensor,
                        stuck_frames=self.stuck_frames)

    def submit(self, finger: str, qdot: np.ndarray) -> str | None:
        return self.watchdog.submit(finger, qdot, self.tick_count)

    def release(self, fingers, reason: str) -> None:
        self.watchdog.release(fingers, self.tick_count, reason)

    def tick(self) -> dict[str, FingerReading]:
        """One hand step with the watchdog's commands; the new frame of every finger."""
        self.readings = self.driver.exchange(self.watchdog.commands(self.tick_count))
        for finger, reading in self.readings.items():
            self.watchdog.sensor_frame(finger, reading.frame_counts, reading.delivered)
        self.tick_count += 1
        return self.readings

    @property
    def events(self) -> list[WatchdogEvent]:
        return self.watchdog.events
