"""Messages off the bus are untrusted input: decoding checks every field against the
message's schema, and whatever the bytes, raises nothing but a DecodeError.

The fuzz tests (hypothesis, bounded in examples) build headers for every registered type
from values of the declared types and of any other, and mutate the bytes of good ones."""

from __future__ import annotations

import dataclasses
import math
import typing

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vmrt import codec
from vmrt import messages as m
from vmrt.errors import DecodeError

TYPES = sorted(m.REGISTRY.values(), key=lambda c: c.TYPE)
FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


def _header(cls, values, *, version=None) -> bytes:
    return msgpack.packb([cls.TYPE, cls.VERSION if version is None else version, values],
                         default=codec._default, use_bin_type=True)


def _values(msg, *, with_blob=False) -> list:
    return [getattr(msg, n) for n in codec._order(type(msg), with_blob)[0]]


def _with(msg, **fields) -> bytes:
    """The header of ``msg`` with some field values replaced (anything msgpack packs)."""
    names = codec._order(type(msg), False)[0]
    values = _values(msg)
    for k, v in fields.items():
        values[names.index(k)] = v
    return _header(type(msg), values)


def _decodes(header: bytes, payload: bytes = b"") -> m.Message | None:
    """The message, or None for a DecodeError; any other exception fails the test."""
    try:
        return codec.decode(header, payload, where="vmrt/t/key")
    except DecodeError:
        return None


def _refused(header: bytes, text: str, payload: bytes = b"") -> None:
    """Refused by codec.decode and by what a node does (the per-type reader it binds, then
    codec.check_blob on the payload's size), naming ``text``."""
    with pytest.raises(DecodeError, match=text):
        codec.decode(header, payload, where="vmrt/t/key")
    name = msgpack.unpackb(header, raw=False, strict_map_key=False, ext_hook=lambda c, b: None)[0]
    with pytest.raises(DecodeError, match=text):
        msg = codec.reader(m.REGISTRY[name])(header, "vmrt/t/key")
        codec.check_blob(msg, len(payload), where="vmrt/t/key")


# --------------------------------------------------------------------------- the cases


@pytest.mark.parametrize("vx, text", [
    ("abc", r"VelocityCommand.vx: expected a number, got str 'abc'"),
    ([1.0], "VelocityCommand.vx: expected a number, got list"),
    ({"a": 1}, "VelocityCommand.vx: expected a number, got dict"),
    (None, "VelocityCommand.vx: expected a number, got None"),
    (True, "VelocityCommand.vx: expected a number, got bool"),
])
def test_a_velocity_of_another_type_is_refused(vx, text):
    _refused(_with(m.VelocityCommand(), vx=vx), text)


def test_numbers_are_coerced_where_the_schema_means_it():
    got = codec.decode(_with(m.VelocityCommand(), vx=1, stamp=2, seq=3.0))
    assert (got.vx, got.stamp, got.seq) == (1.0, 2.0, 3) and type(got.vx) is float and type(got.seq) is int
    _refused(_with(m.VelocityCommand(), seq=3.5), r"seq: expected an integer, got float 3\.5")
    _refused(_with(m.Path(), nodes=[1, 2.5]), r"Path.nodes\[1\]: expected an integer, got float 2\.5")
    assert codec.decode(_with(m.Path(), nodes=[1, 2.0])).nodes == [1, 2]
    assert codec.decode(_with(m.Pose(), position=[1, 2, 3])).position == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("stamp, text", [
    (float("nan"), r"stamp: nan is outside"),
    (float("inf"), r"stamp: inf is outside"),
    (1e12, r"stamp: 1000000000000\.0 is outside \[-1e\+10, 1e\+10\]"),
    ("12.5", r"stamp: expected a number, got str"),
    (None, r"stamp: expected a number, got None"),
])
def test_stamps_are_finite_numbers_in_range(stamp, text):
    for msg in (m.Clock(), m.VelocityCommand(), m.Image(), m.NodeStatus()):
        _refused(_with(msg, stamp=stamp), text)


def test_seq_is_a_non_negative_integer():
    _refused(_with(m.Event(), seq=-1), r"Event.seq: -1 is outside")
    _refused(_with(m.Event(), seq="1"), r"Event.seq: expected an integer")


def test_arrays_have_their_declared_dtype_and_dimensions():
    _refused(_with(m.JointTargets(names=["HeadYaw"]), position=3.0), r"JointTargets.position: expected an array of "
             r"float of shape \(N,\), got float 3\.0")
    _refused(_with(m.JointTargets(names=["a"]), position=np.zeros((1, 1))), r"got float64 of shape \(1, 1\)")
    _refused(_with(m.JointTargets(names=["a"]), position=np.array(["x"])), "an array of dtype")  # no str arrays
    _refused(_with(m.Features(), ids=np.zeros(0, np.float32)), r"Features.ids: expected an array of int or uint")
    _refused(_with(m.Features(), points=np.zeros((3, 3), np.float32)), r"of shape \(N, 2\)")
    # numbers sent as a list (a client without numpy): the field's array
    got = codec.decode(_with(m.JointTargets(names=["a", "b"]), position=[0.5, 1]))
    assert got.position.dtype == np.float64 and got.position.tolist() == [0.5, 1.0]
    _refused(_with(m.JointTargets(names=["a"]), position=["x"]), "got a list of str")


def test_cross_field_rules():
    _refused(_with(m.JointState(names=["a", "b"]), position=np.zeros(3)), "JointState: 2 names but 3 positions")
    _refused(_with(m.JointState(names=["a"]), position=np.zeros(1), velocity=np.zeros(2)),
             "1 names but 2 velocities")
    assert codec.decode(_with(m.JointState(names=["a"]), position=np.zeros(1))).velocity.size == 0  # not measured
    _refused(_with(m.JointTargets(names=["a", "b"]), position=np.zeros(1)), "JointTargets: 2 names but 1 positions")
    _refused(_with(m.Features(), points=np.zeros((2, 2), np.float32)), "2 points but 0 ids")
    _refused(_with(m.Pose(), orientation=[0.0, 1.0]), r"Pose.orientation: expected 4 values, got 2")


def test_images_are_checked_by_their_scalars_and_the_size_of_their_pixels():
    img = m.Image.from_array(np.zeros((4, 5, 3), np.uint8))
    header, payload = codec.encode(img)
    assert codec.decode(header, payload) == img
    _refused(header, r"Image.data: 59 bytes of pixels for 4 rows of 15 bytes", payload[:-1])
    _refused(header, r"Image.data: 0 bytes", b"")
    _refused(_with(img, encoding="yuv422"), "unknown encoding 'yuv422'", payload)
    _refused(_with(img, step=14), "rows from 3 x width", payload)
    _refused(_with(img, width=-5), "a -5 x 4 rgb8 image", payload)
    _refused(_with(img, K=[0.0] * 8), r"Image.K: expected 9 values, got 8", payload)
    _refused(_with(img, K=[0.0] * 8 + ["x"]), r"Image.K\[8\]: expected a number", payload)
    # nested (the blob in the header): checked as well
    req = m.LocalizeRequest(target=3, image=img)
    assert codec.decode(*codec.encode(req)) == req
    bad = m.LocalizeRequest(image=m.Image(width=5, height=4, step=15, data=b"\0" * 10))
    _refused(codec.encode(bad)[0], "nested: vmrt.Image.data: 10 bytes of pixels")


def test_plain_values_and_mappings():
    _refused(_with(m.NodeStatus(), published={"k": "3"}), r"NodeStatus.published\['k'\]: expected an integer")
    _refused(_with(m.NodeStatus(), published={3: 3}), r"NodeStatus.published: key 3: expected a string")
    _refused(_with(m.NodeStatus(), received=[1, 2]), "NodeStatus.received: expected a mapping, got list")
    assert codec.decode(_with(m.Event(), data={"x": [1, {"y": None}], "z": np.zeros(2)})).data["x"] == [1, {"y": None}]
    deep: typing.Any = 1
    for _ in range(40):
        deep = [deep]
    _refused(_with(m.Event(), data={"x": deep}), r"Event.data\['x'\]\[0\].*nested deeper than 32 levels")
    ts = msgpack.packb(["vmrt.Event", 1, [0.0, 0, "", "", {"t": msgpack.Timestamp(1)}]])  # a msgpack timestamp
    _refused(ts, r"Event.data\['t'\]: not a plain value: Timestamp")


def test_unknown_extensions_and_odd_arrays_are_decode_errors():
    ext = msgpack.ExtType(9, b"xx")
    _refused(msgpack.packb(["vmrt.Event", 1, [0.0, 0, "", "", {"x": ext}]]), "unknown msgpack extension type 9")
    for dtype, shape, raw in [("O", [1], b"\0" * 8), ("f8,f8", [1], b"\0" * 16), ("<U2", [1], b"\0" * 8),
                              ("bogus", [1], b""), (3, [1], b"\0" * 8), ("<f8", [-1], b"\0" * 8),
                              ("<f8", [3], b"\0" * 8), ("<f8", "x", b""), ("<f8", [1], "text")]:
        arr = msgpack.ExtType(1, msgpack.packb([dtype, shape, raw], use_bin_type=True))
        header = msgpack.packb(["vmrt.JointTargets", 1, [0.0, 0, ["a"], arr]], use_bin_type=True)
        _refused(header, "undecodable header")


def test_the_reader_names_the_field_as_decode_does():
    read = codec.reader(m.VelocityCommand)
    with pytest.raises(DecodeError, match=r"^vmrt/t/cmd: vmrt.VelocityCommand.vy: expected a number, got str"):
        read(_with(m.VelocityCommand(), vy="x"), "vmrt/t/cmd")


# --------------------------------------------------------------------------- fuzzing

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=8),
                     st.binary(max_size=8))
_dtypes = st.sampled_from(["<f8", "<f4", "<i8", "|u1", "|b1", ">f8", "O", "<U3", "f8,f8", "V8", "<c16", "bogus"])


@st.composite
def _arrays(draw, c=None):
    """An array extension: of constraint ``c``'s dtype and shape, or of numbers of any shape,
    or of any dtype and bytes."""
    n = draw(st.integers(0, 6))
    if c is not None:
        a = np.zeros([n if d is None else d for d in c.shape], dtype=c.dtype)
        return msgpack.ExtType(1, msgpack.packb([a.dtype.str, list(a.shape), a.tobytes()], use_bin_type=True))
    if draw(st.booleans()):
        shape = draw(st.sampled_from([[n], [n, 2], [n, 0], [n, 3], []]))
        dtype = draw(st.sampled_from(["<f8", "<f4", "<i8", "|u1", "|b1"]))
        a = np.zeros(shape, dtype=dtype)
        return msgpack.ExtType(1, msgpack.packb([a.dtype.str, list(a.shape), a.tobytes()], use_bin_type=True))
    return msgpack.ExtType(1, msgpack.packb([draw(_dtypes), draw(st.lists(st.integers(-2, 4), max_size=3)),
                                             draw(st.binary(max_size=32))], use_bin_type=True))


_any = st.recursive(st.one_of(_scalars, _arrays()), lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.text(max_size=4), st.integers(-3, 3)), inner,
                                                 max_size=4)), max_leaves=12)


def _plausible(tp, f=None):
    """Strategies (good, bad) for annotation ``tp``: values inside its constraint, and values
    on its edges or of any other type."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    c = m.constraint(f) if f is not None else None
    lo = c.lo if c is not None and c.lo is not None else None
    hi = c.hi if c is not None and c.hi is not None else None
    if tp is float:
        good = st.floats(lo, hi) if lo is not None else st.floats()
        s = good | st.integers(-(2**63), 2**63) | st.sampled_from([float("nan"), float("inf"), 1e12, -0.0])
    elif tp is int:
        good = st.integers(int(lo), int(hi)) if lo is not None else st.integers(-(2**63), 2**64 - 1)
        s = good | st.floats(-1e6, 1e6).map(lambda x: float(round(x))) | st.sampled_from([-1, 2**64 - 1, 3.5])
    elif tp is str:
        good = st.text(max_size=12) | st.sampled_from(["rgb8", "mono8", "bgr8", "camera_top"])
        s = good
    elif tp is bool:
        good = s = st.booleans()
    elif tp is bytes:
        good = s = st.binary(max_size=64)
    elif tp is np.ndarray:
        good, s = _arrays(c), _arrays()
    elif origin is list:
        item = _plausible(args[0])[0] if args else _any
        n = c.size if c is not None and c.size is not None else None
        good = st.lists(item, min_size=n or 0, max_size=n or 6)
        s = good | st.lists(item, max_size=10)
    elif origin is dict:
        good = st.dictionaries(st.text(max_size=6), _plausible(args[1])[0], max_size=4)
        s = st.dictionaries(st.text(max_size=6) | st.integers(-9, 9), _plausible(args[1])[1], min_size=1, max_size=4)
    elif origin in (typing.Union, __import__("types").UnionType):
        inner = _plausible([a for a in args if a is not type(None)][0])
        good, s = st.none() | inner[0], inner[1]
    elif isinstance(tp, type) and issubclass(tp, m.Message):
        good = s = _nested(tp)
    else:
        good = s = _any
    return good, st.one_of(s, _any)


def _nested(cls):
    @st.composite
    def nested(draw):
        values = draw(_field_values(cls, with_blob=True))
        return msgpack.ExtType(2, msgpack.packb([cls.TYPE, cls.VERSION, values], default=codec._default,
                                                use_bin_type=True))
    return nested()


def _field_values(cls, *, with_blob=False):
    """The field values of a ``cls`` header: all good, or with one or two of them bad."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = codec._order(cls, with_blob)[0]
    strategies = [_plausible(hints[n], fields[n]) for n in names]

    @st.composite
    def values(draw):
        out = [draw(good) for good, _bad in strategies]
        for _ in range(draw(st.sampled_from([0, 1, 1, 2]))):
            i = draw(st.integers(0, len(out) - 1))
            out[i] = draw(strategies[i][1])
        return out

    return values()


@st.composite
def _headers(draw):
    """(class, header bytes, payload) for a random registered type."""
    cls = draw(st.sampled_from(TYPES))
    values = draw(st.one_of(_field_values(cls), _field_values(cls), _field_values(cls), st.lists(_any, max_size=6)))
    name = cls.TYPE if draw(st.integers(0, 9)) < 9 else draw(st.sampled_from(["vmrt.Nope", ""]) | st.text(max_size=5))
    version = cls.VERSION if draw(st.integers(0, 9)) < 9 else draw(st.sampled_from([cls.VERSION + 1, -1]) | _scalars)
    head = draw(st.lists(_any, max_size=4)) if draw(st.integers(0, 9)) == 9 else [name, version, values]
    payload = draw(st.binary(max_size=64)) if cls.BLOB or draw(st.integers(0, 4)) == 4 else b""
    return cls, msgpack.packb(head, default=codec._default, use_bin_type=True), payload


def _assert_typed(msg: m.Message) -> None:
    """A decoded message has its fields' declared types (a float is a float, ...)."""
    hints = typing.get_type_hints(type(msg))
    for f in dataclasses.fields(msg):
        v, tp = getattr(msg, f.name), hints[f.name]
        if tp in (float, int, str, bool, bytes):
            assert type(v) is tp, (msg.TYPE, f.name, v)
        elif tp is np.ndarray:
            assert type(v) is np.ndarray and v.dtype.kind in "biuf", (msg.TYPE, f.name, v)
    assert math.isfinite(msg.stamp) and abs(msg.stamp) <= m.STAMP_LIMIT and msg.seq >= 0
    assert msg.violation() is None


@FUZZ
@given(_headers())
def test_random_headers_of_every_type_give_a_message_or_a_decode_error(case):
    cls, header, payload = case
    msg = _decodes(header, payload)
    try:
        by_reader = codec.reader(cls)(header, "vmrt/t/key")
    except DecodeError:
        by_reader = None
    if msg is not None:
        _assert_typed(msg)
        again = codec.encode(msg)  # what decodes, encodes and decodes the same (bytes: NaN != NaN)
        assert codec.encode(codec.decode(*again))[0] == again[0]
    if by_reader is not None:
        _assert_typed(by_reader)
        assert type(by_reader) is cls


def _good_samples():
    img = m.Image.from_array(np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3), np.eye(3), stamp=1.0)
    out = {cls: cls() for cls in TYPES}
    out[m.Image] = img
    out[m.JointState] = m.JointState(names=["a", "b"], position=np.zeros(2), velocity=np.ones(2), effort=np.ones(2))
    out[m.JointTargets] = m.JointTargets(names=["a"], position=np.ones(1))
    out[m.Features] = m.Features(points=np.ones((3, 2), np.float32), ids=np.arange(3), tracked=np.ones(3, bool),
                                 descriptors=np.ones((3, 4), np.uint8))
    out[m.LocalizeRequest] = m.LocalizeRequest(target=2, image=img)
    out[m.Event] = m.Event(kind="x", data={"a": [1, 2.5, "s"], "b": {"c": None}})
    out[m.NodeStatus] = m.NodeStatus(node="n", published={"k": 3}, rejected={"k: why": 1})
    return [(cls, *codec.encode(msg)) for cls, msg in out.items()]


GOOD = _good_samples()


@pytest.mark.parametrize("cls, header, payload", GOOD, ids=[c.TYPE for c, *_ in GOOD])
def test_every_type_round_trips_its_good_sample(cls, header, payload):
    msg = codec.decode(header, payload)
    assert type(msg) is cls
    _assert_typed(msg)


@FUZZ
@given(st.sampled_from(GOOD), st.data())
def test_mutated_headers_and_payloads_give_a_message_or_a_decode_error(good, data):
    cls, header, payload = good
    h, p = bytearray(header), bytearray(payload)
    for _ in range(data.draw(st.integers(1, 4))):
        target = h if not p or data.draw(st.integers(0, 3)) else p
        op = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        i = data.draw(st.integers(0, max(0, len(target) - 1)))
        if op == "flip" and target:
            target[i] = data.draw(st.integers(0, 255))
        elif op == "insert":
            target[i:i] = data.draw(st.binary(min_size=1, max_size=4))
        elif op == "delete" and target:
            del target[i:i + data.draw(st.integers(1, 4))]
        elif op == "truncate":
            del target[i:]
    msg = _decodes(bytes(h), bytes(p))
    if msg is not None:
        _assert_typed(msg)
    try:
        got = codec.reader(cls)(bytes(h), "vmrt/t/key")
    except DecodeError:
        return
    _assert_typed(got)
