"""The ``recorder`` plugin: record the session's key expressions to an MCAP file.

The launcher adds a node ``recorder`` with this plugin when the config's
``recording.enabled`` is true (or ``vmrt up --record FILE``); its params are the
``recording`` section. On SIGTERM the file is finalized (summary, indexes, statistics);
after a SIGKILL, ``vmrt bag recover FILE`` salvages every finished chunk.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field
from vmrt.errors import VmrtError
from vmrt.plugin import plugin


class RecorderParams(BaseModel):
    path: str = Field("recordings/{namespace}-{time}.mcap", description="output file; {namespace} and {time} expand")
    topics: list[str] = Field(default_factory=lambda: ["**"], description="key patterns (relative to the namespace)")
    exclude: list[str] = Field(default_factory=list, description="key patterns left out")
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    chunk_size: int = Field(4 * 1024 * 1024, gt=0, description="bytes per MCAP chunk (before compression)")
    flush_period_s: float = Field(1.0, gt=0, description="finish a chunk at least this often (bounds SIGKILL loss)")
    max_backlog_mb: float = Field(1024.0, gt=0, description="samples waiting to be written at most (MB); past it "
                                                            "new ones are dropped, counted in the file's statistics")


@plugin(name="recorder", params=RecorderParams, early=True)
def recorder(node, params: RecorderParams):
    """Record the selected key expressions to MCAP (Foxglove schemas + exact vmrt form)."""
    from vmrt.recording.session import SessionRecorder
    from vmrt.recording.writer import Recorder, expand_path

    session = getattr(node, "session", None)
    if session is None:
        raise VmrtError(f"node {node.name}: the recorder needs a Zenoh session (run it with `vmrt up`)")
    path = expand_path(params.path, node.namespace)
    rec = Recorder(path, namespace=node.namespace, compression=params.compression, chunk_size=params.chunk_size,
                   metadata={"node": node.name})
    sr = SessionRecorder(session, rec, namespace=node.namespace, topics=params.topics, exclude=params.exclude,
                         flush_period_s=params.flush_period_s, max_backlog_bytes=int(params.max_backlog_mb * 1e6))
    sr.start()
    node.log.info("recording %s to %s", ", ".join(params.topics), path)
    try:
        for _ev in node.events():
            pass
    finally:
        sr.stop()
        gaps = sum(s.gaps for s in rec.stats.values())
        node.log.info("recorded %d messages on %d keys to %s (%d missing by seq, %d dropped for a full backlog, "
                      "max backlog %d messages / %.1f MB)", sr.received, len(rec.stats), path, gaps,
                      sum(sr.dropped.values()), sr.max_backlog, sr.max_backlog_bytes_seen / 1e6)
