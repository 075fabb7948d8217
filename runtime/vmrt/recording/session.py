"""Recording from and replaying onto a live session, through raw (undecoded) samples.

Both take the bus as functions, so a plugin passes its node's public raw API
(``node.subscribe_raw``, ``node.publish_raw``) and a command a bare Zenoh session
(:func:`vmrt.bus.subscribe_raw`, :class:`vmrt.bus.RawPublisher`).

- :class:`SessionRecorder`: subscribes to key expressions; the transport's callback only
  queues ``(key, attachment, payload, receive time)``; one writer thread transcodes and
  writes, so a slow chunk compression never stalls reception. The queue holds at most
  ``max_backlog_bytes``: past that (a disk or a compression that cannot keep up), new
  samples are dropped, counted per key, logged once per key and written into the file's
  statistics, instead of memory growing until the machine swaps. The writer thread never
  dies from one message (a sample that fails is counted and skipped); when the file cannot
  be written for good (a full disk) it says so once, stops, and calls ``on_failure``
  (the recorder node stops, and exits with status 1).
- :class:`Replayer`: publishes a recording's messages back on their keys, header and
  payload byte for byte as recorded (``seq`` and ``stamp`` included), at the recorded
  log-time spacing divided by ``rate``. A recording that holds the session ``clock``
  replays it like any other key (nodes on simulated time follow it); one that does not
  gets a clock made from its log times, so that nodes downstream run on recorded time.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from vmrt import bus
from vmrt.config import RecordingSettings
from vmrt.errors import VmrtError
from vmrt.messages import Clock
from vmrt.recording.reader import Recording, matches_any
from vmrt.recording.writer import Recorder

log = logging.getLogger("vmrt.recording")

CLOCK = "clock"


Subscribe = Callable[[str, Callable[[bus.RawSample], None]], Any]  # (pattern, callback) -> handle
Publish = Callable[[str, bytes, bytes], None]  # (key suffix, header, payload)


class SessionRecorder:
    """Record ``topics`` (key patterns relative to the namespace) minus ``exclude``;
    ``subscribe(pattern, callback)`` is the bus (``node.subscribe_raw``)."""

    def __init__(self, subscribe: Subscribe, recorder: Recorder, *, namespace: str, topics: list[str] | None = None,
                 exclude: list[str] | None = None, flush_period_s: float, max_backlog_bytes: int,
                 on_failure: Callable[[BaseException], None] | None = None) -> None:
        self.subscribe = subscribe
        self.on_failure = on_failure
        self.recorder = recorder
        self.namespace = namespace
        self.topics = list(topics or ["**"])
        self.exclude = list(exclude or [])
        self.flush_period_s = flush_period_s
        self.max_backlog_bytes = max_backlog_bytes
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._subs: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="vmrt-recorder", daemon=True)
        self.received = 0
        self.excluded = 0
        #: key -> samples dropped because the backlog was full
        self.dropped: dict[str, int] = {}
        self.max_backlog = 0  # messages
        self.max_backlog_bytes_seen = 0
        # queued by the callbacks (under _qlock: Zenoh may call from several threads),
        # written by the writer thread (its only writer): the backlog is the difference
        self._queued = self._queued_bytes = 0
        self._done = self._done_bytes = 0
        self._qlock = threading.Lock()
        self.error: BaseException | None = None  # why the writer thread stopped early
        #: key -> samples the writer thread could not handle (an unexpected error; logged once per key)
        self.failed: dict[str, int] = {}

    def start(self) -> None:
        self._thread.start()
        for t in self.topics:
            self._subs.append(self.subscribe(t, self._on_sample))

    def _on_sample(self, sample: bus.RawSample) -> None:
        if self.error is not None:  # the writer stopped: nothing more is queued
            return
        t = time.time_ns()
        n = len(sample.payload) + len(sample.header)
        with self._qlock:
            backlog = self._queued_bytes - self._done_bytes
            if backlog + n > self.max_backlog_bytes and self._queued > self._done:
                key = sample.key
                k = self.dropped[key] = self.dropped.get(key, 0) + 1
                if k == 1:
                    log.warning("recorder: backlog over %.0f MB, dropping samples on %s (writing cannot keep up; "
                                "counted in the file's statistics)", self.max_backlog_bytes / 1e6, key)
                return
            self._queued += 1
            self._queued_bytes += n
            self.max_backlog = max(self.max_backlog, self._queued - self._done)
            self.max_backlog_bytes_seen = max(self.max_backlog_bytes_seen, backlog + n)
        self._q.put((sample.key, sample.header, sample.payload, t))

    def _wanted(self, key: str, cache: dict[str, bool]) -> bool:
        ok = cache.get(key)
        if ok is None:
            suffix = bus.suffix_of(self.namespace, key)
            ok = not (self.exclude and (matches_any(self.exclude, suffix) or matches_any(self.exclude, key)))
            cache[key] = ok
        return ok

    def _loop(self) -> None:
        cache: dict[str, bool] = {}
        last_flush = time.monotonic()
        try:
            while True:
                try:
                    item = self._q.get(timeout=0.1)
                except queue.Empty:
                    item = None
                if item is not None:
                    key, att, pay, t = item
                    if self._wanted(key, cache):
                        self._write(key, att, pay, t)
                        self.received += 1
                    else:
                        self.excluded += 1
                    self._done += 1
                    self._done_bytes += len(att) + len(pay)
                now = time.monotonic()
                if now - last_flush >= self.flush_period_s:
                    self.recorder.flush()
                    last_flush = now
                if item is None and self._stop.is_set():
                    return
        except BaseException as e:  # the file cannot be written (a VmrtError saying so): surfaced by stop()
            self.error = e
            if self.on_failure is None:
                log.error("recorder: %s", e)
            else:  # its owner reports it
                self.on_failure(e)

    def _write(self, key: str, att: bytes, pay: bytes, t: int) -> None:
        """One sample; an error that is not the file's (a VmrtError) is counted and skipped."""
        try:
            self.recorder.write(key, att, pay, t)
        except VmrtError:
            raise
        except Exception as e:  # noqa: BLE001 - one message never stops the recording
            n = self.failed[key] = self.failed.get(key, 0) + 1
            if n == 1:
                log.error("recorder: a sample on %s could not be written (%s: %s); skipped, counted",
                          key, type(e).__name__, e)

    def stop(self) -> None:
        """Undeclare the subscribers, write what is queued, finalize the file."""
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs.clear()
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.recorder.dropped.update(self.dropped)
        for k, n in self.failed.items():
            self.recorder.untranscodable[k] = self.recorder.untranscodable.get(k, 0) + n
        try:
            self.recorder.close()
        except VmrtError as e:
            if self.error is None:
                log.error("recorder: %s", e)
                self.error = e
        if self.error is not None:
            raise self.error


def start_recording(subscribe: Subscribe, settings: RecordingSettings, *, namespace: str,
                    metadata: dict[str, str] | None = None,
                    on_failure: Callable[[BaseException], None] | None = None) -> SessionRecorder:
    """Open the file of ``settings`` and start recording what ``subscribe`` delivers;
    ``on_failure(error)`` is called (on the writer thread) if the file cannot be written."""
    rec = Recorder(settings.file(namespace), namespace=namespace, compression=settings.compression,
                   chunk_size=settings.chunk_size, metadata=metadata)
    sr = SessionRecorder(subscribe, rec, namespace=namespace, topics=settings.topics, exclude=settings.exclude,
                         flush_period_s=settings.flush_period_s, max_backlog_bytes=int(settings.max_backlog_mb * 1e6),
                         on_failure=on_failure)
    sr.start()
    return sr


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    clock_synthesized: int = 0
    loops: int = 0
    duration_s: float = 0.0
    max_lag_s: float = 0.0  # how late the most delayed message went out


class Replayer:
    """Publish a recording under ``namespace`` (default: the recorded one) through
    ``publish(suffix, header, payload)`` (``node.publish_raw``)."""

    def __init__(self, publish: Publish, recording: Recording, *, namespace: str | None = None, rate: float = 1.0,
                 loop: bool = False, start_s: float = 0.0, topics: list[str] | None = None,
                 exclude: list[str] | None = None, clock: bool | None = None, clock_hz: float = 100.0,
                 stop: threading.Event | None = None, on_message: Callable | None = None) -> None:
        if rate <= 0:
            from vmrt.errors import VmrtError

            raise VmrtError(f"replay: --rate must be > 0, got {rate}")
        self.publish = publish
        self.rec = recording
        self.namespace = namespace or recording.namespace or "nao"
        self.rate = rate
        self.loop = loop
        self.start_s = start_s
        self.topics = topics
        self.exclude = list(exclude or [])
        keys = {s for s in recording.keys() if matches_any(topics, s)
                and not (self.exclude and matches_any(self.exclude, s))}
        self.keys = sorted(keys)
        #: make a clock from log times when the recording has none (and a clock is wanted)
        self.synthesize_clock = (CLOCK not in recording.keys()) if clock is None else bool(clock and CLOCK not in keys)
        self.clock_hz = clock_hz
        self.stop_event = stop or threading.Event()
        self.on_message = on_message
        self.stats = ReplayStats()

    def run(self) -> ReplayStats:
        """Publish until the end (or forever with ``loop``), or until :attr:`stop_event` is set."""
        from vmrt import codec

        t_first, _t_last = self.rec.time_range()
        t_begin = t_first + int(self.start_s * 1e9)
        clock_seq = 0
        wall0 = time.monotonic()
        while not self.stop_event.is_set():
            base_wall = time.monotonic()
            next_clock = 0.0
            for r in self.rec.messages(self.keys, start_ns=t_begin if self.start_s > 0 else None):
                if r.log_time < t_begin:
                    continue
                due = base_wall + (r.log_time - t_begin) / 1e9 / self.rate
                if self.synthesize_clock:  # clock ticks up to this message's time
                    while next_clock <= (r.log_time - t_begin) / 1e9:
                        self._wait_until(base_wall + next_clock / self.rate)
                        if self.stop_event.is_set():
                            break
                        h, p = codec.encode(Clock(stamp=(t_begin / 1e9) + next_clock, seq=clock_seq,
                                                  realtime_factor=self.rate))
                        self.publish(CLOCK, h, p)
                        clock_seq += 1
                        self.stats.clock_synthesized += 1
                        next_clock += 1.0 / self.clock_hz
                self._wait_until(due)
                if self.stop_event.is_set():
                    break
                self.stats.max_lag_s = max(self.stats.max_lag_s, time.monotonic() - due)
                self.publish(r.suffix, r.header, r.payload)
                self.stats.published[r.suffix] = self.stats.published.get(r.suffix, 0) + 1
                if self.on_message is not None:
                    self.on_message(r)
            self.stats.loops += 1
            if not self.loop:
                break
        self.stats.duration_s = time.monotonic() - wall0
        return self.stats

    def _wait_until(self, t: float) -> None:
        while not self.stop_event.is_set():
            d = t - time.monotonic()
            if d <= 0:
                return
            if d > 0.002:
                self.stop_event.wait(min(d - 0.001, 0.05))
            else:
                time.sleep(d)
