"""ZenohNode on a real (in-process, loopback) Zenoh session: what arrives, what is dropped,
and what is copied."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from vmrt import bus, codec
from vmrt import messages as m
from vmrt.node import ZenohNode
from vmrt.plugin import Input, plugin


@plugin(name="test_sink", inputs={"image": Input("camera/top/image", m.Image, queue=1)})
def _sink(node, params):  # pragma: no cover - driven by the test
    pass


@pytest.fixture()
def session():
    s = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{bus.free_tcp_port()}"]))
    yield s
    s.close()


def _wait(cond, timeout=5.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_latest_only_input_copies_only_the_image_it_delivers(session, monkeypatch):
    copied = []
    real = codec.attach_payload

    def counting(msg, payload, **kw):
        copied.append(msg.seq)
        return real(msg, payload, **kw)

    monkeypatch.setattr(codec, "attach_payload", counting)
    node = ZenohNode(_sink, "sink", session, namespace="t")
    try:
        key = bus.key("t", "camera/top/image")
        for i in range(3):
            img = m.Image.from_array(np.full((48, 64, 3), i, np.uint8), stamp=float(i))
            img.seq = i
            header, payload = codec.encode(img)
            session.put(key, payload, attachment=header)
        assert _wait(lambda: node.received.get("camera/top/image", 0) == 3)
        events = node.poll()
        assert [e.value.seq for e in events] == [2]  # the newest; the two before were dropped
        assert events[0].value.array()[0, 0, 0] == 2
        assert copied == [2]  # the dropped images were never copied out of Zenoh
        assert node.dropped["camera/top/image"] == 2
    finally:
        node.close()


def test_wrong_type_and_garbage_are_counted_not_delivered(session):
    node = ZenohNode(_sink, "sink", session, namespace="t")
    try:
        key = bus.key("t", "camera/top/image")
        header, payload = codec.encode(m.Path(nodes=[1]))
        session.put(key, payload, attachment=header)  # a vmrt message, but not an Image
        session.put(key, b"\x00" * 10)  # no header at all
        session.put(key, b"", attachment=codec.encode(m.Image.from_array(np.zeros((4, 4, 3), np.uint8)))[0])
        assert _wait(lambda: node.decode_errors.get(key, 0) == 2)
        time.sleep(0.1)
        events = node.poll()
        # the header-only image decodes but its (empty) pixels are not an image: array() says so
        assert len(events) == 1 and events[0].value.data == b""
        with pytest.raises(Exception, match="do not hold"):
            events[0].value.array()
    finally:
        node.close()


@pytest.mark.parametrize("on", [True, False])
def test_shared_memory_setting_reaches_zenoh(on):
    conf = bus.zenoh_config(bus.ZenohSettings(shared_memory=on))
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is on
