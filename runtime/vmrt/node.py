"""The node: what a plugin's ``run(node, params)`` talks to.

A node is a plain loop over events (as in dora-rs): ``for ev in node.events(): ...``,
where ``ev.kind`` is ``"input"`` (a decoded message on input ``ev.name``), ``"timer"``
(a timer set with :meth:`Node.every` fired) or ``"request"`` (a service query; answer it
with ``ev.reply(msg)``). The loop ends when the node is asked to stop.

:class:`Node` holds everything that does not depend on the transport: the event queue,
per-input drop-oldest queues, timers on the session clock, sequence numbers, counters.
:class:`ZenohNode` binds it to a Zenoh session; :class:`vmrt.testing.MockNode` binds it
to scripted inputs for unit tests.
"""

from __future__ import annotations

import collections
import logging
import os
import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from vmrt import bus, codec
from vmrt.clock import Clock
from vmrt.errors import DecodeError, VmrtError
from vmrt.messages import Clock as ClockMsg
from vmrt.messages import Message, NodeStatus
from vmrt.plugin import PluginSpec

CLOCK_KEY = "clock"


@dataclass(slots=True)
class NodeEvent:
    kind: str  # input | timer | request
    name: str  # the port or timer name
    value: Message | None = None
    _reply: Callable[[Message], None] | None = None

    def reply(self, msg: Message) -> None:
        if self._reply is None:
            raise VmrtError(f"event {self.kind}:{self.name} cannot be replied to")
        self._reply(msg)
        self._reply = None


_STOP = object()


class Node:
    """Transport-independent node state; subclasses implement ``_publish`` and ``query``."""

    def __init__(self, spec: PluginSpec, name: str, *, namespace: str = "nao", sim_time: bool = False,
                 remap: dict[str, str] | None = None) -> None:
        self.spec = spec
        self.name = name
        self.namespace = namespace
        self.clock = Clock(sim_time)
        self.log = logging.getLogger(f"vmrt.node.{name}")
        remap = dict(remap or {})
        unknown = set(remap) - set(spec.ports())
        if unknown:
            raise VmrtError(f"node {name}: remap names unknown port(s) {sorted(unknown)} "
                            f"(ports of {spec.name}: {', '.join(spec.ports()) or 'none'})")
        #: port name -> key suffix after remapping
        self.keys = {p: remap.get(p, port.key) for p, port in spec.ports().items()}
        self._tokens: queue.SimpleQueue = queue.SimpleQueue()
        self._pending = {n: collections.deque(maxlen=max(1, i.queue)) for n, i in spec.inputs.items()}
        self._taken = dict.fromkeys(spec.inputs, 0)  # per input: messages the loop took
        self._latest: dict[str, Message] = {}  # wake=False inputs: the newest message read
        self._lock = threading.Lock()
        #: output port -> (message type, key suffix)
        self._outputs = {p: (o.type, self.keys[p]) for p, o in spec.outputs.items()}
        self.published: dict[str, int] = collections.defaultdict(int)
        self.received: dict[str, int] = collections.defaultdict(int)
        self._deliverers = {p: self._deliverer(p) for p in spec.inputs}
        self.decode_errors: dict[str, int] = collections.defaultdict(int)
        #: "key: why" -> messages the plugin refused or corrected for their meaning (see reject)
        self.rejected: dict[str, int] = {}
        self._stopping = threading.Event()
        self._waiting = False  # True while the loop blocks on an empty queue (MockNode syncs on it)

    # -- time ---------------------------------------------------------------------------
    def now(self) -> float:
        """Session-clock time in seconds (simulated when a simulator runs)."""
        return self.clock.now()

    def every(self, period: float, name: str = "tick") -> None:
        """Fire a ``timer`` event named ``name`` every ``period`` seconds of session time."""
        with self._lock:
            self.clock.add_timer(period, name)
        self._tokens.put(("wake", None))

    # -- stopping -----------------------------------------------------------------------
    @property
    def stopping(self) -> bool:
        return self._stopping.is_set()

    def stop(self) -> None:
        """Ask the event loop to end (called on SIGTERM, or by the plugin itself)."""
        self._stopping.set()
        self._tokens.put(_STOP)

    # -- receiving ----------------------------------------------------------------------
    def _deliver_input(self, port: str, item: Any) -> None:
        """Called from transport threads with a message, or with an arrival of the transport
        (see ZenohNode: the sample and its header, decoded or not yet), which the loop's
        thread finishes with :meth:`_decode` when it takes it: a sample dropped for a newer
        one (a full ``queue``) is never copied."""
        self._deliverers[port](item)

    def _deliverer(self, port: str) -> Callable[[Any], None]:
        """``deliver(item)`` for input ``port``, its lookups done once (it runs per sample).

        No lock: a deque's append (which drops the oldest when full) and popleft are atomic.
        ``received`` is counted on delivery (after the wake-up token: the loop is waking up
        meanwhile), ``_taken`` by the loop; :attr:`dropped` is computed from them."""
        append, put, token = self._pending[port].append, self._tokens.put, ("input", port)
        received, key = self.received, self.keys[port]

        def deliver(item: Any) -> None:
            append(item)
            put(token)
            received[key] += 1

        def keep(item: Any) -> None:  # a wake=False input: held for node.latest(), no event
            append(item)
            received[key] += 1

        return deliver if self.spec.inputs[port].wake else keep

    def latest(self, port: str) -> Message | None:
        """The newest message of input ``port`` (declared ``wake=False``), or None if none came;
        the same message again until a newer one arrives (older ones count as dropped)."""
        dq = self._pending[port]
        item = None
        while dq:
            try:
                item = dq.popleft()
            except IndexError:
                break
        if item is not None:
            self._taken[port] += 1
            msg = item if isinstance(item, Message) else self._decode(port, item)
            if msg is not None:
                self._latest[port] = msg
        return self._latest.get(port)

    @property
    def dropped(self) -> collections.Counter:
        """Input key -> messages dropped for newer ones (a full ``queue``): received, minus
        taken by the loop, minus still waiting (over the inputs on that key)."""
        received = dict(self.received)  # first: a delivery after it is not taken for a drop
        out: collections.Counter = collections.Counter()
        for port, dq in self._pending.items():
            out[self.keys[port]] -= self._taken[port] + len(dq)
        for k in list(out):
            out[k] += received.get(k, 0)
            if out[k] <= 0:  # nothing dropped (or a delivery in progress)
                del out[k]
        return out

    def _deliver_clock(self, t: float) -> None:
        with self._lock:
            self.clock.advance(t)
        self._tokens.put(("wake", None))

    def _deliver_request(self, port: str, msg: Message, reply: Callable[[Message], None]) -> None:
        self.received[self.keys[port]] += 1
        self._tokens.put(("request", NodeEvent("request", port, msg, reply)))

    def _decode_failed(self, key: str, err: Exception) -> None:
        n = self.decode_errors[key]
        self.decode_errors[key] = n + 1
        if n == 0:  # once per key expression; the count is in the node status
            self.log.warning("dropping undecodable message on %s: %s", key, err)

    def reject(self, what: str, detail: str = "") -> None:
        """Count a message that decoded but that the plugin refuses, or corrects, for what it
        means: a NaN velocity, a target outside the joint limits, a pose outside the world.
        ``what`` names the input and the reason (``"cmd/base_velocity: non-finite"``): counted
        per ``what`` in the node's status (``rejected``) and logged once per ``what``, with
        ``detail`` (the first message's values)."""
        n = self.rejected.get(what, 0)
        self.rejected[what] = n + 1
        if n == 0:
            self.log.warning("%s%s (counted in the node status, logged once)", what, f": {detail}" if detail else "")

    def _next(self, block: bool) -> NodeEvent | None | object:
        """One event, None when there is none (non-blocking) or _STOP."""
        while True:
            with self._lock:
                fired = self.clock.due_timers()
                timeout = self.clock.wall_timeout()
            if fired:
                for name in fired[1:]:
                    self._tokens.put(("timer", name))
                return NodeEvent("timer", fired[0])
            try:
                if not block:
                    tok = self._tokens.get_nowait()
                else:
                    self._waiting = True
                    tok = self._tokens.get(timeout=timeout) if timeout is not None else self._tokens.get()
                    self._waiting = False
            except queue.Empty:
                if not block:
                    return None
                continue
            if tok is _STOP:
                return _STOP
            kind, arg = tok
            if kind == "input":
                try:
                    msg = self._pending[arg].popleft()
                except IndexError:
                    continue  # that message was dropped for a newer one
                self._taken[arg] += 1
                if not isinstance(msg, Message):  # an arrival: finish it on this thread
                    msg = self._decode(arg, msg)
                    if msg is None:  # counted, logged once
                        continue
                return NodeEvent("input", arg, msg)
            if kind == "request":
                return arg
            if kind == "timer":
                return NodeEvent("timer", arg)
            # "wake": re-check timers

    def events(self) -> Iterator[NodeEvent]:
        """The node's events in arrival order, until the node is asked to stop."""
        while not self.stopping:
            ev = self._next(block=True)
            if ev is _STOP:
                return
            yield ev  # type: ignore[misc]

    def poll(self) -> list[NodeEvent]:
        """All events pending now, without waiting (for loops that pace themselves)."""
        out: list[NodeEvent] = []
        while True:
            ev = self._next(block=False)
            if ev is None:
                return out
            if ev is _STOP:
                self._tokens.put(_STOP)  # keep it for events()
                return out
            out.append(ev)  # type: ignore[arg-type]

    # -- sending ------------------------------------------------------------------------
    def send(self, output: str, msg: Message) -> Message:
        """Publish ``msg`` on output ``output``; fills ``seq`` and, if unset, ``stamp``."""
        try:
            cls, k = self._outputs[output]
        except KeyError:
            raise VmrtError(f"node {self.name}: {self.spec.name} has no output {output!r} "
                            f"(outputs: {', '.join(self.spec.outputs) or 'none'})") from None
        if not isinstance(msg, cls):
            raise VmrtError(f"node {self.name}: output {output!r} carries {cls.TYPE}, "
                            f"got {type(msg).__name__}")
        seq = self.published[k]  # seq counts this output's messages from 0
        self.published[k] = seq + 1
        msg.seq = seq
        if not msg.stamp:
            msg.stamp = self.now()
        self._publish(k, msg)
        return msg

    def publish_clock(self, t: float, realtime_factor: float = 1.0) -> None:
        """Publish the simulated time (the simulator's job); this node's clock follows it."""
        seq = self.published[CLOCK_KEY]
        self.published[CLOCK_KEY] = seq + 1
        self._publish(CLOCK_KEY, ClockMsg(stamp=t, seq=seq, realtime_factor=realtime_factor))
        if self.clock.sim_time:
            self._deliver_clock(t)

    def status(self, state: str = "running") -> NodeStatus:
        return NodeStatus(node=self.name, plugin=self.spec.name, pid=os.getpid(), state=state,
                          published=dict(self.published), received=dict(self.received),
                          decode_errors=dict(self.decode_errors), dropped=dict(self.dropped),
                          rejected=dict(self.rejected), stamp=self.now())

    # -- transport hooks ----------------------------------------------------------------
    def _decode(self, port: str, item: Any) -> Message | None:
        """The message of an arrival that the transport delivered to input ``port``, or None
        if it is not one of the port's type (counted and logged once per key)."""
        raise NotImplementedError

    def _publish(self, key_suffix: str, msg: Message) -> None:
        raise NotImplementedError

    def query(self, key_suffix: str, request: Message, timeout: float = 5.0) -> Message:
        """Call the service at ``key_suffix`` and return its (first) reply."""
        raise NotImplementedError

    # -- raw access: samples as bytes, not decoded (the recorder, replay, the live view) ----
    def subscribe_raw(self, pattern: str, callback: Callable[[bus.RawSample], None]) -> Any:
        """Call ``callback(RawSample)`` for every sample on ``pattern`` (a key pattern relative
        to the namespace, or a full ``vmrt/...`` key), on the transport's thread. The
        subscription ends with the node; the returned handle may ``undeclare()`` it sooner."""
        raise NotImplementedError

    def publish_raw(self, key_suffix: str, header: bytes, payload: bytes) -> None:
        """Publish a header and payload as they are (no encoding, no seq or stamp filled in)."""
        raise NotImplementedError

    def declare_raw(self, key_suffixes: Iterable[str], *, block: bool = False) -> None:
        """Declare the publishers of :meth:`publish_raw` for these keys now, before their first
        message (so that it is not lost to discovery); ``block``: on congestion, wait rather
        than drop (a replay, whose every message counts). Undeclared with the node."""
        raise NotImplementedError

    def node_alive(self, name: str, timeout: float = 1.0) -> bool:
        """True if the node ``name`` of this session has joined the bus."""
        raise NotImplementedError

    def service_available(self, key_suffix: str, timeout: float = 1.0) -> bool:
        """True if some node of this session serves ``key_suffix``."""
        raise NotImplementedError


class ZenohNode(Node):
    """A node on a Zenoh session: subscribers, publishers, queryables, liveliness, status."""

    def __init__(self, spec: PluginSpec, name: str, session, *, namespace: str = "nao", sim_time: bool = False,
                 remap: dict[str, str] | None = None, status_period: float = 1.0) -> None:
        super().__init__(spec, name, namespace=namespace, sim_time=sim_time, remap=remap)
        self.session = session
        self._publishers: dict[str, Any] = {}
        self._handles: list[Any] = []
        self._input_keys = {p: bus.key(namespace, self.keys[p]) for p in spec.inputs}
        self._readers: dict[str, Callable[[bytes, object], Message]] = {}
        for port_name in spec.inputs:
            self._subscribe(port_name)
        if sim_time and CLOCK_KEY not in (self.keys[p] for p in spec.inputs):
            self._handles.append(session.declare_subscriber(bus.key(namespace, CLOCK_KEY), self._on_clock))
        for port_name, svc in spec.services.items():
            self._serve(port_name, svc)
        for port_name, out in spec.outputs.items():
            k = self.keys[port_name]
            if out.latched:  # the last message is kept for subscribers that join later
                import zenoh.ext

                self._publishers[k] = zenoh.ext.declare_advanced_publisher(
                    session, bus.key(namespace, k), cache=zenoh.ext.CacheConfig(max_samples=1),
                    publisher_detection=True)
            else:
                self._publishers[k] = session.declare_publisher(bus.key(namespace, k))
        self._raw_publisher = bus.RawPublisher(session, namespace)
        self._status_key = bus.key(namespace, f"{bus.STATUS}/{name}")
        self._token = session.liveliness().declare_token(bus.key(namespace, f"{bus.LIVELINESS}/{name}"))
        self._status_period = status_period
        self._status_thread = threading.Thread(target=self._status_loop, name="vmrt-status", daemon=True)
        self._status_thread.start()

    def _subscribe(self, port_name: str) -> None:
        full = self._input_keys[port_name]
        cls = self.spec.inputs[port_name].type
        self._readers[port_name] = codec.reader(cls)
        prefix = codec.header_prefix(cls)
        deliver, resolve = self._deliverers[port_name], self._resolve
        # the clock must advance on arrival (timers), so it is decoded before it is delivered
        is_clock = self.keys[port_name] == CLOCK_KEY and self.clock.sim_time
        early = prefix is not None and not is_clock
        has_blob = bool(cls.BLOB)

        def on_sample(sample) -> None:
            att = sample.attachment
            # an arrival: [sample, header bytes, then the decoded header (see _resolve)]
            arrival = [sample, b"" if att is None else att.to_bytes()]
            if early and arrival[1].startswith(prefix) and (has_blob or not len(sample.payload)):
                # this input's type and version: queue it now (the node's thread starts
                # waking up), and decode the header meanwhile, here on Zenoh's thread
                deliver(arrival)
                resolve(port_name, arrival)
            elif is_clock:
                if (msg := self._decode(port_name, arrival)) is not None:
                    self._deliver_clock(msg.stamp)
                    deliver(msg)
            elif isinstance(msg := resolve(port_name, arrival), Message):  # a subtype, say: decoded first
                if self._payload_fits(msg, sample):
                    deliver(arrival)
            # anything else was counted and logged, and never queued: a sample of another type
            # or version, garbage, or a payload where the type has none cannot push a good
            # message out of a latest-only queue (a header with the right type and version
            # that then does not decode, a corrupt one, is queued first, and counted once)

        if self.spec.inputs[port_name].latched:  # also the last message published before we joined
            import zenoh.ext

            self._handles.append(zenoh.ext.declare_advanced_subscriber(
                self.session, full, on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)))
        else:
            self._handles.append(self.session.declare_subscriber(full, on_sample))

    def _resolve(self, port: str, arrival: list) -> Message | DecodeError:
        """An arrival's header decoded, by whichever thread gets to it first (Zenoh's, or the
        node's when it takes the sample sooner): each appends its result (list.append is
        atomic), the first one appended is the result, and only its thread counts an error."""
        if len(arrival) == 2:
            sample, header = arrival[0], arrival[1]  # (not unpacked: the other thread may append)
            read = self._readers[port]
            try:
                mine = read(header, self._input_keys[port])
            except DecodeError:
                mine = None
            if mine is None:  # again, outside the except: to name the sample's own key
                try:
                    mine = read(header, sample.key_expr)
                except DecodeError as e:
                    mine = e.with_traceback(None)  # no frame kept alive (it holds the sample)
            arrival.append(mine)
            if arrival[2] is mine and isinstance(mine, DecodeError):
                self._decode_failed(str(sample.key_expr), mine)
        return arrival[2]

    def _decode(self, port: str, arrival: list) -> Message | None:
        """The message of an arrival, its blob copied out of Zenoh's buffer (on the node's
        thread, for a message the loop takes), or None (counted and logged once per key)."""
        msg = self._resolve(port, arrival)
        if isinstance(msg, DecodeError) or not self._payload_fits(msg, arrival[0]):
            return None
        if msg.BLOB:
            setattr(msg, msg.BLOB, arrival[0].payload.to_bytes())  # the one copy of the blob
        return msg

    def _payload_fits(self, msg: Message, sample: Any) -> bool:
        """The payload is the one the header describes (codec.check_blob: an image's pixels,
        by their size, before they are copied), or empty for a type without a blob
        (codec.attach_payload's rule, which copies nothing for such a type); else counted
        and logged."""
        try:
            if msg.BLOB:
                codec.check_blob(msg, len(sample.payload), where=sample.key_expr)
            else:
                codec.attach_payload(msg, sample.payload, where=sample.key_expr)
        except DecodeError as e:
            self._decode_failed(str(sample.key_expr), e)
            return False
        return True

    def _on_clock(self, sample) -> None:
        # decoded like any input (a stamp that is not a finite number is a DecodeError): a
        # forged clock is counted and logged once, never a traceback in Zenoh's thread
        try:
            msg = bus.decode_sample(sample)
            if not isinstance(msg, ClockMsg):
                raise DecodeError(f"{sample.key_expr}: expected {ClockMsg.TYPE}, got {msg.TYPE}")
        except DecodeError as e:
            self._decode_failed(str(sample.key_expr), e)
            return
        self._deliver_clock(msg.stamp)

    def _serve(self, port_name: str, svc) -> None:
        full = bus.key(self.namespace, self.keys[port_name])

        def on_query(query) -> None:
            try:
                req = bus.decode_sample(query, where=full)
                if not isinstance(req, svc.request):
                    raise DecodeError(f"{full}: expected {svc.request.TYPE}, got {req.TYPE}")
            except DecodeError as e:
                self._decode_failed(full, e)
                query.reply_err(str(e))
                query.drop()
                return

            def reply(msg: Message) -> None:
                if not msg.stamp:
                    msg.stamp = self.now()
                header, payload = codec.encode(msg)
                try:
                    query.reply(full, payload, attachment=header)
                finally:
                    query.drop()

            self._deliver_request(port_name, req, reply)

        self._handles.append(self.session.declare_queryable(full, on_query))
        self._handles.append(self.session.liveliness().declare_token(
            bus.key(self.namespace, f"{bus.SERVICES}/{self.keys[port_name]}")))

    def _publish(self, key_suffix: str, msg: Message) -> None:
        header, payload = codec.encode(msg)
        pub = self._publishers.get(key_suffix)
        if pub is not None:
            pub.put(payload, attachment=header)
        else:
            self.session.put(bus.key(self.namespace, key_suffix), payload, attachment=header)

    def query(self, key_suffix: str, request: Message, timeout: float = 5.0) -> Message:
        full = bus.key(self.namespace, key_suffix)
        return call_service(self.session, full, request, timeout)

    def subscribe_raw(self, pattern: str, callback: Callable[[bus.RawSample], None]) -> Any:
        handle = bus.subscribe_raw(self.session, self.namespace, pattern, callback)
        self._handles.append(handle)
        return handle

    def publish_raw(self, key_suffix: str, header: bytes, payload: bytes) -> None:
        self._raw_publisher.put(key_suffix, header, payload)

    def declare_raw(self, key_suffixes: Iterable[str], *, block: bool = False) -> None:
        for k in key_suffixes:
            self._raw_publisher.declare(k, block=block)

    def node_alive(self, name: str, timeout: float = 1.0) -> bool:
        return bus.node_alive(self.session, self.namespace, name, timeout)

    def service_available(self, key_suffix: str, timeout: float = 1.0) -> bool:
        return bus.service_available(self.session, self.namespace, key_suffix, timeout)

    def _status_loop(self) -> None:
        while not self._stopping.wait(self._status_period):
            try:
                st = self.status()
                header, payload = codec.encode(st)
                self.session.put(self._status_key, payload, attachment=header)
            except Exception:  # the session is closing
                return

    def close(self) -> None:
        self._stopping.set()
        self._raw_publisher.close()
        for h in self._handles:
            try:
                h.undeclare()
            except Exception:
                pass
        try:
            self._token.undeclare()
        except Exception:
            pass


def call_service(session, full_key: str, request: Message, timeout: float = 5.0) -> Message:
    """Query a vmrt service and decode its first reply; no reply is a VmrtError."""
    header, payload = codec.encode(request)
    replies = session.get(full_key, payload=payload, attachment=header, timeout=timeout)
    errors = []
    for r in replies:
        if r.ok is not None:
            return bus.decode_sample(r.ok)
        errors.append(r.err.payload.to_string())
    if errors:
        raise VmrtError(f"service {full_key}: {errors[0]}")
    raise VmrtError(f"service {full_key}: no reply within {timeout:g} s (is the node serving it running?)")
