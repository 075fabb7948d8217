"""The ``replay`` plugin: a recording as the source of a session (instead of the simulator).

```yaml
nodes:
  - name: replay
    plugin: replay
    params: {path: recordings/run.mcap, topics: ["camera/**", "clock"], rate: 1.0}
  - name: perception ...        # re-run on the recorded camera images
```
Publishes the recorded messages byte for byte on their keys with the recorded timing
(divided by ``rate``). It is the session's clock source: the recorded ``clock`` is
replayed, or, for a recording without one, a clock is made from the log times.
The node ends (exit 0) when the file is done, unless ``loop``.

**Latched inputs** (``latched``, e.g. ``servo/path``; ``vmrt replay --check`` names the
latched inputs of the nodes it re-runs): each message on such a key is followed by a
pause of ``latched_settle_s``, so that it reaches its subscribers before whatever the
replay sends next (see :func:`_settling`).

**Lockstep** (``lockstep``: keys that the session's nodes produce anew, as
``vmrt replay --check`` does with the keys it compares): the simulator's camera lockstep,
replayed. The recorded messages of those keys are not published. Each message on a
``lockstep_on`` key (default: the recorded images) opens a *period* at its stamp; a
message stamped ``s`` belongs to the period of the last image stamped at or before ``s``
and is published only once the nodes have produced every lockstep output that the
recording holds stamped before that period (from the first image on). So no image goes
out before the previous one was handled (no latest-only queue drops a frame), and the
joint states, poses, clock and path of a period reach the nodes between the same two
images as in the recorded session, whatever the rate (then an upper bound: the replay
runs at most that fast, and no faster than the nodes) and the machine's load.

Stamps, not the recorder's log times, order the replay: a recorder receives a large
image late (its transfer, on a busy machine, can outlast the perception that handles it),
and with it what its publisher sent next, so a recording can hold an image's features
before the image. Stamps are the session clock: the simulator stamps with the time it
publishes at, a node handling an image stamps its outputs with the image's stamp. Not
resolved: a message a node sent while the simulator waited for the vision loop (stamped
with the last tick before the next image) is handed over before that image's outputs,
even if it arrived after them when recorded. A recorded output the nodes do not reproduce
within ``lockstep_timeout_s`` (a node that no longer answers) is given up, logged once
per key, and the replay goes on.
"""

from __future__ import annotations

import bisect
import threading
import time

from pydantic import BaseModel, Field, model_validator

from vmrt.plugin import plugin


class ReplayParams(BaseModel):
    path: str = Field(..., description="the MCAP recording")
    rate: float = Field(1.0, gt=0, description="time scale (2 = twice as fast); with lockstep, at most this fast")
    loop: bool = False
    start: float = Field(0.0, ge=0, description="seconds into the recording to start at")
    topics: list[str] = Field(default_factory=lambda: ["**"], description="recorded key patterns to publish")
    exclude: list[str] = Field(default_factory=list)
    wait_for: list[str] = Field(default_factory=list, description="node names to wait for (liveliness) first")
    wait_timeout_s: float = 20.0
    delay_s: float = Field(0.5, ge=0, description="wait before the first message (subscribers connect)")
    lockstep: list[str] = Field(default_factory=list, description="recorded keys the session's nodes produce anew: "
                                "publish in step with them (not published themselves)")
    lockstep_on: list[str] | None = Field(None, description="keys whose messages open a lockstep period (default: "
                                          "the replayed keys of type vmrt.Image)")
    lockstep_timeout_s: float = Field(2.0, gt=0, description="wall s to wait for a lockstep output, then go on "
                                      "without it")
    latched: list[str] = Field(default_factory=list, description="keys the session's nodes take as latched inputs "
                               "(the servoing node's path): each message is followed by a pause of latched_settle_s")
    latched_settle_s: float = Field(0.2, ge=0, description="wall s between a latched key's message and the next one")

    @model_validator(mode="after")
    def _lockstep_once(self) -> ReplayParams:
        if self.lockstep and self.loop:
            raise ValueError("lockstep and loop exclude each other (the nodes handle a recording once)")
        return self


class OutputGate:
    """The lockstep of a replay with the nodes it feeds, in stamps (ns, the session clock).

    ``periods``: the stamps of the recorded messages that open a period (images, on the
    keys ``on``), sorted; ``recorded``: per lockstep key, the sorted stamps of its recorded
    outputs. A message stamped ``s`` waits (:meth:`wait`) until, per key, the nodes have
    produced (:meth:`produced`) as many outputs stamped in ``[first period, p)`` as the
    recording holds, ``p`` being the last period stamp at or before ``s``; at most
    ``timeout_s``, then the missing ones are given up (logged once per key). Through
    :meth:`publisher`, a message that is not an image waits at most for the outputs of the
    last image published: a node may stamp ahead of the simulator (the mission's state at
    the next image's time, recorded before the current image)."""

    def __init__(self, periods: list[int], recorded: dict[str, list[int]], timeout_s: float, log=None,
                 on: set[str] | frozenset[str] = frozenset()) -> None:
        self.periods = sorted(periods)
        self.on = set(on)
        self.recorded = {k: sorted(v) for k, v in recorded.items()}
        self.keys = set(recorded)
        self.timeout_s = timeout_s
        self.log = log
        self.fresh: dict[str, list[int]] = {k: [] for k in self.keys}  # stamps the nodes produced, sorted
        self.given_up = dict.fromkeys(self.keys, 0)  # recorded outputs no longer waited for
        self.waits = 0  # messages that had to wait for the nodes
        self._cond = threading.Condition()

    def produced(self, key: str, stamp_ns: int) -> None:
        """The nodes published a message on ``key`` stamped ``stamp_ns`` (a subscriber's callback)."""
        with self._cond:
            bisect.insort(self.fresh[key], stamp_ns)
            self._cond.notify_all()

    def behind(self, stamp_ns: int) -> dict[str, int]:
        """Key -> outputs recorded before the period of ``stamp_ns`` that the nodes have not
        produced yet (and that are not given up)."""
        i = bisect.bisect_right(self.periods, stamp_ns)
        if i == 0:
            return {}
        lo, hi = self.periods[0], self.periods[i - 1]
        out = {}
        for k in self.keys:
            rec, fresh = self.recorded[k], self.fresh[k]
            n = (bisect.bisect_left(rec, hi) - bisect.bisect_left(rec, lo) - self.given_up[k]
                 - (bisect.bisect_left(fresh, hi) - bisect.bisect_left(fresh, lo)))
            if n > 0:
                out[k] = n
        return out

    def wait(self, stamp_ns: int, stop: threading.Event) -> None:
        deadline = time.monotonic() + self.timeout_s
        with self._cond:
            if self.behind(stamp_ns):
                self.waits += 1
            while (late := self.behind(stamp_ns)) and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    for k, n in late.items():
                        if not self.given_up[k] and self.log is not None:
                            self.log.warning("replay: lockstep: %d recorded message(s) on %s stamped before t=%.3f "
                                             "not produced anew within %g s; going on without them (logged once "
                                             "per key)", n, k, stamp_ns / 1e9, self.timeout_s)
                        self.given_up[k] += n
                    return
                self._cond.wait(min(left, 0.05))

    def publisher(self, publish, stop: threading.Event):
        """``publish(suffix, header, payload)`` in lockstep: a message waits until the nodes
        have caught up with its period."""
        from vmrt import codec
        from vmrt.recording.transcode import stamp_ns

        cap = [self.periods[0] if self.periods else 0]  # the period after the last image published

        def gated(suffix: str, header: bytes, payload: bytes) -> None:
            t = stamp_ns(codec.decode_header(header, where=suffix).stamp)
            image = suffix in self.on
            self.wait(t if image else min(t, cap[0]), stop)
            if stop.is_set():
                return
            publish(suffix, header, payload)
            if image:
                i = bisect.bisect_right(self.periods, t)
                cap[0] = max(cap[0], self.periods[i] if i < len(self.periods) else t + 1)

        return gated


def replayed_keys(rec, params: ReplayParams) -> list[str]:
    """The recorded keys this node publishes: ``topics`` minus ``exclude`` and the lockstep's."""
    from vmrt.recording.reader import matches_any

    return sorted(k for k in rec.keys() if matches_any(params.topics, k)
                  and not (params.exclude and matches_any(params.exclude, k)) and k not in params.lockstep)


def provided_keys(params: ReplayParams) -> list[str]:
    """The key suffixes this node will publish (for config validation)."""
    from vmrt.recording.reader import Recording

    return sorted(set(replayed_keys(Recording(params.path), params)) | {"clock"})


@plugin(name="replay", params=ReplayParams, provides=provided_keys, clock=True)
def replay(node, params: ReplayParams):
    """Publish a recording back on its key expressions with its timing."""
    from vmrt.recording.reader import Recording
    from vmrt.recording.session import Replayer

    rec = Recording(params.path)
    stop = threading.Event()
    keys = replayed_keys(rec, params)
    # declared now, before the wait for the nodes, so that the first message of a key (the
    # first image, the one path) is not sent by a publisher declared a moment before it;
    # congestion blocks the replay rather than dropping a message
    node.declare_raw([*keys, "clock"], block=True)
    publish = node.publish_raw
    if params.latched:
        publish = _settling(publish, set(params.latched), params.latched_settle_s, stop)
    gate = None
    if params.lockstep:
        gate = _gate(node, rec, params, keys)
        publish = gate.publisher(publish, stop)
    rp = Replayer(publish, rec, namespace=node.namespace, rate=params.rate, loop=params.loop, start_s=params.start,
                  topics=keys, stop=stop)
    _wait_nodes(node, params)
    if params.delay_s:
        time.sleep(params.delay_s)
    th = threading.Thread(target=rp.run, name="vmrt-replay", daemon=True)
    th.start()
    node.log.info("replaying %s (%d keys) at rate %g", params.path, len(rp.keys), params.rate)
    while th.is_alive():
        if node.stopping:
            stop.set()
        th.join(0.05)
    node.log.info("replayed %d messages in %.2f s%s", sum(rp.stats.published.values()), rp.stats.duration_s,
                  f"; {gate.waits} waited for the nodes' outputs, given up: {sum(gate.given_up.values())}"
                  if gate else "")


def _settling(publish, keys: set[str], settle_s: float, stop: threading.Event):
    """``publish``, pausing ``settle_s`` after each message on ``keys``. A node with inputs
    from two publishers (the path from this replay, features from perception) takes them
    in the order they reach it, and on a loaded machine that order can differ by a few
    milliseconds from the order they were sent in: measured, the path sent 4 ms before
    the image whose features the servoing node had to follow it on arrived after those
    features, once in four replays. A latched input is rare (one path per goal): it gets a
    margin no scheduling delay eats."""

    def settled(suffix: str, header: bytes, payload: bytes) -> None:
        publish(suffix, header, payload)
        if suffix in keys:
            stop.wait(settle_s)

    return settled


def _gate(node, rec, params: ReplayParams, keys: list[str]) -> OutputGate:
    """The lockstep of ``params`` on ``rec`` (replaying ``keys``), subscribed to the nodes'
    fresh outputs."""
    from vmrt import codec
    from vmrt.errors import VmrtError
    from vmrt.recording.reader import matches_any
    from vmrt.recording.transcode import stamp_ns

    types = rec.keys()
    missing = sorted(set(params.lockstep) - set(types))
    if missing:
        raise VmrtError(f"replay: lockstep keys {missing} are not in {params.path}; name recorded keys that the "
                        "session's nodes publish")
    on = [k for k in keys if (matches_any(params.lockstep_on, k) if params.lockstep_on is not None
                              else types[k] == "vmrt.Image")]
    if not on:
        raise VmrtError(f"replay: lockstep: no replayed key of {params.path} opens a period (lockstep_on: "
                        f"{params.lockstep_on or 'the images'}); name one with lockstep_on")
    periods, recorded = [], {k: [] for k in params.lockstep}
    t_start = rec.time_range()[0] + int(params.start * 1e9)
    for r in rec.messages(on + list(params.lockstep)):
        if r.suffix in recorded:
            recorded[r.suffix].append(r.publish_time)
        elif r.log_time >= t_start:  # the images the nodes will get
            periods.append(r.publish_time)
    gate = OutputGate(periods, recorded, params.lockstep_timeout_s, node.log, on=set(on))
    for k in params.lockstep:
        def on_sample(s, k=k):
            try:
                gate.produced(k, stamp_ns(codec.decode_header(s.header, where=s.key).stamp))
            except VmrtError:
                pass  # not a vmrt message: the nodes' own decoding counts and logs it
        node.subscribe_raw(k, on_sample)
    node.log.info("replay: in lockstep with %s, periods opened by %s", ", ".join(params.lockstep), ", ".join(on))
    return gate


def _wait_nodes(node, params: ReplayParams) -> None:
    pending = set(params.wait_for)
    t_end = time.monotonic() + params.wait_timeout_s
    while pending and time.monotonic() < t_end and not node.stopping:
        for name in list(pending):
            if node.node_alive(name):
                pending.discard(name)
        if pending:
            time.sleep(0.1)
    if pending:
        node.log.warning("replay: nodes %s did not come up within %g s; replaying anyway",
                         ", ".join(sorted(pending)), params.wait_timeout_s)
