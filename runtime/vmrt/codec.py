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

A message off the bus is untrusted input: decoding checks every field against the message's
schema (its dataclass annotations, the :class:`~vmrt.messages.Constraint` declared with a
field, the type's :meth:`~vmrt.messages.Message.violation` rule, and the blob's size
against :meth:`~vmrt.messages.Message.blob_violation`), with the checks of each type built
once. Coerced, as the schema means: an int where a float is declared (a float), a float
with an integral value where an int is declared (``3.0`` -> 3; ``3.5`` is refused), a list
of numbers where an array is declared (an array of the field's dtype). Refused: anything
else of another type (a bool is neither an int nor a float), None where the field is not
optional, a stamp that is not a finite number within ``STAMP_LIMIT``, a negative ``seq``.
Anything that does not decode raises :class:`~vmrt.errors.DecodeError`, naming the field.
"""

from __future__ import annotations

import dataclasses
import operator
import struct
import threading
import types
import typing
from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from vmrt.errors import DecodeError, VmrtError
from vmrt.messages import REGISTRY, SEQ_LIMIT, STAMP_LIMIT, Constraint, Message, constraint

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
        dt = _DTYPES.get(dtype) if type(dtype) is str else None
        if dt is None:
            dt = _dtype(dtype)
        if type(shape) is not list or -1 in shape:  # reshape refuses other negatives, and non-integers
            raise ValueError(f"an array of shape {shape!r}")
        return np.frombuffer(raw, dtype=dt).reshape(shape)
    if code == _EXT_MESSAGE:
        try:
            return _build(_unpack(data), "nested", with_blob=True)
        except DecodeError as e:
            raise _Nested(str(e)) from None
    raise ValueError(f"unknown msgpack extension type {code}")


_DTYPES: dict[str, np.dtype] = {}  # the dtype strings seen in headers, checked


def _dtype(name: Any) -> np.dtype:
    """The dtype an array's header names: numbers only (no objects, records, sub-arrays)."""
    try:
        dt = np.dtype(name) if type(name) is str else None
    except TypeError:
        dt = None
    if dt is None or dt.kind not in "biuf" or dt.subdtype is not None or dt.fields is not None:
        raise ValueError(f"an array of dtype {name!r}")
    if len(_DTYPES) < 64:
        _DTYPES[name] = dt
    return dt


def _unpack(header: bytes | memoryview) -> Any:
    return msgpack.unpackb(header, ext_hook=_ext_hook, raw=False, strict_map_key=False)


def encode(msg: Message) -> tuple[bytes, Any]:
    """``(header, payload)`` of a message: the Zenoh attachment and payload."""
    if not isinstance(msg, Message):
        raise TypeError(f"encode() takes a vmrt message, not {type(msg).__name__}")
    write = _WRITERS.get(type(msg))
    return (write or writer(type(msg)))(msg)


# --------------------------------------------------------------------------- the schema check

MAX_DEPTH = 32  # nesting of lists and dicts in a field of type Any (Event.data, Reply.data)


class _Invalid(Exception):
    """A value that does not fit its declared type: why, and where inside the field."""

    def __init__(self, why: str, path: str = "") -> None:
        self.why, self.path = why, path


def _show(v: Any) -> str:
    """A value for an error message: its type, and the value when short."""
    if v is None:
        return "None"
    r = repr(v) if type(v) in (bool, int, float, str) else ""
    return f"{type(v).__name__} {r[:40] + '...' if len(r) > 43 else r}".rstrip()


Convert = Callable[[Any], Any]  # a value -> the value as declared (the same object when it is), or _Invalid


def _number(c: Constraint | None) -> Convert:
    lo = -float("inf") if c is None or c.lo is None else c.lo
    hi = float("inf") if c is None or c.hi is None else c.hi

    def conv(v: Any) -> float:
        if type(v) is float and lo <= v <= hi:  # the common case first (NaN fails the bounds)
            return v
        if type(v) is int:  # a bool is not a number here
            try:
                v = float(v)
            except OverflowError:
                raise _Invalid(f"{v} does not fit a float") from None
        elif type(v) is not float:
            raise _Invalid(f"expected a number, got {_show(v)}")
        if c is not None and not lo <= v <= hi:
            raise _Invalid(f"{v!r} is outside [{lo:g}, {hi:g}]")
        return v

    return conv


def _integer(c: Constraint | None) -> Convert:
    lo = -float("inf") if c is None or c.lo is None else c.lo
    hi = float("inf") if c is None or c.hi is None else c.hi

    def conv(v: Any) -> int:
        if type(v) is not int:
            if not (type(v) is float and v.is_integer()):  # 3.0 is 3; 3.5, inf, NaN are not integers
                raise _Invalid(f"expected an integer, got {_show(v)}")
            v = int(v)
        if not lo <= v <= hi:
            raise _Invalid(f"{v!r} is outside [{lo:g}, {hi:g}]")
        return v

    return conv


def _exactly(tp: type, what: str) -> Convert:
    def conv(v: Any) -> Any:
        if type(v) is not tp:
            raise _Invalid(f"expected {what}, got {_show(v)}")
        return v

    return conv


_KINDS = {"b": "bool", "i": "int", "u": "uint", "f": "float"}


def _array(c: Constraint | None) -> Convert:
    kinds = (c.kinds if c and c.kinds else "biuf")
    shape = c.shape if c else None
    ndim = None if shape is None else len(shape)
    fixed = None if shape is None else tuple((i, d) for i, d in enumerate(shape) if d is not None)
    dtype = c.dtype if c else None
    what = f"an array of {' or '.join(_KINDS[k] for k in kinds)}"
    if shape is not None:
        what += f" of shape ({', '.join('N' if d is None else str(d) for d in shape)}{',' if len(shape) == 1 else ''})"

    def from_list(v: list) -> np.ndarray:  # numbers sent as (nested) lists, by a client without numpy
        try:
            a = np.array(v)
        except (ValueError, TypeError, OverflowError):
            raise _Invalid(f"expected {what}, got a list that is not one") from None
        if a.dtype.kind not in "biuf" or not (a.dtype.kind in kinds or (a.dtype.kind in "biu" and "f" in kinds)):
            raise _Invalid(f"expected {what}, got a list of {_KINDS.get(a.dtype.kind, a.dtype.name)}")
        return a.astype(dtype) if dtype is not None and a.dtype.kind in "biu" and dtype.kind in kinds else a

    def conv(v: Any) -> np.ndarray:
        if type(v) is not np.ndarray:
            if type(v) is not list:
                raise _Invalid(f"expected {what}, got {_show(v)}")
            v = from_list(v)
        if v.dtype.kind not in kinds or (ndim is not None and (
                v.ndim != ndim or (fixed and any(v.shape[i] != d for i, d in fixed)))):
            raise _Invalid(f"expected {what}, got {v.dtype} of shape {v.shape}")
        return v

    return conv


def _plain(v: Any, depth: int = 0) -> Any:
    """A value of a field declared Any: plain values (None, bool, numbers, str, bytes, arrays,
    messages) in lists and dicts (keys scalars), nested at most MAX_DEPTH levels."""
    t = type(v)
    if t in _SCALARS or t is np.ndarray or isinstance(v, Message):
        return v
    if depth >= MAX_DEPTH:
        raise _Invalid(f"nested deeper than {MAX_DEPTH} levels")
    if t is list:
        for i, x in enumerate(v):
            try:
                _plain(x, depth + 1)
            except _Invalid as e:
                raise _Invalid(e.why, f"[{i}]{e.path}") from None
        return v
    if t is dict:
        for k, x in v.items():
            if type(k) not in _KEYS:
                raise _Invalid(f"a key of type {type(k).__name__}")
            try:
                _plain(x, depth + 1)
            except _Invalid as e:
                raise _Invalid(e.why, f"[{k!r}]{e.path}") from None
        return v
    raise _Invalid(f"not a plain value: {type(v).__name__}")


_SCALARS = frozenset({type(None), bool, int, float, str, bytes})
_KEYS = frozenset({type(None), bool, int, float, str})  # what a JSON view can name


def _items(conv: Convert, v: Any, keys: Any) -> Any:
    """Each item of a list (``keys`` None) or the values of a dict converted; copied only if one changed."""
    out = v
    for k in (range(len(v)) if keys is None else keys):
        x = v[k]
        try:
            y = conv(x)
        except _Invalid as e:
            raise _Invalid(e.why, f"[{k!r}]{e.path}") from None
        if y is not x:
            if out is v:
                out = list(v) if keys is None else dict(v)
            out[k] = y
    return out


def _converter(tp: Any, c: Constraint | None, where: str) -> tuple[Convert | None, type | None]:
    """(conversion or None when the type alone says it all, the exact type a value has when
    it needs no conversion or None) for annotation ``tp`` with constraint ``c``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float:
        return (_number(c) if c else None), float
    if tp is int:
        return (_integer(c) if c else None), int
    if tp in (str, bool, bytes):
        return None, tp
    if tp is np.ndarray:
        return _array(c), np.ndarray
    if tp is Any:
        return _plain, None
    if isinstance(tp, type) and issubclass(tp, Message):  # nested: built and checked by the ext hook
        return None, tp
    if origin in (typing.Union, types.UnionType):
        opts = [a for a in args if a is not type(None)]
        if len(opts) != 1 or len(args) != 2:
            raise VmrtError(f"{where}: {tp} is not a type the codec checks (one type, or it | None)")
        inner = _full(opts[0], c, where)
        return (lambda v: v if v is None else inner(v)), None
    if origin is list or tp is list:
        item = _full(args[0] if args else Any, None, where)
        only = _exact_item(args[0] if args else Any)
        size = c.size if c else None

        def conv_list(v: Any) -> list:
            if type(v) is not list:
                raise _Invalid(f"expected a list, got {_show(v)}")
            if size is not None and len(v) != size:
                raise _Invalid(f"expected {size} values, got {len(v)}")
            if only is not None and only(map(type, v)):  # all of the item type already: nothing to do
                return v
            return _items(item, v, None)

        return conv_list, list
    if origin is dict or tp is dict:
        key = _full(args[0] if args else Any, None, where)
        val = _full(args[1] if args else Any, None, where)
        only_key, only_val = _exact_item(args[0] if args else Any), _exact_item(args[1] if args else Any)

        def conv_dict(v: Any) -> dict:
            if type(v) is not dict:
                raise _Invalid(f"expected a mapping, got {_show(v)}")
            if only_key is None or not only_key(map(type, v)):
                for k in v:
                    try:
                        key(k)
                    except _Invalid as e:
                        raise _Invalid(f"key {k!r}: {e.why}") from None
            if only_val is not None and only_val(map(type, v.values())):
                return v
            return _items(val, v, list(v))

        return conv_dict, dict
    raise VmrtError(f"{where}: {tp} is not a type the codec checks (float, int, str, bool, bytes, numpy.ndarray, "
                    "a message, list[...], dict[...], X | None, Any)")


def _full(tp: Any, c: Constraint | None, where: str) -> Convert:
    """The complete conversion of ``tp`` (also checking the exact type where that is all)."""
    conv, exact = _converter(tp, c, where)
    if conv is not None:
        return conv
    what = {float: "a number", int: "an integer", str: "a string", bool: "true or false", bytes: "bytes"}
    if exact in what:
        return _number(None) if exact is float else _integer(None) if exact is int else _exactly(exact, what[exact])

    def is_message(v: Any) -> Any:
        if type(v) is not exact:
            raise _Invalid(f"expected a {exact.TYPE} message, got {_show(v)}")  # type: ignore[union-attr]
        return v

    return is_message


def _exact_item(tp: Any) -> Callable[[Any], bool] | None:
    """For the items of a list or dict: ``test(map(type, items))`` True when every item has
    the exact type that needs no conversion (one C call), or None when there is no such type."""
    if tp in (float, int, str, bool):
        return frozenset({tp}).issuperset
    return None


def _maker(cls: type[Message], with_blob: bool) -> Callable[[list, object], Message]:
    """``make(values, where)``: the ``cls`` message of a header's field values, checked against
    the schema (DecodeError naming the field), converted where the schema means it.

    Values that have exactly their fields' types (the common case, one C call to tell) are
    only checked where the type alone does not say all (bounds, lists' items, arrays' dtype
    and shape); else each is converted. Then the type's violation() rule."""
    key = (cls, with_blob)
    make = _MAKERS.get(key)
    if make is not None:
        return make
    names = _order(cls, with_blob)[0]
    by_name = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    convs, exact, deep = [], [], []
    for i, n in enumerate(names):
        where = f"{cls.TYPE}.{n}"
        conv, ex = _converter(hints.get(n, Any), constraint(by_name[n]), where)
        convs.append(_full(hints.get(n, Any), constraint(by_name[n]), where))
        exact.append(ex)
        if conv is not None:
            deep.append((i, conv))
    sig = tuple(exact) if None not in exact else None  # an Optional or Any field: always the long way
    all_convs = tuple(enumerate(convs))
    # stamp and seq (every message's first two fields) are checked inline on the fast path
    assert names[:2] == ("stamp", "seq"), names
    deep_t = tuple((i, conv) for i, conv in deep if i >= 2)
    lo, hi, seq_max = -STAMP_LIMIT, STAMP_LIMIT, SEQ_LIMIT
    rule = cls.violation if cls.violation is not Message.violation else None
    blob_rule = cls.blob_violation if with_blob and cls.BLOB and cls.blob_violation is not Message.blob_violation \
        else None
    type_name, blob, new = cls.TYPE, cls.BLOB, cls.__new__

    def make(values: list, where: object) -> Message:
        i = 0
        try:
            if sig is not None and tuple(map(type, values)) == sig and lo <= values[0] <= hi \
                    and 0 <= values[1] <= seq_max:
                for i, conv in deep_t:
                    values[i] = conv(values[i])
            else:
                for i, conv in all_convs:
                    values[i] = conv(values[i])
        except _Invalid as e:
            raise DecodeError(f"{where}: {type_name}.{names[i]}{e.path}: {e.why}") from None
        except Exception as e:  # not expected (a conversion raises _Invalid); never let it escape
            raise DecodeError(f"{where}: {type_name}.{names[i]}: {type(e).__name__}: {e}") from None
        # every field is in the header, so the dataclass __init__ (which only assigns them) is
        # bypassed: a third of the decoding time
        msg = new(cls)
        msg.__dict__.update(zip(names, values))
        if rule is not None:
            try:
                why = rule(msg)
            except Exception as e:  # a rule is written for well-typed fields; never let it escape
                why = f"{type(e).__name__}: {e}"
            if why is not None:
                raise DecodeError(f"{where}: {type_name}: {why}")
        if blob_rule is not None and (why := blob_rule(msg, len(getattr(msg, blob)))) is not None:
            raise DecodeError(f"{where}: {type_name}.{blob}: {why}")
        return msg

    _MAKERS[key] = make
    return make


_MAKERS: dict[tuple[type, bool], Callable[[list, object], Message]] = {}

#: (type name, blob included) -> (class, version, field count, maker): what decoding looks up
_READERS: dict[tuple[str, bool], tuple[type, int, int, Callable[[list, object], Message]]] = {}


def _reader(d: Any, where: object, with_blob: bool) -> tuple[type, int, int, Callable[[list, object], Message]]:
    """The reader for header ``d`` (checked, cached), or a DecodeError saying what is wrong."""
    if not (isinstance(d, list) and len(d) == 3 and isinstance(d[0], str) and isinstance(d[2], list)):
        raise DecodeError(f"{where}: not a vmrt message header")
    cls = REGISTRY.get(d[0])
    if cls is None:
        raise DecodeError(f"{where}: unknown message type {d[0]!r}")
    r = _READERS[d[0], with_blob] = (cls, cls.VERSION, len(_order(cls, with_blob)[0]), _maker(cls, with_blob))
    return r


def _build(d: Any, where: object, *, with_blob: bool = False) -> Message:
    try:  # the common case in as few steps as possible: this runs for every message
        name, version, values = d
        cls, cls_version, n, make = _READERS[name, with_blob]
    except (TypeError, ValueError, KeyError):
        cls, cls_version, n, make = _reader(d, where, with_blob)
        name, version, values = d
    if type(version) is not int or version != cls_version:
        raise DecodeError(f"{where}: {name} version {version!r} (this vmrt reads version {cls_version})")
    if type(values) is not list or len(values) != n:
        raise DecodeError(f"{where}: {name} has {n} fields, the header holds "
                          f"{len(values) if type(values) is list else 'none'}")
    return make(values, where)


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
    n, type_name, version = len(_order(cls, False)[0]), cls.TYPE, cls.VERSION
    unpackb, hook = msgpack.unpackb, _ext_hook
    fast = REGISTRY.get(type_name) is cls  # else (a class not registered under its TYPE) always the long way
    make = _maker(cls, False)

    def read(header: bytes, where: object) -> Message:
        if fast:
            try:
                name, ver, values = unpackb(header, ext_hook=hook, raw=False, strict_map_key=False)
            except Exception:
                pass  # decode_header below names the problem
            else:
                if (type(name) is str and name == type_name and type(ver) is int and ver == version
                        and type(values) is list and len(values) == n):
                    return make(values, where)  # as in _build: checked against the schema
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


def check_blob(msg: Message, size: int, *, where: object = "message") -> None:
    """A DecodeError if a blob of ``size`` bytes is not the one ``msg``'s header describes (an
    Image's ``step x height`` bytes): checked before the blob is copied."""
    why = msg.blob_violation(size)
    if why is not None:
        raise DecodeError(f"{where}: {msg.TYPE}.{msg.BLOB}: {why}")


def attach_payload(msg: Message, payload: Any, *, where: object = "message") -> Message:
    """Fill ``msg``'s blob from ``payload``: bytes, or an object with ``to_bytes()`` (a Zenoh
    ZBytes, copied out here), once :func:`check_blob` accepts its size. A type without a
    blob must come with an empty payload."""
    if msg.BLOB:
        check_blob(msg, len(payload), where=where)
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
