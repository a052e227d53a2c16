"""Framing of the HEETR env protocol (version 1). See docs/ENV_PROTOCOL.md.

One message (both directions):

    u32 LE  body_len                      bytes that follow this field
    u32 LE  header_len                    bytes of the JSON header
    header  UTF-8 JSON object             {"op"/"ok": ..., "blobs": [{"name","dtype","shape"}, ...]}
    blobs   raw little-endian arrays      concatenated in the order listed in header["blobs"]

Numbers that must survive bit for bit (actions, proprio, images) travel as blobs, never as
JSON numbers.
"""

from __future__ import annotations

import json
import struct
from typing import BinaryIO

import numpy as np

MAX_BODY = 1 << 30  # 1 GiB: anything larger is a framing error, not a message

DTYPES = {"u8": np.dtype("u1"), "f32": np.dtype("<f4"), "f64": np.dtype("<f8"), "i64": np.dtype("<i8")}
_NAMES = {v: k for k, v in DTYPES.items()}


class ProtocolError(Exception):
    """A malformed frame. The server answers it once and then exits (the stream is unusable)."""


def _read_exact(stream: BinaryIO, n: int) -> bytes | None:
    chunks = []
    got = 0
    while got < n:
        chunk = stream.read(n - got)
        if not chunk:
            if got == 0:
                return None
            raise ProtocolError(f"stream ended after {got} of {n} bytes")
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def read_message(stream: BinaryIO) -> tuple[dict, dict[str, np.ndarray]] | None:
    """Read one message; None on a clean EOF before any byte of it."""
    raw = _read_exact(stream, 4)
    if raw is None:
        return None
    (body_len,) = struct.unpack("<I", raw)
    if body_len < 4 or body_len > MAX_BODY:
        raise ProtocolError(f"bad body length {body_len}")
    body = _read_exact(stream, body_len)
    if body is None:
        raise ProtocolError("stream ended inside a message")
    (header_len,) = struct.unpack_from("<I", body, 0)
    if header_len > body_len - 4:
        raise ProtocolError(f"header length {header_len} exceeds body length {body_len}")
    try:
        header = json.loads(body[4 : 4 + header_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"header is not JSON: {exc}") from exc
    if not isinstance(header, dict):
        raise ProtocolError("header is not a JSON object")
    blobs: dict[str, np.ndarray] = {}
    offset = 4 + header_len
    for spec in header.pop("blobs", []) or []:
        try:
            name, dtype, shape = spec["name"], DTYPES[spec["dtype"]], tuple(int(s) for s in spec["shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ProtocolError(f"bad blob spec {spec!r}") from exc
        n = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if offset + n > len(body):
            raise ProtocolError(f"blob {name!r} runs past the end of the message")
        blobs[name] = np.frombuffer(body, dtype=dtype, count=n // dtype.itemsize, offset=offset).reshape(shape)
        offset += n
    if offset != len(body):
        raise ProtocolError(f"{len(body) - offset} trailing bytes after the blobs")
    return header, blobs


def encode_message(header: dict, blobs: dict[str, np.ndarray] | None = None) -> bytes:
    specs = []
    parts = []
    for name, arr in (blobs or {}).items():
        arr = np.asarray(arr)
        dt = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        if dt not in _NAMES:
            raise ValueError(f"blob {name!r}: unsupported dtype {arr.dtype}")
        arr = np.ascontiguousarray(arr, dtype=dt)
        specs.append({"name": name, "dtype": _NAMES[dt], "shape": list(arr.shape)})
        parts.append(arr.tobytes())
    head = dict(header)
    if specs:
        head["blobs"] = specs
    hbytes = json.dumps(head, separators=(",", ":")).encode("utf-8")
    body_len = 4 + len(hbytes) + sum(len(p) for p in parts)
    return b"".join([struct.pack("<II", body_len, len(hbytes)), hbytes, *parts])


def write_message(stream: BinaryIO, header: dict, blobs: dict[str, np.ndarray] | None = None) -> None:
    stream.write(encode_message(header, blobs))
    stream.flush()
