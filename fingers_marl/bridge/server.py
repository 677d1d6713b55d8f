"""The hand server: one hand, behind its watchdog, to any number of clients over ZeroMQ.

:func:`serve_hand` (or :class:`HandServer`) puts any :class:`~fingers_marl.bridge.drivers.HandDriver`
on a ROUTER socket speaking the :mod:`~fingers_marl.bridge.wire` layout. Each client claims fingers
(``hello``; all of them by default, each finger one client at most) and sees and commands only
those: a finger process cannot read another finger's data. Operations (body fields in brackets):

=============  =================================  ===============================================
operation      request                            answer
=============  =================================  ===============================================
``hello``      [version, fingers or null]         [info] the hand seen through the claimed fingers
``start``      [seed]                             a readings frame message; the first start
                                                  starts the hand, later ones join it
``baseline``                                      arrays ``FINGER.baseline``
``exchange``   a commands frame message (or       the next frame's readings frame message
               [tick seen], arrays ``FINGER``:    (readings, truth, tick, done, holding)
               joint velocities, rad/s)
``stats``                                         [ticks, late_ticks, wall_s, realtime_factor,
                                                  frames_due, frames_missed, step_cpu_s]
``events``                                        [events] the watchdog's holds and resumes of
                                                  the client's fingers
``close``                                         the client's fingers hold still; it is gone
=============  =================================  ===============================================

An answer carries the request's seq and op (readings: a frame message), or op ``error`` and
[message]. Unclocked (lockstep), the hand steps once every started client has sent its exchange for
the current tick, so one client runs frame for frame as the env does; a started client silent for
``lost_after_s`` is dropped and the hand goes on without it (one not yet started, after
``UNSTARTED_LOST_AFTER_S``). Clocked (``realtime=True``), the hand
steps one frame period after each frame it sent, with what its watchdog lets through, as a real hand
does, and an exchange waits for the next frame (a simulated hand's stepping time comes on top of the
period: its real-time factor says how much).

Nothing a peer sends stops the server: probes, drops, malformed, oversized or unauthenticated
messages and clients that vanish are logged (logger ``fingers_marl.bridge``) and served around.
"""

from __future__ import annotations

import logging
import select
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import zmq
from zmq.utils.monitor import recv_monitor_message

from fingers_marl.bridge.drivers import HandDriver
from fingers_marl.bridge.watchdog import CLIENT_CLOSED, CLIENT_LOST, DEFAULT_DEADLINE_FRAMES, GuardedHand
from fingers_marl.bridge.wire import (
    MAX_MESSAGE_BYTES,
    PROTOCOL_VERSION,
    Message,
    WireError,
    decode,
    encode,
    encode_readings,
    resolve_host,
    session_key,
)
from fingers_marl.errors import FingersMarlError

LOG = logging.getLogger("fingers_marl.bridge")

#: a client silent this long is lost (its fingers hold still, the lockstep hand goes on without it):
#: long against a frame (hundreds of periods) so a busy client is not dropped, short enough that the
#: others wait no longer than a person notices
DEFAULT_LOST_AFTER_S = 2.0
#: a client that said hello but has not started is lost only after this long: none of its fingers
#: moves yet, and what a client does before its first start (loading its predictor, building its
#: agents: 1.2 s for five law fingers on this machine) is not silence. Under ``lost_after_s`` a
#: `serve-hand --clients 1` dropped such a client, counted it served and exited, and the client's
#: start then waited its whole timeout for an answer (issue 18, seen twice in session 16)
UNSTARTED_LOST_AFTER_S = 60.0
#: frame-to-command latency is measured for commands answering one of the newest this many ticks
TICK_TIMES_KEPT = 1000
#: how often an idle server wakes to look for lost clients and a stop request
IDLE_POLL_S = 0.05
_MONITOR_EVENTS = {zmq.EVENT_ACCEPTED: "connection accepted", zmq.EVENT_DISCONNECTED: "connection closed",
                   zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL: "handshake failed (not a ZeroMQ peer)",
                   zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "handshake failed (protocol error)"}


@dataclass
class _Session:
    """One client: its fingers, what it last did, its pending exchange."""

    identity: bytes
    fingers: tuple[str, ...]
    last_seen_s: float
    started: bool = False
    pending: Message | None = None  # an exchange waiting for the next tick
    answered_tick: int = -1  # lockstep: the tick its last exchange answer carried
    last_answer: list[bytes] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"client {self.identity.hex()} ({', '.join(self.fingers)})"


#: how long a served thread is given to end after its server is stopped
SERVER_JOIN_TIMEOUT_S = 30.0


class HandServer:
    """A served hand: bind, then :meth:`serve` until :meth:`stop` (any thread), ``clients`` clients
    have come and gone, or the hand is done and every client has left."""

    def __init__(self, driver: HandDriver, address: tuple[str, int] = ("127.0.0.1", 0), *,
                 key: bytes | None = None, allow_remote: bool = False, realtime: bool = False,
                 clients: int | None = None, deadline_frames: int = DEFAULT_DEADLINE_FRAMES,
                 lost_after_s: float = DEFAULT_LOST_AFTER_S) -> None:
        if clients is not None and (isinstance(clients, bool) or not isinstance(clients, int) or clients < 1):
            raise FingersMarlError(f"clients={clients!r} is not allowed; it must be an integer >= 1 or None")
        host, port = address
        self._key = session_key(host, key, allow_remote=allow_remote, serving=True)
        self.hand = GuardedHand(driver, deadline_frames)
        self.info = driver.info
        self.realtime, self.clients, self.lost_after_s = realtime, clients, lost_after_s
        self._ctx = zmq.Context()
        self._socket = self._ctx.socket(zmq.ROUTER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE_BYTES)  # a larger message drops its peer
        try:
            if port == 0:
                port = self._socket.bind_to_random_port(f"tcp://{resolve_host(host)}")
            else:
                self._socket.bind(f"tcp://{resolve_host(host)}:{port}")
        except zmq.ZMQError as error:
            self._close_sockets()
            raise FingersMarlError(f"cannot serve on {host}:{port} ({error})") from None
        self.address = (host, int(port))
        self._monitor = self._socket.get_monitor_socket(sum(_MONITOR_EVENTS))
        self._descriptors = [self._socket.getsockopt(zmq.FD), self._monitor.getsockopt(zmq.FD)]
        self._sessions: dict[bytes, _Session] = {}
        self._stop = threading.Event()
        self._running = False  # the hand started and not yet left by every client
        self.served = 0
        self.late_ticks = 0
        #: clocked: finger frames whose command was due before a step, and those it had not come for
        self.frames_due = self.frames_missed = 0
        #: clocked: this thread's CPU time stepping the hand and sending its frames (out of the
        #: agents' periods; the rest of its time goes to taking their commands in)
        self.step_cpu_s = 0.0
        self._tick_times: dict[int, float] = {}  # the newest ticks' wall times (frame-to-command latency)
        self._latencies_s: list[float] = []
        self._started_at = self._stopped_at = self._next_tick = 0.0
        self._truth, self._truth_tick = None, -1

    # -- the loop -------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop.set()

    def serve(self, on_ready: Callable[[tuple[str, int]], None] | None = None) -> None:
        if on_ready is not None:
            on_ready(self.address)
        LOG.info("serving %s (%s) on %s:%d, %s", self.info.hand, ", ".join(self.info.fingers), *self.address,
                 "on its frame clock" if self.realtime else "in lockstep")
        try:
            while not self._stop.is_set() and not self._finished():
                self._wait(self._poll_timeout_s())
                while self._monitor.getsockopt(zmq.EVENTS) & zmq.POLLIN:
                    self._log_connection_event()
                self._receive()
                self._drop_lost_clients()
                if self.realtime and self._running and time.perf_counter() >= self._next_tick:
                    self._clock_tick()
                elif not self.realtime:
                    self._lockstep_step()
        finally:
            LOG.info("server on %s:%d shutting down after %d clients", *self.address, self.served)
            self._close_sockets()

    def _finished(self) -> bool:
        return self.clients is not None and self.served >= self.clients and not self._sessions

    def _wait(self, timeout_s: float) -> None:
        """Sleep until a message or a connection event is in, or ``timeout_s`` has passed, to the
        microsecond: ZeroMQ's own poll counts whole milliseconds, and rounding a clocked hand's
        sub-millisecond wait down to 0 made the server spin through its agents' whole frame period.
        ZeroMQ's file descriptors are edge-triggered, so what is waiting is asked first
        (``zmq.EVENTS``) and the descriptors are only waited on when nothing is."""
        if any(s.getsockopt(zmq.EVENTS) & zmq.POLLIN for s in (self._socket, self._monitor)):
            return
        select.select(self._descriptors, [], [], timeout_s)

    def _poll_timeout_s(self) -> float:
        if self.realtime and self._running:
            return max(0.0, self._next_tick - time.perf_counter())
        return IDLE_POLL_S

    def _close_sockets(self) -> None:
        if getattr(self, "_monitor", None) is not None:
            self._socket.disable_monitor()
            self._monitor.close(0)
        self._socket.close(0)
        self._ctx.term()

    def _log_connection_event(self) -> None:
        event = recv_monitor_message(self._monitor)
        what = _MONITOR_EVENTS.get(event["event"])
        if what is not None:
            LOG.info("%s: %s", event["endpoint"].decode(errors="replace"), what)

    # -- messages -------------------------------------------------------------------------------
    def _receive(self) -> None:
        """Every message waiting, handled in turn."""
        while self._socket.getsockopt(zmq.EVENTS) & zmq.POLLIN:
            identity, *frames = self._socket.recv_multipart(zmq.NOBLOCK)
            try:
                message = decode(frames, self._key)
            except WireError as error:
                LOG.warning("refused a message from client %s: %s", identity.hex(), error)
                self._send(identity, Message("error", 0, {"message": f"refused: {error}"}))
                continue
            try:
                self._handle(identity, message)
            except FingersMarlError as error:
                LOG.warning("client %s, %s: %s", identity.hex(), message.op, error)
                self._send(identity, Message("error", message.seq, {"message": str(error)}))

    def _send(self, identity: bytes, message: Message) -> None:
        self._send_frames(identity, encode(message, self._key))

    def _send_frames(self, identity: bytes, frames: list[bytes]) -> None:
        try:
            self._socket.send_multipart([identity, *frames], zmq.NOBLOCK)
        except zmq.ZMQError as error:  # the peer is gone or not reading: its loss, not the server's
            LOG.warning("could not answer client %s (%s)", identity.hex(), error)

    def _handle(self, identity: bytes, message: Message) -> None:
        if message.op == "hello":
            self._hello(identity, message)
            return
        session = self._sessions.get(identity)
        if session is None and message.op == "close":  # a repeated close: it is gone already
            self._send(identity, Message("close", message.seq))
            return
        if session is None:
            raise FingersMarlError(f"{message.op} from a client that has not said hello (or was dropped as "
                                   f"lost after {self.lost_after_s} s of silence); connect again")
        session.last_seen_s = time.monotonic()
        handler = {"start": self._start, "baseline": self._baseline, "exchange": self._exchange,
                   "stats": self._stats, "events": self._events, "close": self._close}.get(message.op)
        if handler is None:
            raise FingersMarlError(f"operation {message.op!r} is not allowed; the operations are hello, "
                                   "start, baseline, exchange, stats, events, close")
        handler(session, message)

    def _hello(self, identity: bytes, message: Message) -> None:
        version, wanted = message.body.get("version"), message.body.get("fingers")
        if version != PROTOCOL_VERSION:
            raise FingersMarlError(f"protocol version {version!r} is not allowed; this server speaks "
                                   f"{PROTOCOL_VERSION}")
        if wanted == []:  # a look at the hand, no claim: not a client
            self._send(identity, Message("hello", message.seq, {"info": self.info.as_dict()}))
            return
        fingers = tuple(self.info.fingers) if wanted is None else tuple(wanted)
        unknown = [f for f in fingers if f not in self.info.fingers]
        if unknown or not fingers:
            raise FingersMarlError(f"fingers {list(fingers)!r} are not allowed; this hand has "
                                   f"{list(self.info.fingers)}")
        known = self._sessions.get(identity)
        if known is not None and known.fingers == fingers:  # a repeated hello (its answer was lost)
            self._send(identity, Message("hello", message.seq, {"info": self.info.only(fingers).as_dict()}))
            return
        taken = {f: s for s in self._sessions.values() if s.identity != identity for f in s.fingers}
        busy = [f for f in fingers if f in taken]
        if busy:
            raise FingersMarlError(f"fingers {busy} are driven by {taken[busy[0]].name}; a finger takes one "
                                   "client")
        self._sessions[identity] = session = _Session(identity, fingers, time.monotonic())
        LOG.info("%s connected", session.name)
        self._send(identity, Message("hello", message.seq, {"info": self.info.only(fingers).as_dict()}))

    def _start(self, session: _Session, message: Message) -> None:
        seed = message.body.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise FingersMarlError(f"seed={seed!r} is not allowed; it must be an integer >= 0 or null")
        if not self._running:
            self.hand.start(seed)  # seconds for a simulated scene: no client's silence while it ran
            self._truth_tick = -1  # a new episode: its truth not asked yet
            for other in self._sessions.values():
                other.last_seen_s = time.monotonic()
            self._running, self.late_ticks, self.frames_due, self.frames_missed = True, 0, 0, 0
            self.step_cpu_s = 0.0
            self._started_at = time.perf_counter()
            self._tick_times, self._latencies_s = {0: self._started_at}, []
            self._next_tick = self._started_at + self.info.frame_period_s
        session.started, session.pending = True, None
        session.answered_tick = self.hand.tick_count
        self._send_frames(session.identity, [self._readings_frame(message.seq, session)])

    def _readings_frame(self, seq: int, session: _Session) -> bytes:
        """The session's fingers' readings, holds and truth at the current tick, as a frame message."""
        readings = {f: self.hand.readings[f] for f in session.fingers}
        truth = self._hand_truth()
        holding = self.hand.watchdog.holding
        mine = None if truth is None else {f: truth[f] for f in session.fingers}
        return encode_readings(seq, self.hand.tick_count, bool(self.hand.driver.done), readings,
                               {f: holding[f] for f in session.fingers}, mine, self._key)

    def _hand_truth(self) -> dict | None:
        """The driver's ground truth at the current tick, asked once per tick, not once per client."""
        if self._truth_tick != self.hand.tick_count:
            self._truth, self._truth_tick = self.hand.driver.ground_truth(), self.hand.tick_count
        return self._truth

    def _baseline(self, session: _Session, message: Message) -> None:
        self._require_started(session, "baseline")
        baselines = self.hand.driver.baseline_counts()
        self._send(session.identity, Message("baseline", message.seq, {},
                                             {f"{f}.baseline": baselines[f] for f in session.fingers}))

    def _require_started(self, session: _Session, call: str) -> None:
        if not session.started:
            raise FingersMarlError(f"{call}() before start(); call start() first")

    def _exchange(self, session: _Session, message: Message) -> None:
        self._require_started(session, "exchange")
        foreign = [name for name in message.arrays if name not in session.fingers]
        if foreign:
            raise FingersMarlError(f"commands for {foreign}, which are not this client's fingers "
                                   f"{list(session.fingers)}")
        seen = message.body.get("tick")
        if not self.realtime and seen == session.answered_tick - 1 and session.last_answer:
            self._send_frames(session.identity, session.last_answer)  # its answer was lost: again
            return
        if self.hand.driver.done:
            raise FingersMarlError("the hand can go on no longer (its episode ended); call start() again")
        for finger, qdot in message.arrays.items():
            self.hand.submit(finger, qdot)
        if seen in self._tick_times:
            self._latencies_s.append(time.perf_counter() - self._tick_times[seen])
        session.pending = message
        if self.realtime and isinstance(seen, int) and seen < self.hand.tick_count:
            self._answer(session)  # the client is behind: the newest frame at once

    def _answer(self, session: _Session) -> None:
        seq = session.pending.seq
        session.pending, session.last_seen_s = None, time.monotonic()  # its silence counts from now
        session.answered_tick = self.hand.tick_count
        session.last_answer = [self._readings_frame(seq, session)]
        self._send_frames(session.identity, session.last_answer)

    def _stats(self, session: _Session, message: Message) -> None:
        self._send(session.identity, Message("stats", message.seq, self.stats()))

    def stats(self) -> dict:
        """The hand's clock since its last start (ticks, late ticks, wall time, real-time factor) and
        the frame-to-command latency: from a frame's tick to the command answering it coming in."""
        end = time.perf_counter() if self._running else self._stopped_at
        wall = end - self._started_at if self._started_at else 0.0
        ticks = self.hand.tick_count
        latency = np.asarray(self._latencies_s or [np.nan]) * 1e6
        return {
            "ticks": ticks, "late_ticks": self.late_ticks, "wall_s": wall,
            "frames_due": self.frames_due, "frames_missed": self.frames_missed, "step_cpu_s": self.step_cpu_s,
            "realtime_factor": ticks * self.info.frame_period_s / wall if wall > 0 else 0.0,
            "commands": len(self._latencies_s),  # frame-to-command: a frame made to its command come
            "latency_us_p50": None if not self._latencies_s else float(np.median(latency)),
            "latency_us_p99": None if not self._latencies_s else float(np.percentile(latency, 99))}

    def _events(self, session: _Session, message: Message) -> None:
        mine = [e.as_dict() for e in self.hand.events if e.finger in session.fingers]  # no other finger's
        self._send(session.identity, Message("events", message.seq, {"events": mine}))

    def _close(self, session: _Session, message: Message) -> None:
        self._send(session.identity, Message("close", message.seq))
        self._leave(session, CLIENT_CLOSED)

    def _leave(self, session: _Session, reason: str) -> None:
        del self._sessions[session.identity]
        self.served += 1
        if self._running:
            self.hand.release(session.fingers, reason)
        LOG.log(logging.INFO if reason == CLIENT_CLOSED else logging.WARNING, "%s: %s", session.name, reason)
        if self._running and not any(s.started for s in self._sessions.values()):
            self._running = False  # the next start starts the hand anew
            self._stopped_at = time.perf_counter()

    def _drop_lost_clients(self) -> None:
        now = time.monotonic()
        silent = [s for s in self._sessions.values()  # a client waiting for its answer is not silent
                  if s.pending is None and now - s.last_seen_s > self._lost_after_s(s)]
        for session in silent:
            self._leave(session, CLIENT_LOST)

    def _lost_after_s(self, session: _Session) -> float:
        return self.lost_after_s if session.started else max(self.lost_after_s, UNSTARTED_LOST_AFTER_S)

    # -- stepping the hand ----------------------------------------------------------------------
    def _step(self) -> bool:
        """One guarded hand step; False if the hand can go on no longer."""
        if self.hand.driver.done:
            return False
        self.hand.tick()
        return True

    def _stamp_tick(self) -> None:
        """The new tick's wall time, kept for the few ticks a command can still answer."""
        self._tick_times[self.hand.tick_count] = time.perf_counter()
        self._tick_times.pop(self.hand.tick_count - TICK_TIMES_KEPT, None)

    def _lockstep_step(self) -> None:
        started = [s for s in self._sessions.values() if s.started]
        if not self._running or not started or any(s.pending is None for s in started):
            return
        if self._step():
            self._stamp_tick()
            for session in started:
                self._answer(session)

    def _count_deadlines(self) -> None:
        """Before a clocked step: each started client's fingers were due a command answering the
        current frame; a client with none waiting (silent, or late and answered at once) missed it."""
        for session in self._sessions.values():
            if session.started:
                self.frames_due += len(session.fingers)
                self.frames_missed += len(session.fingers) * (session.pending is None)

    def _clock_tick(self) -> None:
        """Step, send the frame, then give the agents one whole frame period to answer it before the
        next step: a real hand's frames come a period apart whatever the agents do, and a simulated
        hand's own stepping time (physics, which a real hand does in the world) is not taken out of
        the agents' period; the real-time factor in ``stats`` shows what that stepping costs."""
        if time.perf_counter() - self._next_tick > self.info.frame_period_s:
            self.late_ticks += 1  # this server woke a whole period after the step was due
        self._count_deadlines()
        cpu_before = time.thread_time()
        if self._step():
            self._stamp_tick()
            for session in self._sessions.values():
                if session.pending is not None:
                    self._answer(session)
        self.step_cpu_s += time.thread_time() - cpu_before
        self._next_tick = time.perf_counter() + self.info.frame_period_s


@contextmanager
def serving_in_thread(driver: HandDriver, address: tuple[str, int] = ("127.0.0.1", 0),
                      **options) -> Iterator[HandServer]:
    """``driver`` served from a thread of this process for the ``with`` block (tests, benchmarks):
    the server stopped and its thread joined at the end; the driver stays the caller's to close."""
    server = HandServer(driver, address, **options)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(timeout=SERVER_JOIN_TIMEOUT_S)


def serve_hand(driver: HandDriver, address: tuple[str, int] = ("127.0.0.1", 0), *,
               key: bytes | None = None, allow_remote: bool = False, realtime: bool = False,
               clients: int | None = 1, deadline_frames: int = DEFAULT_DEADLINE_FRAMES,
               lost_after_s: float = DEFAULT_LOST_AFTER_S,
               on_ready: Callable[[tuple[str, int]], None] | None = None) -> None:
    """Serve ``driver`` until ``clients`` clients have come and gone (None: until stopped).

    Port 0 takes a free port; ``on_ready`` gets the bound address before the first client is awaited.
    """
    HandServer(driver, address, key=key, allow_remote=allow_remote, realtime=realtime, clients=clients,
               deadline_frames=deadline_frames, lost_after_s=lost_after_s).serve(on_ready)
