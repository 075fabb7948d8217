"""The one message codec, used on the bus, in services and in recordings.

A message travels as two byte strings:

- the **header** (sent as the Zenoh *attachment*): msgpack of
  ``[type name, version, [field values in the dataclass's field order, blob left out]]``,
  numpy arrays as msgpack extension 1 (dtype, shape, raw bytes) and nested messages as
  extension 2 (a nested header whose values include its blob). Values by position, not
  by name: half the bytes and half the decoding work of a keyed map; a message type's
  field order is part of its schema, so reordering or adding fields bumps its version;
- the **payload**: the message's blob field (``Image.data``) as raw bytes, or empty.

Keeping the large blob out of the header means an image crosses the bus with exactly the
copies that raw bytes would need. :func:`encode_bytes` / :func:`decode_bytes` pack both
parts into one self-delimiting byte string where a single buffer is needed (files).
Anything that does not decode raises :class:`~vmrt.errors.DecodeError`.
"""

from __future__ import annotations

import dataclasses
import operator
import struct
import threading
from typing import Any, Callable

import msgpack
import numpy as np

from vmrt.errors import DecodeError
from vmrt.messages import REGISTRY, Message

_EXT_NDARRAY = 1
_EXT_MESSAGE = 2
MAGIC = b"VMRT"  # prefix of encode_bytes' single-buffer form
FORMAT = 2

#: per (message class, blob included): the field names in header order and a getter
#: returning their values as one tuple (operator.attrgetter: one C call per message)
_ORDER: dict[tuple[type, bool], tuple[tuple[str, ...], Any]] = {}


def _order(cls: type, with_blob: bool) -> tuple[tuple[str, ...], Any]:
    key = (cls, with_blob)
    entry = _ORDER.get(key)
    if entry is None:
        names = tuple(f.name for f in dataclasses.fields(cls) if with_blob or f.name != cls.BLOB)
        getter = operator.attrgetter(*names)
        entry = _ORDER[key] = (names, getter if len(names) > 1 else (lambda o, g=getter: (g(o),)))
    return entry


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        if a.dtype.hasobject:
            raise TypeError("object arrays cannot be encoded")
        return msgpack.ExtType(_EXT_NDARRAY, msgpack.packb([a.dtype.str, list(a.shape), a.tobytes()]))
    if isinstance(obj, Message):
        return msgpack.ExtType(_EXT_MESSAGE, _pack(obj, with_blob=True))
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _pack(msg: Message, *, with_blob: bool) -> bytes:
    """A message's header on a fresh packer (nested messages: packing is not re-entrant)."""
    values = _order(type(msg), with_blob)[1](msg)
    return msgpack.packb((msg.TYPE, msg.VERSION, values), default=_default, use_bin_type=True)


_local = threading.local()  # one reusable top-level packer per thread (see writer)


class _Nested(Exception):
    """A nested message that did not decode (raised through msgpack's ext hook)."""


def _ext_hook(code: int, data: bytes) -> Any:
    if code == _EXT_NDARRAY:
        dtype, shape, raw = msgpack.unpackb(data)
        return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape)
    if code == _EXT_MESSAGE:
        try:
            return _build(_unpack(data), "nested", with_blob=True)
        except DecodeError as e:
            raise _Nested(str(e)) from None
    return msgpack.ExtType(code, data)


def _unpack(header: bytes | memoryview) -> Any:
    return msgpack.unpackb(header, ext_hook=_ext_hook, raw=False, strict_map_key=False)


def encode(msg: Message) -> tuple[bytes, Any]:
    """``(header, payload)`` of a message: the Zenoh attachment and payload."""
    if not isinstance(msg, Message):
        raise TypeError(f"encode() takes a vmrt message, not {type(msg).__name__}")
    write = _WRITERS.get(type(msg))
    return (write or writer(type(msg)))(msg)


#: (type name, blob included) -> (class, version, field names): what decoding looks up
_READERS: dict[tuple[str, bool], tuple[type, int, tuple[str, ...]]] = {}


def _reader(d: Any, where: object, with_blob: bool) -> tuple[type, int, tuple[str, ...]]:
    """The reader for header ``d`` (checked, cached), or a DecodeError saying what is wrong."""
    if not (isinstance(d, list) and len(d) == 3 and isinstance(d[0], str) and isinstance(d[2], list)):
        raise DecodeError(f"{where}: not a vmrt message header")
    cls = REGISTRY.get(d[0])
    if cls is None:
        raise DecodeError(f"{where}: unknown message type {d[0]!r}")
    r = _READERS[d[0], with_blob] = (cls, cls.VERSION, _order(cls, with_blob)[0])
    return r


def _build(d: Any, where: object, *, with_blob: bool = False) -> Message:
    try:  # the common case in as few steps as possible: this runs for every message
        name, version, values = d
        cls, cls_version, names = _READERS[name, with_blob]
    except (TypeError, ValueError, KeyError):
        cls, cls_version, names = _reader(d, where, with_blob)
        name, version, values = d
    if type(version) is not int or version != cls_version:
        raise DecodeError(f"{where}: {name} version {version!r} (this vmrt reads version {cls_version})")
    if type(values) is not list or len(values) != len(names):
        raise DecodeError(f"{where}: {name} has {len(names)} fields, the header holds "
                          f"{len(values) if type(values) is list else 'none'}")
    # every field is in the header, so the dataclass __init__ (which only assigns them) is
    # bypassed: a third of the decoding time
    msg = cls.__new__(cls)
    msg.__dict__.update(zip(names, values))
    return msg


def peek_type(header: bytes | memoryview) -> str | None:
    """The type name in a header, without decoding the fields (None if it is not one)."""
    try:
        d = msgpack.unpackb(header, raw=False, strict_map_key=False, ext_hook=lambda c, b: None)
        return d[0] if isinstance(d, list) and d and isinstance(d[0], str) else None
    except Exception:
        return None


def decode_header(header: bytes | memoryview, *, where: object = "message") -> Message:
    """The message in a header, its blob (if its type has one) not yet filled in.

    ``where`` names the source in errors (anything with a ``str()``, formatted only when
    there is an error).
    """
    if header is None or len(header) == 0:
        raise DecodeError(f"{where}: no vmrt header (attachment) on this sample")
    try:
        d = _unpack(header)
    except _Nested as e:
        raise DecodeError(f"{where}: {e}") from None
    except Exception as e:  # msgpack raises several types for garbage
        raise DecodeError(f"{where}: undecodable header ({type(e).__name__}: {e})") from None
    return _build(d, where)


def reader(cls: type[Message]) -> Callable[[bytes, object], Message]:
    """A decoder for headers that should hold a ``cls`` message: ``read(header, where)``
    returns the message (blob not yet filled in) or raises a DecodeError, also when the
    header holds another type (``where: expected ..., got ...``).

    This is :func:`decode_header` specialised for one type, for the receive path of a node
    input: the common case is one msgpack call and one object, with the type, version and
    field count checked against values bound here; anything unusual goes through
    :func:`decode_header`, which says precisely what is wrong.
    """
    names = _order(cls, False)[0]
    n, type_name, version = len(names), cls.TYPE, cls.VERSION
    new, unpackb, hook = cls.__new__, msgpack.unpackb, _ext_hook
    fast = REGISTRY.get(type_name) is cls  # else (a class not registered under its TYPE) always the long way

    def read(header: bytes, where: object) -> Message:
        if fast:
            try:
                name, ver, values = unpackb(header, ext_hook=hook, raw=False, strict_map_key=False)
                if name == type_name and ver == version and type(values) is list and len(values) == n:
                    msg = new(cls)
                    msg.__dict__.update(zip(names, values))  # as in _build
                    return msg
            except Exception:
                pass  # decode_header below names the problem
        msg = decode_header(header, where=where)
        if not isinstance(msg, cls):
            raise DecodeError(f"{where}: expected {type_name}, got {msg.TYPE}")
        return msg

    return read


def header_prefix(cls: type[Message]) -> bytes | None:
    """The bytes every header of a ``cls`` message starts with (type name and version), for
    a cheap check before decoding; None for a class not registered under its TYPE."""
    if REGISTRY.get(cls.TYPE) is not cls:
        return None
    return b"\x93" + msgpack.packb(cls.TYPE) + msgpack.packb(cls.VERSION)  # a 3-element array, then its first two


_WRITERS: dict[type, Callable[[Message], tuple[bytes, Any]]] = {}


def writer(cls: type[Message]) -> Callable[[Message], tuple[bytes, Any]]:
    """The encoder of ``cls`` messages (what :func:`encode` calls): ``write(msg)`` is
    ``encode(msg)`` without the type check and the lookup."""
    write = _WRITERS.get(cls)
    if write is not None:
        return write
    values = _order(cls, False)[1]
    type_name, version, blob = cls.TYPE, cls.VERSION, cls.BLOB

    def write(msg: Message) -> tuple[bytes, Any]:
        try:
            pack = _local.pack
        except AttributeError:  # a packer is reused, but not across threads
            pack = _local.pack = msgpack.Packer(default=_default, use_bin_type=True).pack
        if blob is None:
            return pack((type_name, version, values(msg))), b""
        payload = getattr(msg, blob)
        if not isinstance(payload, (bytes, bytearray)):
            raise TypeError(f"{type_name}.{blob} must be bytes, got {type(payload).__name__}")
        return pack((type_name, version, values(msg))), payload

    _WRITERS[cls] = write
    return write


def attach_payload(msg: Message, payload: Any, *, where: object = "message") -> Message:
    """Fill ``msg``'s blob from ``payload``: bytes, or an object with ``to_bytes()`` (a Zenoh
    ZBytes, copied out here). A type without a blob must come with an empty payload."""
    if msg.BLOB:
        setattr(msg, msg.BLOB, payload.to_bytes() if hasattr(payload, "to_bytes") else bytes(payload))
    elif len(payload):
        raise DecodeError(f"{where}: {msg.TYPE} carries no payload, got {len(payload)} bytes")
    return msg


def decode(header: bytes | memoryview, payload: Any = b"", *, where: object = "message") -> Message:
    """Rebuild a message from :func:`encode`'s two parts (:func:`decode_header`, then
    :func:`attach_payload`: a large blob is copied once, last)."""
    return attach_payload(decode_header(header, where=where), payload, where=where)


def encode_bytes(msg: Message) -> bytes:
    """One buffer: MAGIC, u32 header length, header, payload."""
    header, payload = encode(msg)
    return MAGIC + struct.pack("<I", len(header)) + header + bytes(payload)


def decode_bytes(data: bytes | memoryview, *, where: str = "message") -> Message:
    data = memoryview(data)
    if len(data) < 8 or bytes(data[:4]) != MAGIC:
        raise DecodeError(f"{where}: not a vmrt message buffer")
    (n,) = struct.unpack("<I", data[4:8])
    if 8 + n > len(data):
        raise DecodeError(f"{where}: truncated message ({len(data)} bytes, header says {8 + n}+)")
    return decode(data[8 : 8 + n], data[8 + n :], where=where)
