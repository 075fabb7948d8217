"""Zenoh sessions: one place that turns vmrt's Zenoh settings into a session.

Key expressions are ``vmrt/<namespace>/<suffix>``; node liveliness tokens are
``vmrt/<namespace>/@node/<name>``, node status messages ``vmrt/<namespace>/@status/<name>``.

The embedded default (no settings given) is a peer on loopback: multicast scouting off,
the launcher listening on ``tcp/127.0.0.1:<free port>``, every node listening on an
ephemeral loopback port and connecting to the launcher, gossip discovering the rest, so
peers talk directly and nothing listens on a non-loopback interface.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field
from pathlib import Path

from vmrt import codec
from vmrt.errors import VmrtError

ROOT = "vmrt"
LIVELINESS = "@node"
SERVICES = "@service"  # a liveliness token per service a node serves: vmrt/<ns>/@service/<key suffix>
STATUS = "@status"


def key(namespace: str, suffix: str) -> str:
    """The full key expression of a topic ``suffix`` in ``namespace``."""
    return f"{ROOT}/{namespace}/{suffix.strip('/')}"


def suffix_of(namespace: str, full_key: str) -> str:
    prefix = f"{ROOT}/{namespace}/"
    return full_key[len(prefix):] if full_key.startswith(prefix) else full_key


def full_key(namespace: str, pattern: str) -> str:
    """``pattern`` under ``vmrt/<namespace>/``, unless it is already a full ``vmrt/...`` key."""
    return pattern if pattern.startswith(ROOT + "/") else key(namespace, pattern)


@dataclass(frozen=True, slots=True)
class RawSample:
    """A sample as it crossed the bus, not decoded: its full key, the header (the Zenoh
    attachment, empty if none) and the payload bytes (one copy out of Zenoh's buffer)."""

    key: str
    header: bytes
    payload: bytes


def subscribe_raw(session, namespace: str, pattern: str, callback):
    """Subscribe ``callback(RawSample)`` to ``pattern`` (relative to the namespace, or a full
    key); called on Zenoh's thread. Returns the subscriber (``undeclare()`` it)."""

    def on_sample(sample) -> None:
        att = sample.attachment
        callback(RawSample(str(sample.key_expr), att.to_bytes() if att is not None else b"", sample.payload.to_bytes()))

    return session.declare_subscriber(full_key(namespace, pattern), on_sample)


class RawPublisher:
    """``put(suffix, header, payload)``: publish bytes as they are (a recording's, replayed),
    one Zenoh publisher per key, declared on first use or ahead by :meth:`declare`;
    :meth:`close` undeclares them."""

    def __init__(self, session, namespace: str) -> None:
        self.session = session
        self.namespace = namespace
        self._pubs: dict[str, object] = {}

    def declare(self, suffix: str, *, block: bool = False) -> None:
        """Declare the publisher of ``suffix`` now (its first sample then does not race the
        subscribers' discovery of a publisher declared a moment before it). ``block``: when
        the link is congested, wait instead of dropping (Zenoh's congestion control)."""
        import zenoh

        if suffix in self._pubs:
            return
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pubs[suffix] = self.session.declare_publisher(full_key(self.namespace, suffix), congestion_control=cc)

    def put(self, suffix: str, header: bytes, payload: bytes) -> None:
        pub = self._pubs.get(suffix)
        if pub is None:
            self.declare(suffix)
            pub = self._pubs[suffix]
        pub.put(payload, attachment=header)

    def close(self) -> None:
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs.clear()


def node_alive(session, namespace: str, name: str, timeout: float = 1.0) -> bool:
    """True if node ``name``'s liveliness token is on the bus."""
    replies = session.liveliness().get(key(namespace, f"{LIVELINESS}/{name}"), timeout=timeout)
    return any(r.ok is not None for r in replies)


def service_available(session, namespace: str, suffix: str, timeout: float = 1.0) -> bool:
    """True if some node serves ``suffix`` (its service liveliness token is on the bus)."""
    replies = session.liveliness().get(key(namespace, f"{SERVICES}/{suffix.strip('/')}"), timeout=timeout)
    return any(r.ok is not None for r in replies)


def decode_sample(sample, where: str | None = None):
    """The vmrt message in a Zenoh sample or query (header in the attachment, blob in the
    payload); raises :class:`vmrt.errors.DecodeError` naming the key when it is not one."""
    att = sample.attachment
    payload = sample.payload
    # the key expression is formatted only into an error message, never on success
    return codec.decode(att.to_bytes() if att is not None else b"", payload if payload is not None else b"",
                        where=where or sample.key_expr)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@dataclass
class ZenohSettings:
    """What a process needs to join the session (a plain, JSON-able record)."""

    mode: str = "peer"  # peer | client | router
    listen: list[str] = field(default_factory=list)  # exactly these (see zenoh_config)
    connect: list[str] = field(default_factory=list)
    config_file: str | None = None  # a Zenoh JSON5 config (TLS, ACL, ...): what vmrt sets is in zenoh_config
    multicast_scouting: bool = False
    shared_memory: bool = True  # Zenoh's own default; False really turns it off
    #: Zenoh user/password authentication: {"user", "password", "dictionary_file"}, any of
    #: them absent (the session's credentials, see :func:`new_credentials` and
    #: :func:`outward_auth`), or None
    auth: dict | None = None

    def to_json(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, d: dict) -> ZenohSettings:
        return cls(**d)


def load_config_file(path: str | Path):
    """The Zenoh config in ``path`` (JSON5, JSON or YAML, as Zenoh reads it); a missing or
    invalid file is a one-line VmrtError naming it."""
    import zenoh

    p = Path(path).expanduser()
    if not p.is_file():
        raise VmrtError(f"zenoh.config_file: {p} does not exist")
    try:
        return zenoh.Config.from_file(str(p))
    except Exception as e:
        raise VmrtError(f"zenoh.config_file: {p}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None


def _get(conf, key: str):
    return json.loads(conf.get_json(key))


def _endpoints(value, mode: str) -> list:
    """Endpoints of a Zenoh ``listen``/``connect`` value: a list, or a list per mode."""
    if isinstance(value, dict):
        value = value.get(mode)
    return list(value or [])


def config_file_endpoints(path: str | Path | None, mode: str) -> tuple[list, list]:
    """The (listen, connect) endpoints config file ``path`` gives for ``mode``; a list is
    empty when the file gives none (Zenoh's built-in listen default, ``tcp/[::]:7447`` on
    every interface, is not the file's). ``([], [])`` without a file."""
    import zenoh

    if not path:
        return [], []
    conf = load_config_file(path)
    listen = _get(conf, "listen/endpoints")
    listen = [] if listen == _get(zenoh.Config(), "listen/endpoints") else _endpoints(listen, mode)
    return listen, _endpoints(_get(conf, "connect/endpoints"), mode)


#: Zenoh's TLS files and the user/password dictionary: keys of a config file that name files
CONFIG_FILE_PATHS = tuple(f"transport/link/tls/{k}" for k in (
    "root_ca_certificate", "listen_private_key", "listen_certificate", "connect_private_key",
    "connect_certificate")) + ("transport/auth/usrpwd/dictionary_file",)


def config_file_problems(path: str | Path, *, vmrt_sets_auth: bool) -> list[str]:
    """What is wrong with config file ``path`` for a session's processes, one line each:
    unreadable by Zenoh, a file it names that does not exist (relative paths are Zenoh's:
    from the working directory), or user/password settings where vmrt sets them
    (``zenoh.auth: session`` or ``zenoh.credentials_file``, see :func:`zenoh_config`)."""
    try:
        conf = load_config_file(path)
    except VmrtError as e:
        return [str(e).removeprefix("zenoh.config_file: ")]
    problems = []
    for k in CONFIG_FILE_PATHS:
        v = _get(conf, k)
        if isinstance(v, str) and not Path(v).expanduser().is_file():
            problems.append(f"{path}: {k}: no such file {v} (Zenoh reads it from {Path.cwd()})")
    usrpwd = _get(conf, "transport/auth/usrpwd")
    if vmrt_sets_auth and any(usrpwd.get(k) for k in ("user", "password", "dictionary_file")):
        problems.append(f"{path}: transport/auth/usrpwd: vmrt sets it (zenoh.auth: session; a router's user and "
                        "password: zenoh.credentials_file): remove it from the file, or set zenoh.auth: none")
    return problems


def zenoh_config(s: ZenohSettings):
    """A ``zenoh.Config`` for these settings: the config file's (if any), with vmrt's keys.

    What vmrt sets over the file, and only this (docs/runtime.md, "Several machines"):
    ``mode``; ``listen/endpoints`` and ``connect/endpoints``: exactly ``s.listen`` and
    ``s.connect`` (every process listens and connects where vmrt says; the launcher and `vmrt
    router` add the file's own endpoints to theirs, see :func:`config_file_endpoints`);
    ``scouting/multicast/enabled``: ``s.multicast_scouting`` (off); ``timestamping/enabled``:
    on (latched outputs need it); ``transport/shared_memory/enabled``: off when
    ``s.shared_memory`` is False, else the file's; ``transport/auth/usrpwd``: ``s.auth`` when
    given, else the file's; ``scouting/gossip/autoconnect_strategy``: peers link to each
    other from one side (``greater-zid``) unless the file says otherwise. TLS, access
    control and everything else are the file's."""
    import zenoh

    conf = load_config_file(s.config_file) if s.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(s.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(s.multicast_scouting))
    conf.insert_json5("listen/endpoints", json.dumps(list(s.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
    if not s.shared_memory:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    # samples carry an HLC timestamp: latched outputs (Zenoh's advanced publisher cache) need it
    conf.insert_json5("timestamping/enabled", "true")
    if _get(conf, "scouting/gossip/autoconnect_strategy") is None:
        # of two peers that learn of each other by gossip only one opens the link: with both
        # opening at once ("always", Zenoh's default) 6 of 24 trials of four peers joining a
        # hub left a pair unlinked for good, each missing the other's messages (peers do not
        # relay for each other); with greater-zid none of 24 did
        conf.insert_json5("scouting/gossip/autoconnect_strategy", json.dumps(
            {"peer": {"to_router": "always", "to_peer": "greater-zid"}}))
    if s.auth:  # the links this process opens present user/password; those it accepts must match the dictionary
        conf.insert_json5("transport/auth/usrpwd", json.dumps(
            {k: s.auth[k] for k in ("user", "password", "dictionary_file") if s.auth.get(k)}))
    return conf


def open_session(s: ZenohSettings):
    """Open a Zenoh session; a bad endpoint or config is a one-line VmrtError. With
    ``RUST_LOG`` set (Zenoh's convention, e.g. ``RUST_LOG=warn``) Zenoh's own log goes to
    stdout: why a link was refused, from this side."""
    import zenoh

    if os.environ.get("RUST_LOG"):
        zenoh.try_init_log_from_env()
    try:
        return zenoh.open(zenoh_config(s))
    except VmrtError:
        raise
    except Exception as e:
        raise VmrtError(f"zenoh: could not open a {s.mode} session (listen {s.listen}, connect {s.connect}): "
                        f"{e}") from None


def joined(session, timeout: float) -> bool:
    """True once ``session`` has a link to a router or a peer (within ``timeout`` seconds)."""
    import time

    t_end = time.monotonic() + timeout
    while True:
        if session.info.routers_zid() or session.info.peers_zid():
            return True
        if time.monotonic() >= t_end:
            return False
        time.sleep(0.05)


# --------------------------------------------------------------------------- session files
# A running `vmrt up` writes where it listens, and the session's credentials, into a file
# only its user can read, so that `vmrt topics/echo/hz/record/goto` of the same user find
# and join it; nobody else can (docs/security.md).


def session_dir() -> Path:
    """Where sessions leave their files: $XDG_RUNTIME_DIR/vmrt/sessions or ~/.cache/vmrt/sessions,
    made private to the user (0700)."""
    base = os.environ.get("XDG_RUNTIME_DIR") or os.path.join(os.path.expanduser("~"), ".cache")
    d = Path(base) / "vmrt" / "sessions"
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(d, 0o700)
    return d


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` readable and writable by the owner only (atomically)."""
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def new_credentials(namespace: str, pid: int) -> dict:
    """Fresh credentials for one session: a user and a random password, and the Zenoh
    dictionary file (0600) that makes every link of the session demand them."""
    import secrets

    user, password = f"vmrt-{namespace}", secrets.token_urlsafe(24)
    path = session_dir() / f"{namespace}.{pid}.auth"
    _write_private(path, f"{user}:{password}\n")
    return {"user": user, "password": password, "dictionary_file": str(path)}


def read_credentials(path: str | Path) -> dict:
    """The user and password in a file of one ``user:password`` line, private to its owner
    (as ssh wants its keys)."""
    p = Path(path).expanduser()
    try:
        mode = p.stat().st_mode
        text = p.read_text()
    except OSError as e:
        raise VmrtError(f"zenoh.credentials_file: {p}: {e.strerror}") from None
    if mode & 0o077:
        raise VmrtError(f"zenoh.credentials_file: {p} can be read by other users (mode {mode & 0o777:o}): "
                        f"chmod 600 {p}")
    lines = [x.strip() for x in text.splitlines() if x.strip()]
    user, _, password = lines[0].partition(":") if len(lines) == 1 else ("", "", "")
    if not user.strip() or not password.strip():
        raise VmrtError(f"zenoh.credentials_file: {p}: expected one line USER:PASSWORD (this host's, as the "
                        "router's dictionary lists it)")
    return {"user": user.strip(), "password": password.strip()}


def outward_auth(session: dict | None, credentials_file: str | None) -> dict | None:
    """What a process that links to other machines presents and demands: this host's user
    and password (``zenoh.credentials_file``, as the router's dictionary lists them), and
    the session's own dictionary for whoever joins it. Without a credentials file it
    presents nothing (a router that asks for no password lets it in; one that asks refuses
    it, and the launcher says so) and still demands the session's credentials."""
    if not session and not credentials_file:
        return None
    host = read_credentials(credentials_file) if credentials_file else {}
    return {**host, "dictionary_file": session["dictionary_file"] if session else None}


def write_session_file(namespace: str, endpoints: list[str], pid: int, auth: dict | None = None) -> Path:
    p = session_dir() / f"{namespace}.json"
    _write_private(p, json.dumps({"namespace": namespace, "endpoints": endpoints, "pid": pid, "auth": auth}))
    return p


def read_session_file(namespace: str) -> dict | None:
    """The record of a live `vmrt up` for ``namespace`` (endpoints, pid, auth), or None."""
    p = session_dir() / f"{namespace}.json"
    try:
        d = json.loads(p.read_text())
        os.kill(int(d["pid"]), 0)
        d["endpoints"] = list(d["endpoints"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return d


def remove_session_file(namespace: str, pid: int) -> None:
    p = session_dir() / f"{namespace}.json"
    try:
        d = json.loads(p.read_text())
        if d.get("pid") == pid:
            p.unlink()
    except (OSError, ValueError):
        pass
    (session_dir() / f"{namespace}.{pid}.auth").unlink(missing_ok=True)


def tool_settings(namespace: str, connect: list[str] | None) -> ZenohSettings:
    """Settings for a command-line tool joining a session: the session file's endpoints and
    credentials, or ``--connect`` endpoints (with the session file's credentials if any). A
    tool is a Zenoh client of the launcher: it listens on nothing, and the launcher forwards
    the whole session to it from the start (a peer would have to wait to be linked to every
    node by gossip)."""
    rec = read_session_file(namespace)
    endpoints = connect or (rec["endpoints"] if rec else None)
    if not endpoints:
        raise VmrtError(
            f"no running vmrt session for namespace {namespace!r} (start one with `vmrt up CONFIG`, "
            "or pass --connect tcp/HOST:PORT)"
        )
    return ZenohSettings(mode="client", listen=[], connect=endpoints, auth=rec.get("auth") if rec else None)
