"""``vmrt goto TARGET``: send a navigation goal to a running session and follow it."""

from __future__ import annotations

import queue
import time

import typer

from vmrt.cli.common import ConnectOpt, NamespaceOpt, out, tool_session
from vmrt.errors import VmrtError


def goto(
    target: str = typer.Argument(..., help="Key-image id, named place (<branch>:start|end) or <branch>:<index>."),
    timeout: float | None = typer.Option(None, "--timeout", "-t", help="Give up after this many wall seconds."),
    namespace: str = NamespaceOpt,
    connect: list[str] | None = ConnectOpt,
) -> None:
    """Send a goal to the session's mission and print its progress until the outcome
    (exit 0 arrived, 1 failed)."""
    from vmrt import bus
    from vmrt import messages as m
    from vmrt.node import call_service

    session = tool_session(namespace, connect)
    states: queue.SimpleQueue = queue.SimpleQueue()
    sub = bus.subscribe_raw(session, namespace, "mission/state", states.put)
    try:
        _wait_for_mission(session, namespace)
        reply = call_service(session, bus.key(namespace, "mission/goto"), m.GotoRequest(target=target), timeout=10.0)
        goal = int(reply.data.get("goal_id", 0)) if isinstance(reply, m.Reply) else 0
        if not isinstance(reply, m.Reply) or not reply.ok:
            out.print(f"[vmrt] goal refused: {getattr(reply, 'text', reply)}", markup=False)
            raise typer.Exit(1)
        out.print(f"[vmrt] {reply.text}", markup=False)
        code = _follow(states, goal, timeout)
    finally:
        sub.undeclare()
        session.close()
    raise typer.Exit(code)


def _wait_for_mission(session, namespace: str, timeout: float = 30.0) -> None:
    """Until the session's mission serves goals (a session just started is still joining)."""
    from vmrt import bus

    t_end = time.monotonic() + timeout
    while not bus.service_available(session, namespace, "mission/goto", timeout=1.0):
        if time.monotonic() > t_end:
            raise VmrtError(f"no mission in session {namespace!r}: nothing serves mission/goto after {timeout:g} s "
                            "(is a node with the mission plugin in its config?)")
        time.sleep(0.2)


def _follow(states: queue.SimpleQueue, goal: int, timeout: float | None) -> int:
    """Print each change of the goal's state; the exit status once it has an outcome."""
    from vmrt import codec
    from vmrt.errors import DecodeError
    from vmrt.messages import MissionState

    t_end = None if timeout is None else time.monotonic() + timeout
    last = None
    while t_end is None or time.monotonic() < t_end:
        try:
            raw = states.get(timeout=0.2)
        except queue.Empty:
            continue
        try:
            st = codec.decode(raw.header, raw.payload)
        except DecodeError:
            continue
        if not isinstance(st, MissionState) or st.goal_id != goal:
            continue
        line = f"{st.stage}"
        if st.path:
            line += (f": key image {st.key_image} ({st.path_index + 1} of {len(st.path)}), "
                     f"{st.distance_left_images} left, cost {st.distance_left_cost:.3f}")
        if st.recoveries:
            line += f", {st.recoveries} recoveries"
        if line != last:
            out.print(f"[vmrt] goal {goal}: {line}", markup=False)
            last = line
        if st.outcome:
            out.print(f"[vmrt] goal {goal}: {st.outcome}" + (f" ({st.text})" if st.text else ""), markup=False)
            return 0 if st.outcome == "arrived" else 1
    raise VmrtError(f"goal {goal}: no outcome within {timeout:g} s (the mission goes on; `vmrt echo mission/state`)")
