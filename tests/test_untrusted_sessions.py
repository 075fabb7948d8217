"""Untrusted input into running multi-process sessions (every node its own process and
process group, stopped at the end): forged commands into a kinematic simulator, forged
stamps into a recorded session, a recording onto a full disk."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest

from vmrt import bus, codec
from vmrt import messages as m
from vmrt.config import load_config
from vmrt.launcher import Launcher
from vmrt.recording.reader import Recording
from vmrt.testing import process_gone, wait_until

ASSETS = Path(__file__).parent / "assets" / "untrusted"


class _Session:
    """A Launcher supervising in a thread, and a Zenoh session for the test (a raw client)."""

    def __init__(self, config: Path, overrides=None):
        from vmrt.registry import discover

        self.cfg = load_config(config, overrides)
        self.ns = self.cfg.namespace
        self.launcher = Launcher(self.cfg, discover(), live_table=False)
        self.thread = threading.Thread(target=self.launcher.wait, daemon=True)
        self.zs = None
        self.pids: list[int] = []

    def __enter__(self):
        self.launcher.start()
        self.thread.start()
        self.zs = bus.open_session(self.launcher.node_settings())
        assert wait_until(lambda: all(n.state == "running" for n in self.launcher.nodes.values()), 30), \
            {k: n.state for k, n in self.launcher.nodes.items()}
        self.pids = [n.pid for n in self.launcher.nodes.values()]
        return self

    def statuses(self, node: str) -> list[m.NodeStatus]:
        """Collects the node's NodeStatus messages (decoded here, as the launcher does)."""
        out: list[m.NodeStatus] = []
        self._status_sub = self.zs.declare_subscriber(bus.key(self.ns, f"{bus.STATUS}/{node}"),
                                                      lambda s: out.append(bus.decode_sample(s)))
        return out

    def __exit__(self, *exc):
        self.launcher.request_stop()
        self.thread.join(15)
        if self.zs is not None:
            self.zs.close()
        self.launcher.shutdown()
        assert all(process_gone(p) for p in self.pids)


def _forged(cls, **fields) -> bytes:
    """A ``cls`` header with some fields replaced by anything msgpack packs."""
    names = codec._order(cls, False)[0]
    values = [getattr(cls(), n) for n in names]
    for k, v in fields.items():
        values[names.index(k)] = v
    return msgpack.packb([cls.TYPE, cls.VERSION, values], default=codec._default, use_bin_type=True)


def test_forged_commands_into_a_running_kinematic_simulator():
    """Wrong-typed and non-finite base velocities from a raw Zenoh client: the simulator runs
    on (same process, no restart), its pose stays finite and bounded, and its status counts
    the undecodable ones (decode_errors) and the refused or saturated ones (rejected)."""
    with _Session(ASSETS / "kinematic.yaml") as s:
        sim = s.launcher.nodes["sim"]
        pid = sim.pid
        poses: list[m.Pose] = []
        pose_sub = s.zs.declare_subscriber(bus.key(s.ns, "ground_truth/torso_pose"),
                                           lambda smp: poses.append(bus.decode_sample(smp)))
        statuses = s.statuses("sim")
        key = bus.key(s.ns, "cmd/base_velocity")
        pub = s.zs.declare_publisher(key)
        good = codec.encode(m.VelocityCommand(vx=0.2))
        forged = [_forged(m.VelocityCommand, vx=v) for v in ("abc", [1.0], {"a": 1}, None)]
        forged += [_forged(m.VelocityCommand, stamp="now")]
        silly = [codec.encode(m.VelocityCommand(vx=v))[0] for v in (float("nan"), float("inf"))]
        silly.append(codec.encode(m.VelocityCommand(vx=1000.0))[0])
        assert wait_until(lambda: len(poses) > 5, 20), "no ground truth from the simulator"
        for i in range(60):  # 3 s at 20 Hz: good commands, the forged ones in between
            pub.put(good[1], attachment=good[0])
            if i % 6 == 3:
                s.zs.put(key, b"", attachment=forged[(i // 6) % len(forged)])
            if i in (20, 30, 40):
                s.zs.put(key, b"", attachment=silly[(i - 20) // 10])
            time.sleep(0.05)

        def counted() -> bool:
            st = statuses[-1] if statuses else None
            return (st is not None and st.decode_errors.get(key, 0) >= 5
                    and st.rejected.get("base_velocity: non-finite, refused", 0) == 2
                    and st.rejected.get("base_velocity: over the limits, saturated", 0) == 1)

        assert wait_until(counted, 5), statuses[-1:] or "no status"
        assert sim.state == "running" and sim.pid == pid and sim.restarts == 0
        pose_sub.undeclare()
        xy = [p.position[:2] for p in poses]
        assert all(math.isfinite(v) for p in xy for v in p)
        assert 2.3 < xy[-1][0] < 2.0 + 0.2 * 4 + 1.0 * 0.1 + 0.2, xy[-1]  # 0.2 m/s, one tick at most at 1 m/s
        assert abs(xy[-1][1] - 5.0) < 1e-6


def test_forged_stamps_into_a_recorded_session(tmp_path):
    """Stamps of 1e12 s, strings and NaN on a recorded key: counted as undecodable, the
    recording goes on (the ticks after them are in it), finalizes and reads back."""
    path = tmp_path / "forged.mcap"
    with _Session(ASSETS / "recorded.yaml", [f"recording.path={path}"]) as s:
        recorder = s.launcher.nodes["recorder"]
        key = bus.key(s.ns, "forged/events")
        time.sleep(1.0)
        good = codec.encode(m.Event(kind="good", stamp=1.0))
        for stamp in (1e12, "1.0", float("nan")):
            s.zs.put(key, good[1], attachment=good[0])
            s.zs.put(key, b"", attachment=_forged(m.Event, stamp=stamp, kind="forged"))
        s.zs.put(key, good[1], attachment=good[0])
        t_forged = time.time()
        time.sleep(1.5)
    assert recorder.proc.returncode == 0
    rec = Recording(path)
    assert rec.finalized
    assert [r.message().kind for r in rec.messages(["forged/events"])] == ["good"] * 4
    assert rec.recorder_stats()["undecodable"] == {key: 3}
    ticks = [r.log_time / 1e9 for r in rec.messages(["example/ticks"])]
    assert sum(t > t_forged + 0.5 for t in ticks) >= 10  # still recording a second after


def test_a_recording_onto_a_full_disk_fails_cleanly():
    """`vmrt up --record /dev/full`: the recorder says once, in one line, that it cannot
    write, and exits 1 (the launcher shows it, and exits 1); no traceback; the ticker is
    not touched."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this machine")
    proc = subprocess.Popen([sys.executable, "-m", "vmrt", "up", str(ASSETS / "recorded.yaml"), "--no-table",
                             "--record", "/dev/full", "--duration", "6"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"vmrt up did not end:\n{out[-3000:]}")
    lines = out.splitlines()
    errors = [ln for ln in lines if "cannot write (No space left on device)" in ln]
    assert len(errors) == 1 and "recording /dev/full" in errors[0] and "recorder" in errors[0], out[-3000:]
    assert any("recorder ended, exit code 1" in ln for ln in lines), out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    assert proc.returncode == 1, out[-3000:]  # the session says so
    assert not any(ln.startswith("[vmrt] ticker") and ("failed" in ln or "exit code 1" in ln) for ln in lines), \
        out[-3000:]
