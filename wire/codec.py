"""Encoding of the wire contract: msgpack framing, arrays, images and checked fields.

Messages are msgpack maps carrying the protocol version ``v`` and a ``kind``; arrays
travel as ``{dtype, shape, data}`` with little-endian raw bytes. Every decoding step
validates what a remote peer could get wrong and raises :class:`WireError` with a code.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from enslsr.errors import Code, WireError
from enslsr.plan import float_image_to_uint8
from enslsr.wire.limits import DTYPES, MAX_IMAGE_SIDE, MAX_NDIM, MAX_REPLY_BYTES, PROTOCOL_VERSION

_LITTLE = {np.dtype(n).newbyteorder("<"): n for n in DTYPES}


def pack_array(a: np.ndarray) -> dict:
    """``{dtype, shape, data}`` with C-order little-endian bytes."""
    a = np.asarray(a)
    name = _LITTLE.get(a.dtype)  # a dict lookup: dtype.name is slow, and replies hold many arrays
    if name is not None:
        data = a.tobytes()  # C order, already little-endian
    else:
        name = a.dtype.name
        if name not in DTYPES:
            raise WireError(Code.BAD_MESSAGE, f"dtype {name} cannot travel; use one of {DTYPES}")
        data = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes()
    return {"dtype": name, "shape": list(a.shape), "data": data}


_BY_NAME = {n: np.dtype(n).newbyteorder("<") for n in DTYPES}  # name -> little-endian dtype
_MAX_SIDE = 2**31


def unpack_array(m: Any, what: str = "array") -> np.ndarray:
    """The array of a ``{dtype, shape, data}`` map, checked for a consistent byte length.

    Called for every array of every member reply (a dozen or more per reply), so the checks
    are written as plain loops and dict lookups; they refuse exactly what they always did."""
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, f"{what} must be a map {{dtype, shape, data}}")
    dtype, shape, data = m.get("dtype"), m.get("shape"), m.get("data")
    dt = _BY_NAME.get(dtype) if isinstance(dtype, str) else None
    if dt is None:
        raise WireError(Code.BAD_MESSAGE, f"{what}: dtype {dtype!r} not one of {DTYPES}")
    if not isinstance(shape, list):
        raise WireError(Code.BAD_MESSAGE, f"{what}: shape {shape!r} is not a list of sizes")
    n = dt.itemsize
    for side in shape:
        if type(side) is not int or not 0 <= side < _MAX_SIDE:  # (type: a bool is no size)
            raise WireError(Code.BAD_MESSAGE, f"{what}: shape {shape!r} is not a list of sizes")
        n *= side
    if len(shape) > MAX_NDIM:
        raise WireError(
            Code.BAD_MESSAGE, f"{what}: {len(shape)} dimensions; the limit is {MAX_NDIM}"
        )
    if not isinstance(data, bytes):
        raise WireError(Code.BAD_MESSAGE, f"{what}: data must be binary")
    if len(data) != n:
        raise WireError(
            Code.BAD_MESSAGE, f"{what}: {len(data)} bytes do not fit shape {shape} of {dtype}"
        )
    return np.frombuffer(data, dtype=dt).astype(dtype).reshape(shape)  # a writable copy


def check_image(a: np.ndarray, what: str, side: int | None = None) -> np.ndarray:
    """An RGB image (H, W, 3) as uint8; float images must be finite and in [0, 1].

    ``side`` (the members' image size) is checked where it is known.
    """
    if a.ndim != 3 or a.shape[2] != 3:
        raise WireError(Code.BAD_IMAGE, f"{what} must have shape (H, W, 3), got {a.shape}")
    h, w = a.shape[:2]
    if h > MAX_IMAGE_SIDE or w > MAX_IMAGE_SIDE:
        raise WireError(
            Code.TOO_LARGE, f"{what} is {h}x{w}; the limit is {MAX_IMAGE_SIDE} per side"
        )
    if side is not None and (h, w) != (side, side):
        raise WireError(Code.BAD_IMAGE, f"{what} must be {side}x{side} RGB, got {h}x{w}")
    if a.dtype == np.uint8:
        return a
    if a.dtype.kind != "f":
        raise WireError(Code.BAD_IMAGE, f"{what} must be uint8 (or float in [0, 1]), got {a.dtype}")
    return float_image_to_uint8(a, what, lambda message: WireError(Code.BAD_IMAGE, message))


def encode_map(kind: str, body: dict) -> bytes:
    return msgpack.packb({"v": PROTOCOL_VERSION, "kind": kind, **body}, use_bin_type=True)


def decode_map(payload: bytes, kinds: tuple[str, ...], limit: int = MAX_REPLY_BYTES) -> dict:
    """The checked map of one message whose ``kind`` is one of ``kinds``."""
    if len(payload) > limit:
        raise WireError(Code.TOO_LARGE, f"message of {len(payload)} bytes; the limit is {limit}")
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types on garbage
        raise WireError(Code.BAD_MESSAGE, f"not a msgpack message ({type(e).__name__})") from e
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, "a message must be a msgpack map")
    if m.get("v") != PROTOCOL_VERSION:
        raise WireError(
            Code.BAD_VERSION,
            f"protocol version {m.get('v')!r}; this side speaks {PROTOCOL_VERSION}",
        )
    if m.get("kind") not in kinds:
        raise WireError(Code.BAD_MESSAGE, f"kind {m.get('kind')!r}; expected one of {kinds}")
    return m


def get(m: dict, key: str, types: type | tuple, default: Any = ...) -> Any:
    """Field ``key`` of map ``m``, of one of ``types`` (a bool is never an int here)."""
    if not isinstance(m, dict):
        raise WireError(Code.BAD_MESSAGE, f"expected a map holding {key!r}, got {type(m).__name__}")
    if key not in m or m[key] is None:
        if default is ...:
            raise WireError(Code.BAD_MESSAGE, f"field {key!r} is missing")
        return default
    v = m[key]
    allowed = types if isinstance(types, tuple) else (types,)
    if isinstance(v, bool) and bool not in allowed:
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must be {types}, got a bool")
    if not isinstance(v, types):
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must be {types}, got {type(v).__name__}")
    return v


def get_int(m: dict, key: str, lo: int, hi: int, default: int) -> int:
    """An integer field in [lo, hi] (floats are refused: the contract says int)."""
    v = get(m, key, int, default)
    if not lo <= v <= hi:
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} = {v} outside [{lo}, {hi}]")
    return int(v)


def get_str(m: dict, key: str, max_len: int, default: str = "") -> str:
    """A string field of at most ``max_len`` characters (longer ones are refused)."""
    v = get(m, key, str, default)
    if len(v) > max_len:
        raise WireError(
            Code.BAD_MESSAGE, f"field {key!r} has {len(v)} characters; the limit is {max_len}"
        )
    return v


def get_names(m: dict, key: str, default: Any = ...) -> list[str]:
    v = get(m, key, list, default)
    if not all(isinstance(x, str) for x in v):
        raise WireError(Code.BAD_MESSAGE, f"field {key!r} must list strings")
    return list(v)
