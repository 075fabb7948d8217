"""The node event loop and the session clock, through MockNode (no Zenoh)."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt import messages as m
from vmrt.clock import Clock
from vmrt.errors import VmrtError
from vmrt.plugin import Input, Output, plugin
from vmrt.testing import MockNode
from vmrt_plugins import examples


def test_relay_with_mock_node():
    node = MockNode(examples.relay, name="r1")
    for i in range(5):
        node.feed("in", m.Event(kind="tick", data={"n": i}))
    node.run_until_idle()
    sent = node.sent["out"]
    assert [e.data["n"] for e in sent] == list(range(5))
    assert [e.seq for e in sent] == list(range(5))  # sequence numbers set by the runtime
    assert all(e.text == "r1" for e in sent)


def test_ticker_runs_on_simulated_time():
    node = MockNode(examples.ticker, params={"rate_hz": 10})
    node.start()
    for _ in range(10):
        node.advance(0.05)  # 0.5 s of simulated time -> 5 ticks at 10 Hz
    node.join()
    assert len(node.sent["out"]) == 5
    assert node.sent["out"][-1].stamp == pytest.approx(0.5)


def test_counter_service():
    node = MockNode(examples.counter)
    for _ in range(3):
        node.feed("in", m.Event())
    node.request("count", m.Reply())
    node.run_until_idle()
    assert node.replies[0].data["count"] == 3


def test_latest_only_queue_drops_oldest():
    @plugin(name="slow", inputs={"x": Input("x", m.Event, queue=1)}, outputs={"y": Output("y", m.Event)})
    def slow(node, params):
        for ev in node.events():
            node.send("y", m.Event(data=ev.value.data))

    node = MockNode(slow)
    for i in range(10):
        node.feed("x", m.Event(data={"i": i}))
    node.run_until_idle()
    assert [e.data["i"] for e in node.sent["y"]] == [9]
    assert node.dropped["x"] == 9
    assert node.status().dropped == {"x": 9}  # reported in the node's status (the table's "dropped")


def test_send_checks_port_and_type():
    node = MockNode(examples.relay)
    with pytest.raises(VmrtError, match="no output 'nope'"):
        node.send("nope", m.Event())
    with pytest.raises(VmrtError, match="carries vmrt.Event"):
        node.send("out", m.Path())


def test_remap_checks_ports():
    with pytest.raises(VmrtError, match="unknown port"):
        MockNode(examples.relay, remap={"bogus": "x"})
    node = MockNode(examples.relay, remap={"in": "other/ticks"})
    assert node.keys["in"] == "other/ticks"


def test_clock_timers_and_reset():
    c = Clock(sim_time=True)
    assert c.due_timers() == [] and not c.started
    c.advance(0.0)
    c.add_timer(0.1, "a")
    c.advance(0.05)
    assert c.due_timers() == []
    c.advance(0.1)
    assert c.due_timers() == ["a"]
    c.advance(1.0)  # a stall: fires once, not ten times
    assert c.due_timers() == ["a"]
    c.advance(0.0)  # the simulation was reset: timers re-based, not stalled for 1 s
    c.advance(0.1)
    assert c.due_timers() == ["a"]


def test_an_input_that_does_not_wake_the_loop_is_read_with_latest():
    """wake=False: no event per message; node.latest() gives the newest, the same one again
    until a newer arrives; the ones overtaken count as dropped."""
    from vmrt.plugin import Input, Output, plugin
    from vmrt.testing import MockNode

    seen = []

    @plugin(name="latest_reader", inputs={"js": Input("joint_states", m.JointState, queue=1, wake=False),
                                          "tick": Input("example/ticks", m.Event)},
            outputs={"out": Output("example/out", m.Event)})
    def reader(node, params):
        for ev in node.events():
            seen.append(ev.name)
            js = node.latest("js")
            node.send("out", m.Event(kind="read", data={"seq": -1 if js is None else js.seq}))

    node = MockNode(reader)
    node.start()
    node.feed("tick", m.Event(kind="t"))
    for i in range(3):
        node.feed("js", m.JointState(names=["a"], position=np.array([float(i)]), seq=i))
    node.feed("tick", m.Event(kind="t"))
    node.feed("tick", m.Event(kind="t"))
    node.run_until_idle()
    assert seen == ["tick", "tick", "tick"]  # the joint states woke nothing
    assert [e.data["seq"] for e in node.sent["out"]][1:] == [2, 2]
    assert node.dropped["joint_states"] == 2 and node.received["joint_states"] == 3


def test_reject_counts_per_reason_logs_once_and_reaches_the_status(caplog):
    """What a plugin refuses or corrects for its meaning is visible: counted per reason in
    the node's status (``rejected``), logged once per reason."""

    @plugin(name="picky", inputs={"cmd": Input("cmd", m.VelocityCommand)})
    def picky(node, params):
        for ev in node.events():
            if not np.isfinite(ev.value.vx):
                node.reject("cmd: non-finite, refused", f"vx={ev.value.vx}")

    node = MockNode(picky)
    node.start()
    with caplog.at_level("WARNING", logger="vmrt.node.picky"):
        for vx in (float("nan"), 0.1, float("inf"), float("nan")):
            node.feed("cmd", m.VelocityCommand(vx=vx))
            node.advance(0.0)
        node.run_until_idle()
    assert node.rejected == {"cmd: non-finite, refused": 3}
    assert node.status().rejected == {"cmd: non-finite, refused": 3}
    assert [r.getMessage() for r in caplog.records] == [
        "cmd: non-finite, refused: vx=nan (counted in the node status, logged once)"]
