"""``vmrt record``, ``vmrt replay`` and ``vmrt bag info|recover``: recordings."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import typer
from rich.table import Table

from vmrt.cli.common import ConnectOpt, NamespaceOpt, out
from vmrt.config import RecordingSettings

_REC = RecordingSettings.model_fields  # `vmrt record`'s defaults and help are the recording settings'

bag_app = typer.Typer(help="Inspect and repair MCAP recordings.", no_args_is_help=True)


def _stop_on_signals(stop: threading.Event) -> dict:
    return {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}


def record(
    keys: list[str] | None = typer.Argument(None, help="Key patterns to record (default **)."),
    output: Path = typer.Option(..., "--output", "-o", help="MCAP file to write ({namespace}, {time} expand)."),
    exclude: list[str] | None = typer.Option(None, "--exclude", "-x", help="Key patterns left out."),
    duration: float | None = typer.Option(None, "--duration", "-t", help="Stop after this many seconds."),
    compression: str = typer.Option(_REC["compression"].default, "--compression", help="zstd | lz4 | none"),
    chunk_size: int = typer.Option(_REC["chunk_size"].default, "--chunk-size",
                                   help=_REC["chunk_size"].description),
    flush_period_s: float = typer.Option(_REC["flush_period_s"].default, "--flush-period-s",
                                         help=_REC["flush_period_s"].description),
    max_backlog_mb: float = typer.Option(_REC["max_backlog_mb"].default, "--max-backlog-mb",
                                         help=_REC["max_backlog_mb"].description),
    namespace: str = NamespaceOpt,
    connect: list[str] | None = ConnectOpt,
) -> None:
    """Record key expressions of a running session to an MCAP file, until Ctrl-C."""
    import functools

    import pydantic

    from vmrt import bus
    from vmrt.errors import VmrtError
    from vmrt.recording.session import start_recording

    try:
        settings = RecordingSettings(path=str(output), topics=list(keys or ["**"]), exclude=list(exclude or []),
                                     compression=compression, chunk_size=chunk_size, flush_period_s=flush_period_s,
                                     max_backlog_mb=max_backlog_mb)
    except pydantic.ValidationError as e:
        raise VmrtError("; ".join(f"--{str(x['loc'][0]).replace('_', '-')}: {x['msg']}" for x in e.errors())) from None
    session = bus.open_session(bus.tool_settings(namespace, connect))
    try:
        sr = start_recording(functools.partial(bus.subscribe_raw, session, namespace), settings,
                             namespace=namespace, metadata={"node": "vmrt record"})
    except BaseException:
        session.close()
        raise
    rec, path = sr.recorder, sr.recorder.path
    stop = threading.Event()
    old = _stop_on_signals(stop)
    try:
        out.print(f"[vmrt] recording {', '.join(sr.topics)} to {path} (Ctrl-C to stop)", markup=False)
        stop.wait(duration)
    finally:
        sr.stop()
        session.close()
        for s, h in old.items():
            signal.signal(s, h)
    gaps = sum(s.gaps for s in rec.stats.values())
    dropped = sum(sr.dropped.values())
    out.print(f"[vmrt] {path}: {sr.received} messages on {len(rec.stats)} keys, {gaps} missing by seq"
              + (f", {dropped} dropped by the recorder (backlog over {max_backlog_mb:g} MB)" if dropped else ""),
              markup=False)


def replay(
    file: Path = typer.Argument(..., help="The MCAP recording."),
    rate: float = typer.Option(1.0, "--rate", "-r", help="Time scale (2 = twice as fast)."),
    loop: bool = typer.Option(False, "--loop", help="Start over at the end."),
    start: float = typer.Option(0.0, "--start", help="Seconds into the recording to start at."),
    topics: list[str] | None = typer.Option(None, "--topics", "-k", help="Recorded key patterns to publish."),
    exclude: list[str] | None = typer.Option(None, "--exclude", "-x", help="Key patterns left out."),
    check: Path | None = typer.Option(None, "--check", help="Re-run CONFIG's plugins on the recording and "
                                                               "compare their outputs with the recorded ones."),
    drop: list[str] | None = typer.Option(None, "--drop", help="With --check: also leave out these nodes."),
    atol: float = typer.Option(1e-6, "--atol", help="With --check: absolute tolerance of numbers."),
    rtol: float = typer.Option(1e-6, "--rtol", help="With --check: relative tolerance of numbers."),
    max_shift: int = typer.Option(5, "--max-shift", help="With --check: how many messages the two runs' "
                                                         "streams may start apart."),
    ignore: list[str] | None = typer.Option(None, "--ignore", help="With --check: fields not compared "
                                                                       "(default stamp, seq; a message's "
                                                                       "wall-time fields never are)."),
    namespace: str | None = typer.Option(None, "--namespace", "-N", help="Publish under this namespace "
                                                                            "(default: the recorded one)."),
    connect: list[str] | None = ConnectOpt,
) -> None:
    """Publish a recording back on its key expressions with its original timing."""
    from vmrt.recording.reader import Recording

    rec = Recording(file)
    if check is not None:
        from vmrt.recording.check import run_check

        code = run_check(file, check, rate=rate, drop=list(drop or []), atol=atol, rtol=rtol,
                         ignore=list(ignore) if ignore else None, console=out, max_shift=max_shift)
        raise typer.Exit(code)
    from vmrt import bus
    from vmrt.recording.session import Replayer

    ns = namespace or rec.namespace or "nao"
    if connect or bus.read_session_file(ns):
        settings = bus.tool_settings(ns, connect)
    else:  # no session running: listen on loopback so that one can join
        settings = bus.ZenohSettings(mode="peer", listen=[f"tcp/127.0.0.1:{bus.free_tcp_port()}"])
        out.print(f"[vmrt] no running session for {ns!r}: publishing on {settings.listen[0]}", markup=False)
    session = bus.open_session(settings)
    publisher = bus.RawPublisher(session, ns)
    stop = threading.Event()
    old = _stop_on_signals(stop)
    try:
        rp = Replayer(publisher.put, rec, namespace=ns, rate=rate, loop=loop, start_s=start, topics=topics,
                      exclude=exclude, stop=stop)
        out.print(f"[vmrt] replaying {file} ({len(rp.keys)} keys) at rate {rate:g} under vmrt/{ns}", markup=False)
        time.sleep(0.3)  # let subscribers' interest reach us
        st = rp.run()
    finally:
        publisher.close()
        session.close()
        for s, h in old.items():
            signal.signal(s, h)
    out.print(f"[vmrt] published {sum(st.published.values())} messages in {st.duration_s:.2f} s "
              f"(max lag {st.max_lag_s * 1e3:.1f} ms)", markup=False)


@bag_app.command("info")
def info_command(file: Path = typer.Argument(..., help="The MCAP recording."),
                 all_: bool = typer.Option(False, "--all", help="Also list the exact (/.vmrt/...) channels."),
                 as_json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """Channels, schemas, message counts, rates and duration of a recording."""
    import json

    from vmrt.recording.reader import Recording

    rec = Recording(file)
    info = rec.info()
    if as_json:
        out.print_json(json.dumps(info))
        return
    dur = info["duration_s"]
    out.print(f"{file}: {'finalized' if rec.finalized else 'NOT finalized (run `vmrt bag recover`)'}, "
              f"namespace {info['namespace'] or '?'}, {info['messages']} messages, duration {dur:.3f} s, "
              f"{info['size_bytes'] / 1e6:.1f} MB")
    for c in info["corrupt_chunks"]:
        out.print(f"  corrupt chunk at byte {c['offset']}: skipped when read ({c['why']})", style="yellow",
                  markup=False)
    t = Table(title="channels")
    numbers = ("count", "Hz", "missing (seq)", "dropped (backlog)")
    for c in ("topic", "vmrt type", "schema", "encoding") + numbers:
        t.add_column(c, justify="right" if c in numbers else "left")
    for c in info["channels"]:
        if c["role"] == "exact" and not all_:
            continue
        t.add_row(c["topic"], c["type"], c["schema"], c["message_encoding"], str(c["count"]), f"{c['hz']:.2f}",
                  "" if c["missing"] is None else str(c["missing"]), "" if c["dropped"] is None else str(c["dropped"]))
    out.print(t)


@bag_app.command("recover")
def recover_command(
    file: Path = typer.Argument(..., help="A recording that was not finalized."),
    output: Path | None = typer.Option(None, "--output", "-o", help="Where to write (default FILE.recovered.mcap)."),
) -> None:
    """Salvage every complete chunk of a recording whose recorder was killed."""
    from vmrt.recording.recover import recover

    dst = output or file.with_suffix(".recovered.mcap")
    r = recover(file, dst)
    lost = r.size - r.stopped_at
    out.print(f"[vmrt] {r.output}: {r.messages} messages from {r.chunks} chunks"
              + (f", {r.corrupt} corrupt chunks skipped" if r.corrupt else "")
              + ("" if r.complete else f"; stopped at byte {r.stopped_at} of {r.size} ({lost} bytes lost: {r.reason})"),
              markup=False)
