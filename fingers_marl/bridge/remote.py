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
``close``      None                             None; the server ends the connection
=============  ===============================  =========================================

Every answer is ``("ok", value)`` or ``("error", message)``; the client raises the message.
With ``realtime=True`` the server answers each exchange on the frame clock, as a real hand would.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from multiprocessing.connection import Client, Connection, Listener
from typing import Any

import numpy as np

from fingers_marl.bridge.drivers import FingerReading, HandDriver, HandInfo
from fingers_marl.errors import FingersMarlError

#: the key a server and client share unless told another
DEFAULT_AUTHKEY = b"fingers-marl"


def _answer(conn: Connection, driver: HandDriver, realtime: bool) -> None:
    """Serve one client until it closes or goes away."""
    next_tick = None
    period = driver.info.frame_period_s
    while True:
        try:
            operation, payload = conn.recv()
        except EOFError:
            return
        try:
            if operation == "info":
                value: Any = driver.info
            elif operation == "start":
                value = (driver.start(payload), driver.ground_truth())
                next_tick = time.perf_counter() + period
            elif operation == "baseline":
                value = driver.baseline_counts()
            elif operation == "exchange":
                readings = driver.exchange(payload)
                if realtime and next_tick is not None:
                    wait = next_tick - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                    next_tick += period
                value = (readings, driver.done, driver.ground_truth())
            elif operation == "close":
                conn.send(("ok", None))
                return
            else:
                raise FingersMarlError(f"operation {operation!r} is not allowed; the operations are "
                                       "info, start, baseline, exchange, close")
        except FingersMarlError as error:
            conn.send(("error", str(error)))
            continue
        conn.send(("ok", value))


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
