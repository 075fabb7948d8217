"""Reading a vmrt MCAP recording back: messages with their key and times.

```python
rec = Recording("run.mcap")
rec.keys()                       # {suffix: type name}
for r in rec.messages(topics=["camera/top/image"]):
    r.suffix, r.log_time, r.header, r.payload   # bytes exactly as published
    r.message()                                   # the decoded vmrt message
```
Messages are read in file order (the recorder's, which is log-time order) through
:func:`vmrt.recording.scan.scan`: a file that was not finalized (a recorder killed with
SIGKILL) is read up to its last complete chunk, and a corrupt chunk (its CRC or its
compressed bytes) is reported (logged once, :attr:`Recording.corrupt_chunks`, `vmrt bag
info`) and skipped, never replayed with altered messages; :func:`vmrt.recording.recover.recover`
writes a clean copy.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from vmrt import codec
from vmrt.config import _key_matches
from vmrt.errors import DecodeError, VmrtError
from vmrt.messages import Message, type_for
from vmrt.recording import transcode as tc
from vmrt.recording.scan import ScanReport, scan
from vmrt.recording.writer import META_SESSION, META_STATS

log = logging.getLogger("vmrt.recording")


@dataclass
class RecordedMessage:
    """One recorded vmrt message: ``header``/``payload`` are the codec's bytes as published."""

    key: str  # full key expression as recorded (vmrt/<ns>/<suffix>)
    suffix: str
    type: str
    header: bytes
    payload: bytes
    log_time: int  # ns, recorder wall clock
    publish_time: int  # ns, the message stamp
    sequence: int

    def message(self) -> Message:
        return codec.decode(self.header, self.payload, where=f"{self.key}@{self.log_time}")


@dataclass
class ChannelInfo:
    id: int
    topic: str
    role: str  # view | exact | tf | other
    key: str
    suffix: str
    type: str
    schema: str
    schema_encoding: str
    message_encoding: str
    count: int = 0
    blob_in_view: bool = False


def matches_any(patterns: Iterable[str] | None, suffix: str) -> bool:
    """Zenoh-style patterns (``*``, ``**``) against a key suffix; None matches everything."""
    if patterns is None:
        return True
    return any(_key_matches(p.strip("/"), suffix) for p in patterns)


class Recording:
    """A recording opened for reading (summary, channels, metadata, messages)."""

    def __init__(self, path: str | os.PathLike) -> None:
        from mcap.reader import make_reader

        self.path = Path(path)
        if not self.path.is_file():
            raise VmrtError(f"{self.path}: no such recording")
        self.corrupt_chunks: list[tuple[int, str]] = []  # (offset, why) met by the last read
        try:
            with open(self.path, "rb") as f:
                reader = make_reader(f)
                self.header = reader.get_header()
                try:
                    self.summary = reader.get_summary()
                except Exception:
                    self.summary = None
                self.metadata = {}
                if self.summary is not None:
                    try:
                        self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                    except Exception:
                        self.metadata = {}
        except VmrtError:
            raise
        except Exception as e:
            raise VmrtError(f"{self.path}: not a readable MCAP file ({type(e).__name__}: {e})") from None
        self.finalized = self.summary is not None
        recorded_codec = self.metadata.get(META_SESSION, {}).get("codec")
        if recorded_codec is not None and recorded_codec != str(codec.FORMAT):
            raise VmrtError(f"{self.path}: recorded with vmrt codec format {recorded_codec}, "
                            f"this vmrt reads format {codec.FORMAT}")
        self.channels: dict[int, ChannelInfo] = {}
        if self.summary is not None:
            counts = self.summary.statistics.channel_message_counts if self.summary.statistics else {}
            for cid, ch in self.summary.channels.items():
                self.channels[cid] = self._info(ch, self.summary.schemas.get(ch.schema_id), counts.get(cid, 0))
        else:
            self._scan()

    @staticmethod
    def _info(ch, schema, count: int) -> ChannelInfo:
        md = dict(ch.metadata)
        return ChannelInfo(id=ch.id, topic=ch.topic, role=md.get(tc.META_ROLE, "other"), key=md.get(tc.META_KEY, ""),
                           suffix=tc.suffix_of_topic(ch.topic), type=md.get(tc.META_TYPE, ""),
                           schema=schema.name if schema else "", schema_encoding=schema.encoding if schema else "",
                           message_encoding=ch.message_encoding, count=count,
                           blob_in_view=md.get(tc.META_BLOB_IN_VIEW) == "true")

    def _scan(self) -> None:
        """An unfinalized file: channels and counts from a linear read of complete chunks."""
        for schema, ch, _msg in self._iter_raw(None):
            info = self.channels.get(ch.id)
            if info is None:
                info = self.channels[ch.id] = self._info(ch, schema, 0)
            info.count += 1

    # -- queries ------------------------------------------------------------------------
    @property
    def namespace(self) -> str:
        return self.metadata.get(META_SESSION, {}).get("namespace", "") or _ns_of(self.channels.values())

    def recorder_stats(self) -> dict | None:
        """The recorder's statistics record (counts, gaps, drops per key), None if absent or unreadable."""
        raw = self.metadata.get(META_STATS, {}).get("stats")
        try:
            stats = json.loads(raw) if raw else None
        except (ValueError, TypeError):
            return None
        return stats if isinstance(stats, dict) else None

    def view_channels(self) -> list[ChannelInfo]:
        return [c for c in self.channels.values() if c.role != "exact"]

    def exact_channels(self) -> list[ChannelInfo]:
        return [c for c in self.channels.values() if c.role == "exact"]

    def keys(self) -> dict[str, str]:
        """Recorded vmrt keys: suffix -> message type."""
        return {c.suffix: c.type for c in self.exact_channels()}

    def time_range(self) -> tuple[int, int]:
        """(first, last) log time in ns."""
        st = self.summary.statistics if self.summary is not None else None
        if st is not None and st.message_count:
            return st.message_start_time, st.message_end_time
        first = last = None
        for _s, _c, m in self._iter_raw(None):
            first = m.log_time if first is None else min(first, m.log_time)
            last = m.log_time if last is None else max(last, m.log_time)
        return (first or 0, last or 0)

    # -- messages -----------------------------------------------------------------------
    def _iter_raw(self, topics: list[str] | None, start_ns: int | None = None):
        """(schema, channel, message) of the wanted topics in file order, corrupt chunks skipped."""
        from mcap.records import Channel, Message, Schema

        wanted = None if topics is None else set(topics)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        report = ScanReport()

        def corrupt(offset: int, why: str) -> None:
            log.warning("%s: corrupt chunk at byte %d skipped (%s)", self.path, offset, why)

        for r in scan(self.path, report, on_corrupt=corrupt):
            if isinstance(r, Message):
                ch = channels.get(r.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                if start_ns is not None and r.log_time < start_ns:
                    continue
                yield schemas.get(ch.schema_id), ch, r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Schema):
                schemas[r.id] = r
        self.corrupt_chunks = report.corrupt

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 exclude: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """The recorded vmrt messages in log-time order; ``topics``/``exclude`` are key patterns."""
        exclude = list(exclude or [])
        pats = list(topics) if topics is not None else None
        wanted = [c for c in self.exact_channels() if matches_any(pats, c.suffix) and not
                  (exclude and matches_any(exclude, c.suffix))]
        if not wanted:
            return
        need_view = {c.suffix for c in wanted if _blob_in_view(c)}
        topic_list = [c.topic for c in wanted] + [tc.view_topic(s) for s in need_view]
        pending_view: dict[tuple[str, int, int], bytes] = {}  # (suffix, seq, log_time) -> view bytes
        pending_exact: dict[tuple[str, int, int], tuple] = {}
        for _schema, ch, m in self._iter_raw(sorted(set(topic_list)), start_ns):
            md = ch.metadata
            role = md.get(tc.META_ROLE)
            suffix = tc.suffix_of_topic(ch.topic)
            k = (suffix, m.sequence, m.log_time)
            if role == "view":
                if k in pending_exact:
                    yield self._join(pending_exact.pop(k), m.data)
                else:
                    pending_view[k] = m.data
                continue
            if role != "exact":
                continue
            item = (ch, m)
            if md.get(tc.META_BLOB_IN_VIEW) == "true":
                view = pending_view.pop(k, None)
                if view is None:
                    pending_exact[k] = item
                    continue
                yield self._join(item, view)
            else:
                yield self._join(item, None)

    def _join(self, item, view: bytes | None) -> RecordedMessage:
        ch, m = item
        md = ch.metadata
        where = f"{self.path}:{ch.topic}@{m.log_time}"
        header, payload = tc.split_exact(m.data, where=where)
        tname = md.get(tc.META_TYPE, "")
        if view is not None:
            payload = tc.blob_from_view(type_for(tname), view, where=where)
        return RecordedMessage(key=md.get(tc.META_KEY, ""), suffix=tc.suffix_of_topic(ch.topic), type=tname,
                               header=header, payload=payload, log_time=m.log_time, publish_time=m.publish_time,
                               sequence=m.sequence)

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[RecordedMessage, Message]]:
        for r in self.messages(topics):
            try:
                yield r, r.message()
            except DecodeError as e:
                raise VmrtError(f"{self.path}: {e}") from None

    def verify(self) -> list[tuple[int, str]]:
        """Read every record (CRCs, decompression): the corrupt chunks, (offset, why)."""
        for _ in self._iter_raw(None):
            pass
        return self.corrupt_chunks

    def info(self) -> dict:
        """What ``vmrt bag info`` shows, as a dict: file, namespace, duration, and per channel its
        type, schema, count, rate, messages missing by seq and dropped by the recorder; the
        corrupt chunks (the file is read through)."""
        self.verify()
        t0, t1 = self.time_range()
        dur = max(0.0, (t1 - t0) / 1e9)
        rstats = self.recorder_stats() or {}
        stats, dropped = rstats.get("keys", {}), rstats.get("dropped_backlog", {})
        stats = stats if isinstance(stats, dict) else {}
        dropped = dropped if isinstance(dropped, dict) else {}
        chans = []
        for c in sorted(self.channels.values(), key=lambda c: c.topic):
            ks = stats.get(c.key)
            missing = ks.get("gaps") if c.role == "view" and isinstance(ks, dict) else None
            chans.append({"topic": c.topic, "role": c.role, "key": c.key, "type": c.type, "schema": c.schema,
                          "schema_encoding": c.schema_encoding, "message_encoding": c.message_encoding,
                          "count": c.count, "hz": (c.count - 1) / dur if dur > 0 and c.count > 1 else 0.0,
                          "missing": missing, "dropped": dropped.get(c.key, 0) if c.role == "view" else None})
        return {"path": str(self.path), "finalized": self.finalized, "namespace": self.namespace,
                "corrupt_chunks": [{"offset": o, "why": w} for o, w in self.corrupt_chunks],
                "messages": sum(c.count for c in self.channels.values() if c.role == "exact"),
                "duration_s": dur, "start_ns": t0, "end_ns": t1, "size_bytes": self.path.stat().st_size,
                "channels": chans}


def _blob_in_view(c: ChannelInfo) -> bool:
    return c.role == "exact" and c.blob_in_view


def _ns_of(channels) -> str:
    for c in channels:
        parts = c.key.split("/")
        if len(parts) > 2 and parts[0] == "vmrt":
            return parts[1]
    return ""
