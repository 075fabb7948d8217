"""A session admits only its own processes and its user's tools (docs/security.md): every
link demands the session's credentials, which only the launcher, its nodes and the user's
private session file hold."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from vmrt import bus, codec
from vmrt import messages as m

RT = Path(__file__).parent / "assets" / "runtime"


@pytest.fixture()
def session():
    """The example pipeline (ticker -> relay -> counter, a `count` service) under vmrt up."""
    ns = f"sec{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "vmrt", "up", str(RT / "pipeline.yaml"), "--no-table",
                             "--set", f"namespace={ns}", "--set", "zenoh.auth=session", "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(x.rstrip() for x in proc.stdout), daemon=True).start()
    t_end = time.monotonic() + 30
    while sum("running (pid" in x for x in lines) < 3 and time.monotonic() < t_end:
        time.sleep(0.1)
    assert sum("running (pid" in x for x in lines) == 3, "\n".join(lines)
    yield ns, lines
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(30)


def _raw_client(endpoints: list[str], auth: dict | None = None):
    """A plain Zenoh peer that knows the session's endpoint (anyone can read the port)."""
    return bus.open_session(bus.ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=endpoints, auth=auth))


def test_the_session_file_and_credentials_are_private_to_the_user(session):
    ns, _ = session
    d = bus.session_dir()
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    rec = bus.read_session_file(ns)
    assert rec and rec["auth"]["user"] == f"vmrt-{ns}" and len(rec["auth"]["password"]) >= 24
    for f in (d / f"{ns}.json", Path(rec["auth"]["dictionary_file"])):
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f


def test_a_client_without_the_credentials_can_neither_listen_nor_publish_nor_query(session):
    ns, lines = session
    rec = bus.read_session_file(ns)
    for auth in (None, {**rec["auth"], "password": "wrong-password-of-the-right-length"}):
        intruder = _raw_client(rec["endpoints"], auth)
        got: list[str] = []
        try:
            intruder.declare_subscriber(bus.key(ns, "**"), lambda s, got=got: got.append(str(s.key_expr)))
            header, payload = codec.encode(m.Event(kind="intruder", text="forged tick"))
            for _ in range(10):
                intruder.put(bus.key(ns, "example/ticks"), payload, attachment=header)
                time.sleep(0.1)
            replies = list(intruder.get(bus.key(ns, "example/count"), timeout=2.0))
        finally:
            intruder.close()
        # it hears only its own ten puts (Zenoh delivers them locally): nothing of the session's
        assert got == [bus.key(ns, "example/ticks")] * 10 and replies == [], (auth is None, got[:12], len(replies))
    # the session's own tools (same user: the session file) work, and saw no forged tick
    with_creds = _raw_client(rec["endpoints"], rec["auth"])
    try:
        relayed: list[m.Event] = []
        with_creds.declare_subscriber(bus.key(ns, "example/relayed"),
                                      lambda s: relayed.append(bus.decode_sample(s)))
        t_end = time.monotonic() + 10
        while len(relayed) < 5 and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        with_creds.close()
    assert len(relayed) >= 5 and all(e.kind == "tick" for e in relayed)
    echo = subprocess.run([sys.executable, "-m", "vmrt", "echo", "example/relayed", "-N", ns, "-n", "3"],
                          capture_output=True, text=True, timeout=60)
    assert echo.returncode == 0 and echo.stdout.count("vmrt.Event") == 3, echo.stdout + echo.stderr
    topics = subprocess.run([sys.executable, "-m", "vmrt", "topics", "-N", ns, "--json"], capture_output=True,
                            text=True, timeout=60)
    assert {t["key"].rsplit("/", 1)[-1] for t in json.loads(topics.stdout)} >= {"ticks", "relayed"}


def test_credentials_are_gone_when_the_session_ends(tmp_path):
    ns = f"secend{os.getpid()}"
    r = subprocess.run([sys.executable, "-m", "vmrt", "up", str(RT / "pipeline.yaml"), "--no-table",
                        "--set", f"namespace={ns}", "--set", "zenoh.auth=session", "--duration", "3"],
                       capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout
    assert bus.read_session_file(ns) is None
    assert not list(bus.session_dir().glob(f"{ns}.*"))
