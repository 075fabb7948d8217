"""Salvage a recording that was never finalized (recorder killed, disk full, power cut).

The file is read record by record from the start (:func:`vmrt.recording.scan.scan`):
every intact (CRC-checked, decompressed) chunk is kept, a corrupt one is skipped and
counted and the reading goes on after it; it stops at an incomplete record, normally the
chunk the recorder was filling when it died. The kept schemas, channels, messages and metadata are
written to a new, finalized file (summary, indexes, statistics), which every MCAP tool
opens. The mcap CLI's ``mcap recover`` does the same job.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from vmrt.errors import VmrtError


@dataclass
class RecoverReport:
    source: str
    output: str
    messages: int
    chunks: int
    channels: int
    stopped_at: int  # byte offset where reading stopped
    size: int  # bytes in the source
    reason: str  # "footer" when the source was complete, else why reading stopped
    corrupt: int = 0  # corrupt chunks skipped (the intact ones after them are kept)

    @property
    def complete(self) -> bool:
        return self.reason == "footer"


def recover(src: str | os.PathLike, dst: str | os.PathLike, *, compression: str = "zstd",
            chunk_size: int = 4 * 1024 * 1024) -> RecoverReport:
    """Copy every intact chunk of ``src`` into a new, finalized MCAP file ``dst`` (a folder:
    ``<src stem>.recovered.mcap`` in it). Corrupt chunks are skipped and counted, the ones
    after them kept; a truncated tail is where it stops."""
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.writer import Writer

    from vmrt.recording.scan import MAGIC, ScanReport, scan
    from vmrt.recording.writer import PROFILE, _compression

    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise VmrtError(f"{src}: no such recording")
    if dst.is_dir():
        dst = dst / f"{src.stem}.recovered.mcap"
    if src.resolve() == dst.resolve():
        raise VmrtError(f"{src}: recover writes a new file; give another output path")
    with open(src, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:  # checked before anything is written
            raise VmrtError(f"{src}: not an MCAP file (no MCAP magic at its start)")
    size = src.stat().st_size
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    n_msgs = 0
    report = ScanReport()
    footer = False
    tmp = dst.with_name(dst.name + ".part")
    try:
        with open(tmp, "wb") as out:
            w = Writer(out, chunk_size=chunk_size, compression=_compression(compression))
            w.start(profile=PROFILE, library="vmrt recover")
            for r in scan(src, report):
                if isinstance(r, Schema):
                    if r.id not in schema_ids:
                        schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel):
                    if r.id not in channel_ids:
                        channel_ids[r.id] = w.register_channel(
                            r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0), dict(r.metadata))
                elif isinstance(r, Message):
                    cid = channel_ids.get(r.channel_id)
                    if cid is not None:
                        w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
                        n_msgs += 1
                elif isinstance(r, Metadata):
                    w.add_metadata(r.name, dict(r.metadata))
                elif isinstance(r, Footer):
                    footer = True
            w.finish()
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    if report.data_end:
        reason = "footer"
    elif report.truncated_at is not None:
        reason = f"truncated record at byte {report.truncated_at}"
    else:
        reason = "end of file" if not footer else "footer"
    return RecoverReport(str(src), str(dst), n_msgs, report.chunks_ok, len(channel_ids), report.end, size, reason,
                         corrupt=len(report.corrupt))
