"""The bridge's wire: keys, addresses and the message layout (version 2), plain numbers only.

Two kinds of ZeroMQ message (docs/bridge.md has the full contract). A *general message*, for every
call, is multipart::

    frame 0      b"FMB2"                                  magic and layout version
    frame 1      UTF-8 JSON header: {"op": str, "seq": int, "body": {...},
                                     "arrays": [{"name": str, "dtype": str, "shape": [int, ...]}]}
    frames 2..   one frame per header array: its raw bytes, C order, in the dtype named
    last frame   HMAC-SHA256 (32 bytes) under the shared key of every frame before it,
                 each prefixed by its length as 8 bytes little-endian

A *frame message* carries what goes each way once per sensor frame (a client's commands, the
hand's readings) in one ZeroMQ frame of fixed little-endian fields and raw number arrays, so
neither side parses JSON or builds a header per frame::

    b"FMF2", kind (u8: 1 commands, 2 readings), fingers (u8), flags (u8: bit 0 done), 0 (u8),
    seq (i64), tick (i64), then per kind its records (:func:`encode_commands`,
    :func:`encode_readings`), then HMAC-SHA256 (32 bytes) under the shared key of every byte before

The body holds JSON numbers, strings, booleans, null, lists and objects; arrays are little-endian
numbers of the dtypes in :data:`ARRAY_DTYPES`. Nothing in a message becomes code or an object of a
class it names, and nothing is evaluated: a message that does not parse as this layout, fails its
HMAC or is larger than :data:`MAX_MESSAGE_BYTES` is refused with a :class:`WireError` (the server
logs it and goes on).
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import ipaddress
import json
import math
import os
import socket
import struct
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.bridge.reading import FingerReading
from fingers_marl.errors import FingersMarlError

#: frame 0 of every general message: the layout and its version
MAGIC = b"FMB2"
#: the first bytes of every frame message (one ZeroMQ frame)
FRAME_MAGIC = b"FMF2"
PROTOCOL_VERSION = 2
#: the numbers an array may hold (little-endian; frames are uint16 counts, joints float64)
ARRAY_DTYPES = ("<f8", "<f4", "<i8", "<i4", "<u2", "<i2", "|u1")
_WIRE_DTYPES = {name: np.dtype(name) for name in ARRAY_DTYPES}
_NATIVE_DTYPES = {name: dtype.newbyteorder("=") for name, dtype in _WIRE_DTYPES.items()}
#: the largest message either side takes: a five-finger BioTac SP frame is 5 x 44 x 2 bytes, so a
#: mebibyte is two thousand times what a hand needs, and small enough that no peer can exhaust memory
MAX_MESSAGE_BYTES = 1 << 20
MAX_HEADER_BYTES = 64 << 10
MAX_ARRAYS = 64
MAC_BYTES = hashlib.sha256().digest_size
#: where a user's key comes from (a file or this environment variable) and how long it must be
KEY_ENV = "FINGERS_MARL_BRIDGE_KEY"
MIN_KEY_BYTES = 16
#: the key of a hand served on loopback when the user set none (only this machine can reach it)
LOOPBACK_KEY = b"fingers-marl-loopback-only"
LOOPBACK_NAMES = ("localhost",)


class WireError(FingersMarlError):
    """A message that is not a version-2 bridge message under the shared key."""


@dataclass
class Message:
    """One bridge message: an operation, its sequence number, a JSON body and named arrays."""

    op: str
    seq: int = 0
    body: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


@functools.lru_cache(maxsize=8)
def _keyed(key: bytes) -> hmac.HMAC:
    """HMAC-SHA256 with ``key`` taken in once; each message's MAC starts from a copy of it."""
    return hmac.new(key, digestmod=hashlib.sha256)


def _mac(key: bytes, frames: list[bytes]) -> bytes:
    digest = _keyed(key).copy()
    for frame in frames:
        digest.update(len(frame).to_bytes(8, "little"))
        digest.update(frame)
    return digest.digest()


def _refuse_constant(name: str) -> float:
    raise WireError(f"the header holds {name}; the layout allows finite numbers only")


def encode(message: Message, key: bytes) -> list[bytes]:
    """The message as frames, signed with ``key``."""
    specs, payloads = [], []
    for name, value in message.arrays.items():
        a = np.ascontiguousarray(value)
        dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
        if dtype.str not in ARRAY_DTYPES:
            raise WireError(f"array {name!r} has dtype {a.dtype}; the layout allows {list(ARRAY_DTYPES)}")
        a = a.astype(dtype, copy=False)
        specs.append({"name": name, "dtype": dtype.str, "shape": list(a.shape)})
        payloads.append(a.tobytes())
    header = json.dumps({"op": message.op, "seq": int(message.seq), "body": message.body, "arrays": specs},
                        allow_nan=False, separators=(",", ":")).encode()
    frames = [MAGIC, header, *payloads]
    return [*frames, _mac(key, frames)]


def decode(frames: list[bytes], key: bytes) -> Message | ReadingsFrame:
    """The message these frames carry (a frame message's commands as an ``exchange`` message), or a
    WireError saying what is wrong with them."""
    if len(frames) == 1 and frames[0][:len(FRAME_MAGIC)] == FRAME_MAGIC:
        return _decode_frame(frames[0], key)
    if sum(len(f) for f in frames) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {sum(len(f) for f in frames)} bytes; the most is {MAX_MESSAGE_BYTES}")
    if len(frames) < 3 or frames[0] != MAGIC:
        raise WireError(f"not a fingers-marl bridge message (layout version {PROTOCOL_VERSION})")
    if not hmac.compare_digest(frames[-1], _mac(key, frames[:-1])):
        raise WireError("the message fails authentication: the sender has another key")
    if len(frames[1]) > MAX_HEADER_BYTES:
        raise WireError(f"header of {len(frames[1])} bytes; the most is {MAX_HEADER_BYTES}")
    try:
        header = json.loads(frames[1], parse_constant=_refuse_constant)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise WireError(f"the header is not JSON ({error})") from None
    kinds = {"op": str, "seq": int, "body": dict, "arrays": list}
    if not (isinstance(header, dict) and all(isinstance(header.get(k), t) for k, t in kinds.items())):
        raise WireError("the header needs op (string), seq (integer), body (object) and arrays (list)")
    specs, payloads = header["arrays"], frames[2:-1]
    if len(specs) != len(payloads) or len(specs) > MAX_ARRAYS:
        raise WireError(f"the header names {len(specs)} arrays and {len(payloads)} came (at most "
                        f"{MAX_ARRAYS})")
    return Message(header["op"], header["seq"], header["body"],
                   {_spec_name(spec): _array(spec, data) for spec, data in zip(specs, payloads, strict=True)})


def _spec_name(spec: Any) -> str:
    if not isinstance(spec, dict) or not isinstance(spec.get("name"), str):
        raise WireError(f"array entry {spec!r} has no name")
    return spec["name"]


def _array(spec: dict, data: bytes) -> np.ndarray:
    dtype, shape = _WIRE_DTYPES.get(spec.get("dtype")), spec.get("shape")
    if dtype is None:
        raise WireError(f"array {spec['name']!r} has dtype {spec.get('dtype')!r}; the layout allows "
                        f"{list(ARRAY_DTYPES)}")
    if not (isinstance(shape, list) and all(isinstance(n, int) and n >= 0 for n in shape)):
        raise WireError(f"array {spec['name']!r} has shape {shape!r}; it must be a list of counts")
    expected = math.prod(shape) * dtype.itemsize
    if expected != len(data):
        raise WireError(f"array {spec['name']!r} of shape {shape} and dtype {dtype.str} needs {expected} "
                        f"bytes, {len(data)} came")
    return np.frombuffer(data, dtype=dtype).astype(_NATIVE_DTYPES[dtype.str]).reshape(shape)  # a copy


# ------------------------------------------------------------------------------------------------
# Frame messages: the per-frame commands and readings, fixed fields and raw arrays in one frame

#: magic, kind, fingers, flags, a zero byte, seq, tick
_FRAME_HEADER = struct.Struct("<4sBBBxqq")
COMMANDS_KIND, READINGS_KIND = 1, 2
DONE_FLAG = 1
#: a reading's fixed fields after its finger's name: time_s, delivered, frame dtype, joints, frame length
_READING_FIELDS = struct.Struct("<dBBBH")
_JOINT_DTYPE = np.dtype("<f8")
_U16 = struct.Struct("<H")
#: a frame's counts travel in the dtype they come in, one of these (the code is its index)
FRAME_DTYPES = ("<i2", "<u2", "<i4", "<u4")
_FRAME_DTYPES = [np.dtype(name) for name in FRAME_DTYPES]
_FRAME_DTYPE_CODES = {dtype: code for code, dtype in enumerate(_FRAME_DTYPES)}
_NATIVE = {dtype: dtype.newbyteorder("=") for dtype in (*_FRAME_DTYPES, _JOINT_DTYPE)}
#: the most bytes of a name or reason, and the most joints of a finger (each counted in one byte)
_SHORT_TEXT_BYTES = 255


@dataclass
class ReadingsFrame:
    """The hand's answer to a ``start`` or an ``exchange``: the client's fingers' readings at ``tick``,
    whether the hand is done, why each finger holds (None: it runs its command) and the simulator's
    truth per finger (None for a real hand)."""

    seq: int
    tick: int
    done: bool
    readings: dict[str, FingerReading]
    holding: dict[str, str | None]
    truth: dict[str, dict[str, float]] | None
    op = "readings"


def _text(text: str, what: str) -> bytes:
    """A name or reason as its length (one byte) and its UTF-8 bytes."""
    data = text.encode()
    if len(data) > _SHORT_TEXT_BYTES:
        raise WireError(f"{what} {text[:40]!r}... has {len(data)} bytes; the most is {_SHORT_TEXT_BYTES}")
    return bytes((len(data),)) + data


def _frame_mac(key: bytes, body: bytes | memoryview) -> bytes:
    digest = _keyed(key).copy()
    digest.update(body)
    return digest.digest()


def _signed(parts: list[bytes], key: bytes) -> bytes:
    body = b"".join(parts)
    return body + _frame_mac(key, body)


def encode_commands(seq: int, tick: int, commands: Mapping[str, np.ndarray], key: bytes) -> bytes:
    """An exchange's commands as a frame message: per finger its name, its joints' count (u8) and
    its joint velocities (float64, rad/s). ``tick`` is the tick of the frame they answer."""
    parts = [_FRAME_HEADER.pack(FRAME_MAGIC, COMMANDS_KIND, len(commands), 0, seq, tick)]
    for finger, qdot in commands.items():
        values = np.asarray(qdot, dtype=_JOINT_DTYPE)
        if values.size > _SHORT_TEXT_BYTES:
            raise WireError(f"finger {finger!r}'s command has {values.size} values; the most is "
                            f"{_SHORT_TEXT_BYTES}")
        parts += [_text(finger, "finger"), bytes((values.size,)), values.tobytes()]
    return _signed(parts, key)


def encode_readings(seq: int, tick: int, done: bool, readings: Mapping[str, FingerReading],
                    holding: Mapping[str, str | None], truth: Mapping[str, Mapping[str, float]] | None,
                    key: bytes) -> bytes:
    """Readings as a frame message. After the header: the truth's keys (u16 byte count, then the
    names joined by commas; none for a real hand), then per finger its name, time_s (f64), delivered
    (u8), the frame's dtype (u8, an index into :data:`FRAME_DTYPES`), its joints (u8), the frame's
    length (u16), why it holds (a length byte and UTF-8; 0 when it does not), the frame, the joint
    positions and velocities (f64) and its truth's values (f64, in the keys' order)."""
    truth = truth or None
    truth_keys = list(next(iter(truth.values()))) if truth else []
    names = ",".join(truth_keys).encode()
    if any("," in k for k in truth_keys) or len(names) > 0xFFFF:
        raise WireError(f"truth keys {truth_keys} cannot travel: a key holds a comma, or they are too long")
    flags = DONE_FLAG if done else 0
    parts = [_FRAME_HEADER.pack(FRAME_MAGIC, READINGS_KIND, len(readings), flags, seq, tick),
             _U16.pack(len(names)), names]
    for finger, r in readings.items():
        frame = np.asarray(r.frame_counts)
        code = _FRAME_DTYPE_CODES.get(frame.dtype.newbyteorder("<"))
        if code is None:
            raise WireError(f"finger {finger!r}'s frame has dtype {frame.dtype}; frames travel as "
                            f"{list(FRAME_DTYPES)}")
        q = np.asarray(r.joint_positions_rad, dtype=_JOINT_DTYPE)
        qd = np.asarray(r.joint_velocities_rad_s, dtype=_JOINT_DTYPE)
        if qd.size != q.size or q.size > _SHORT_TEXT_BYTES or frame.size > 0xFFFF:
            raise WireError(f"finger {finger!r} has {q.size} joint positions, {qd.size} velocities and "
                            f"{frame.size} frame counts; the layout takes as many of each joint's, at "
                            f"most {_SHORT_TEXT_BYTES} joints and {0xFFFF} counts")
        if truth is not None and list(truth[finger]) != truth_keys:
            raise WireError(f"finger {finger!r}'s truth has keys {list(truth[finger])}, another's "
                            f"{truth_keys}")
        values = [] if truth is None else [truth[finger][k] for k in truth_keys]
        fields = _READING_FIELDS.pack(r.time_s, bool(r.delivered), code, q.size, frame.size)
        parts += [_text(finger, "finger"), fields, _text(holding.get(finger) or "", "holding reason"),
                  frame.astype(FRAME_DTYPES[code], copy=False).tobytes(), q.tobytes(), qd.tobytes(),
                  np.asarray(values, dtype=_JOINT_DTYPE).tobytes()]
    return _signed(parts, key)


def _short_text(data: bytes, at: int, what: str) -> tuple[str, int]:
    """The name or reason at ``at`` (a length byte, then UTF-8) and the offset after it."""
    n = data[at]
    try:
        return data[at + 1:at + 1 + n].decode(), at + 1 + n
    except UnicodeDecodeError:
        raise WireError(f"a {what} in the frame message is not UTF-8") from None


@functools.lru_cache(maxsize=8)
def _truth_keys(names: bytes) -> tuple[str, ...]:
    """The truth's keys as sent (the same bytes frame after frame: decoded once)."""
    try:
        return tuple(names.decode().split(",")) if names else ()
    except UnicodeDecodeError:
        raise WireError("the truth's keys in the frame message are not UTF-8") from None


def _decode_frame(data: bytes, key: bytes) -> Message | ReadingsFrame:
    """A frame message, read field by field at offsets that its own counts give. A count that runs
    past the end leaves the offset past it: one check at the end (and the reads' own, which stop
    at the end) refuses a cut or padded message."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {len(data)} bytes; the most is {MAX_MESSAGE_BYTES}")
    if len(data) < _FRAME_HEADER.size + MAC_BYTES:
        raise WireError(f"a frame message of {len(data)} bytes; its header and MAC alone take "
                        f"{_FRAME_HEADER.size + MAC_BYTES}")
    size = len(data) - MAC_BYTES
    if not hmac.compare_digest(data[size:], _frame_mac(key, memoryview(data)[:size])):
        raise WireError("the message fails authentication: the sender has another key")
    data = data[:size]  # the reads stop at the body's end, not in the MAC
    _, kind, fingers, flags, seq, tick = _FRAME_HEADER.unpack_from(data)
    at = _FRAME_HEADER.size
    try:
        if kind == COMMANDS_KIND:
            commands = {}
            for _ in range(fingers):
                finger, at = _short_text(data, at, "finger name")
                n = data[at]
                commands[finger] = np.frombuffer(data, _JOINT_DTYPE, n, at + 1).astype(_NATIVE[_JOINT_DTYPE])
                at += 1 + n * _JOINT_DTYPE.itemsize
            message: Message | ReadingsFrame = Message("exchange", seq, {"tick": tick}, commands)
        elif kind == READINGS_KIND:
            (names_bytes,) = _U16.unpack_from(data, at)
            at += _U16.size
            truth_keys = _truth_keys(data[at:at + names_bytes])
            at += names_bytes
            readings, holding, truth = {}, {}, {}
            for _ in range(fingers):
                finger, at = _short_text(data, at, "finger name")
                time_s, delivered, code, n_joints, frame_len = _READING_FIELDS.unpack_from(data, at)
                if code >= len(FRAME_DTYPES):
                    raise WireError(f"finger {finger!r}'s frame dtype code {code} is not an index of "
                                    f"{list(FRAME_DTYPES)}")
                reason, at = _short_text(data, at + _READING_FIELDS.size, "holding reason")
                holding[finger] = reason or None
                dtype = _FRAME_DTYPES[code]
                frame = np.frombuffer(data, dtype, frame_len, at).astype(_NATIVE[dtype])
                at += frame_len * dtype.itemsize
                count = 2 * n_joints + len(truth_keys)  # q, qd, truth: one copy
                numbers = np.frombuffer(data, _JOINT_DTYPE, count, at).astype(_NATIVE[_JOINT_DTYPE])
                at += count * _JOINT_DTYPE.itemsize
                readings[finger] = FingerReading(time_s, frame, numbers[:n_joints],
                                                 numbers[n_joints:2 * n_joints], bool(delivered))
                truth[finger] = dict(zip(truth_keys, numbers[2 * n_joints:].tolist(), strict=True))
            message = ReadingsFrame(seq, tick, bool(flags & DONE_FLAG), readings, holding,
                                    truth if truth_keys else None)
        else:
            raise WireError(f"frame message kind {kind} is not one of {COMMANDS_KIND} (commands), "
                            f"{READINGS_KIND} (readings)")
    except WireError:
        raise
    except (IndexError, ValueError, struct.error):  # a read past the end
        at = size + 1
    if at > size:
        raise WireError(f"the frame message ends at byte {size}; a field needs bytes past it")
    if at < size:
        raise WireError(f"the frame message has {size - at} bytes after its last record")
    return message


# ------------------------------------------------------------------------------------------------
# Keys and addresses


def is_loopback(host: str) -> bool:
    """True for this machine's loopback addresses (127.0.0.0/8, ::1, localhost)."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def read_key(key_file: str | Path | None = None) -> bytes | None:
    """The user's key: ``key_file``'s contents, else the :data:`KEY_ENV` variable, else None."""
    if key_file is not None:
        path = Path(key_file)
        if not path.is_file():
            raise FingersMarlError(f"key_file={str(path)!r} is not a file; write a key of at least "
                                   f"{MIN_KEY_BYTES} bytes into it")
        key, source = path.read_bytes().strip(), f"key_file={str(path)!r}"
    elif os.environ.get(KEY_ENV):
        key, source = os.environ[KEY_ENV].encode(), f"the {KEY_ENV} variable"
    else:
        return None
    if len(key) < MIN_KEY_BYTES:
        raise FingersMarlError(f"{source} holds a key of {len(key)} bytes; it needs at least {MIN_KEY_BYTES}")
    return key


def session_key(host: str, key: bytes | None, *, allow_remote: bool = False, serving: bool = False) -> bytes:
    """The key to use with ``host``: the user's, or on loopback only the built-in one. Serving on
    any other address needs ``allow_remote`` and a user key, and warns."""
    if is_loopback(host):
        return key or LOOPBACK_KEY
    if serving and not allow_remote:
        raise FingersMarlError(f"address {host!r} is not loopback; serving there lets other machines drive "
                               "the hand: pass allow_remote=True (--allow-remote) and a key")
    if key is None:
        raise FingersMarlError(f"address {host!r} is not loopback and no key is set; set {KEY_ENV} or pass "
                               f"a key file (--key-file) with at least {MIN_KEY_BYTES} bytes, the same on "
                               "both sides")
    if serving:
        warnings.warn(f"serving the hand on {host}, reachable from other machines: anyone with the key "
                      "can move it", stacklevel=2)
    return key


def resolve_host(host: str) -> str:
    """An IPv4 address for ``host`` (ZeroMQ binds and connects to addresses), or a clear error."""
    try:
        return socket.getaddrinfo(host, None, socket.AF_INET)[0][4][0]
    except (socket.gaierror, UnicodeError) as error:
        raise FingersMarlError(f"address {host!r} does not resolve to an IPv4 address ({error})") from None


def check_can_bind(host: str, port: int) -> None:
    """The address can be served on (a free port on an address this machine has): checked before
    a hand is built, so a bad address fails in a second, not after the scene."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        probe.bind((resolve_host(host), port))
    except (OSError, OverflowError) as error:
        reason = getattr(error, "strerror", None) or error
        raise FingersMarlError(f"cannot serve on {host}:{port} ({reason}); give an address this machine "
                               "has and a free port in 0..65535 (0 takes any)") from None
    finally:
        probe.close()
