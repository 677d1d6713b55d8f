"""The hand server survives what a network brings; clients never hang; each finger sees only its own."""

from __future__ import annotations

import logging
import socket
import threading
import time

import numpy as np
import pytest
import zmq
from bridge_cases import GRIP, PIN, QUICK_TIMEOUT_S, hold_runner, serving

from fingers_marl.bridge import HandServer, RemoteHandDriver, SimHandDriver, read_log
from fingers_marl.bridge.watchdog import CLIENT_LOST
from fingers_marl.bridge.wire import Message
from fingers_marl.errors import FingersMarlError


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_probes_garbage_oversized_and_unsigned_messages_are_logged_and_served_around(caplog):
    caplog.set_level(logging.INFO, logger="fingers_marl.bridge")
    with serving(PIN) as server:
        host, port = server.address
        with socket.create_connection((host, port)):  # a port probe: connect, say nothing, go
            pass
        with socket.create_connection((host, port)) as s:  # something else's protocol
            s.sendall(b"GET / HTTP/1.0\r\n\r\n")
        ctx = zmq.Context()
        raw = ctx.socket(zmq.DEALER)
        raw.connect(f"tcp://{host}:{port}")
        raw.send_multipart([b"FMB2", b"not json", b"no mac"])  # malformed
        raw.send_multipart([b"x" * (2 << 20)])  # oversized: the server drops this peer
        raw.close(0)
        ctx.term()
        with pytest.raises(FingersMarlError, match="cannot trust.*another key"):
            RemoteHandDriver(server.address, key=b"not the server's key, but long")
        client = RemoteHandDriver(server.address)  # the server still serves
        readings = client.start(seed=0)
        assert set(readings) == {"index"}
        client.exchange({"index": np.zeros(4)})
        client.close()
    log = caplog.text
    assert "refused a message" in log and "fails authentication" in log and "connection accepted" in log
    assert "shutting down" in log


def test_several_clients_each_see_and_command_only_their_own_fingers(tmp_path):
    with serving(GRIP) as server:
        thumb = RemoteHandDriver(server.address, fingers=("thumb",))
        others = RemoteHandDriver(server.address, fingers=("index", "middle"))
        assert thumb.info.fingers == ("thumb",) and others.info.fingers == ("index", "middle")
        with pytest.raises(FingersMarlError, match="fingers \\['index'\\] are driven by client"):
            RemoteHandDriver(server.address, fingers=("index",))
        runs = {}

        def run(name, driver):
            runs[name] = hold_runner(driver).run(12, seed=1, log_path=tmp_path / f"{name}.h5")

        side = threading.Thread(target=run, args=("thumb", thumb))
        side.start()
        run("others", others)
        side.join(timeout=60)
        others.close()  # the thumb steps the hand alone now
        answer = thumb._call(Message("exchange", body={"tick": 0}))  # what a finger process can get
        assert set(answer.readings) == {"thumb"} and set(answer.holding) == {"thumb"}
        assert set(answer.truth) == {"thumb"}
        with pytest.raises(FingersMarlError, match="commands for \\['index'\\], which are not this client's"):
            thumb._call(Message("exchange", body={"tick": 0}, arrays={"index": np.zeros(4)}))
        assert set(thumb.baseline_counts()) == {"thumb"}
        thumb.close()
    assert runs["thumb"].frames == runs["others"].frames == 12
    thumb_log, others_log = read_log(tmp_path / "thumb.h5"), read_log(tmp_path / "others.h5")
    assert set(thumb_log["drivers"]["hand"]) == {"thumb"}
    assert np.array_equal(thumb_log["time_s"], others_log["time_s"])  # the same hand, frame for frame


def test_a_client_killed_mid_run_is_lost_its_fingers_hold_and_the_others_go_on(caplog):
    caplog.set_level(logging.INFO, logger="fingers_marl.bridge")
    with serving(GRIP, lost_after_s=0.3) as server:
        killed = RemoteHandDriver(server.address, fingers=("thumb",))
        alive = RemoteHandDriver(server.address, fingers=("index", "middle"))
        killed.start(seed=0)
        alive.start(seed=0)
        killed._shut()  # gone without a word, as a killed process
        for _ in range(5):
            readings = alive.exchange({"index": np.zeros(4), "middle": np.zeros(4)})
        assert set(readings) == {"index", "middle"} and not alive.done
        assert alive.events() == []  # its own fingers held by nothing; the thumb's events are not its
        alive.close()
        events = server.hand.events
    assert ("thumb", "hold", CLIENT_LOST) in {(e.finger, e.action, e.reason) for e in events}
    assert "client lost" in caplog.text


def test_a_client_that_prepares_between_hello_and_start_is_not_lost():
    """Building its agents takes a client a second or more after its hello: no finger moves before
    its start, so that silence is not a lost client (one process per finger, issue 18)."""
    with serving(PIN, lost_after_s=0.2) as server:
        client = RemoteHandDriver(server.address, timeout_s=QUICK_TIMEOUT_S)
        time.sleep(0.6)  # three times lost_after_s, not started yet
        readings = client.start(seed=0)
        assert set(readings) == {"index"}
        client.exchange({"index": np.zeros(4)})
        client.close()


def test_a_missing_lost_or_foreign_server_is_a_clear_error_not_a_hang():
    with pytest.raises(FingersMarlError, match="no hand server answers at 127.0.0.1:.* within 0.5 s"):
        RemoteHandDriver(("127.0.0.1", free_port()), timeout_s=QUICK_TIMEOUT_S)
    foreign = socket.socket()
    foreign.bind(("127.0.0.1", 0))
    foreign.listen()

    def babble():
        conn, _ = foreign.accept()
        conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
        conn.recv(64)
        conn.close()

    threading.Thread(target=babble, daemon=True).start()
    with pytest.raises(FingersMarlError, match="no hand server answers"):
        RemoteHandDriver(foreign.getsockname(), timeout_s=QUICK_TIMEOUT_S)
    foreign.close()
    with serving(PIN) as server:
        client = RemoteHandDriver(server.address, timeout_s=QUICK_TIMEOUT_S)
        client.start(seed=0)
        server.stop()
        with pytest.raises(FingersMarlError, match="no hand server answers"):
            for _ in range(1000):  # the server ends within a poll; the next exchange finds it gone
                client.exchange({"index": np.zeros(4)})
        client.close()


def test_a_served_hand_refuses_what_it_cannot_take():
    with serving(PIN) as server:
        client = RemoteHandDriver(server.address)
        with pytest.raises(FingersMarlError, match="hand server: operation 'reboot' is not allowed"):
            client._call(Message("reboot"))
        with pytest.raises(FingersMarlError, match="protocol version 9 is not allowed"):
            client._call(Message("hello", body={"version": 9, "fingers": None}))
        with pytest.raises(FingersMarlError, match="seed=-1 is not allowed"):
            client._call(Message("start", body={"seed": -1}))
        client.close()
    with pytest.raises(FingersMarlError, match="clients=0 is not allowed"):
        HandServer(SimHandDriver(**PIN), clients=0)
