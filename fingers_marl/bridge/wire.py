"""The bridge's wire: keys, addresses and the message layout (version 1), plain numbers only.

A message is a ZeroMQ multipart message of frames (docs/bridge.md has the full contract)::

    frame 0      b"FMB1"                                  magic and layout version
    frame 1      UTF-8 JSON header: {"op": str, "seq": int, "body": {...},
                                     "arrays": [{"name": str, "dtype": str, "shape": [int, ...]}]}
    frames 2..   one frame per header array: its raw bytes, C order, in the dtype named
    last frame   HMAC-SHA256 (32 bytes) under the shared key of every frame before it,
                 each prefixed by its length as 8 bytes little-endian

The body holds JSON numbers, strings, booleans, null, lists and objects; arrays are little-endian
numbers of the dtypes in :data:`ARRAY_DTYPES`. Nothing in a message becomes code or an object of a
class it names, and nothing is evaluated: a message that does not parse as this layout, fails its
HMAC or is larger than :data:`MAX_MESSAGE_BYTES` is refused with a :class:`WireError` (the server
logs it and goes on).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import math
import os
import socket
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fingers_marl.errors import FingersMarlError

#: frame 0 of every message: the layout and its version
MAGIC = b"FMB1"
PROTOCOL_VERSION = 1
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
    """A message that is not a version-1 bridge message under the shared key."""


@dataclass
class Message:
    """One bridge message: an operation, its sequence number, a JSON body and named arrays."""

    op: str
    seq: int = 0
    body: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def _mac(key: bytes, frames: list[bytes]) -> bytes:
    digest = hmac.new(key, digestmod=hashlib.sha256)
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


def decode(frames: list[bytes], key: bytes) -> Message:
    """The message these frames carry, or a WireError saying what is wrong with them."""
    if sum(len(f) for f in frames) > MAX_MESSAGE_BYTES:
        raise WireError(f"message of {sum(len(f) for f in frames)} bytes; the most is {MAX_MESSAGE_BYTES}")
    if len(frames) < 3 or frames[0] != MAGIC:
        raise WireError("not a fingers-marl bridge message (layout version 1)")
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
