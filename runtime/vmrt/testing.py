"""Test doubles: run a plugin's logic with scripted inputs and no Zenoh.

```python
from vmrt.testing import MockNode
node = MockNode(my_plugin_spec, params={"gain": 2.0})
node.feed("cmd", m.VelocityCommand(vx=0.1))
node.run_until_idle()            # runs the plugin until no event is left, then stops it
assert node.sent["out"][0].vx == 0.2
```
Time is simulated: :meth:`MockNode.advance` moves the session clock and fires timers.
Raw samples (the recorder's, the live view's inputs) are fed with :meth:`MockNode.feed_raw`;
raw publications land in :attr:`MockNode.raw_sent`.
:class:`FakeSample` stands in for a Zenoh sample where a receiving path is tested alone.
:func:`wait_until` and :func:`process_gone` are what a test of real processes polls with;
:func:`session_trouble` picks the lines of a session's output that say it went wrong.
"""

from __future__ import annotations

import collections
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vmrt import bus
from vmrt.errors import VmrtError
from vmrt.messages import Message
from vmrt.node import Node
from vmrt.plugin import PluginSpec


class MockNode(Node):
    """A node whose inputs come from :meth:`feed` and whose outputs land in :attr:`sent`."""

    def __init__(self, spec: PluginSpec, params: dict[str, Any] | None = None, *, name: str | None = None,
                 namespace: str = "nao", remap: dict[str, str] | None = None,
                 services: dict[str, Any] | None = None, alive: set[str] | None = None) -> None:
        super().__init__(spec, name or spec.name, namespace=namespace, sim_time=True, remap=remap)
        self.params = spec.params_model().model_validate(params or {})
        self.sent: dict[str, list[Message]] = collections.defaultdict(list)  # output port -> messages
        self.replies: list[Message] = []
        self._services = dict(services or {})  # key suffix -> callable(request) -> reply
        self.clock.advance(0.0)
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self._raw_subs: list[tuple[str, Any]] = []  # (full key pattern, callback)
        self.raw_sent: list[bus.RawSample] = []
        self.raw_declared: dict[str, bool] = {}  # key suffix -> block, by declare_raw
        self.alive = set(alive or ())  # node names node_alive() reports as up

    # scripted inputs ----------------------------------------------------------------------
    def feed(self, port: str, msg: Message) -> None:
        if port not in self.spec.inputs:
            raise VmrtError(f"{self.spec.name} has no input {port!r} (inputs: {', '.join(self.spec.inputs)})")
        self._deliver_input(port, msg)

    def feed_raw(self, key: str, header: bytes, payload: bytes = b"") -> int:
        """Deliver a raw sample on ``key`` (suffix or full key) to the matching
        :meth:`subscribe_raw` callbacks; returns how many received it."""
        from vmrt.config import _key_matches

        full = bus.full_key(self.namespace, key)
        n = 0
        for pattern, cb in list(self._raw_subs):
            if _key_matches(pattern, full):
                cb(bus.RawSample(full, header, payload))
                n += 1
        return n

    def request(self, port: str, msg: Message) -> None:
        """Send a service request; the reply is appended to :attr:`replies`."""
        if port not in self.spec.services:
            raise VmrtError(f"{self.spec.name} serves no {port!r}")
        self._deliver_request(port, msg, self.replies.append)

    def advance(self, dt: float, timeout: float = 5.0) -> None:
        """Move the session clock forward by ``dt`` seconds; when the plugin runs, wait
        until it has handled everything that this made due."""
        self._waiting = False
        self._deliver_clock(self.now() + dt)
        if self._thread is not None:
            self._wait_idle(timeout)

    def _wait_idle(self, timeout: float) -> bool:
        """Until the plugin blocks on an empty queue again (or ``timeout`` passes)."""
        import time

        t_end = time.monotonic() + timeout
        while not (self._waiting and self._tokens.empty()):
            if time.monotonic() > t_end or (self._thread is not None and not self._thread.is_alive()):
                return False
            time.sleep(0.0005)
        return True

    # running ------------------------------------------------------------------------------
    def start(self) -> None:
        """Run the plugin in a background thread (use with :meth:`stop` / :meth:`join`)."""

        def target() -> None:
            try:
                self.spec.run(self, self.params)
            except BaseException as e:  # surfaced by join()
                self.error = e

        self._thread = threading.Thread(target=target, daemon=True)
        self._thread.start()
        self._wait_idle(2.0)  # the plugin has reached its event loop

    def join(self, timeout: float = 10.0) -> None:
        self.stop()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise VmrtError(f"plugin {self.spec.name} did not stop within {timeout} s")
        if self.error is not None:
            raise self.error

    def run_until_idle(self, settle: float = 0.05, timeout: float = 10.0) -> None:
        """Start, wait until every queued event was taken, then stop and join."""
        import time

        if self._thread is None:
            self.start()
        self._wait_idle(timeout)
        time.sleep(settle)
        self.join(timeout)

    # transport ----------------------------------------------------------------------------
    def _publish(self, key_suffix: str, msg: Message) -> None:
        for port, k in self.keys.items():
            if k == key_suffix and port in self.spec.outputs:
                self.sent[port].append(msg)
                return
        self.sent[key_suffix].append(msg)  # clock and other non-port publications

    def query(self, key_suffix: str, request: Message, timeout: float = 5.0) -> Message:
        try:
            return self._services[key_suffix](request)
        except KeyError:
            raise VmrtError(f"MockNode: no scripted service at {key_suffix!r}") from None

    def subscribe_raw(self, pattern: str, callback) -> Any:
        entry = (bus.full_key(self.namespace, pattern), callback)
        self._raw_subs.append(entry)
        subs = self._raw_subs

        class _Handle:
            def undeclare(self) -> None:
                if entry in subs:
                    subs.remove(entry)

        return _Handle()

    def publish_raw(self, key_suffix: str, header: bytes, payload: bytes) -> None:
        self.raw_sent.append(bus.RawSample(bus.full_key(self.namespace, key_suffix), header, payload))

    def declare_raw(self, key_suffixes, *, block: bool = False) -> None:
        self.raw_declared.update({k: block for k in key_suffixes})

    def node_alive(self, name: str, timeout: float = 1.0) -> bool:
        return name in self.alive

    def service_available(self, key_suffix: str, timeout: float = 1.0) -> bool:
        return key_suffix in self._services


class FakeZBytes:
    """What vmrt reads of a ``zenoh.ZBytes``: ``to_bytes()`` and ``len()``."""

    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data

    def __len__(self) -> int:
        return len(self.data)


class FakeSample:
    """What vmrt reads of a ``zenoh.Sample``: ``key_expr``, ``attachment`` (None when
    ``header`` is None) and ``payload``."""

    def __init__(self, key: str, header: bytes | None, payload: bytes = b"") -> None:
        self.key_expr = key
        self.attachment = None if header is None else FakeZBytes(header)
        self.payload = FakeZBytes(payload)


def wait_until(pred: Callable[[], Any], timeout: float, step: float = 0.05) -> bool:
    """Poll ``pred`` every ``step`` s until it holds or ``timeout`` s have passed; its answer
    at the deadline then."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def process_gone(pid: int) -> bool:
    """Whether process ``pid`` has exited (a zombie, which still answers kill(0), counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] == "Z"
    except OSError:
        return True


#: what a session that ended well never prints: a node failed, crashed, stalled or was
#: restarted, a traceback, a node SIGKILLed for ignoring SIGTERM (the launcher's lines and
#: the nodes' own)
_TROUBLE = ("failed", "crashed", "Traceback", "ignored SIGTERM", ": restarting in", ": stalled")

#: a shutdown grace for tests of real sessions: long enough that a node slowed by a loaded
#: machine is not taken for one that hangs (the launcher names slow stops either way)
TEST_GRACE_S = 15.0


def session_trouble(out: str) -> list[str]:
    """The lines of a ``vmrt up`` output that say something went wrong (see ``_TROUBLE``):
    a test asserts the list is empty and shows it when it is not."""
    return [ln for ln in out.splitlines() if any(t in ln for t in _TROUBLE)]
