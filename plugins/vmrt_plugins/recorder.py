"""The ``recorder`` plugin: record the session's key expressions to an MCAP file.

The launcher adds a node ``recorder`` with this plugin when the config's
``recording.enabled`` is true (or ``vmrt up --record FILE``); its params are the
``recording`` section. On SIGTERM the file is finalized (summary, indexes, statistics);
after a SIGKILL, ``vmrt bag recover FILE`` salvages every finished chunk. A sample that
cannot be recorded is counted and skipped; a file that cannot be written (a full disk)
stops the node at once with one error line and exit status 1.
"""

from __future__ import annotations

from vmrt.config import RecordingSettings
from vmrt.hookspecs import hookimpl
from vmrt.plugin import plugin


@hookimpl
def vmrt_config_validate(config, plugins):
    """A recording that cannot be written is a config error (else the session runs unrecorded)."""
    problems = []
    for n in config.enabled_nodes():
        if n.plugin != "recorder":
            continue
        try:
            why = RecordingSettings.model_validate(n.params).unwritable(config.namespace)
        except ValueError:
            continue  # the params' own errors are reported by the plugin-level validation
        if why:
            problems.append(f"{config.source}: nodes.{n.name}.params.path: {why}")
    return problems


@plugin(name="recorder", params=RecordingSettings, early=True)
def recorder(node, params: RecordingSettings):
    """Record the selected key expressions to MCAP (Foxglove schemas + exact vmrt form)."""
    from vmrt.recording.session import start_recording

    sr = start_recording(node.subscribe_raw, params, namespace=node.namespace, metadata={"node": node.name},
                         on_failure=lambda e: node.stop())  # a file that cannot be written: stop, report, exit 1
    node.log.info("recording %s to %s", ", ".join(params.topics), sr.recorder.path)
    try:
        for _ev in node.events():
            pass
    finally:
        sr.stop()  # raises the writer's VmrtError (the node process logs it and exits 1)
        rec = sr.recorder
        gaps = sum(s.gaps for s in rec.stats.values())
        node.log.info("recorded %d messages on %d keys to %s (%d missing by seq, %d dropped for a full backlog, "
                      "%d not vmrt messages, %d that could not be written, max backlog %d messages / %.1f MB)",
                      rec.written, len(rec.stats), rec.path, gaps, sum(sr.dropped.values()),
                      sum(rec.errors.values()), sum(rec.untranscodable.values()), sr.max_backlog,
                      sr.max_backlog_bytes_seen / 1e6)
