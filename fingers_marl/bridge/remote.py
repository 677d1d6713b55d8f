"""A hand server and its client: a hand driven from another process or machine.

:func:`serve_hand` puts any :class:`~fingers_marl.bridge.drivers.HandDriver` (a real hand's, or the
simulated hand) on a socket; :class:`RemoteHandDriver` is the driver on the other end. The messages
are ``(operation, payload)`` pairs over :mod:`multiprocessing.connection`, authenticated with a
shared key (the payloads are pickled, so serve only on networks you trust):

=============  ===============================  =========================================
operation      payload                          answer
=============  ===============================  =========================================
``info``       None                             the driver's :class:`HandInfo`
``start``      seed (int or None)               (readings, ground truth or None)
``baseline``   None                             finger -> rest frame
``exchange``   finger -> joint velocities       (readings, done, ground truth or None)
``stats``      None                             the frame clock's ticks, late ticks, wall
                                                time and real-time factor (None unclocked)
``close``      None                             None; the server ends the connection
=============  ===============================  =========================================

Every answer is ``("ok", value)`` or ``("error", message)``; the client raises the message.

Unclocked (the default), the hand steps once per exchange: client and hand in lockstep, as fast as
both go, reproducible frame for frame. With ``realtime=True`` the hand runs on its own frame clock,
as a real hand does: it steps every frame period with the newest commands it has, and an exchange
hands over the client's commands and waits for the next frame. A client slower than the frame
rate then misses frames (the readings' ``time_s`` shows the gaps) instead of slowing the hand.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Client, Connection, Listener
from typing import Any

import numpy as np

from fingers_marl.bridge.drivers import FingerReading, HandDriver, HandInfo
from fingers_marl.errors import FingersMarlError

#: the key a server and client share unless told another
DEFAULT_AUTHKEY = b"fingers-marl"


class _Clock:
    """A served hand on the frame clock: a thread steps the driver every frame period with the
    newest commands (held until new ones come, as a real hand's controller holds them), whatever
    the client does; an exchange leaves the client's commands and waits for the next frame."""

    def __init__(self, driver: HandDriver) -> None:
        self.driver = driver
        self.period_s = driver.info.frame_period_s
        self._lock = threading.Condition()
        self._commands: dict[str, np.ndarray] = {}
        self.ticks = 0  # frames stepped since start
        self.late_ticks = 0  # ticks that came a whole period late
        self._sent = 0  # the newest frame the client has (its tick)
        self._readings: dict[str, FingerReading] = {}
        self._truth = None
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started_at = 0.0

    def start(self, seed: int | None) -> tuple[dict[str, FingerReading], Any]:
        self.stop()
        readings = self.driver.start(seed)
        self._commands, self.ticks, self.late_ticks, self._sent = {}, 0, 0, 0
        self._readings, self._truth, self._error = readings, self.driver.ground_truth(), None
        self._stop.clear()
        self._started_at = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name="hand clock", daemon=True)
        self._thread.start()
        return readings, self._truth

    def _run(self) -> None:
        next_tick = self._started_at + self.period_s
        while not self._stop.is_set() and not self.driver.done:
            wait = next_tick - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            elif wait < -self.period_s:  # a whole period behind: count it, and keep time from now
                self.late_ticks += 1
                next_tick = time.perf_counter()
            with self._lock:
                commands = dict(self._commands)
            try:
                readings = self.driver.exchange(commands)
            except FingersMarlError as error:
                with self._lock:
                    self._error = str(error)
                    self._lock.notify_all()
                return
            with self._lock:
                self._readings, self._truth = readings, self.driver.ground_truth()
                self.ticks += 1
                self._lock.notify_all()
            next_tick += self.period_s

    def exchange(self, commands: dict[str, np.ndarray]) -> tuple[dict[str, FingerReading], bool, Any]:
        if self._thread is None:
            raise FingersMarlError("exchange() before start(); call start() first")
        with self._lock:
            self._commands = commands
            while self.ticks <= self._sent and self._error is None and self._thread.is_alive():
                self._lock.wait(timeout=1.0)
            if self._error is not None:
                raise FingersMarlError(self._error)
            self._sent = self.ticks
            return self._readings, self.driver.done, self._truth

    def stats(self) -> dict[str, float]:
        wall = time.perf_counter() - self._started_at if self._thread is not None else 0.0
        return {"ticks": self.ticks, "late_ticks": self.late_ticks, "wall_s": wall,
                "realtime_factor": self.ticks * self.period_s / wall if wall > 0 else 0.0}

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)


def _answer(conn: Connection, driver: HandDriver, realtime: bool) -> None:
    """Serve one client until it closes or goes away."""
    clock = _Clock(driver) if realtime else None
    try:
        while True:
            try:
                operation, payload = conn.recv()
            except EOFError:
                return
            try:
                if operation == "info":
                    value: Any = driver.info
                elif operation == "start":
                    value = clock.start(payload) if clock else (driver.start(payload), driver.ground_truth())
                elif operation == "baseline":
                    value = driver.baseline_counts()
                elif operation == "exchange":
                    value = (clock.exchange(driver.check_commands(payload)) if clock else
                             (driver.exchange(payload), driver.done, driver.ground_truth()))
                elif operation == "stats":
                    value = clock.stats() if clock else None
                elif operation == "close":
                    conn.send(("ok", None))
                    return
                else:
                    raise FingersMarlError(f"operation {operation!r} is not allowed; the operations are "
                                           "info, start, baseline, exchange, stats, close")
            except FingersMarlError as error:
                conn.send(("error", str(error)))
                continue
            conn.send(("ok", value))
    finally:
        if clock is not None:
            clock.stop()


def serve_hand(driver: HandDriver, address: tuple[str, int] = ("127.0.0.1", 0), *,
               authkey: bytes = DEFAULT_AUTHKEY, realtime: bool = False, clients: int | None = 1,
               on_ready: Callable[[tuple[str, int]], None] | None = None) -> None:
    """Serve ``driver`` to one client at a time, ``clients`` clients in all (None: until killed).

    Port 0 takes a free port; ``on_ready`` gets the bound address before the first client is awaited.
    """
    with Listener(address, authkey=authkey) as listener:
        if on_ready is not None:
            on_ready(listener.address)
        served = 0
        while clients is None or served < clients:
            with listener.accept() as conn:
                _answer(conn, driver, realtime)
            served += 1


class RemoteHandDriver(HandDriver):
    """The driver of a hand that :func:`serve_hand` serves elsewhere."""

    def __init__(self, address: tuple[str, int], *, authkey: bytes = DEFAULT_AUTHKEY) -> None:
        try:
            self._conn = Client(tuple(address), authkey=authkey)
        except (ConnectionError, OSError) as error:
            raise FingersMarlError(f"address={address!r}: no hand server answers there ({error})") from None
        self.info: HandInfo = self._call("info")
        self._done = False
        self._truth: dict | None = None

    def _call(self, operation: str, payload: Any = None) -> Any:
        self._conn.send((operation, payload))
        status, value = self._conn.recv()
        if status == "error":
            raise FingersMarlError(f"hand server: {value}")
        return value

    def server_stats(self) -> dict[str, float] | None:
        """The server's frame clock (ticks, late ticks, wall time, real-time factor); None unclocked."""
        return self._call("stats")

    def start(self, seed: int | None = None) -> dict[str, FingerReading]:
        self._done = False
        readings, self._truth = self._call("start", seed)
        return readings

    def baseline_counts(self) -> dict[str, np.ndarray]:
        return self._call("baseline")

    def exchange(self, commands: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        readings, self._done, self._truth = self._call("exchange", self.check_commands(commands))
        return readings

    @property
    def done(self) -> bool:
        return self._done

    def ground_truth(self) -> dict[str, dict[str, float]] | None:
        return self._truth

    def close(self) -> None:
        if not self._conn.closed:
            try:
                self._call("close")
            except (EOFError, OSError):
                pass
            self._conn.close()
