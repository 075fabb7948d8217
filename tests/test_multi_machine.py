"""Sessions across machines through `vmrt router` (docs/security.md, configs/multi_machine/):
TLS with client certificates, user/password and the example's access-control list, with
certificates made at test time by configs/multi_machine/make_certs.sh (openssl).

Two hosts, each a `vmrt up --host` launcher of one config with a session folder of its own:
on loopback, and, where the machine allows it (root and `ip netns`), in two network
namespaces of the test's own joined by a veth pair on a private /30, so that the robot and
the workstation really are two hosts. The example pipeline stands in for the navigation
nodes under their names and keys: the workstation's `mission` publishes `servo/path`, the
robot's `servoing` turns it into `cmd/com_velocity`, its `locomotion` counts those and
serves `sim/reset` (which the workstation may not call).

Every process is stopped by its process group, and checked gone by pid.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from vmrt.testing import process_gone, wait_until

ROOT = Path(__file__).parent.parent
EXAMPLE = ROOT / "configs" / "multi_machine"
PIPELINE = Path(__file__).parent / "assets" / "runtime" / "pipeline.yaml"
NETNS_NET = ("10.213.77.1", "10.213.77.2")  # robot, workstation: a /30 inside namespaces of the test's own

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")


# --------------------------------------------------------------------------- helpers


def example_copy(dest: Path, *router_names: str) -> Path:
    """The example as a repository root holds it (configs/default.yaml, configs/multi_machine/),
    its secrets made by make_certs.sh for ``router_names``: the folder to run vmrt from."""
    (dest / "configs").mkdir(parents=True)
    shutil.copy(ROOT / "configs" / "default.yaml", dest / "configs")
    shutil.copytree(EXAMPLE, dest / "configs" / "multi_machine", ignore=shutil.ignore_patterns("secrets"))
    subprocess.run(["sh", "configs/multi_machine/make_certs.sh", "configs/multi_machine/secrets", *router_names],
                   cwd=dest, check=True, capture_output=True, timeout=60)
    return dest


@dataclass
class Host:
    name: str          # robot | workstation
    prefix: list[str]  # how to run a command on it: [] or ["ip", "netns", "exec", NS]
    address: str       # where the others reach it
    home: Path         # its session folder (XDG_RUNTIME_DIR): each machine has its own

    def popen(self, args: list[str], log: Path, cwd: Path) -> subprocess.Popen:
        env = dict(os.environ, XDG_RUNTIME_DIR=str(self.home), NO_COLOR="1")
        return subprocess.Popen([*self.prefix, *args], cwd=cwd, env=env, stdout=log.open("w"),
                                stderr=subprocess.STDOUT, start_new_session=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@contextlib.contextmanager
def loopback_hosts(tmp: Path):
    yield tuple(Host(n, [], "127.0.0.1", tmp / f"home-{n}") for n in ("robot", "workstation"))


@contextlib.contextmanager
def netns_hosts(tmp: Path):
    """Two network namespaces (robot, workstation) joined by a veth pair on a private /30;
    skipped with the reason when the machine does not allow it; removed in any case."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("two network namespaces need root and `ip` (iproute2)")
    tag = os.getpid() % 100000
    names, veths, made = (f"vmrt-robot-{tag}", f"vmrt-ws-{tag}"), (f"vmr{tag}", f"vmw{tag}"), []

    def ip(*args: str) -> None:
        subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)

    try:
        try:
            for n in names:
                ip("netns", "add", n)
                made.append(n)
        except subprocess.CalledProcessError as e:
            pytest.skip(f"`ip netns add` refused here: {e.stderr.decode(errors='replace').strip()}")
        ip("link", "add", veths[0], "type", "veth", "peer", "name", veths[1])
        for n, v, a in zip(names, veths, NETNS_NET):
            ip("link", "set", v, "netns", n)
            ip("-n", n, "addr", "add", f"{a}/30", "dev", v)
            ip("-n", n, "link", "set", v, "up")
            ip("-n", n, "link", "set", "lo", "up")  # the session's own links are on 127.0.0.1
        yield tuple(Host(h, ["ip", "netns", "exec", n], a, tmp / f"home-{h}")
                    for h, n, a in zip(("robot", "workstation"), names, NETNS_NET))
    finally:
        for n in made:  # the veth pair goes with its namespaces
            subprocess.run(["ip", "netns", "del", n], capture_output=True, timeout=10)
        with contextlib.suppress(subprocess.CalledProcessError, subprocess.TimeoutExpired):
            ip("link", "del", veths[0])  # only if it never moved into a namespace


def host_config(repo: Path, host: str, router: str) -> Path:
    """The pipeline under the navigation nodes' names and keys, with the example's Zenoh
    settings for ``host`` (its client config and credentials), joining ``router``."""
    path = repo / f"pipeline_{host}.yaml"
    path.write_text(f"""
extends: {PIPELINE}
namespace: nao
grace_s: 5
nodes:
  - {{name: ticker, enabled: false}}
  - {{name: relay, enabled: false}}
  - {{name: counter, enabled: false}}
  - {{name: mission, plugin: ticker, host: workstation, params: {{rate_hz: 10}}, remap: {{out: servo/path}}}}
  - {{name: servoing, plugin: relay, host: robot, remap: {{in: servo/path, out: cmd/com_velocity}}}}
  - {{name: locomotion, plugin: counter, host: robot, remap: {{in: cmd/com_velocity, count: sim/reset}}}}
zenoh:
  auth: session
  connect: [{router}]
  config_file: configs/multi_machine/{host}_zenoh.json5
  credentials_file: configs/multi_machine/secrets/{host}.credentials
""")
    return path


def probe(host: Host, repo: Path, log: Path, *args: str) -> subprocess.Popen:
    """This module as a script on ``host``: ``probe_robot`` or ``probe_workstation`` below."""
    return host.popen([sys.executable, str(Path(__file__).resolve()), *args], log, cwd=repo)


def _result(log: Path) -> dict:
    lines = [x for x in log.read_text().splitlines() if x.startswith("RESULT ")]
    assert lines, log.read_text()[-3000:]
    return json.loads(lines[-1].removeprefix("RESULT "))


# --------------------------------------------------------------------------- the probes
# Run as `python tests/test_multi_machine.py robot|workstation ...` on a host (its session
# folder in XDG_RUNTIME_DIR): they join that host's session as `vmrt echo` does.


def probe_robot(until: str) -> dict:
    """On the robot, from READY until file ``until`` appears: what reaches it on the keys
    only the robot may send and on servo/path; then the count of the `locomotion` node (its
    `sim/reset` service: local, so allowed)."""
    from vmrt import bus
    from vmrt import messages as m
    from vmrt.node import call_service

    s = bus.open_session(bus.tool_settings("nao", None))
    seen: dict[str, list[str]] = {"cmd/com_velocity": [], "joint_targets": [], "servo/path": []}
    for k, texts in seen.items():
        s.declare_subscriber(bus.key("nao", k), lambda x, t=texts: t.append(bus.decode_sample(x).text))
    print("READY", flush=True)
    t_end = time.monotonic() + 60
    while not Path(until).exists() and time.monotonic() < t_end:
        time.sleep(0.1)
    count = call_service(s, bus.key("nao", "sim/reset"), m.Reply(), timeout=5.0).data["count"]
    s.close()
    return {"seen": seen, "count": count}


def probe_workstation(router: str) -> dict:
    """On the workstation: the session's flow from the robot; what it sends that the robot
    may get (servo/path) and may not (cmd/com_velocity, joint_targets, sim/reset); and
    clients of the router without the certificate, the CA or the right password."""
    from vmrt import bus, codec
    from vmrt import messages as m
    from vmrt.errors import VmrtError
    from vmrt.node import call_service

    out: dict = {}
    s = bus.open_session(bus.tool_settings("nao", None))
    relayed: list[str] = []
    s.declare_subscriber(bus.key("nao", "cmd/com_velocity"), lambda x: relayed.append(bus.decode_sample(x).text))
    time.sleep(1.0)
    for i in range(20):
        for k in ("servo/path", "cmd/com_velocity", "joint_targets"):
            h, p = codec.encode(m.Event(kind="tick", text=f"from-workstation:{k}", data={"n": i}))
            s.put(bus.key("nao", k), p, attachment=h)
        time.sleep(0.1)
    try:  # the robot serves it (locomotion), the router does not let the question through
        out["sim_reset"] = f"replied {call_service(s, bus.key('nao', 'sim/reset'), m.Reply(), timeout=2.0).data}"
    except VmrtError as e:
        out["sim_reset"] = f"no reply: {e}"
    out["relayed_texts"] = sorted(set(relayed))
    s.close()

    sec = Path("configs/multi_machine/secrets")
    tls = {"root_ca_certificate": str(sec / "ca.pem"), "enable_mtls": True,
           "connect_certificate": str(sec / "workstation.pem"), "connect_private_key": str(sec / "workstation-key.pem")}
    user, password = (sec / "workstation.credentials").read_text().strip().split(":", 1)
    attempts = {
        "right": (tls, {"user": user, "password": password}),
        "no_certificate": ({"root_ca_certificate": tls["root_ca_certificate"]}, {"user": user, "password": password}),
        "no_ca": ({k: v for k, v in tls.items() if k != "root_ca_certificate"}, {"user": user, "password": password}),
        "wrong_password": (tls, {"user": user, "password": "not-" + password}),
        "no_password": (tls, None),
    }
    for name, (tls_conf, auth) in attempts.items():
        f = Path(f"attempt_{name}.json5")
        f.write_text(json.dumps({"transport": {"link": {"tls": tls_conf}}}))
        settings = bus.ZenohSettings(mode="client", connect=[router], config_file=str(f),
                                     auth={**auth, "dictionary_file": None} if auth else None)
        try:
            c = bus.open_session(settings)
        except VmrtError as e:
            out[name] = f"refused: {e}"
            continue
        got: list[str] = []
        c.declare_subscriber(bus.key("nao", "cmd/com_velocity"), lambda x, got=got: got.append(str(x.key_expr)))
        time.sleep(1.0)
        c.close()
        out[name] = f"joined, {len(got)} samples"
    return out


# --------------------------------------------------------------------------- settings


def test_what_vmrt_sets_over_a_config_file(tmp_path):
    """vmrt sets mode, endpoints, multicast scouting (off) and timestamping (on) over the
    file; shared memory only to turn it off, user/password only when it has credentials,
    the gossip strategy only when the file has none; TLS and access control are the file's."""
    from vmrt import bus

    f = tmp_path / "zenoh.json5"
    f.write_text("""{
      mode: "client",
      listen: { endpoints: ["tcp/127.0.0.1:1"] },
      connect: { endpoints: ["tcp/127.0.0.1:2"] },
      scouting: { multicast: { enabled: true },
                  gossip: { autoconnect_strategy: { peer: { to_router: "always", to_peer: "always" } } } },
      timestamping: { enabled: false },
      transport: { shared_memory: { enabled: false },
                   link: { tls: { root_ca_certificate: "ca.pem", enable_mtls: true } },
                   auth: { usrpwd: { user: "u", password: "p" } } },
      access_control: { enabled: true, default_permission: "deny" },
    }""")

    def get(conf, k):
        return json.loads(conf.get_json(k))

    mine = bus.ZenohSettings(mode="peer", listen=["tcp/127.0.0.1:0"], connect=["tcp/127.0.0.1:3"], config_file=str(f))
    c = bus.zenoh_config(mine)
    assert get(c, "mode") == "peer"
    assert get(c, "listen/endpoints") == ["tcp/127.0.0.1:0"] and get(c, "connect/endpoints") == ["tcp/127.0.0.1:3"]
    assert get(c, "scouting/multicast/enabled") is False and get(c, "timestamping/enabled") is True
    assert get(c, "transport/shared_memory/enabled") is False  # the file turned it off; vmrt only turns it off
    assert get(c, "transport/auth/usrpwd")["user"] == "u"  # no credentials of vmrt's: the file's
    assert get(c, "scouting/gossip/autoconnect_strategy") == {"peer": {"to_router": "always", "to_peer": "always"}}
    assert get(c, "transport/link/tls")["root_ca_certificate"] == "ca.pem"
    assert get(c, "access_control")["enabled"] is True
    auth = {"user": "vmrt-x", "password": "secret", "dictionary_file": None}
    assert get(bus.zenoh_config(bus.ZenohSettings(config_file=str(f), auth=auth)), "transport/auth/usrpwd") == auth
    plain = bus.zenoh_config(bus.ZenohSettings())
    assert get(plain, "scouting/gossip/autoconnect_strategy")["peer"]["to_peer"] == "greater-zid"
    assert get(plain, "listen/endpoints") == [] and get(plain, "transport/shared_memory/enabled") is True
    # the file's own endpoints, for the launcher and the router to add to theirs
    assert bus.config_file_endpoints(str(f), "router") == (["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:2"])
    bare = tmp_path / "bare.json5"
    bare.write_text("{}")  # Zenoh's built-in listen default (every interface) is not the file's
    assert bus.config_file_endpoints(str(bare), "router") == ([], [])


def test_the_router_listens_where_its_config_file_says_unless_told(tmp_path):
    from vmrt import bus

    ports = [bus.free_tcp_port() for _ in range(2)]
    f = tmp_path / "router.json5"
    f.write_text(json.dumps({"listen": {"endpoints": [f"tcp/127.0.0.1:{ports[0]}"]}}))
    for extra, where in (([], ports[0]), (["--listen", f"tcp/127.0.0.1:{ports[1]}"], ports[1])):
        r = subprocess.run([sys.executable, "-m", "vmrt", "router", "--zenoh-config", str(f), "--duration", "0.3",
                            *extra], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and f"listening on tcp/127.0.0.1:{where}\n" in r.stdout, r.stdout + r.stderr
        assert "no TLS, no user/password, no access control" in r.stdout


def test_the_launcher_alone_links_out_with_this_hosts_credentials(tmp_path):
    """A session that joins a router: its launcher is this host's router, presenting this
    host's user and password and demanding the session's own; its nodes join only the
    launcher's loopback port with the session's credentials; in client mode every process
    presents this host's."""
    from vmrt.config import load_config
    from vmrt.launcher import Launcher
    from vmrt.registry import discover

    cred = tmp_path / "robot.credentials"
    cred.write_text("robot:host-password\n")
    cred.chmod(0o600)
    sets = ["zenoh.auth=session", "zenoh.connect=[tls/10.0.0.1:7447]", f"zenoh.credentials_file={cred}"]
    session_auth = {"user": "vmrt-x", "password": "session-password", "dictionary_file": "/run/x.auth"}
    launcher = Launcher(load_config(PIPELINE, sets), discover(), live_table=False)
    launcher.auth = session_auth
    me = launcher._launcher_settings()
    assert me.mode == "router" and me.connect == ["tls/10.0.0.1:7447"] and me.listen[0].startswith("tcp/127.0.0.1:")
    assert me.auth == {"user": "robot", "password": "host-password", "dictionary_file": "/run/x.auth"}
    launcher.endpoints = me.listen[:1]
    node = launcher.node_settings()
    assert node.mode == "peer" and node.connect == me.listen[:1] and node.auth == session_auth
    alone = Launcher(load_config(PIPELINE, ["zenoh.auth=session"]), discover(), live_table=False)
    assert alone._launcher_settings().mode == "peer" and alone._launcher_settings().connect == []
    client = Launcher(load_config(PIPELINE, [*sets, "zenoh.mode=client"]), discover(), live_table=False)
    client.auth, client.endpoints = session_auth, ["tls/10.0.0.1:7447"]
    assert client._launcher_settings().auth["user"] == "robot" and client.node_settings().auth["user"] == "robot"
    assert client.node_settings().connect == ["tls/10.0.0.1:7447"] and client.node_settings().listen == []


def test_a_launcher_the_router_does_not_let_in_says_so(tmp_path, monkeypatch):
    import io

    from rich.console import Console

    from vmrt import bus, launcher
    from vmrt.config import load_config
    from vmrt.registry import discover

    monkeypatch.setattr(launcher, "JOIN_TIMEOUT_S", 0.5)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))  # its session file is this test's
    text = io.StringIO()
    closed = f"tcp/127.0.0.1:{bus.free_tcp_port()}"  # nothing listens there
    L = launcher.Launcher(load_config(PIPELINE, [f"zenoh.connect=[{closed}]"]), discover(),
                          console=Console(file=text, width=200), live_table=False)
    try:
        L._open_bus()
    finally:
        L.shutdown()
    assert f"not joined to {closed} after 0.5 s" in text.getvalue(), text.getvalue()


def test_check_refuses_what_would_fail_across_machines(tmp_path, monkeypatch):
    from vmrt.config import load_config
    from vmrt.errors import ConfigError

    monkeypatch.chdir(tmp_path)
    f = tmp_path / "client.json5"
    f.write_text('{ transport: { link: { tls: { root_ca_certificate: "secrets/ca.pem" } } } }')
    with pytest.raises(ConfigError, match=r"root_ca_certificate: no such file secrets/ca.pem"):
        load_config(PIPELINE, [f"zenoh.config_file={f}"])
    cred = tmp_path / "host.credentials"
    cred.write_text("robot:pw\n")
    cred.chmod(0o644)
    with pytest.raises(ConfigError, match=r"can be read by other users .*chmod 600"):
        load_config(PIPELINE, [f"zenoh.credentials_file={cred}"])
    cred.write_text("robot:pw\nworkstation:pw2\n")
    cred.chmod(0o600)
    with pytest.raises(ConfigError, match=r"expected one line USER:PASSWORD"):
        load_config(PIPELINE, [f"zenoh.credentials_file={cred}"])
    f.write_text('{ transport: { auth: { usrpwd: { user: "u", password: "p" } } } }')
    with pytest.raises(ConfigError, match=r"usrpwd: vmrt sets it"):
        load_config(PIPELINE, [f"zenoh.config_file={f}", "zenoh.auth=session"])
    f.write_text("{ not json5")
    with pytest.raises(ConfigError, match=r"client.json5"):
        load_config(PIPELINE, [f"zenoh.config_file={f}"])


@needs_openssl
def test_the_example_passes_vmrt_check_once_its_secrets_are_made(tmp_path, monkeypatch):
    """configs/multi_machine/ as the README runs it: from the repository's root, after
    make_certs.sh; before, vmrt check says which file is missing."""
    from vmrt.config import check_config
    from vmrt.errors import ConfigError
    from vmrt.registry import discover

    reg = discover()
    monkeypatch.chdir(ROOT)
    if not (EXAMPLE / "secrets").exists():
        with pytest.raises(ConfigError, match=r"secrets/ca.pem"):
            check_config(EXAMPLE / "robot.yaml", reg)
    repo = example_copy(tmp_path / "repo", "robot.local")
    monkeypatch.chdir(repo)
    hosts = {}
    for host in ("robot", "workstation"):
        cfg = check_config(Path("configs/multi_machine") / f"{host}.yaml", reg)
        hosts[host] = {n.name for n in cfg.enabled_nodes(host)}
        assert cfg.zenoh.auth == "session" and cfg.zenoh.connect[0].startswith("tls/")
    assert hosts == {"robot": {"sim", "perception", "servoing", "locomotion"},
                     "workstation": {"localization", "planning", "mission", "recorder"}}
    modes = {p.name: p.stat().st_mode & 0o777 for p in (repo / "configs/multi_machine/secrets").iterdir()}
    assert all(m == 0o600 for n, m in modes.items() if n.endswith(("-key.pem", ".credentials", ".passwords"))), modes


# --------------------------------------------------------------------------- across two hosts


@needs_openssl
@pytest.mark.parametrize("where", ["loopback", "netns"])
def test_a_session_across_two_hosts_through_the_router(tmp_path, where):
    """Router (TLS, client certificates, user/password, the example's ACL) on the robot, one
    launcher per host: the workstation's output crosses to the robot and the robot's back;
    the robot's keys and services stay closed to the workstation; no certificate, no CA or
    a wrong password is refused; the router's log says so."""
    from vmrt import bus
    from vmrt.cli.bus_tools import ACL_TRACE, ROUTER_LOG

    hosts_of = loopback_hosts if where == "loopback" else netns_hosts
    with hosts_of(tmp_path) as (robot, ws):
        repo = example_copy(tmp_path / "repo", *([robot.address] if robot.address != "127.0.0.1" else []))
        port = bus.free_tcp_port() if where == "loopback" else 7447
        router = f"tls/{robot.address}:{port}"
        # the router's own config file, listening where this test says (no --listen: the file's)
        router_conf = repo / "configs" / "multi_machine" / "router.json5"
        router_conf.write_text(router_conf.read_text().replace('"tls/0.0.0.0:7447"', json.dumps(router)))
        for h in (robot, ws):
            h.home.mkdir(mode=0o700)
        procs: list[subprocess.Popen] = []
        logs = {k: tmp_path / f"{k}.log" for k in ("router", "robot", "workstation", "probe_robot", "probe_ws")}
        try:
            procs.append(robot.popen([sys.executable, "-m", "vmrt", "router", "--zenoh-config", str(router_conf),
                                      "--log", f"{ROUTER_LOG},{ACL_TRACE}"], logs["router"], cwd=repo))
            assert wait_until(lambda: "listening on" in logs["router"].read_text(), 20), logs["router"].read_text()
            for h in (robot, ws):
                procs.append(h.popen([sys.executable, "-m", "vmrt", "up", str(host_config(repo, h.name, router)),
                                      "--host", h.name, "--no-table"], logs[h.name], cwd=repo))
            up = wait_until(lambda: "mission: remote up" in logs["robot"].read_text()
                       and logs["robot"].read_text().count("running (pid") == 2
                       and "servoing: remote up" in logs["workstation"].read_text(), 45)
            assert up, logs["robot"].read_text()[-2000:] + logs["workstation"].read_text()[-2000:]
            # only the launcher holds this host's password: not the nodes, not the session file
            host_password = (repo / "configs/multi_machine/secrets/robot.credentials").read_text().split(":")[1].strip()
            nodes = [int(x) for x in re.findall(r"running \(pid (\d+)\)", logs["robot"].read_text())]
            assert len(nodes) == 2 and all(host_password.encode() not in Path(f"/proc/{n}/environ").read_bytes()
                                           for n in nodes)
            session_file = robot.home / "vmrt" / "sessions" / "nao.json"
            assert host_password not in session_file.read_text() and "vmrt-nao" in session_file.read_text()
            on_robot = probe(robot, repo, logs["probe_robot"], "robot", "workstation_done")
            procs.append(on_robot)
            assert wait_until(lambda: "READY" in logs["probe_robot"].read_text(), 30), logs["probe_robot"].read_text()
            on_ws = probe(ws, repo, logs["probe_ws"], "workstation", router)
            procs.append(on_ws)
            ws_code = on_ws.wait(60)
            (repo / "workstation_done").touch()
            assert ws_code == 0 and on_robot.wait(60) == 0, \
                logs["probe_ws"].read_text()[-2000:] + logs["probe_robot"].read_text()[-2000:]
        finally:
            _stop(procs)
        assert all(process_gone(p.pid) for p in procs)
        r, w, router_log = _result(logs["probe_robot"]), _result(logs["probe_ws"]), logs["router"].read_text()

    # the router listened where its config file says, over TLS, demanding certificates and passwords
    assert f"listening on {router}" in router_log
    assert "TLS with client certificates, user/password, access control (default deny" in router_log
    # the flow, end to end: the workstation's mission -> router -> the robot's servoing ->
    # cmd/com_velocity -> the robot's locomotion, and back across the router to the workstation
    assert r["count"] > 10 and "servoing" in w["relayed_texts"], (r, w)
    assert "routing this host's share of the session: joined" in logs["robot"].read_text()
    # what the workstation may send reaches the robot; what only the robot may send never does
    assert "from-workstation:servo/path" in r["seen"]["servo/path"], r
    assert r["seen"]["joint_targets"] == [], r
    assert "from-workstation:cmd/com_velocity" not in r["seen"]["cmd/com_velocity"], r
    assert "servoing" in r["seen"]["cmd/com_velocity"], r  # while the robot's own got through
    assert w["sim_reset"].startswith("no reply"), w
    assert "is unauthorized to Put (ingress) on vmrt/nao/cmd/com_velocity" in router_log
    assert "is unauthorized to Query (ingress) on vmrt/nao/sim/reset" in router_log
    # the right client joins and hears the session; the others are refused, and the router says why
    assert w["right"].startswith("joined") and not w["right"].endswith(" 0 samples"), w
    for name in ("no_certificate", "no_ca", "wrong_password", "no_password"):
        assert w[name].startswith("refused"), (name, w[name])
    assert "peer sent no certificates" in router_log  # no_certificate
    assert "UnknownCA" in router_log                  # no_ca: the client did not trust the router
    assert "Invalid password" in router_log           # wrong_password
    assert "Expected extension" in router_log         # no_password


if __name__ == "__main__":
    which = sys.argv[1]
    result = probe_robot(sys.argv[2]) if which == "robot" else probe_workstation(sys.argv[2])
    print("RESULT " + json.dumps(result), flush=True)
