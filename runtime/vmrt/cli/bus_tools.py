"""``vmrt echo``, ``vmrt hz``, ``vmrt topics``, ``vmrt router``: looking at a running session."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import typer
from rich.table import Table

from vmrt.cli.common import ConnectOpt, NamespaceOpt, out, tool_session


@contextlib.contextmanager
def _listening(namespace: str, connect: list[str] | None, key_expr: str, callback):
    """Join the session, subscribe ``callback`` to ``key_expr``; Ctrl-C ends the block
    quietly; the subscription and session are closed on the way out."""
    session = tool_session(namespace, connect)
    sub = session.declare_subscriber(key_expr, callback)
    try:
        yield
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()


def _full_key(namespace: str, k: str) -> str:
    from vmrt import bus

    return k if k.startswith(bus.ROOT + "/") else bus.key(namespace, k)


def summarize(msg) -> str:
    """One line of a decoded message: arrays by shape, blobs by size."""
    import dataclasses

    import numpy as np

    parts = []
    for f in dataclasses.fields(msg):
        if f.name in ("stamp", "seq"):
            continue
        v = getattr(msg, f.name)
        if isinstance(v, (bytes, bytearray)):
            s = f"<{len(v)} bytes>"
        elif isinstance(v, np.ndarray):
            s = (np.array2string(v, precision=3, separator=",", threshold=8)
                 if v.size <= 8 else f"<{v.dtype} {'x'.join(map(str, v.shape))}>")
        elif isinstance(v, float):
            s = f"{v:.4g}"
        elif isinstance(v, list) and len(v) > 12:
            s = f"[{len(v)} items]"
        else:
            s = repr(v) if not hasattr(v, "TYPE") else f"<{v.TYPE}>"
        parts.append(f"{f.name}={s}")
    return f"{msg.TYPE} seq={msg.seq} stamp={msg.stamp:.3f} " + " ".join(parts)



def echo(
    key: str = typer.Argument(..., help="Key suffix (camera/top/image) or full key expression; wildcards allowed."),
    count: int = typer.Option(0, "--count", "-n", help="Stop after N messages (0: never)."),
    duration: float | None = typer.Option(None, "--duration", "-t", help="Stop after this many seconds."),
    namespace: str = NamespaceOpt,
    connect: list[str] | None = ConnectOpt,
) -> None:
    """Print the messages on a key expression, decoded, one line each."""
    import queue

    from vmrt import bus
    from vmrt.errors import DecodeError

    q: queue.SimpleQueue = queue.SimpleQueue()
    n, t_end = 0, None if duration is None else time.monotonic() + duration
    with _listening(namespace, connect, _full_key(namespace, key), q.put):
        while (count == 0 or n < count) and (t_end is None or time.monotonic() < t_end):
            try:
                sample = q.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                line = summarize(bus.decode_sample(sample))
            except DecodeError as e:
                line = f"<undecodable: {e}>"
            out.print(f"{sample.key_expr}: {line}", soft_wrap=True, markup=False)
            n += 1



def hz(
    key: str = typer.Argument(..., help="Key suffix or full key expression."),
    duration: float | None = typer.Option(None, "--duration", "-t", help="Stop after this many seconds."),
    window: int = typer.Option(100, "--window", "-w", help="Intervals averaged."),
    namespace: str = NamespaceOpt,
    connect: list[str] | None = ConnectOpt,
) -> None:
    """Print the rate of messages on a key expression once a second."""
    import collections
    import threading

    import numpy as np

    stamps: collections.deque = collections.deque(maxlen=window + 1)
    lock = threading.Lock()

    def on(_s):
        with lock:
            stamps.append(time.monotonic())

    t_end = None if duration is None else time.monotonic() + duration
    with _listening(namespace, connect, _full_key(namespace, key), on):
        while t_end is None or time.monotonic() < t_end:
            time.sleep(1.0 if t_end is None else max(0.0, min(1.0, t_end - time.monotonic())))
            with lock:
                ts = np.array(stamps)
            if len(ts) < 2:
                out.print(f"{key}: no messages")
                continue
            d = np.diff(ts)
            out.print(f"{key}: {1.0 / d.mean():.2f} Hz  min {d.min() * 1e3:.1f} ms  max {d.max() * 1e3:.1f} ms  "
                      f"std {d.std() * 1e3:.2f} ms  window {len(d)}")



def topics(
    duration: float = typer.Option(2.0, "--duration", "-t", help="Seconds to listen."),
    all_: bool = typer.Option(False, "--all", help="Include the runtime's own @status keys."),
    namespace: str = NamespaceOpt,
    connect: list[str] | None = ConnectOpt,
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """List the live key expressions with their message types and rates."""
    import threading

    from vmrt import bus, codec

    stats: dict[str, list] = {}
    lock = threading.Lock()

    def on(s):
        k = str(s.key_expr)
        att = s.attachment.to_bytes() if s.attachment is not None else b""
        with lock:
            st = stats.setdefault(k, [0, 0, "?"])
            st[0] += 1
            st[1] += len(att) + len(s.payload)
            if st[2] == "?":
                st[2] = codec.peek_type(att) or "<not vmrt>"

    with _listening(namespace, connect, bus.key(namespace, "**"), on):
        time.sleep(duration)
    rows = sorted((k, n, b, t) for k, (n, b, t) in stats.items() if all_ or f"/{bus.STATUS}/" not in k)
    if as_json:
        out.print_json(json.dumps([{"key": k, "type": t, "hz": n / duration, "kB_s": b / duration / 1e3}
                                   for k, n, b, t in rows]))
        return
    tb = Table(title=f"live keys in vmrt/{namespace} over {duration:g} s")
    for c in ("key", "type", "Hz", "kB/s"):
        tb.add_column(c, justify="right" if c in ("Hz", "kB/s") else "left")
    for k, n, b, t in rows:
        tb.add_row(bus.suffix_of(namespace, k), t, f"{n / duration:.1f}", f"{b / duration / 1e3:.1f}")
    out.print(tb)



#: Zenoh's log for `vmrt router` (RUST_LOG-style; the RUST_LOG variable wins): warnings, and
#: who is let in or refused (TLS handshakes, user/password, access-control subjects)
ROUTER_LOG = ("warn,zenoh_transport::unicast::establishment::accept=debug,zenoh_link_tls::unicast=debug,"
              "zenoh::net::routing::interceptor::access_control=info")
#: add to --log to see every access-control decision ("... is unauthorized to put on KEY"):
#: one line per message, for setting up rules rather than for a busy session
ACL_TRACE = "zenoh::net::routing::interceptor::access_control=trace"


def router(
    listen: list[str] | None = typer.Option(None, "--listen", "-l",
                                               help="Endpoint(s) to listen on (default: the --zenoh-config file's, "
                                                    "else tcp/127.0.0.1:7447; tcp/0.0.0.0:7447 accepts other "
                                                    "machines)."),
    connect: list[str] | None = typer.Option(None, "--connect", "-e", help="Other routers to connect to."),
    zenoh_config: Path | None = typer.Option(None, "--zenoh-config",
                                                help="Zenoh JSON5 config (TLS, user/password, access control)."),
    log: str = typer.Option(ROUTER_LOG, "--log", help="Zenoh's log filter, RUST_LOG syntax (RUST_LOG wins); "
                                                      f"add ,{ACL_TRACE} to see every access-control decision."),
    duration: float | None = typer.Option(None, "--duration", "-t", help="Stop after this many seconds."),
) -> None:
    """Run a Zenoh router, so that sessions on several machines meet."""
    import os
    import signal
    import sys
    import threading

    import zenoh

    from vmrt import bus
    from vmrt.bus import ZenohSettings, open_session

    if not sys.stdout.isatty():
        os.environ.setdefault("NO_COLOR", "1")  # Zenoh's log lines without colour codes in a file
    zenoh.init_log_from_env_or(log)
    config_file = str(zenoh_config) if zenoh_config else None
    their_listen, their_connect = bus.config_file_endpoints(config_file, "router")
    endpoints = list(listen or their_listen or ["tcp/127.0.0.1:7447"])  # --listen, else the file's, else loopback
    settings = ZenohSettings(mode="router", listen=endpoints, config_file=config_file,
                             connect=list(dict.fromkeys([*(connect or []), *their_connect])))
    session = open_session(settings)
    out.print(f"[vmrt] zenoh router {session.zid()} listening on {', '.join(endpoints)}", soft_wrap=True)
    out.print(f"[vmrt] {describe_router(settings)}", soft_wrap=True)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    stop.wait(duration)
    session.close()


def describe_router(settings) -> str:
    """One line: what the router demands of who joins it (TLS, user/password, access control)."""
    import json

    from vmrt import bus

    conf = bus.zenoh_config(settings)
    tls = json.loads(conf.get_json("transport/link/tls"))
    usrpwd = json.loads(conf.get_json("transport/auth/usrpwd"))
    acl = json.loads(conf.get_json("access_control"))
    plain = [e for e in settings.listen if not str(e).startswith(("tls/", "quic/"))]
    parts = [f"TLS{' with client certificates' if tls.get('enable_mtls') else ''}"
             if len(plain) < len(settings.listen) else "no TLS",
             "user/password" if usrpwd.get("dictionary_file") else "no user/password",
             f"access control (default {acl.get('default_permission', 'deny')}, {len(acl.get('rules') or [])} rules)"
             if acl.get("enabled") else "no access control"]
    line = ", ".join(parts)
    exposed = [e for e in plain if not str(e).startswith(("unixsock-stream/", "unixpipe/", "vsock/"))
               and not any(h in str(e) for h in ("127.0.0.1", "[::1]", "localhost"))]
    if exposed:  # TCP on a network: readable on the way; without a password, open to anyone who reaches it
        line += (f"; WARNING: {', '.join(exposed)} is plain TCP on a network: unencrypted"
                 + ("" if usrpwd.get("dictionary_file") else ", and any host that reaches it joins")
                 + " (docs/security.md)")
    return line + "; refusals are logged below (Zenoh's log)"
