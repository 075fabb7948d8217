"""ZenohNode on a real (in-process, loopback) Zenoh session: what arrives, what is dropped,
and what is copied."""

from __future__ import annotations

import functools
import json
import time

import numpy as np
import pytest

from vmrt import bus, codec
from vmrt import messages as m
from vmrt.node import ZenohNode
from vmrt.plugin import Input, Output, plugin
from vmrt.testing import FakeSample, wait_until

_wait = functools.partial(wait_until, timeout=5.0, step=0.01)  # these waits are for in-process messages


@plugin(name="test_sink", inputs={"image": Input("camera/top/image", m.Image, queue=1)})
def _sink(node, params):  # pragma: no cover - driven by the test
    pass


@pytest.fixture()
def session():
    s = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{bus.free_tcp_port()}"]))
    yield s
    s.close()


def _put(session, key: str, msg: m.Message) -> None:
    """Publish ``msg`` on ``key`` as a vmrt node does (header as the attachment)."""
    header, payload = codec.encode(msg)
    session.put(key, payload, attachment=header)


def test_latest_only_input_copies_only_the_image_it_delivers(session, monkeypatch):
    copied = []
    node = ZenohNode(_sink, "sink", session, namespace="t")
    real = node._decode

    def counting(port, sample):  # _decode is where the blob leaves Zenoh's buffer
        msg = real(port, sample)
        copied.append(msg.seq)
        return msg

    monkeypatch.setattr(node, "_decode", counting)
    try:
        key = bus.key("t", "camera/top/image")
        for i in range(3):
            img = m.Image.from_array(np.full((48, 64, 3), i, np.uint8), stamp=float(i))
            img.seq = i
            _put(session, key, img)
        assert _wait(lambda: node.received.get("camera/top/image", 0) == 3)
        events = node.poll()
        assert [e.value.seq for e in events] == [2]  # the newest; the two before were dropped
        assert events[0].value.array()[0, 0, 0] == 2
        assert copied == [2]  # the dropped images were never copied out of Zenoh
        assert node.dropped["camera/top/image"] == 2
    finally:
        node.close()


@plugin(name="test_queue_sink", inputs={"image": Input("camera/top/image", m.Image, queue=8)})
def _queue_sink(node, params):  # pragma: no cover - driven by the test
    pass


def test_wrong_type_and_garbage_are_counted_not_delivered(session):
    node = ZenohNode(_sink, "sink", session, namespace="t")
    try:
        key = bus.key("t", "camera/top/image")
        _put(session, key, m.Path(nodes=[1]))  # a vmrt message, but not an Image
        session.put(key, b"\x00" * 10)  # no header at all
        session.put(key, b"", attachment=codec.encode(m.Image.from_array(np.zeros((4, 4, 3), np.uint8)))[0])
        assert _wait(lambda: node.decode_errors.get(key, 0) == 2 and node.received.get("camera/top/image") == 1)
        # the header-only image has the input's type and is queued, but it has no pixels: refused
        # when the loop takes it and checks its blob, before any copy, and counted
        assert node.poll() == []
        assert node.decode_errors[key] == 3
    finally:
        node.close()


@pytest.mark.parametrize("on", [True, False])
def test_shared_memory_setting_reaches_zenoh(on):
    conf = bus.zenoh_config(bus.ZenohSettings(shared_memory=on))
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is on


def test_an_arrival_is_finished_on_the_node_thread_whoever_decoded_its_header(session):
    """Zenoh's thread queues a sample of the input's type first and decodes its header after
    (overlapping the loop's wake-up); the loop may take it before or after: same result."""
    node = ZenohNode(_queue_sink, "sink", session, namespace="t")
    try:
        img = m.Image.from_array(np.arange(48, dtype=np.uint8).reshape(4, 4, 3), stamp=2.5)
        img.seq = 7
        header, payload = codec.encode(img)
        key = bus.key("t", "camera/top/image")

        def arrival(h, p=b""):
            return [FakeSample(key, h, p), h]

        early = node._decode("image", arrival(header, payload))  # header not decoded yet
        late = arrival(header, payload)
        node._resolve("image", late)  # as Zenoh's thread does after queueing it
        for got in (early, node._decode("image", late)):
            assert (got.stamp, got.seq, got.K) == (2.5, 7, img.K)
            assert np.array_equal(got.array(), img.array())
        bad = arrival(codec.encode(m.Path(nodes=[1]))[0])
        node._resolve("image", bad)  # Zenoh's thread finds the error first ...
        assert node._decode("image", bad) is None  # ... and the loop does not count it again
        assert node._decode("image", arrival(b"")) is None  # no header at all
        assert node.decode_errors == {key: 2}
    finally:
        node.close()


def test_a_bad_sample_never_pushes_a_good_one_out_of_a_latest_only_queue(session):
    node = ZenohNode(_sink, "sink", session, namespace="t")  # queue=1
    try:
        key = bus.key("t", "camera/top/image")
        img = m.Image.from_array(np.full((4, 4, 3), 5, np.uint8))
        img.seq = 5
        _put(session, key, img)
        _put(session, key, m.Path(nodes=[1]))  # wrong type
        session.put(key, b"\x00" * 10)  # no header
        assert _wait(lambda: node.decode_errors.get(key, 0) == 2)  # counted on arrival, before any poll
        events = node.poll()
        assert [e.value.seq for e in events] == [5] and not node.dropped
    finally:
        node.close()


@plugin(name="test_two_inputs", inputs={"a": Input("x/ev", m.Event, queue=4), "b": Input("x/ev", m.Event, queue=4)})
def _two_inputs(node, params):  # pragma: no cover - driven by the test
    pass


def test_dropped_counts_per_key_over_the_inputs_on_it(session):
    node = ZenohNode(_two_inputs, "two", session, namespace="t")
    try:
        _put(session, bus.key("t", "x/ev"), m.Event(kind="x"))
        assert _wait(lambda: node.received.get("x/ev", 0) == 2)
        assert sorted(e.name for e in node.poll()) == ["a", "b"]
        assert node.dropped == {} and node.dropped["x/ev"] == 0
    finally:
        node.close()


@plugin(name="test_event_sink", inputs={"ev": Input("x/ev", m.Event, queue=1)})
def _event_sink(node, params):  # pragma: no cover - driven by the test
    pass


def test_a_payload_on_a_type_without_blob_is_counted_on_arrival_and_not_queued(session):
    node = ZenohNode(_event_sink, "ev", session, namespace="t")
    try:
        key = bus.key("t", "x/ev")
        _put(session, key, m.Event(kind="good"))
        session.put(key, b"junk", attachment=codec.encode(m.Event(kind="bad"))[0])
        assert _wait(lambda: node.decode_errors.get(key, 0) == 1)
        assert [e.value.kind for e in node.poll()] == ["good"]
    finally:
        node.close()


def test_sim_time_follows_only_clock_messages(session):
    node = ZenohNode(_event_sink, "ev", session, namespace="t", sim_time=True)
    try:
        key = bus.key("t", "clock")
        _put(session, key, m.Clock(stamp=2.0))
        assert _wait(lambda: node.now() == 2.0)
        _put(session, key, m.Event(kind="x", stamp=9.0))  # not a clock: time does not jump
        assert _wait(lambda: node.decode_errors.get(key, 0) == 1) and node.now() == 2.0
    finally:
        node.close()


@plugin(name="test_path_source", outputs={"path": Output("servo/path", m.FollowRequest, latched=True)})
def _path_source(node, params):  # pragma: no cover - driven by the test
    pass


@plugin(name="test_path_sink", inputs={"path": Input("servo/path", m.FollowRequest, queue=1, latched=True)})
def _path_sink(node, params):  # pragma: no cover - driven by the test
    pass


def test_latched_output_reaches_a_node_that_joins_after_it_was_published():
    """Transient-local: the last path published before the subscriber existed is delivered
    to it when it joins (and later ones as usual); a plain subscriber gets only later ones."""
    port = bus.free_tcp_port()
    session = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"]))
    src = ZenohNode(_path_source, "mission", session, namespace="t")
    late = None
    other = bus.open_session(bus.ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        src.send("path", m.FollowRequest(path=[1, 2, 3], goal_id=1))
        src.send("path", m.FollowRequest(path=[4, 5], goal_id=2))
        time.sleep(0.3)
        late = ZenohNode(_path_sink, "servo", other, namespace="t")
        plain = []
        plain_sub = other.declare_subscriber(bus.key("t", "servo/path"), lambda s: plain.append(s))
        assert _wait(lambda: late.received.get("servo/path", 0) >= 1)
        ev = late.poll()
        assert [e.value.path for e in ev] == [[4, 5]]  # only the last one is kept
        assert plain == []
        src.send("path", m.FollowRequest(path=[6], goal_id=3))
        assert _wait(lambda: late.received.get("servo/path", 0) >= 2 and len(plain) == 1)
        assert [e.value.path for e in late.poll()] == [[6]]
        plain_sub.undeclare()
    finally:
        if late is not None:
            late.close()
        src.close()
        other.close()
        session.close()
