"""The launcher behind ``vmrt up``: one OS process per node, supervised.

- Each node runs ``python -m vmrt.process`` in a process group of its own; its output is
  read line by line and printed prefixed with the node's name.
- Health: a node's exit is seen by polling its process (every 50 ms) and its Zenoh
  liveliness token (``vmrt/<ns>/@node/<name>``) shows when it has joined the bus; the
  node's restart policy (never, on-failure, always; bounded, with exponential backoff)
  is applied; the other nodes keep running.
- Shutdown (Ctrl-C, SIGTERM, ``--duration``, or every node done): every node's group gets
  SIGTERM, then after the grace period SIGKILL; the launcher returns only when no child is
  left. Children also get SIGKILL from the kernel if the launcher itself is killed
  (``PR_SET_PDEATHSIG``), so no orphan survives in any case.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from rich.console import Console
from rich.live import Live
from rich.table import Table
from rich.text import Text

from vmrt import bus
from vmrt.bus import ZenohSettings
from vmrt.config import Config, NodeConfig, sim_time_enabled
from vmrt.errors import DecodeError
from vmrt.messages import MissionState, NodeStatus
from vmrt.process import DUMP_STACKS, ENV, LaunchRecord

MISSION_STATE = "mission/state"  # shown under the status table when a node publishes it
EARLY_TIMEOUT_S = 10.0  # how long to wait for an early node (recorder) to join the bus
EARLY_SETTLE_S = 0.3
JOIN_TIMEOUT_S = 5.0  # how long to wait for a zenoh.connect endpoint (a router) before saying it refused us

COLOURS = ["cyan", "magenta", "green", "yellow", "blue", "bright_red", "bright_cyan", "bright_magenta",
           "bright_green", "bright_yellow"]


@dataclass
class NodeProc:
    cfg: NodeConfig
    colour: str
    proc: subprocess.Popen | None = None
    state: str = "pending"  # pending starting running backoff exited failed stopped remote
    restarts: int = 0
    next_start: float = 0.0
    exit_code: int | None = None
    alive_token: bool = False
    status: NodeStatus | None = None
    rate_out: float = 0.0
    rate_in: float = 0.0
    _last: tuple[float, int, int] | None = None
    reader: threading.Thread | None = None
    history: list[str] = field(default_factory=list)  # state transitions, for tests and logs
    last_seen: float = 0.0  # monotonic time of the node's last liveliness or status message
    killed_at_grace: bool = False  # SIGKILLed at shutdown after ignoring SIGTERM (reported, not a failure)
    stop_s: float | None = None  # wall s from SIGTERM at shutdown to its exit (reported when slow)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None


#: a node that needs longer than this to exit after SIGTERM is named at shutdown
SLOW_STOP_S = 1.0


class Launcher:
    """Start, watch and stop the nodes of one config (optionally one host's share)."""

    def __init__(self, cfg: Config, registry, *, host: str | None = None, console: Console | None = None,
                 live_table: bool | None = None, log_level: str = "INFO") -> None:
        self.cfg = cfg
        self.registry = registry
        self.host = host
        self.console = console or Console(stderr=False, highlight=False)
        self.live_table = self.console.is_terminal if live_table is None else live_table
        self.log_level = log_level
        self.sim_time = sim_time_enabled(cfg, registry)
        self.nodes: dict[str, NodeProc] = {}
        for i, n in enumerate(cfg.enabled_nodes()):
            np_ = NodeProc(n, COLOURS[i % len(COLOURS)])
            if host is not None and n.host != host:
                np_.state = "remote"
            self.nodes[n.name] = np_
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._print_lock = threading.Lock()
        self.session = None
        self.endpoints: list[str] = []
        self._handles: list = []
        self.sim_clock: tuple[float, float] | None = None  # (simulated time, real-time factor)
        self.ended_by: NodeProc | None = None  # the ends_session node whose exit ended the session
        self.mission: MissionState | None = None  # the latest mission state, for the table
        self.auth: dict | None = None  # the session's credentials (zenoh.auth: session)
        self._router = False  # this host's Zenoh router: the session reaches other machines

    # -- Zenoh --------------------------------------------------------------------------
    def _launcher_settings(self) -> ZenohSettings:
        """The launcher listens on a private loopback port for its nodes and its user's tools.
        A session that reaches other machines (``zenoh.listen``/``zenoh.connect``, or the
        config file's endpoints) makes it this host's Zenoh router: the one link of the
        session to them, presenting this host's credentials (docs/runtime.md, "Several
        machines"). In client mode it is a client of ``zenoh.connect`` like every node."""
        z = self.cfg.zenoh
        their_listen, their_connect = bus.config_file_endpoints(z.config_file, z.mode)
        listen = list(dict.fromkeys([*z.listen, *their_listen]))
        connect = list(dict.fromkeys([*z.connect, *their_connect]))
        auth = bus.outward_auth(self.auth, z.credentials_file)
        if z.mode == "client":
            return ZenohSettings(mode="client", listen=[], connect=connect, config_file=z.config_file,
                                 shared_memory=z.shared_memory, auth=auth)
        return ZenohSettings(mode="router" if listen or connect else "peer",
                             listen=[f"tcp/127.0.0.1:{bus.free_tcp_port()}", *listen], connect=connect,
                             config_file=z.config_file, shared_memory=z.shared_memory, auth=auth)

    def node_settings(self) -> ZenohSettings:
        """A node is a peer on loopback joined to the launcher (gossip links it to the other
        nodes), presenting the session's own credentials; in client mode a client of
        ``zenoh.connect``, presenting this host's."""
        z = self.cfg.zenoh
        if z.mode == "client":
            return ZenohSettings(mode="client", listen=[], connect=list(self.endpoints), config_file=z.config_file,
                                 shared_memory=z.shared_memory, auth=bus.outward_auth(self.auth, z.credentials_file))
        return ZenohSettings(mode="peer", listen=["tcp/127.0.0.1:0"], connect=list(self.endpoints),
                             config_file=z.config_file, shared_memory=z.shared_memory, auth=self.auth)

    def _open_bus(self) -> None:
        z = self.cfg.zenoh
        if z.auth == "session":
            self.auth = bus.new_credentials(self.cfg.namespace, os.getpid())
        settings = self._launcher_settings()
        self._router = settings.mode == "router"
        self.session = bus.open_session(settings)
        # where the nodes and tools join: the private loopback port (peer, router), or zenoh.connect (client)
        self.endpoints = settings.listen[:1] if settings.mode != "client" else settings.connect
        if settings.connect:  # a router or another host's launcher: say whether it let us in
            where = ", ".join(map(str, settings.connect))
            if bus.joined(self.session, JOIN_TIMEOUT_S):
                self.say(f"routing this host's share of the session: joined {where}")
            else:
                self.say(f"not joined to {where} after {JOIN_TIMEOUT_S:g} s: unreachable, or it refused this "
                         "host's certificate or credentials (its log says which; RUST_LOG=warn shows Zenoh's "
                         "reason here); the nodes keep trying", style="yellow")
        ns = self.cfg.namespace
        self._handles.append(self.session.liveliness().declare_subscriber(
            bus.key(ns, f"{bus.LIVELINESS}/*"), self._on_liveliness, history=True))
        self._handles.append(self.session.declare_subscriber(bus.key(ns, f"{bus.STATUS}/*"), self._on_status))
        if self.sim_time:
            self._handles.append(self.session.declare_subscriber(bus.key(ns, "clock"), self._on_clock))
        if any(self._spec(n) is not None and MissionState in (o.type for o in self._spec(n).outputs.values())
               for n in self.nodes.values()):
            self._handles.append(self.session.declare_subscriber(bus.key(ns, MISSION_STATE), self._on_mission))
        bus.write_session_file(ns, self.endpoints, os.getpid(), self.auth)

    def _on_liveliness(self, sample) -> None:
        import zenoh

        name = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            n = self.nodes.get(name)
            if n is None:
                return
            n.alive_token = sample.kind == zenoh.SampleKind.PUT
            if n.alive_token and n.state == "starting":
                n.last_seen = time.monotonic()
                self._set_state(n, "running")
            elif n.state.startswith("remote"):  # a node of another host, seen on the bus
                self._set_state(n, "remote up" if n.alive_token else "remote down")

    def _on_clock(self, sample) -> None:
        try:
            c = bus.decode_sample(sample)
        except DecodeError:
            return
        self.sim_clock = (c.stamp, getattr(c, "realtime_factor", 0.0))

    def _on_mission(self, sample) -> None:
        try:
            st = bus.decode_sample(sample)
        except DecodeError:
            return
        if isinstance(st, MissionState):
            self.mission = st

    def _on_status(self, sample) -> None:
        try:
            st = bus.decode_sample(sample)
        except DecodeError:
            return
        if not isinstance(st, NodeStatus) or not _counters_ok(st):
            return  # untrusted: a forged or broken status never reaches the table
        with self._lock:
            n = self.nodes.get(st.node)
            if n is None or (n.pid is not None and st.pid != n.pid):
                return
            now = time.monotonic()
            n.last_seen = now
            if n.state == "stalled":
                self._set_state(n, "running")
            out_total, in_total = sum(st.published.values()), sum(st.received.values())
            if n._last is not None and now > n._last[0]:
                dt = now - n._last[0]
                n.rate_out = max(0.0, (out_total - n._last[1]) / dt)
                n.rate_in = max(0.0, (in_total - n._last[2]) / dt)
            n._last = (now, out_total, in_total)
            n.status = st

    # -- processes ----------------------------------------------------------------------
    def _record(self, n: NodeProc) -> LaunchRecord:
        return LaunchRecord(name=n.cfg.name, plugin=n.cfg.plugin, params=n.cfg.params, remap=n.cfg.remap,
                            namespace=self.cfg.namespace, sim_time=self.sim_time,
                            zenoh=self.node_settings().to_json(), log_level=self.log_level)

    def _spawn(self, n: NodeProc) -> None:
        env = dict(os.environ)
        env[ENV] = self._record(n).to_env()
        env["VMRT_LAUNCHER_PID"] = str(os.getpid())
        env["PYTHONUNBUFFERED"] = "1"
        n.proc = subprocess.Popen([sys.executable, "-m", "vmrt.process"], env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        n.exit_code = None
        n.alive_token = False
        n._last = None
        n.last_seen = time.monotonic()  # the stall clock starts with the process
        self._set_state(n, "starting")
        n.reader = threading.Thread(target=self._pump, args=(n, n.proc), daemon=True, name=f"log-{n.cfg.name}")
        n.reader.start()

    def _pump(self, n: NodeProc, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            self.print_line(n, raw.decode(errors="replace").rstrip("\n"))

    def print_line(self, n: NodeProc, line: str) -> None:
        t = Text(f"[{n.cfg.name}] ", style=f"bold {n.colour}")
        t.append(line)
        with self._print_lock:
            self.console.print(t, soft_wrap=True)

    def say(self, text: str, style: str = "dim") -> None:
        with self._print_lock:
            self.console.print(Text(f"[vmrt] {text}", style=style), soft_wrap=True)

    def _set_state(self, n: NodeProc, state: str) -> None:
        if n.state != state:
            n.history.append(state)
            n.state = state
            if not self.live_table and state not in ("starting",):
                self.say(f"{n.cfg.name}: {state}" + (f" (pid {n.pid})" if state == "running" else ""))

    def _check_children(self) -> None:
        now = time.monotonic()
        for n in self.nodes.values():
            if n.state.startswith("remote"):
                continue
            if n.proc is not None and n.state in ("starting", "running", "stalled"):
                code = n.proc.poll()
                if code is None:
                    self._check_stall(n, now)
                    continue
                n.exit_code = code
                if n.reader is not None:
                    n.reader.join(timeout=0.5)
                pol = n.cfg.restart
                again = pol.policy == "always" or (pol.policy == "on-failure" and code != 0)
                how = f"exit code {code}" if code >= 0 else f"killed by {signal.Signals(-code).name}"
                if again and n.restarts < pol.max_restarts:
                    delay = min(pol.backoff_s * (2 ** n.restarts), pol.backoff_max_s)
                    n.next_start = now + delay
                    self.say(f"{n.cfg.name} ({n.pid}) ended, {how}: restarting in {delay:.1f} s "
                             f"({n.restarts + 1}/{pol.max_restarts})", style="yellow")
                    self._set_state(n, "backoff")
                elif again:
                    self.say(f"{n.cfg.name} ended, {how}: gave up after {n.restarts} restarts", style="red")
                    self._set_state(n, "failed")
                else:
                    self.say(f"{n.cfg.name} ended, {how}", style="yellow" if code else "dim")
                    self._set_state(n, "exited" if code == 0 else "failed")
                if n.cfg.ends_session and n.state in ("exited", "failed"):
                    self.ended_by = n
            elif n.state == "backoff" and now >= n.next_start:
                n.restarts += 1
                self._spawn(n)

    def _check_stall(self, n: NodeProc, now: float) -> None:
        """A running node that has sent no status (every node does, once a second, from a
        thread of its own) for ``restart.stall_s`` is stalled (a stopped or hung process; Zenoh
        drops its liveliness token only ~10 s later): said once; with a restart policy it is
        killed, which the next check restarts."""
        limit = n.cfg.restart.stall_s
        if limit is None or n.state not in ("running", "stalled") or now - n.last_seen < limit:
            return
        if n.state != "stalled":
            self._set_state(n, "stalled")
            self.say(f"{n.cfg.name} ({n.pid}) stalled: no liveliness or status for {now - n.last_seen:.0f} s",
                     style="yellow")
            if n.cfg.restart.policy != "never":
                self.say(f"{n.cfg.name} ({n.pid}): killing the stalled process to restart it", style="yellow")
                _killpg(n.proc, signal.SIGKILL)

    def _running(self) -> list[NodeProc]:
        return [n for n in self.nodes.values() if n.proc is not None and n.proc.poll() is None]

    # -- the table ----------------------------------------------------------------------
    def table(self) -> Table:
        title = f"vmrt session {self.cfg.namespace}" + (f" (host {self.host})" if self.host else "")
        if self.sim_clock is not None:
            title += f" · sim time {self.sim_clock[0]:.1f} s · x{self.sim_clock[1]:.2f} real time"
        caption = None
        if (ms := self.mission) is not None:
            caption = f"mission: {ms.stage}" + (f" -> {ms.target}" if ms.target else "")
            if ms.path:
                caption += (f" · key image {ms.path_index + 1} of {len(ms.path)} · {ms.distance_left_images} left"
                            f" (cost {ms.distance_left_cost:.2f})")
            if ms.outcome:
                caption += f" · {ms.outcome}" + (f": {ms.text}" if ms.text else "")
        t = Table(title=title, caption=caption, expand=False)
        # dropped: by latest-only inputs; bad msgs: did not decode; refused: decoded, but refused
        # or corrected by the plugin for what they mean (a non-finite or out-of-range command)
        numbers = ("pid", "restarts", "out msg/s", "in msg/s", "dropped", "bad msgs", "refused")
        for col in ("node", "plugin", *numbers[:1], "state", *numbers[1:]):
            t.add_column(col, justify="right" if col in numbers else "left")
        with self._lock:
            for n in self.nodes.values():
                st_style = {"running": "green", "remote up": "green", "failed": "red", "remote down": "red",
                            "backoff": "yellow", "stalled": "yellow"}.get(n.state, "")
                counts = [sum(getattr(n.status, f).values()) if n.status else 0
                          for f in ("dropped", "decode_errors", "rejected")]
                t.add_row(Text(n.cfg.name, style=n.colour), n.cfg.plugin, str(n.pid or "-"),
                          Text(n.state if n.state != "exited" else f"exited ({n.exit_code})", style=st_style),
                          str(n.restarts), f"{n.rate_out:.1f}", f"{n.rate_in:.1f}", *map(str, counts))
        return t

    # -- the main loop ------------------------------------------------------------------
    def request_stop(self, *_args) -> None:
        self._stop.set()

    def start(self) -> None:
        self._open_bus()
        where = ", ".join(self.endpoints)
        role = ("client of" if self.cfg.zenoh.mode == "client" else "router on" if self._router else "peer on")
        self.say(f"namespace {self.cfg.namespace}: zenoh {role} {where}"
                 + (" (session credentials)" if self.auth else "") + (", simulated time" if self.sim_time else ""))
        pending = [n for n in self.nodes.values() if n.state == "pending"]
        early = [n for n in pending if self._spec(n) is not None and self._spec(n).early]
        for n in early:
            self._spawn(n)
        if early:  # e.g. the recorder: it must be subscribed before the first message is sent
            t_end = time.monotonic() + EARLY_TIMEOUT_S
            while time.monotonic() < t_end and not all(n.alive_token or n.proc.poll() is not None for n in early):
                time.sleep(0.02)
            time.sleep(EARLY_SETTLE_S)  # let its subscriptions propagate to the peers
        for n in pending:
            if n not in early:
                self._spawn(n)

    def _spec(self, n: NodeProc):
        return self.registry.plugins.get(n.cfg.plugin)

    def wait(self, duration: float | None = None) -> None:
        """Supervise until stopped, ``duration`` elapsed, or no local node is left to run."""
        t_end = None if duration is None else time.monotonic() + duration
        live = Live(self.table(), console=self.console, refresh_per_second=2, transient=False) \
            if self.live_table else None
        if live is not None:
            live.start()
        try:
            while not self._stop.is_set():
                with self._lock:
                    self._check_children()
                if live is not None:
                    live.update(self.table())
                local = [n for n in self.nodes.values() if not n.state.startswith("remote")]
                if local and all(n.state in ("exited", "failed", "stopped") for n in local):
                    self.say("every node has ended")
                    break
                if self.ended_by is not None:
                    self.say(f"{self.ended_by.cfg.name} ended the session (exit code {self.ended_by.exit_code})")
                    break
                if t_end is not None and time.monotonic() >= t_end:
                    break
                self._stop.wait(0.05)
        finally:
            if live is not None:
                live.update(self.table())
                live.stop()

    def shutdown(self) -> None:
        """SIGTERM every node's process group, SIGKILL what is left after the grace period,
        reap everything. Early nodes (the recorder) stop last, so they keep what the others
        publish until the end. Returns only when no child is left."""
        running = self._running()
        late = [n for n in running if self._spec(n) is not None and self._spec(n).early]
        for group in ([n for n in running if n not in late], late):
            self._stop_group(group)
        for n in self.nodes.values():
            if n.proc is not None:
                code = n.proc.wait()
                if n.reader is not None:
                    n.reader.join(timeout=1.0)
                if n.state == "stopping":
                    # a node that fails its own shutdown (a recorder that cannot finalize) failed
                    ok = code in (0, -signal.SIGTERM, -signal.SIGINT) or n.killed_at_grace
                    n.exit_code = code
                    if ok and n.stop_s is not None and n.stop_s > SLOW_STOP_S:
                        self.say(f"{n.cfg.name} took {n.stop_s:.1f} s to stop after SIGTERM", style="yellow")
                    self._set_state(n, "stopped" if ok else "failed")
                    if not ok:
                        self.say(f"{n.cfg.name} failed at shutdown: exit code {code}", style="red")
            if n.state == "backoff":  # it had crashed and was waiting to be restarted
                self._set_state(n, "failed")
        for h in self._handles:
            try:
                h.undeclare()
            except Exception:
                pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
        bus.remove_session_file(self.cfg.namespace, os.getpid())

    def _stop_group(self, nodes: list[NodeProc]) -> None:
        grace = self.cfg.grace_s
        for n in nodes:
            n.state = "stopping"
            _killpg(n.proc, signal.SIGTERM)
        t0 = time.monotonic()
        waiting = list(nodes)
        while waiting and time.monotonic() < t0 + grace:
            time.sleep(0.02)
            for n in [n for n in waiting if n.proc.poll() is not None]:
                n.stop_s = time.monotonic() - t0
                waiting.remove(n)
        stuck = [n for n in nodes if n.proc.poll() is None]
        for n in stuck:  # its threads' stacks into its log first: where it hangs
            try:
                os.kill(n.proc.pid, DUMP_STACKS)
            except (ProcessLookupError, PermissionError):
                pass
        if stuck:
            time.sleep(0.3)
        for n in nodes:
            if n.proc.poll() is None:
                self.say(f"{n.cfg.name} ({n.pid}) ignored SIGTERM for {grace:g} s: SIGKILL "
                         "(its threads' stacks above)", style="yellow")
                n.killed_at_grace = True
            _killpg(n.proc, signal.SIGKILL)  # also reaches anything the node started itself

    def run(self, duration: float | None = None) -> int:
        """start + wait + shutdown, with SIGINT/SIGTERM handled; the exit status."""
        old = {s: signal.signal(s, self.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.start()
            self.wait(duration)
        finally:
            self.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
        failed = [n.cfg.name for n in self.nodes.values() if n.state == "failed" and n is not self.ended_by]
        if failed:
            self.say(f"failed: {', '.join(failed)}", style="red")
        if self.ended_by is not None:  # its exit status is the session's (unless another node failed)
            return 1 if failed or self.ended_by.exit_code else 0
        return 1 if failed else 0


def _counters_ok(st: NodeStatus) -> bool:
    """A status whose counters are what the table sums: key -> int (a forged status is not)."""
    for d in (st.published, st.received, st.decode_errors, st.dropped, st.rejected):
        if not isinstance(d, dict) or not all(isinstance(k, str) and type(v) is int for k, v in d.items()):
            return False
    return isinstance(st.node, str) and type(st.pid) is int


def _killpg(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
