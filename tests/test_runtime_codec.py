"""The message codec: exact round trips, and garbage rejected with a DecodeError."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt import codec
from vmrt import messages as m
from vmrt.errors import DecodeError, VmrtError


def _samples():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    K = np.array([[544.0, 0, 32], [0, 544, 24], [0, 0, 1]])
    return [
        m.Image.from_array(img, K, stamp=1.25),
        m.Image.from_array(img[:, :, 0], K),
        m.JointState(names=["a", "b"], position=np.array([0.1, -0.2]), velocity=np.zeros(2), effort=np.ones(2)),
        m.JointTargets(names=["HeadYaw"], position=np.array([0.3])),
        m.Pose(child_frame_id="torso", position=[1.0, 2.0, 0.3], orientation=[0, 0, 0.3826834, 0.9238795]),
        m.VelocityCommand(vx=0.1, vy=-0.05, wz=0.3, stamp=3.0, seq=7),
        m.Twist(linear=[0.1, 0, 0], angular=[0, 0.2, 0]),
        m.Event(kind="fall", text="torso below 0.2 m", data={"height": 0.15, "nested": [1, 2, {"x": None}]}),
        m.Features(points=rng.random((30, 2)).astype(np.float32), ids=np.arange(30), tracked=np.ones(30, bool)),
        m.LocalizeRequest(target=4, image=m.Image.from_array(img, K)),
        m.LocalizeReply(ok=True, key_image=3, rule="same_branch", candidates=[{"id": 3, "matches": 120}]),
        m.Path(nodes=[1, 2, 3], cost=1.5),
        m.Clock(stamp=12.5, realtime_factor=0.9),
        m.NodeStatus(node="a", published={"x": 3}),
    ]


@pytest.mark.parametrize("msg", _samples(), ids=lambda x: x.TYPE)
def test_round_trip(msg):
    header, payload = codec.encode(msg)
    back = codec.decode(header, payload)
    assert type(back) is type(msg) and back == msg
    assert codec.decode_bytes(codec.encode_bytes(msg)) == msg


def test_image_blob_is_the_payload():
    img = m.Image.from_array(np.zeros((480, 640, 3), np.uint8))
    header, payload = codec.encode(img)
    assert payload is img.data  # no copy on the way out
    assert len(header) < 300
    back = codec.decode(header, payload)
    assert back.array().shape == (480, 640, 3) and back.step == 640 * 3


@pytest.mark.parametrize("header, payload, text", [
    (b"", b"", "no vmrt header"),
    (b"\xc1\xc1garbage", b"", "undecodable header"),
    (b"\x93\x01\x02\x03", b"", "not a vmrt message header"),
    (codec.encode(m.Event())[0].replace(b"vmrt.Event", b"vmrt.Nope!"), b"", "unknown message type"),
    (codec.encode(m.Event())[0], b"extra", "carries no payload"),
])
def test_garbage_is_a_decode_error(header, payload, text):
    with pytest.raises(DecodeError, match=text):
        codec.decode(header, payload, where="vmrt/x/key")


def test_wrong_field_count_version_and_nested():
    import msgpack

    bad = msgpack.packb(["vmrt.Event", 1, ["x"]])
    with pytest.raises(DecodeError, match="fields, the header holds 1"):
        codec.decode(bad)
    newer = msgpack.packb(["vmrt.Event", 99, []])
    with pytest.raises(DecodeError, match="version 99"):
        codec.decode(newer)
    ndarray = msgpack.ExtType(1, msgpack.packb(["<i8", [2], b"\0" * 16], use_bin_type=True))
    array_version = msgpack.packb(["vmrt.Event", ndarray, []], use_bin_type=True)
    for read in (codec.decode, lambda h: codec.reader(m.Event)(h, "k")):
        with pytest.raises(DecodeError, match="version"):
            read(array_version)  # a version that is an array is a DecodeError, not a ValueError
    old_format = msgpack.packb({"t": "vmrt.Event", "v": 1, "f": {}})
    with pytest.raises(DecodeError, match="not a vmrt message header"):
        codec.decode(old_format)
    inner = msgpack.ExtType(2, msgpack.packb(["vmrt.Nope", 1, []]))
    req = msgpack.packb(["vmrt.LocalizeRequest", 1, [0.0, 0, 3, inner]], use_bin_type=True)
    with pytest.raises(DecodeError, match="unknown message type 'vmrt.Nope'"):
        codec.decode(req)


def test_peek_type():
    assert codec.peek_type(codec.encode(m.Path())[0]) == "vmrt.Path"
    assert codec.peek_type(b"\xc1garbage") is None


def test_truncated_buffer():
    data = codec.encode_bytes(m.Path(nodes=[1, 2]))
    with pytest.raises(DecodeError, match="truncated"):
        codec.decode_bytes(data[:10])


def test_image_checks_its_buffer():
    img = m.Image(width=10, height=10, encoding="rgb8", step=30, data=b"\0" * 20)
    with pytest.raises(VmrtError, match="do not hold"):
        img.array()


def test_pose_matrix_round_trip():
    from vmrt.transforms import planar_pose

    T = planar_pose(1.0, -2.0, 0.7, z=0.3)
    assert np.allclose(m.Pose.from_matrix(T).matrix(), T)


def test_json_schema_covers_fields():
    s = m.json_schema(m.Image)
    assert s["title"] == "vmrt.Image"
    assert {"stamp", "seq", "width", "height", "encoding", "step", "K", "data"} <= set(s["properties"])


def test_header_then_payload_is_decode():
    img = m.Image.from_array(np.arange(48 * 64 * 3, dtype=np.uint8).reshape(48, 64, 3) % 251, stamp=2.0)
    header, payload = codec.encode(img)
    partial = codec.decode_header(header)
    assert partial.data == b"" and partial.width == 64 and partial.stamp == 2.0  # no blob yet

    class ZBytesLike:  # a Zenoh payload: copied out only on to_bytes(), its size known before
        calls = 0

        def __len__(self):
            return len(payload)

        def to_bytes(self):
            ZBytesLike.calls += 1
            return payload

    assert codec.attach_payload(partial, ZBytesLike()) == img and ZBytesLike.calls == 1
    with pytest.raises(DecodeError, match="vmrt/x: vmrt.Path carries no payload"):
        codec.attach_payload(codec.decode_header(codec.encode(m.Path())[0]), b"xx", where="vmrt/x")


def test_error_names_the_source_lazily():
    class Key:  # like a Zenoh KeyExpr: formatted only into an error
        def __str__(self):
            return "vmrt/nao/camera/top/image"

    assert codec.decode(*codec.encode(m.Path(nodes=[1])), where=Key()) == m.Path(nodes=[1])
    with pytest.raises(DecodeError, match="^vmrt/nao/camera/top/image: undecodable header"):
        codec.decode(b"\xc1", where=Key())


def test_encoding_from_many_threads_and_nested():
    """One reusable packer per thread; a nested message packs on a fresh one."""
    import concurrent.futures

    msgs = _samples()

    def work(i):
        msg = msgs[i % len(msgs)]
        return codec.decode(*codec.encode(msg)) == msg

    with concurrent.futures.ThreadPoolExecutor(4) as ex:
        assert all(ex.map(work, range(400)))
    with pytest.raises(TypeError, match="cannot encode"):
        codec.encode(m.Event(data={"x": object()}))
    assert codec.decode(*codec.encode(m.Path(nodes=[3]))) == m.Path(nodes=[3])  # the packer recovered


def test_image_array_with_padded_rows():
    rows = np.arange(4 * 8, dtype=np.uint8).reshape(4, 8)  # 6 pixels of mono8 + 2 bytes of padding
    img = m.Image(width=6, height=4, encoding="mono8", step=8, data=rows.tobytes())
    assert np.array_equal(img.array(), rows[:, :6])
    packed = m.Image.from_array(rows[:, :6].copy())
    assert np.array_equal(packed.array(), rows[:, :6]) and not packed.array().flags.writeable


@pytest.mark.parametrize("msg", _samples(), ids=lambda x: x.TYPE)
def test_reader_and_writer_are_decode_header_and_encode(msg):
    """The per-type reader/writer a node binds to a port give what the generic calls give."""
    cls = type(msg)
    header, payload = codec.writer(cls)(msg)
    assert header == codec._pack(msg, with_blob=False)  # as a fresh msgpack packer writes it
    assert header.startswith(codec.header_prefix(cls))
    got = codec.reader(cls)(header, "vmrt/x/key")
    assert type(got) is cls
    assert codec.attach_payload(got, payload) == msg


def test_reader_says_what_is_wrong_as_decode_header_does():
    import msgpack

    read = codec.reader(m.Image)
    with pytest.raises(DecodeError, match="vmrt/x/key: expected vmrt.Image, got vmrt.Path"):
        read(codec.encode(m.Path(nodes=[1]))[0], "vmrt/x/key")
    for header, text in [(b"", "no vmrt header"), (b"\xc1\xc1", "undecodable header"),
                         (msgpack.packb(["vmrt.Image", 99, []]), "version 99"),
                         (msgpack.packb(["vmrt.Image", 1, [0.0]]), "fields, the header holds 1")]:
        with pytest.raises(DecodeError, match=f"vmrt/x/key: .*{text}"):
            read(header, "vmrt/x/key")


def test_reader_of_an_unregistered_subclass_takes_the_long_way():
    class MyEvent(m.Event):  # not registered: its TYPE is still vmrt.Event
        pass

    assert codec.header_prefix(MyEvent) is None
    with pytest.raises(DecodeError, match="vmrt/x/key: expected vmrt.Event"):
        codec.reader(MyEvent)(codec.encode(m.Event())[0], "vmrt/x/key")
    assert type(codec.reader(m.Event)(codec.encode(m.Event())[0], "k")) is m.Event
