"""The client of a hand server: :class:`RemoteHandDriver`, a hand driven from another process or machine.

It speaks the :mod:`~fingers_marl.bridge.wire` layout to a :class:`~fingers_marl.bridge.server.HandServer`
over a ZeroMQ DEALER socket. Every call has a timeout: a server that is not there, is lost, or is not
a fingers-marl hand server is a :class:`~fingers_marl.errors.FingersMarlError`, never a hang. An
exchange whose request or answer is lost is sent again after ``retry_s`` (the server answers a
repeat without stepping twice), so lossy links cost frames, not the run.

:class:`LinkFaults` injects packet loss and delay on the client's side of the link, for tests and
``benchmarks/bridge_load.py``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import zmq

from fingers_marl.bridge.drivers import FingerReading, HandDriver, HandInfo, nothing_sent
from fingers_marl.bridge.server import HandServer, serve_hand
from fingers_marl.bridge.wire import (
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    Message,
    ReadingsFrame,
    WireError,
    decode,
    encode,
    encode_commands,
    resolve_host,
    session_key,
)
from fingers_marl.errors import FingersMarlError, check_positive

#: how long a call waits for its answer: long against a lockstep barrier (a lost client is dropped
#: after 2 s), short enough that a lost server is told within seconds
DEFAULT_TIMEOUT_S = 5.0
#: ``start`` may reset a simulated scene (settling a grasp takes seconds)
START_TIMEOUT_S = 60.0
#: an exchange unanswered for this many frame periods is sent again (a lost packet either way; the
#: server answers a repeated exchange without stepping twice)
RETRY_FRAMES = 20
#: any other call (all are safe to repeat) is sent again after this long
CALL_RETRY_S = 0.2

__all__ = ["HandServer", "LinkFaults", "RemoteHandDriver", "hand_info", "serve_hand"]


@dataclass
class LinkFaults:
    """Faults on the link, injected at the client: each message either way is lost with
    ``loss_probability``, each request sent ``delay_s`` late."""

    loss_probability: float = 0.0
    delay_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_probability < 1.0:
            raise FingersMarlError(f"loss_probability={self.loss_probability!r} is not allowed; it must "
                                   "be in [0, 1)")
        check_positive("delay_s", self.delay_s, allow_zero=True)
        self.rng = np.random.default_rng(self.seed)
        self.lost = 0

    def drops(self) -> bool:
        lost = bool(self.rng.random() < self.loss_probability)
        self.lost += lost
        return lost


class RemoteHandDriver(HandDriver):
    """The driver of a hand that :func:`serve_hand` serves elsewhere, through ``fingers`` (default all)."""

    def __init__(self, address: tuple[str, int], *, key: bytes | None = None,
                 fingers: tuple[str, ...] | None = None, timeout_s: float = DEFAULT_TIMEOUT_S,
                 faults: LinkFaults | None = None) -> None:
        host, port = address
        self.address = f"{host}:{port}"
        self._key = session_key(host, key)
        self.timeout_s = check_positive("timeout_s", timeout_s)
        self.faults = faults
        self._ctx = zmq.Context()
        self._socket = self._ctx.socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)
        self._receive_timeout_ms = -1  # the socket's RCVTIMEO (ZeroMQ's default until a receive sets it)
        self._socket.connect(f"tcp://{resolve_host(host)}:{port}")
        self._seq = 0
        self._tick = 0
        self._exchange_frames: list[bytes] | None = None  # an exchange sent and not yet answered
        self._done, self._truth, self.holding = False, None, {}
        try:
            claim = None if fingers is None else list(fingers)
            answer = self._call(Message("hello", body={"version": PROTOCOL_VERSION, "fingers": claim}))
        except FingersMarlError as error:
            self._shut()
            raise FingersMarlError(f"address={self.address!r}: {error}") from None
        self.info: HandInfo = HandInfo.from_dict(answer.body.get("info", {}))
        self.retry_s = RETRY_FRAMES * self.info.frame_period_s

    # -- the link -------------------------------------------------------------------------------
    def _send(self, frames: list[bytes]) -> None:
        if self.faults is not None:
            if self.faults.delay_s:
                time.sleep(self.faults.delay_s)
            if self.faults.drops():
                return
        self._socket.send_multipart(frames)

    def _next_frames(self, wait_s: float) -> list[bytes] | None:
        """The next message's frames within ``wait_s`` (a blocking receive with a timeout: one call,
        no poller per wait), else None."""
        timeout_ms = max(1, math.ceil(wait_s * 1e3))
        if timeout_ms != self._receive_timeout_ms:  # an exchange's wait is the same frame after frame
            self._socket.setsockopt(zmq.RCVTIMEO, timeout_ms)
            self._receive_timeout_ms = timeout_ms
        try:
            return self._socket.recv_multipart()
        except zmq.Again:
            return None

    def _receive(self, seq: int, wait_s: float) -> Message | ReadingsFrame | None:
        """The answer to request ``seq`` within ``wait_s``, else None (answers to older requests dropped)."""
        end = time.monotonic() + wait_s
        while (left := end - time.monotonic()) > 0:
            frames = self._next_frames(left)
            if frames is None:
                return None
            if self.faults is not None and self.faults.drops():
                continue
            try:
                answer = decode(frames, self._key)
            except WireError as error:
                raise FingersMarlError(f"the server at {self.address} answers in a way this client cannot "
                                       f"trust ({error}): another key on the two sides, or not a "
                                       "fingers-marl hand server") from None
            if answer.op == "error" and answer.seq in (seq, 0):
                raise FingersMarlError(f"hand server: {answer.body.get('message')}")
            if answer.seq == seq:
                return answer
        return None

    def _call(self, message: Message, timeout_s: float | None = None,
              retry_s: float = CALL_RETRY_S) -> Message | ReadingsFrame:
        self._seq += 1
        message.seq = self._seq
        return self._request(encode(message, self._key), message.seq, message.op, timeout_s, retry_s)

    def _request(self, frames: list[bytes], seq: int, op: str, timeout_s: float | None,
                 retry_s: float) -> Message | ReadingsFrame:
        """Send ``frames`` (request ``seq``) until its answer comes, again every ``retry_s``."""
        self._send(frames)
        return self._await(frames, seq, op, timeout_s, retry_s)

    def _await(self, frames: list[bytes], seq: int, op: str, timeout_s: float | None,
               retry_s: float) -> Message | ReadingsFrame:
        """The answer to request ``seq``, whose ``frames`` went out already: sent again every
        ``retry_s`` until it comes."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            answer = self._receive(seq, min(left, retry_s))
            if answer is not None:
                return answer
            if end - time.monotonic() > 0:
                self._send(frames)
        raise FingersMarlError(f"no hand server answers at {self.address} within {timeout_s} s "
                               f"({op}): none runs there, it was lost, or it is not a fingers-marl "
                               "hand server")

    # -- the driver -----------------------------------------------------------------------------
    def _readings(self, answer: Message | ReadingsFrame) -> dict[str, FingerReading]:
        if not isinstance(answer, ReadingsFrame) or set(answer.readings) != set(self.info.fingers):
            got = sorted(answer.readings) if isinstance(answer, ReadingsFrame) else f"a {answer.op!r} message"
            raise FingersMarlError(f"the server at {self.address} sent {got} where the readings of "
                                   f"{list(self.info.fingers)} belong")
        self._tick, self._done = answer.tick, answer.done
        self._truth, self.holding = answer.truth, answer.holding
        return answer.readings

    def server_stats(self) -> dict[str, float]:
        """The server's ``stats`` (its module docstring lists the fields: ticks, deadlines, clock, CPU)."""
        return self._call(Message("stats")).body

    def events(self) -> list[dict]:
        """The server's watchdog holds and resumes of this client's fingers ([] if the server is gone)."""
        try:
            return self._call(Message("events"), timeout_s=min(self.timeout_s, 1.0)).body.get("events", [])
        except FingersMarlError:
            return []

    def start(self, seed: int | None = None) -> dict[str, FingerReading]:
        return self._readings(self._call(Message("start", body={"seed": seed}), START_TIMEOUT_S))

    def baseline_counts(self) -> dict[str, np.ndarray]:
        arrays = self._call(Message("baseline")).arrays
        return {f: arrays[f"{f}.baseline"] for f in self.info.fingers}

    def exchange(self, commands: dict[str, np.ndarray]) -> dict[str, FingerReading]:
        self.send(commands)
        return self.receive()

    def send(self, commands: dict[str, np.ndarray]) -> None:
        self._seq += 1
        frame = encode_commands(self._seq, self._tick, self.check_commands(commands), self._key)
        self._exchange_frames = [frame]
        self._send(self._exchange_frames)

    def receive(self) -> dict[str, FingerReading]:
        if self._exchange_frames is None:
            raise nothing_sent()
        frames, self._exchange_frames = self._exchange_frames, None
        return self._readings(self._await(frames, self._seq, "exchange", None, self.retry_s))

    @property
    def done(self) -> bool:
        return self._done

    def ground_truth(self) -> dict[str, dict[str, float]] | None:
        return self._truth

    def _shut(self) -> None:
        self._socket.close(0)
        self._ctx.term()

    def close(self) -> None:
        if self._socket.closed:
            return
        try:
            self._call(Message("close"), timeout_s=min(self.timeout_s, 1.0))
        except FingersMarlError:
            pass  # the server is gone already: nothing to release
        self._shut()


def hand_info(address: tuple[str, int], *, key: bytes | None = None,
              timeout_s: float = DEFAULT_TIMEOUT_S) -> HandInfo:
    """What the server at ``address`` serves (every finger), without claiming a finger."""
    probe = RemoteHandDriver(address, key=key, fingers=(), timeout_s=timeout_s)
    info = probe.info
    probe._shut()
    return info
