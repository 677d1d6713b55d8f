"""The bridge's wire: plain arrays and numbers, signed; keys and addresses; nothing that runs code."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from fingers_marl.bridge.wire import (
    KEY_ENV,
    LOOPBACK_KEY,
    MAX_MESSAGE_BYTES,
    Message,
    WireError,
    check_can_bind,
    decode,
    encode,
    read_key,
    session_key,
)
from fingers_marl.errors import FingersMarlError

KEY = b"k" * 32


def test_a_message_round_trips_its_arrays_bit_for_bit_and_its_body():
    arrays = {"index.frame": np.arange(44, dtype=np.uint16), "index.q": np.array([0.1, -2.5e-300, 3.0, 4.0]),
              "big": np.arange(6, dtype=">i4").reshape(2, 3)}
    body = {"tick": 7, "truth": {"index": {"normal_force_n": 1.25}}, "holding": {"index": None}}
    out = decode(encode(Message("exchange", 3, body, arrays), KEY), KEY)
    assert (out.op, out.seq, out.body) == ("exchange", 3, body)
    for name, a in arrays.items():
        assert np.array_equal(out.arrays[name], a) and out.arrays[name].dtype.kind == a.dtype.kind, name


def _frames(header: dict, *payloads: bytes, key: bytes = KEY) -> list[bytes]:
    from fingers_marl.bridge.wire import MAGIC, _mac

    frames = [MAGIC, json.dumps(header).encode(), *payloads]
    return [*frames, _mac(key, frames)]


@pytest.mark.parametrize(("frames", "match"), [
    ([b"hello"], "not a fingers-marl bridge message"),
    ([b"FMB0", b"{}", b"x" * 32], "not a fingers-marl bridge message"),
    (_frames({"op": "info", "seq": 0, "body": {}, "arrays": []}, key=b"another key, not ours"),
     "fails authentication"),
    (_frames({"op": "info", "seq": 0, "body": {}, "arrays": [{"name": "x", "dtype": "|O", "shape": [1]}]},
             pickle.dumps(object())), "dtype '\\|O'"),
    (_frames({"op": "info", "seq": 0, "body": {}, "arrays": [{"name": "x", "dtype": "<f8", "shape": [3]}]},
             b"\0" * 16), "needs 24 bytes, 16 came"),
    (_frames({"op": "info", "seq": 0, "body": {}, "arrays": [{"name": "x", "dtype": "<f8", "shape": [1]}]}),
     "names 1 arrays and 0 came"),
    (_frames({"op": "info", "seq": "0", "body": {}, "arrays": []}), "seq \\(integer\\)"),
    ([b"FMB1", b"x" * (MAX_MESSAGE_BYTES + 1), b"m" * 32], "the most is"),
])
def test_anything_else_is_refused_by_what_is_wrong(frames, match):
    with pytest.raises(WireError, match=match):
        decode(frames, KEY)


def test_a_header_with_nan_is_refused_and_none_can_be_sent():
    from fingers_marl.bridge.wire import MAGIC, _mac

    frames = [MAGIC, b'{"op":"x","seq":0,"body":{"v":NaN},"arrays":[]}']
    with pytest.raises(WireError, match="finite numbers only"):
        decode([*frames, _mac(KEY, frames)], KEY)
    with pytest.raises(ValueError):
        encode(Message("x", 0, {"v": float("nan")}), KEY)
    with pytest.raises(WireError, match="dtype object"):
        encode(Message("x", 0, {}, {"a": np.array([object()])}), KEY)


def test_keys_come_from_a_file_or_the_environment_and_must_be_long(tmp_path, monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    assert read_key() is None
    monkeypatch.setenv(KEY_ENV, "from the environment, long enough")
    assert read_key() == b"from the environment, long enough"
    (tmp_path / "key").write_bytes(b"a key from a file, long enough\n")
    assert read_key(tmp_path / "key") == b"a key from a file, long enough"
    (tmp_path / "short").write_bytes(b"short")
    with pytest.raises(FingersMarlError, match="5 bytes; it needs at least 16"):
        read_key(tmp_path / "short")
    with pytest.raises(FingersMarlError, match="is not a file"):
        read_key(tmp_path / "missing")


def test_only_loopback_has_a_default_key_and_remote_serving_needs_the_flag_and_a_key():
    assert session_key("127.0.0.1", None) == LOOPBACK_KEY == session_key("localhost", None, serving=True)
    assert session_key("127.0.0.1", KEY) == KEY
    with pytest.raises(FingersMarlError, match="not loopback and no key is set"):
        session_key("192.0.2.7", None)
    with pytest.raises(FingersMarlError, match="pass allow_remote=True"):
        session_key("0.0.0.0", KEY, serving=True)
    with pytest.raises(FingersMarlError, match="no key is set"):
        session_key("0.0.0.0", None, allow_remote=True, serving=True)
    with pytest.warns(UserWarning, match="reachable from other machines"):
        assert session_key("0.0.0.0", KEY, allow_remote=True, serving=True) == KEY


def test_an_address_is_checked_before_a_hand_is_built():
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with pytest.raises(FingersMarlError, match="cannot serve on 127.0.0.1:.*in use"):
            check_can_bind("127.0.0.1", busy.getsockname()[1])
    finally:
        busy.close()
    with pytest.raises(FingersMarlError, match="cannot serve on 192.0.2.7:6000"):  # TEST-NET: not ours
        check_can_bind("192.0.2.7", 6000)
    with pytest.raises(FingersMarlError, match="does not resolve"):
        check_can_bind("no-such-host.invalid", 6000)


def test_frame_messages_round_trip_commands_and_readings_bit_for_bit():
    from fingers_marl.bridge.reading import FingerReading
    from fingers_marl.bridge.wire import ReadingsFrame, encode_commands, encode_readings

    commands = {"index": np.array([0.1, -2.5e-300, 3.0]), "thumb": np.array([1.0, 2.0])}
    out = decode([encode_commands(9, 41, commands, KEY)], KEY)
    assert (out.op, out.seq, out.body) == ("exchange", 9, {"tick": 41})
    assert out.arrays.keys() == commands.keys()
    for finger, qdot in commands.items():
        assert np.array_equal(out.arrays[finger], qdot) and out.arrays[finger].dtype == np.float64
    readings = {"index": FingerReading(0.125, np.arange(32, dtype=np.int16), np.array([0.1, 0.2, 0.3]),
                                       np.array([-1.0, 0.0, 1e-9]), False),
                "thumb": FingerReading(0.125, np.arange(32, dtype=np.uint16) + 4000, np.zeros(3), np.ones(3))}
    truth = {"index": {"normal_force_n": 1.25, "slip": 0.0}, "thumb": {"normal_force_n": 0.5, "slip": 1.0}}
    holding = {"index": "stale command", "thumb": None}
    got = decode([encode_readings(10, 42, True, readings, holding, truth, KEY)], KEY)
    assert isinstance(got, ReadingsFrame) and (got.seq, got.tick, got.done) == (10, 42, True)
    assert (got.holding, got.truth) == (holding, truth)
    for finger, r in readings.items():
        g = got.readings[finger]
        assert (g.time_s, g.delivered) == (r.time_s, r.delivered)
        for name in ("frame_counts", "joint_positions_rad", "joint_velocities_rad_s"):
            a, b = getattr(g, name), getattr(r, name)
            assert np.array_equal(a, b) and a.dtype == b.dtype and a.flags.writeable, (finger, name)
    real_hand = decode([encode_readings(11, 43, False, readings, holding, None, KEY)], KEY)
    assert real_hand.truth is None and not real_hand.done


def test_a_frame_message_that_is_cut_padded_forged_or_of_another_kind_is_refused():
    from fingers_marl.bridge.wire import FRAME_MAGIC, _signed, encode_commands

    good = encode_commands(1, 0, {"index": np.zeros(3)}, KEY)
    body = good[:-32]
    for frames, match in [
        ([good[:-1]], "fails authentication"),
        ([body + encode_commands(1, 0, {}, b"another key, long enough")[-32:]], "fails authentication"),
        ([_signed([body[:-8]], KEY)], "a field needs bytes"),  # its last joint cut off
        ([_signed([body, b"x"], KEY)], "1 bytes after its last record"),
        ([_signed([FRAME_MAGIC, bytes([7, 0, 0, 0]), bytes(16)], KEY)], "kind 7"),
        ([FRAME_MAGIC + b"x" * MAX_MESSAGE_BYTES], "the most is"),
        ([FRAME_MAGIC + b"short"], "header and MAC alone"),
    ]:
        with pytest.raises(WireError, match=match):
            decode(frames, KEY)
    from fingers_marl.bridge.reading import FingerReading
    from fingers_marl.bridge.wire import encode_readings

    reading = {"index": FingerReading(0.5, np.arange(32, dtype=np.int16), np.zeros(3), np.zeros(3))}
    readings = encode_readings(2, 1, False, reading, {"index": None}, {"index": {"slip": 0.0}}, KEY)[:-32]
    name_at = readings.index(b"index")  # the finger's name, after its length byte
    code_at = name_at + len("index") + 9  # its frame dtype code: after time_s (8) and delivered (1)
    for frames, match in [
        ([_signed([readings[:-8]], KEY)], "a field needs bytes"),  # its truth cut off
        ([_signed([readings[:name_at + 2]], KEY)], "a field needs bytes"),  # cut inside its name
        ([_signed([readings, b"xy"], KEY)], "2 bytes after its last record"),
        ([_signed([readings[:code_at], b"\x09", readings[code_at + 1:]], KEY)], "dtype code 9"),
        ([_signed([readings[:name_at], b"\xff", readings[name_at + 1:]], KEY)], "not UTF-8"),
    ]:
        with pytest.raises(WireError, match=match):
            decode(frames, KEY)
    with pytest.raises(WireError, match="dtype float64; frames travel as"):
        encode_readings(1, 0, False, {"index": FingerReading(0.0, np.zeros(32), np.zeros(3), np.zeros(3))},
                        {"index": None}, None, KEY)
