"""A ZenohNode on a real loopback session receiving what a hostile local process sends:
wrong-typed fields, bad stamps, forged clocks, pixels that do not fit their header. Each is
counted and logged once per key like garbage, and never reaches the plugin."""

from __future__ import annotations

import functools

import msgpack
import numpy as np
import pytest

from vmrt import bus, codec
from vmrt import messages as m
from vmrt.node import ZenohNode
from vmrt.plugin import Input, plugin
from vmrt.testing import wait_until

_wait = functools.partial(wait_until, timeout=5.0, step=0.01)  # these waits are for in-process messages


@plugin(name="test_cmd_sink", inputs={"cmd": Input("cmd/base_velocity", m.VelocityCommand, queue=16),
                                      "image": Input("camera/top/image", m.Image, queue=4)})
def _sink(node, params):  # pragma: no cover - driven by the test
    pass


@pytest.fixture()
def session():
    s = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{bus.free_tcp_port()}"]))
    yield s
    s.close()


def _raw(cls, values) -> bytes:
    """A header with these field values, as a raw Zenoh client would forge it."""
    return msgpack.packb([cls.TYPE, cls.VERSION, values], default=codec._default, use_bin_type=True)


def test_wrong_typed_commands_are_counted_and_never_delivered(session, caplog):
    node = ZenohNode(_sink, "sink", session, namespace="t")
    key = bus.key("t", "cmd/base_velocity")
    try:
        with caplog.at_level("WARNING", logger="vmrt.node.sink"):
            for vx in ("abc", [1.0], {"a": 1}, None):
                session.put(key, b"", attachment=_raw(m.VelocityCommand, [0.0, 0, vx, 0.0, 0.0]))
            session.put(key, b"", attachment=_raw(m.VelocityCommand, ["1.0", 0, 0.1, 0.0, 0.0]))  # a string stamp
            h, p = codec.encode(m.VelocityCommand(vx=0.1, seq=9))
            session.put(key, p, attachment=h)
            assert _wait(lambda: node.decode_errors.get(key, 0) == 5 and node.received.get("cmd/base_velocity") == 6)
            events = node.poll()
        assert [(e.name, e.value.seq, e.value.vx) for e in events] == [("cmd", 9, 0.1)]
        assert node.status().decode_errors == {key: 5}
        warnings = [r.getMessage() for r in caplog.records]
        assert len(warnings) == 1 and "VelocityCommand.vx: expected a number, got str 'abc'" in warnings[0]
    finally:
        node.close()


def test_pixels_that_do_not_fit_their_header_are_refused_before_they_are_copied(session):
    node = ZenohNode(_sink, "sink", session, namespace="t")
    key = bus.key("t", "camera/top/image")
    try:
        img = m.Image.from_array(np.zeros((4, 5, 3), np.uint8))
        h, p = codec.encode(img)
        session.put(key, p[:-3], attachment=h)  # 3 bytes short
        session.put(key, p, attachment=codec.encode(m.Image(width=5, height=4, step=15, encoding="yuv9"))[0])
        session.put(key, p, attachment=h)
        assert _wait(lambda: node.received.get("camera/top/image", 0) == 3)
        events = node.poll()
        assert len(events) == 1 and events[0].value.array().shape == (4, 5, 3)
        assert node.decode_errors == {key: 2}
    finally:
        node.close()


def test_a_forged_clock_is_counted_not_a_traceback(session, capfd):
    """A clock message with a string (or NaN) stamp on a node running on simulated time:
    refused at decode, counted once per key, the time does not move, nothing on stderr."""
    node = ZenohNode(_sink, "sink", session, namespace="t", sim_time=True)
    key = bus.key("t", "clock")
    try:
        h, p = codec.encode(m.Clock(stamp=2.0))
        session.put(key, p, attachment=h)
        assert _wait(lambda: node.now() == 2.0)
        for stamp in ("3.0", float("nan"), 1e12, [4.0]):
            session.put(key, b"", attachment=_raw(m.Clock, [stamp, 1, 1.0]))
        assert _wait(lambda: node.decode_errors.get(key, 0) == 4)
        h, p = codec.encode(m.Clock(stamp=2.5, seq=2))
        session.put(key, p, attachment=h)
        assert _wait(lambda: node.now() == 2.5)
        assert "Traceback" not in capfd.readouterr().err
    finally:
        node.close()


def test_a_forged_service_request_is_answered_with_an_error(session):
    """A request whose fields do not fit is refused at decode: an error reply, not a call."""
    from vmrt.plugin import Service

    @plugin(name="test_reset", services={"reset": Service("sim/reset", m.ResetRequest, m.Reply)})
    def _server(node, params):  # pragma: no cover - driven by the test
        pass

    node = ZenohNode(_server, "srv", session, namespace="t")
    full = bus.key("t", "sim/reset")
    try:
        header = _raw(m.ResetRequest, [0.0, 0, "x", 0.0, 0.0])
        replies = list(session.get(full, attachment=header, timeout=2.0))
        assert len(replies) == 1 and replies[0].ok is None
        assert "ResetRequest.x: expected a number, got str 'x'" in replies[0].err.payload.to_string()
        assert node.poll() == [] and node.decode_errors == {full: 1}
        h, p = codec.encode(m.ResetRequest(x=1.0))
        pending = session.get(full, payload=p, attachment=h, timeout=5.0)  # a good one reaches the plugin
        assert _wait(lambda: node.received.get("sim/reset", 0) == 1)
        (ev,) = node.poll()
        assert ev.kind == "request" and ev.value.x == 1.0
        ev.reply(m.Reply(ok=True))
        assert [bus.decode_sample(r.ok).ok for r in pending] == [True]
    finally:
        node.close()
