"""The navigation, as a user runs it: `vmrt up configs/<x>.yaml` (every stage its own
process), judged from the mission's report and the recording.

- the kinematic simulator, PBVS and IBVS: from 0.4 m and 10 degrees off a memorized path,
  27 key images and a turn to the goal, within 5 cm and 2 degrees;
- faults: a covered camera (servoing `lost`, the mission relocalizes and goes on) and a
  servoing node killed mid-way (restarted, it gets the path again, the mission completes);
- the main job (dynamic walking, the MPC): the memory taught on the first start and reused
  on the second, each run to `arrived`, exit 0, within 10 cm.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vmrt.recording.reader import Recording
from vmrt.testing import TEST_GRACE_S, session_trouble

ROOT = Path(__file__).parent.parent
CONFIGS = ROOT / "configs"
ASSETS = Path(__file__).parent / "assets" / "navigation"
TEACH = ["memory.teach.world=corridor", "memory.teach.route=one_turn", "memory.teach.keyframe_fraction=0.6"]


class Session:
    """`vmrt up` in its own process group, its output collected line by line."""

    def __init__(self, config: Path, *overrides: str, cwd: Path) -> None:
        args = [a for o in overrides for a in ("--set", o)]
        self.proc = subprocess.Popen([sys.executable, "-m", "vmrt", "up", str(config), "--no-table", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd,
                                     start_new_session=True)
        self.lines: list[str] = []
        self._pump = threading.Thread(target=self._read, daemon=True)
        self._pump.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    @property
    def out(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, pattern: str, timeout: float) -> re.Match:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for line in list(self.lines):
                if mt := re.search(pattern, line):
                    return mt
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        self.kill()
        pytest.fail(f"no line matching {pattern!r} within {timeout} s:\n{self.out[-4000:]}")

    def finish(self, timeout: float) -> int:
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            pytest.fail(f"the session did not end within {timeout} s:\n{self.out[-4000:]}")
        self._pump.join(5)
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def navigate(config: Path, tmp: Path, *overrides: str, timeout: float = 600) -> tuple[dict, str, Recording]:
    s = Session(config, f"mission.params.report_dir={tmp}/report", f"recording.path={tmp}/run.mcap",
                f"grace_s={TEST_GRACE_S}", *overrides, cwd=tmp)
    code = s.finish(timeout)
    assert code == 0, s.out[-4000:]
    assert "Traceback" not in s.out, s.out[-4000:]
    return json.loads((tmp / "report" / "mission.json").read_text()), s.out, Recording(tmp / "run.mcap")


@pytest.fixture(scope="module")
def memory(tmp_path_factory) -> str:
    """The corridor memory of configs/default.yaml, taught once for this module."""
    from vmrt.config import MemoryConfig
    from vmrt_sim.taught_memory import ensure_memory

    path = tmp_path_factory.mktemp("memory") / "corridor-one_turn"
    cfg = MemoryConfig.model_validate({"path": str(path), "teach": {"world": "corridor", "route": "one_turn",
                                                                   "keyframe_fraction": 0.6}})
    return str(ensure_memory(cfg))


def assert_commands_bounded(rec: Recording, key: str, limits=(0.1, 0.05, 0.3)) -> int:
    v = np.array([(msg.vx, msg.vy, msg.wz) for _r, msg in rec.decoded([key])])
    assert len(v) and np.all(np.isfinite(v))
    assert np.all(np.abs(v) <= np.asarray(limits) + 1e-9), np.abs(v).max(axis=0)
    return len(v)


@pytest.mark.parametrize("law", ["pbvs", "ibvs"])
def test_kinematic_navigation_reaches_the_goal(law, memory, tmp_path):
    """Issue 13's closed loop: from 0.4 m and 10 degrees off, a path of at least 15 key
    images through a turn, the camera ends within 5 cm and 2 degrees of the last one."""
    report, out, rec = navigate(CONFIGS / "kinematic.yaml", tmp_path, f"memory.path={memory}",
                                f"servoing.plugin={law}", f"servoing.params.memory={memory}")
    assert report["outcome"] == "arrived" and report["recoveries"] == []
    assert len(report["path"]) >= 15
    assert report["final_position_error_m"] < 0.05 and report["final_heading_error_deg"] < 2.0, report
    assert_commands_bounded(rec, "cmd/base_velocity")
    states = [msg for _r, msg in rec.decoded(["servo/state"])]
    assert {s.law for s in states if s.law} == {law}
    assert states[-1].status == "arrived"


def test_covered_camera_is_lost_then_recovered_and_a_killed_servoing_node_comes_back(memory, tmp_path):
    """The lens covered for 3 s: servoing holds, then reports lost, never a wild command; the
    mission relocalizes and replans. Then the servoing node is SIGKILLed: the launcher
    restarts it, it receives the latched path, and the mission still arrives."""
    s = Session(ASSETS / "covered.yaml", f"memory.path={memory}", f"servoing.params.memory={memory}",
                f"mission.params.report_dir={tmp_path}/report", f"recording.path={tmp_path}/run.mcap", cwd=tmp_path)
    s.wait_for(r"mission: recovery 1/\d+: servoing lost", 300)
    s.wait_for(r"servoing: following \d+ key images .*\(goal 1\)", 120)  # the new path after the recovery
    pid = int(s.wait_for(r"\[vmrt\] servoing: running \(pid (\d+)\)", 10).group(1))
    s.wait_for(r"switch at key image", 120)
    os.kill(pid, signal.SIGKILL)
    s.wait_for(r"servoing \(\d+\) ended, killed by SIGKILL: restarting", 30)
    code = s.finish(600)
    assert code == 0, s.out[-4000:]
    report = json.loads((tmp_path / "report" / "mission.json").read_text())
    assert report["outcome"] == "arrived" and len(report["recoveries"]) == 1
    assert "servoing lost" in report["recoveries"][0]["cause"]
    assert report["final_position_error_m"] < 0.05 and report["final_heading_error_deg"] < 2.0, report
    rec = Recording(tmp_path / "run.mcap")
    assert_commands_bounded(rec, "cmd/base_velocity")
    status = [msg.status for _r, msg in rec.decoded(["servo/state"])]
    held = status.index("holding")
    assert "lost" in status[held:] and status[held:].index("lost") >= 3  # held a while before giving up


def test_main_job_teaches_once_then_walks_to_the_goal(tmp_path):
    """`vmrt up configs/default.yaml` on a fresh machine (a fresh memory folder), with a test
    override that shortens the goal to the last leg: the memory is taught first, the walking
    Nao arrives within 10 cm (exit 0); a second start reuses the memory and arrives again."""
    mem = tmp_path / "cache" / "corridor-one_turn"
    (tmp_path / "first").mkdir()
    first, out1, rec = navigate(CONFIGS / "default.yaml", tmp_path / "first", f"memory.path={mem}",
                                "sim.params.start=[9.25, 3.2, 1.42]")
    assert "taught now; reused next time" in out1
    assert first["outcome"] == "arrived" and len(first["path"]) >= 5
    assert first["final_position_error_m"] < 0.10 and first["final_heading_error_deg"] < 2.0, first
    assert_commands_bounded(rec, "cmd/com_velocity")
    assert "fall" not in [msg.kind for _r, msg in rec.decoded(["sim/events"])]
    # the real nodes ran at their rates on the session clock: camera 10 Hz, walking control 100 Hz
    for key, hz in (("camera/top/image", 10.0), ("joint_targets", 100.0)):
        ts = np.array([msg.stamp for _r, msg in rec.decoded([key])])
        assert (len(ts) - 1) / (ts[-1] - ts[0]) == pytest.approx(hz, rel=0.05), key
    for node in ("sim", "perception", "localization", "planning", "servoing", "locomotion", "mission", "recorder"):
        assert f"{node}: running (pid" in out1, node
    assert not session_trouble(out1), "\n".join(session_trouble(out1))
    (tmp_path / "second").mkdir()
    second, out2, _ = navigate(CONFIGS / "default.yaml", tmp_path / "second", f"memory.path={mem}",
                               "sim.params.start=[8.9, 4.1, 1.62]")
    assert "taught before, reused" in out2 and "teaching" not in out2
    assert second["outcome"] == "arrived"
    assert second["final_position_error_m"] < 0.10 and second["final_heading_error_deg"] < 2.0, second
    assert math.isfinite(second["duration_s"])


def test_vmrt_goto_sends_goals_to_a_running_session(memory, tmp_path):
    """A session whose mission waits for goals: `vmrt goto` prints the progress and exits 0
    on arrival; an unknown place is refused at once with exit 1; the session goes on."""
    ns = "gototest"
    s = Session(CONFIGS / "kinematic.yaml", f"namespace={ns}", f"memory.path={memory}",
                f"servoing.params.memory={memory}", "mission.params.target=null",
                "mission.params.exit_on_outcome=false", "sim.params.start=[9.2, 4.0, 1.45]", "recording.enabled=false",
                cwd=tmp_path)
    try:
        s.wait_for(r"mission: memory .* places", 120)
        s.wait_for(r"\[vmrt\] perception: running", 60)
        goto = subprocess.run([sys.executable, "-m", "vmrt", "goto", "one_turn:end", "-N", ns, "--timeout", "240"],
                              capture_output=True, text=True, timeout=300)
        assert goto.returncode == 0, goto.stdout + goto.stderr
        assert "following: key image" in goto.stdout and "arrived" in goto.stdout
        bad = subprocess.run([sys.executable, "-m", "vmrt", "goto", "kitchen", "-N", ns], capture_output=True,
                             text=True, timeout=60)
        assert bad.returncode == 1 and "no key image or place 'kitchen'" in bad.stdout, bad.stdout + bad.stderr
        assert s.proc.poll() is None  # the session is still up
    finally:
        os.killpg(s.proc.pid, signal.SIGTERM)
        code = s.finish(60)
    assert code == 0, s.out[-3000:]
