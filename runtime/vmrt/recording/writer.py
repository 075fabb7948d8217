"""Writing vmrt messages to MCAP: :class:`Recorder` (no Zenoh here, see :mod:`.session`).

```python
rec = Recorder("run.mcap", namespace="nao", compression="zstd", chunk_size=4 << 20)
rec.write("vmrt/nao/camera/top/image", header, payload, log_time_ns)   # codec.encode() parts
rec.close()                                                             # summary, stats
```
The file layout (two channels per key, times, metadata) is described in
:mod:`vmrt.recording.transcode` and docs/recording.md. Chunks are finalized when they
exceed ``chunk_size`` bytes or when :meth:`Recorder.flush` is called (the recorder node
flushes every second), and every finished chunk is handed to the OS at once, so a
recorder killed with SIGKILL loses at most the chunk in progress.

One message never stops a recording: a sample that does not decode is counted in
:attr:`Recorder.errors`, one that decodes but cannot be transcoded in
:attr:`Recorder.untranscodable` (logged once per key), and neither is written. A file that
cannot be written (a full disk) is another matter: :meth:`Recorder.write` raises a
:class:`~vmrt.errors.VmrtError` saying so, and every later call does too
(:attr:`Recorder.failed`); the chunks finished before it are on disk.
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from vmrt import bus, codec
from vmrt.config import RecordingSettings
from vmrt.errors import DecodeError, VmrtError
from vmrt.messages import Message, Pose
from vmrt.recording import transcode as tc

PROFILE = "vmrt"
FORMAT = "1"
META_SESSION = "vmrt"  # metadata record: namespace, started, format
META_STATS = "vmrt.recorder"  # metadata record at close: per-key counts and gaps (JSON)

_DEFAULTS = RecordingSettings()  # the library defaults are the config's
_U64 = 1 << 64  # MCAP times are u64 nanoseconds

log = logging.getLogger("vmrt.recording")


@dataclass
class SeqStats:
    """Per-key message accounting from the ``seq`` numbers (drops are gaps in ``seq``)."""

    count: int = 0
    first_seq: int = -1
    last_seq: int = -1
    gaps: int = 0  # messages missing between consecutive seqs
    restarts: int = 0  # seq went backwards (the publisher restarted)

    def add(self, seq: int) -> None:
        if self.count == 0:
            self.first_seq = seq
        elif seq > self.last_seq:
            self.gaps += seq - self.last_seq - 1
        else:
            self.restarts += 1
        self.last_seq = seq
        self.count += 1


@dataclass
class _Channels:
    view: int
    exact: int
    omit_payload: bool
    is_pose: bool


def _compression(name: str):
    from mcap.writer import CompressionType

    try:
        return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[name]
    except KeyError:
        raise VmrtError(f"recording: unknown compression {name!r} (zstd, lz4, none)") from None


class Recorder:
    """An MCAP file being written. Not thread-safe: one writer thread calls :meth:`write`."""

    def __init__(self, path: str | os.PathLike, *, namespace: str = "nao", compression: str = _DEFAULTS.compression,
                 chunk_size: int = _DEFAULTS.chunk_size, metadata: dict[str, str] | None = None) -> None:
        from mcap.writer import Writer

        self.path = Path(path)
        self.namespace = namespace
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as e:
            raise VmrtError(f"recording: cannot write {self.path}: {e.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=_compression(compression))
        started = _dt.datetime.now(_dt.UTC).isoformat()
        try:
            self._writer.start(profile=PROFILE, library="vmrt")
            self._writer.add_metadata(META_SESSION, {"namespace": namespace, "format": FORMAT,
                                                     "codec": str(codec.FORMAT), "started": started,
                                                     **(metadata or {})})
        except OSError as e:
            self._file.close()
            raise VmrtError(f"recording: cannot write {self.path}: {e.strerror}") from None
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], _Channels] = {}
        self._tf: int | None = None
        self.stats: dict[str, SeqStats] = {}
        self.errors: dict[str, int] = {}  # key -> undecodable messages (not recorded)
        self.untranscodable: dict[str, int] = {}  # key -> messages that decoded but could not be written
        self.dropped: dict[str, int] = {}  # key -> messages the recorder dropped (backlog full)
        self.bytes_in = 0
        self.written = 0  # messages written
        self.closed = False
        self.failed: VmrtError | None = None  # set when the file could not be written: nothing more is

    # -- channels -------------------------------------------------------------------------
    def _schema(self, s: tc.SchemaDef) -> int:
        sid = self._schemas.get(s.name)
        if sid is None:
            sid = self._writer.register_schema(name=s.name, encoding=s.encoding, data=s.data)
            self._schemas[s.name] = sid
        return sid

    def _channels_for(self, key: str, msg: Message) -> _Channels:
        ch = self._channels.get((key, msg.TYPE))
        if ch is None:
            cls = type(msg)
            suffix = bus.suffix_of(self.namespace, key)
            sd = tc.view_schema(cls)
            omit = tc.blob_in_view(cls)
            meta = {tc.META_KEY: key, tc.META_TYPE: cls.TYPE, tc.META_VERSION: str(cls.VERSION)}
            view = self._writer.register_channel(topic=tc.view_topic(suffix), message_encoding=sd.message_encoding,
                                                 schema_id=self._schema(sd), metadata={**meta, tc.META_ROLE: "view"})
            exact = self._writer.register_channel(
                topic=tc.exact_topic(suffix), message_encoding="protobuf", schema_id=self._schema(tc.exact_schema()),
                metadata={**meta, tc.META_ROLE: "exact", tc.META_BLOB_IN_VIEW: "true" if omit else "false"})
            ch = _Channels(view, exact, omit, cls is Pose)
            self._channels[(key, msg.TYPE)] = ch
        return ch

    # -- writing --------------------------------------------------------------------------
    def write(self, key: str, header: bytes, payload: bytes, log_time_ns: int) -> Message | None:
        """Record one sample of ``key`` (the codec's header and payload, as received).

        Returns the decoded message, or None when the sample is not a vmrt message
        (counted in :attr:`errors`, not written) or cannot be transcoded (counted in
        :attr:`untranscodable`). Raises a VmrtError when the file cannot be written."""
        if self.closed:
            raise VmrtError(f"recording {self.path}: write after close")
        try:
            msg = codec.decode(header, payload, where=key)
        except DecodeError:
            self.errors[key] = self.errors.get(key, 0) + 1
            return None
        return msg if self.write_decoded(key, msg, header, payload, log_time_ns) else None

    def write_message(self, key: str, msg: Message, log_time_ns: int) -> None:
        """Record a message object (encodes it first; for tests and tools)."""
        header, payload = codec.encode(msg)
        self.write_decoded(key, msg, header, payload, log_time_ns)

    def write_decoded(self, key: str, msg: Message, header: bytes, payload: bytes, log_time_ns: int) -> bool:
        """Write a decoded message; False (counted, logged once per key) if it cannot be
        transcoded, a VmrtError if the file cannot be written."""
        if self.failed is not None:
            raise self.failed
        try:  # everything that depends on the message first, so a bad one writes nothing
            pub = tc.stamp_ns(msg.stamp)
            seq = int(msg.seq) & 0xFFFFFFFF
            if not (0 <= pub < _U64 and 0 <= log_time_ns < _U64):
                raise ValueError(f"stamp {msg.stamp!r} s or log time {log_time_ns} ns beyond MCAP's u64 nanoseconds")
            view = tc.to_view(msg)
            tf = tc.to_frame_transform(msg) if isinstance(msg, Pose) and msg.child_frame_id else None
            exact = tc.exact_bytes(header, payload, omit_payload=tc.blob_in_view(type(msg)))
        except Exception as e:  # noqa: BLE001 - one message never stops the recording
            n = self.untranscodable[key] = self.untranscodable.get(key, 0) + 1
            if n == 1:
                log.warning("recorder: a %s on %s cannot be written (%s: %s); skipped, counted in the file's "
                            "statistics", msg.TYPE, key, type(e).__name__, e)
            return False
        try:
            ch = self._channels_for(key, msg)
            w = self._writer
            w.add_message(ch.view, log_time=log_time_ns, data=view, publish_time=pub, sequence=seq)
            if tf is not None:
                if self._tf is None:
                    self._tf = w.register_channel(topic=tc.TF_TOPIC, message_encoding="protobuf",
                                                  schema_id=self._schema(tc.tf_schema()),
                                                  metadata={tc.META_ROLE: "tf"})
                w.add_message(self._tf, log_time=log_time_ns, data=tf, publish_time=pub, sequence=seq)
            w.add_message(ch.exact, log_time=log_time_ns, data=exact, publish_time=pub, sequence=seq)
            self._file.flush()  # a chunk finished inside add_message reaches the OS now
        except OSError as e:
            raise self._fail(e) from None
        st = self.stats.get(key)
        if st is None:
            st = self.stats[key] = SeqStats()
        st.add(int(msg.seq))
        self.bytes_in += len(header) + len(payload)
        self.written += 1
        return True

    def _fail(self, e: OSError) -> VmrtError:
        """The error of a file that cannot be written (kept: every later write raises it)."""
        if self.failed is None:
            where = (f"after {self.written} messages: the recording stopped there (`vmrt bag recover {self.path}` "
                     "salvages the chunks finished before)") if self.written else "nothing was recorded"
            self.failed = VmrtError(f"recording {self.path}: cannot write ({e.strerror or e}), {where}")
        return self.failed

    def flush(self) -> None:
        """Finish the chunk in progress and hand everything to the OS (a VmrtError if it cannot)."""
        if self.failed is not None:
            raise self.failed
        if not self.closed:
            try:
                self._writer.flush()
                self._file.flush()
            except OSError as e:
                raise self._fail(e) from None

    def stats_json(self) -> dict:
        return {"keys": {k: vars(s) for k, s in self.stats.items()}, "undecodable": dict(self.errors),
                "untranscodable": dict(self.untranscodable), "dropped_backlog": dict(self.dropped)}

    def close(self) -> None:
        """Write the per-key statistics, the summary and the footer; close the file. A file
        that could not be written is closed as it is, and the VmrtError raised."""
        if self.closed:
            return
        self.closed = True
        if self.failed is None:
            try:
                self._writer.add_metadata(META_STATS, {"stats": json.dumps(self.stats_json())})
                self._writer.finish()
                self._file.close()
                return
            except OSError as e:
                self._fail(e)
        try:
            self._file.close()
        except OSError:
            pass  # what was buffered cannot be written either
        raise self.failed  # type: ignore[misc]

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
