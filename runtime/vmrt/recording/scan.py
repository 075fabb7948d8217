"""Reading an MCAP file record by record, whatever shape it is in.

A recording may end in the middle of a record (the recorder was killed, the disk filled)
or hold a chunk whose bytes changed after it was written (a bad sector, a bad copy).
:func:`scan` walks the file's records from the start and yields the records inside every
chunk that checks out (CRC and decompression), reports each corrupt chunk and goes on with
the next record (its length field says where that is), and stops cleanly at a truncated
tail. The reader (:class:`vmrt.recording.reader.Recording`) and the recovery
(:func:`vmrt.recording.recover.recover`) both read through it: a corrupt chunk is never
replayed with altered messages, and nothing after it is lost.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from vmrt.errors import VmrtError

MAGIC = b"\x89MCAP0\r\n"
OP_CHUNK = 0x06
OP_DATA_END = 0x0F


@dataclass
class ScanReport:
    """What a scan met: corrupt chunks (offset, why), where a truncated tail began, the end."""

    corrupt: list[tuple[int, str]] = field(default_factory=list)
    chunks_ok: int = 0
    truncated_at: int | None = None
    data_end: bool = False  # the DataEnd record was reached (a finalized file's data is complete)
    end: int = 0  # offset after the last complete record read


def scan(path: str | os.PathLike, report: ScanReport | None = None,
         on_corrupt: Callable[[int, str], None] | None = None) -> Iterator:
    """The MCAP records of ``path`` in file order, chunks opened (see the module doc)."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    rep = report if report is not None else ScanReport()
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise VmrtError(f"{path}: not an MCAP file (no MCAP magic at its start)")
        pos = rep.end = len(MAGIC)
        while True:
            head = f.read(9)
            if not head:
                return
            n = int.from_bytes(head[1:9], "little") if len(head) == 9 else -1
            if n < 0 or pos + 9 + n > size:
                rep.truncated_at = pos
                return
            body = f.read(n)
            records = []
            try:
                for r in StreamReader(io.BytesIO(head + body), skip_magic=True, validate_crcs=True).records:
                    records.append(r)
            except EndOfFile:
                pass
            except Exception as e:  # CRC mismatch, decompression error, a garbled record
                why = f"{type(e).__name__}: {e}".splitlines()[0][:200]
                rep.corrupt.append((pos, why))
                if on_corrupt is not None:
                    on_corrupt(pos, why)
                records = []
            if records and head[0] == OP_CHUNK:
                rep.chunks_ok += 1
            pos += 9 + n
            rep.end = pos
            yield from records
            if head[0] == OP_DATA_END:
                rep.data_end = True
                return
