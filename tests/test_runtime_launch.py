"""Multi-process integration: real configs through the code path of `vmrt up`.

Every test stops what it starts (by process group) and checks by pid that nothing is left.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from vmrt import bus
from vmrt import messages as m
from vmrt.config import load_config
from vmrt.launcher import Launcher
from vmrt.node import call_service
from vmrt.testing import process_gone, wait_until

RT = Path(__file__).parent / "assets" / "runtime"


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


class Session:
    """A Launcher supervising in a thread, plus a Zenoh session for the test to talk."""

    def __init__(self, config: Path, overrides=None):
        from vmrt.registry import discover

        self.cfg = load_config(config, overrides)
        self.launcher = Launcher(self.cfg, discover(), live_table=False)
        self.thread = threading.Thread(target=self.launcher.wait, daemon=True)
        self.zs = None

    def __enter__(self):
        self.launcher.start()
        self.thread.start()
        self.zs = bus.open_session(self.launcher.node_settings())
        return self

    def count(self) -> int:
        r = call_service(self.zs, bus.key(self.cfg.namespace, "example/count"), m.Reply(), timeout=2.0)
        return r.data["count"]

    def count_or_zero(self) -> int:
        try:
            return self.count()
        except Exception:
            return 0

    def pids(self) -> list[int]:
        return [n.pid for n in self.launcher.nodes.values() if n.pid]

    def __exit__(self, *exc):
        self.launcher.request_stop()
        self.thread.join(10)
        if self.zs is not None:
            self.zs.close()
        self.launcher.shutdown()


def test_messages_flow_between_processes():
    with Session(RT / "pipeline.yaml") as s:
        assert wait_until(lambda: all(n.state == "running" for n in s.launcher.nodes.values()), 20)
        assert wait_until(lambda: s.count_or_zero() > 20, 20), "the counter received no relayed messages"
        c1 = s.count()
        time.sleep(0.5)
        assert s.count() > c1  # still flowing
        assert wait_until(lambda: s.launcher.nodes["ticker"].rate_out > 20, 5)  # status rates reach the table
        pids = s.pids()
        groups = list(pids)
    for pid in pids:
        assert process_gone(pid)
    for g in groups:
        assert _group_gone(g)


def test_sigkilled_node_is_restarted_and_flow_resumes():
    with Session(RT / "pipeline.yaml") as s:
        relay = s.launcher.nodes["relay"]
        assert wait_until(lambda: s.count_or_zero() > 10, 20)
        old_pid = relay.pid
        os.kill(old_pid, signal.SIGKILL)
        t0 = time.monotonic()
        assert wait_until(lambda: "backoff" in relay.history, 2.0)
        detected = time.monotonic() - t0
        assert detected < 1.0, f"death seen after {detected:.2f} s"
        assert wait_until(lambda: relay.state == "running" and relay.pid != old_pid, 20)
        assert relay.restarts == 1
        c1 = s.count()
        assert wait_until(lambda: s.count() > c1 + 10, 20), "flow did not resume after the restart"
        # the other nodes kept running
        assert s.launcher.nodes["ticker"].restarts == 0 and s.launcher.nodes["counter"].restarts == 0
        pids = s.pids()
    assert all(process_gone(p) for p in pids + [old_pid])


def _start_vmrt_up(config: Path, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    proc = subprocess.Popen([sys.executable, "-m", "vmrt.cli", "up", str(config), "--no-table", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []

    def pump():
        for line in proc.stdout:
            lines.append(line.rstrip())

    threading.Thread(target=pump, daemon=True).start()
    return proc, lines


def _node_pids(lines: list[str]) -> dict[str, int]:
    pids = {}
    for line in list(lines):
        mt = re.search(r"\[vmrt\] (\S+): running \(pid (\d+)\)", line)
        if mt:
            pids[mt.group(1)] = int(mt.group(2))
    return pids


@pytest.mark.parametrize("config, nodes", [("pipeline.yaml", 3), ("stubborn.yaml", 2)])
def test_sigterm_to_launcher_leaves_no_process(config, nodes):
    proc, lines = _start_vmrt_up(RT / config)
    try:
        assert wait_until(lambda: len(_node_pids(lines)) == nodes, 30), "\n".join(lines)
        pids = _node_pids(lines)
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(20)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert code == 0, "\n".join(lines)
    for name, pid in pids.items():
        assert process_gone(pid), f"{name} (pid {pid}) survived the launcher"
        assert _group_gone(pid)
    if config == "stubborn.yaml":
        assert any("ignored SIGTERM" in ln for ln in lines), "\n".join(lines)
        # before SIGKILL, its threads' stacks went to its log: where it hung, by function
        assert any(re.search(r"line \d+ in stubborn", ln) for ln in lines), "\n".join(lines)
        assert took >= 0.9  # it waited the grace period (1 s) before SIGKILL


def test_sigkill_to_launcher_leaves_no_orphan():
    proc, lines = _start_vmrt_up(RT / "pipeline.yaml")
    try:
        assert wait_until(lambda: len(_node_pids(lines)) == 3, 30), "\n".join(lines)
        pids = _node_pids(lines)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        assert wait_until(lambda: all(process_gone(p) for p in pids.values()), 5), pids
    finally:
        for p in _node_pids(lines).values():  # belt and braces: never leave anything running
            try:
                os.killpg(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_host_filter_launches_only_that_host():
    from vmrt.registry import discover

    cfg = load_config(RT / "pipeline.yaml", ["relay.host=robot", "counter.host=robot", "ticker.host=laptop"])
    L = Launcher(cfg, discover(), host="robot", live_table=False)
    assert {n: x.state for n, x in L.nodes.items()} == {"ticker": "remote", "relay": "pending", "counter": "pending"}


def test_duration_run_exits_zero():
    proc, lines = _start_vmrt_up(RT / "pipeline.yaml", "--duration", "3")
    try:
        assert proc.wait(40) == 0, "\n".join(lines)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert all(process_gone(p) for p in _node_pids(lines).values())


def test_garbage_on_a_key_is_counted_not_fatal():
    with Session(RT / "pipeline.yaml") as s:
        assert wait_until(lambda: s.count_or_zero() > 10, 20)
        relay = s.launcher.nodes["relay"]
        pid = relay.pid
        key = bus.key(s.cfg.namespace, "example/ticks")
        for i in range(20):
            s.zs.put(key, b"\x00garbage" * i)  # no vmrt header at all
            s.zs.put(key, b"", attachment=b"\xc1\xc1not msgpack")  # a broken header
        c1 = s.count()
        assert wait_until(lambda: s.count() > c1 + 10, 10), "the flow stopped after garbage"
        assert wait_until(lambda: relay.status is not None and relay.status.decode_errors.get(key, 0) >= 40, 5), \
            relay.status
        assert relay.pid == pid and relay.restarts == 0 and relay.state == "running"


def test_session_through_a_router():
    """Nodes join a router (as on several machines); a client that knows only the
    router reaches the counter's service and sees the flow."""
    port = bus.free_tcp_port()
    router = subprocess.Popen([sys.executable, "-m", "vmrt.cli", "router", "--listen", f"tcp/127.0.0.1:{port}",
                               "--duration", "60"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        time.sleep(1.0)
        with Session(RT / "pipeline.yaml", [f"zenoh.connect=[tcp/127.0.0.1:{port}]"]) as s:
            client = bus.open_session(bus.ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
            try:
                def count():
                    try:
                        r = call_service(client, bus.key(s.cfg.namespace, "example/count"), m.Reply(), 2.0)
                        return r.data["count"]
                    except Exception:
                        return 0

                assert wait_until(lambda: count() > 10, 20)
                c1 = count()
                assert wait_until(lambda: count() > c1, 10)
            finally:
                client.close()
    finally:
        os.killpg(router.pid, signal.SIGTERM)
        try:
            router.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(router.pid, signal.SIGKILL)
            router.wait()
    assert process_gone(router.pid)


def test_zenoh_config_file_is_used(tmp_path):
    """A Zenoh JSON5 file (TLS, auth, ...) is loaded under our keys; a bad one is a one-line error."""
    from vmrt.errors import VmrtError

    good = tmp_path / "zenoh.json5"
    good.write_text('{ "transport": { "unicast": { "max_links": 2 } } }')
    s = bus.open_session(bus.ZenohSettings(listen=["tcp/127.0.0.1:0"], config_file=str(good)))
    s.close()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    with pytest.raises(VmrtError, match="bad.json5"):
        bus.open_session(bus.ZenohSettings(config_file=str(bad)))
    with pytest.raises(VmrtError, match="does not exist"):
        bus.open_session(bus.ZenohSettings(config_file=str(tmp_path / "missing.json5")))


def test_restarts_are_bounded_and_failure_is_exit_1():
    proc, lines = _start_vmrt_up(RT / "crasher.yaml", "--duration", "12")
    try:
        code = proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = "\n".join(lines)
    assert code == 1, text
    assert "restarting in 0.2 s (1/2)" in text and "restarting in 0.4 s (2/2)" in text, text  # backoff doubles
    assert "gave up after 2 restarts" in text, text
    assert "crasher: crashing as asked" in text  # the node's own traceback, prefixed with its name
    assert all(process_gone(p) for p in _node_pids(lines).values())


def _vmrt(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vmrt.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_bus_tools_on_a_live_session():
    """`vmrt topics`, `echo`, `hz` join a running session by its namespace (session file)."""
    import json as _json

    with Session(RT / "pipeline.yaml") as s:
        assert wait_until(lambda: s.count_or_zero() > 10, 20)
        ns = ["--namespace", s.cfg.namespace]
        r = _vmrt("topics", "--duration", "2", "--json", *ns)
        assert r.returncode == 0, r.stderr
        rows = {row["key"].split("/", 2)[2]: row for row in _json.loads(r.stdout)}
        assert rows["example/ticks"]["type"] == "vmrt.Event" and rows["example/ticks"]["hz"] > 20
        assert "example/relayed" in rows
        r = _vmrt("echo", "example/relayed", "-n", "3", *ns)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.strip().splitlines()
        assert len(lines) == 3 and all("vmrt.Event" in ln and "text='relay'" in ln for ln in lines), lines
        r = _vmrt("hz", "example/ticks", "--duration", "2.5", *ns)
        assert r.returncode == 0, r.stderr
        rate = float(re.search(r"([\d.]+) Hz", r.stdout).group(1))
        assert 25 < rate < 75  # the ticker runs at 50 Hz
    r = _vmrt("topics", "--namespace", "rt_pipeline")
    assert r.returncode == 2 and "no running vmrt session" in r.stderr


def test_plugins_command_lists_ports_and_params():
    import json as _json

    r = _vmrt("plugins", "--json")
    assert r.returncode == 0, r.stderr
    plugins = {p["name"]: p for p in _json.loads(r.stdout)["plugins"]}
    assert {"ticker", "relay", "counter", "mujoco_sim", "walking_mpc", "walking_placo", "localization",
            "planning", "recorder", "replay", "live_view", "velocity_script"} <= set(plugins)
    assert plugins["ticker"]["params"]["rate_hz"] == {"type": "float", "default": 10.0}
    assert plugins["relay"]["inputs"] == {"in": "example/ticks [vmrt.Event]"}
    assert "example/count" in plugins["counter"]["services"]["count"]


def test_one_config_across_two_hosts():
    """Two launchers share one config, each with --host: the flow crosses them, and each
    shows the other's nodes as remote (seen through their liveliness tokens). Directly,
    without a router, on a trusted network: so without the session's credentials (which
    the other host cannot know; test_multi_machine.py has the router with passwords)."""
    from vmrt.registry import discover

    port = bus.free_tcp_port()
    hosts = ["ticker.host=laptop", "relay.host=robot", "counter.host=robot", "zenoh.auth=none"]
    robot = Session(RT / "pipeline.yaml", hosts + [f"zenoh.listen=[tcp/127.0.0.1:{port}]"])
    robot.launcher = Launcher(robot.cfg, discover(), host="robot", live_table=False)
    robot.thread = threading.Thread(target=robot.launcher.wait, daemon=True)
    laptop_cfg = load_config(RT / "pipeline.yaml", hosts + [f"zenoh.connect=[tcp/127.0.0.1:{port}]"])
    laptop = Launcher(laptop_cfg, discover(), host="laptop", live_table=False)
    with robot as s:
        laptop.start()
        t = threading.Thread(target=laptop.wait, daemon=True)
        t.start()
        try:
            assert wait_until(lambda: s.count_or_zero() > 10, 30), "no flow from the laptop's ticker"
            assert wait_until(lambda: s.launcher.nodes["ticker"].state == "remote up", 5)
            assert laptop.nodes["relay"].state == "remote up" and laptop.nodes["counter"].state == "remote up"
            assert s.launcher.nodes["ticker"].pid is None  # not launched here
        finally:
            laptop.request_stop()
            t.join(10)
            laptop.shutdown()
        assert wait_until(lambda: s.launcher.nodes["ticker"].state == "remote down", 5)
        pids = s.pids() + [n.pid for n in laptop.nodes.values() if n.pid]
    assert all(process_gone(p) for p in pids)


def test_status_table_renders():
    from rich.console import Console

    from vmrt.registry import discover

    L = Launcher(load_config(RT / "pipeline.yaml"), discover(), live_table=False)
    L.sim_clock = (12.5, 0.98)
    L.nodes["relay"].status = m.NodeStatus(node="relay", dropped={"a": 2, "b": 3}, decode_errors={"a": 7},
                                           rejected={"a: not finite": 4, "b: clipped": 5})
    console = Console(record=True, width=140)
    console.print(L.table())
    text = console.export_text()
    assert "sim time 12.5 s" in text and "x0.98 real time" in text
    for col in ("node", "pid", "state", "restarts", "out msg/s", "in msg/s", "dropped", "bad msgs", "refused"):
        assert col in text
    assert "ticker" in text and "pending" in text
    relay = next(line for line in text.splitlines() if "relay" in line)
    assert re.findall(r"\d+", relay)[-3:] == ["5", "7", "9"], relay  # dropped, bad msgs, refused


def test_node_waiting_for_sim_time_stops_on_sigterm():
    """A node on simulated time with no clock coming blocks on its queue: SIGTERM still
    ends it at once, not after the grace period's SIGKILL."""
    proc, lines = _start_vmrt_up(RT / "simtime.yaml")
    try:
        assert wait_until(lambda: len(_node_pids(lines)) == 1, 30), "\n".join(lines)
        time.sleep(0.5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert not any("ignored SIGTERM" in ln for ln in lines), "\n".join(lines)
    assert took < 4.0  # grace_s is 5: it stopped on SIGTERM itself
    assert all(process_gone(p) for p in _node_pids(lines).values())


@pytest.mark.parametrize("ender, code", [
    ({"name": "script", "plugin": "velocity_script", "restart": "never", "ends_session": True,
      "params": {"steps": [{"duration": 0.5, "vx": 0.1}], "start_delay_s": 0.0, "hold_zero_s": 0.0}}, 0),
    ({"name": "boom", "plugin": "crasher", "restart": "never", "ends_session": True, "params": {"after_s": 0.5}}, 1),
])
def test_a_node_that_ends_the_session_gives_its_exit_status(tmp_path, ender, code):
    """ends_session (a mission): when that node is done, every other node is stopped and
    `vmrt up` exits with its status, without waiting for --duration."""
    import yaml

    cfg = tmp_path / "ends.yaml"
    cfg.write_text(yaml.safe_dump({"namespace": f"ends{code}", "nodes": [
        {"name": "ticker", "plugin": "ticker", "params": {"rate_hz": 20}}, ender]}))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "vmrt", "up", str(cfg), "--no-table", "--duration", "60"],
                       capture_output=True, text=True, timeout=90)
    assert r.returncode == code, r.stdout + r.stderr
    assert time.monotonic() - t0 < 30
    assert f"{ender['name']} ended the session (exit code {code})" in r.stdout
    assert "ticker: running" in r.stdout


def test_a_stopped_node_is_seen_stalled_and_restarted(tmp_path):
    """SIGSTOP a node: it sends no status any more; after stall_s it is shown stalled, killed
    and restarted (its restart policy), and the session goes on and ends cleanly."""
    import yaml

    cfg = tmp_path / "stall.yaml"
    cfg.write_text(yaml.safe_dump({"namespace": "stalltest", "nodes": [
        {"name": "ticker", "plugin": "ticker", "params": {"rate_hz": 20}, "restart": {"policy": "on-failure",
                                                                                      "stall_s": 3.0}},
        {"name": "relay", "plugin": "relay"}]}))
    proc, lines = _start_vmrt_up(cfg, "--duration", "40")
    try:
        assert wait_until(lambda: "ticker" in _node_pids(lines), 30), "\n".join(lines)
        pid = _node_pids(lines)["ticker"]
        time.sleep(1.0)
        os.kill(pid, signal.SIGSTOP)
        stalled = "stalled: no liveliness or status"
        assert wait_until(lambda: any("ticker" in line and stalled in line for line in lines), 20), "\n".join(lines)
        assert wait_until(lambda: _node_pids(lines).get("ticker", pid) != pid
                     or sum("ticker: running" in line for line in lines) >= 2, 20), "\n".join(lines)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(60)
    assert process_gone(pid)
    assert proc.returncode == 0, "\n".join(lines)


def test_exit_status_counts_a_node_waiting_to_restart_and_survives_a_forged_status(tmp_path):
    """A node that crashed and waits in back-off when the session stops counts as failed
    (exit 1); a forged status message (wrong counter types) does not take the launcher down."""
    import yaml

    from vmrt import bus, codec

    cfg = tmp_path / "backoff.yaml"
    cfg.write_text(yaml.safe_dump({"namespace": "backofftest", "nodes": [
        {"name": "ticker", "plugin": "ticker", "params": {"rate_hz": 20}},
        {"name": "boom", "plugin": "crasher", "params": {"after_s": 0.3},
         "restart": {"policy": "on-failure", "max_restarts": 5, "backoff_s": 60, "backoff_max_s": 60}}]}))
    proc, lines = _start_vmrt_up(cfg, "--duration", "12")
    try:
        assert wait_until(lambda: any("boom" in line and "restarting in 60.0 s" in line for line in lines)
                     and "ticker" in _node_pids(lines), 30), "\n".join(lines)
        s = bus.open_session(bus.tool_settings("backofftest", None))
        try:
            forged = m.NodeStatus(node="ticker", plugin="ticker", pid=_node_pids(lines)["ticker"])
            forged.published = {"example/ticks": "many"}  # a string where the table sums ints
            header, payload = codec.encode(forged)
            for _ in range(5):
                s.put(bus.key("backofftest", "@status/ticker"), payload, attachment=header)
                time.sleep(0.2)
        finally:
            s.close()
        proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, "\n".join(lines)
    assert any("failed: boom" in line for line in lines), "\n".join(lines)
    assert not any("Traceback" in line for line in lines if not line.startswith("[boom]")), "\n".join(lines)
