"""The shipped sessions, run as a user runs them: `vmrt up configs/<x>.yaml` as a separate
process (one process per node), recorded, then judged from the recording. The navigation
configs (default, kinematic, ...) run in tests/test_navigation.py; every config passes
`vmrt check` in tests/test_runtime_config.py."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vmrt.recording.reader import Recording
from vmrt.testing import TEST_GRACE_S, session_trouble

CONFIGS = Path(__file__).parent.parent / "configs"


def vmrt_up(config: Path, *args: str, timeout: float) -> tuple[int, str]:
    """Run ``vmrt up CONFIG ARGS`` in its own process group; kill the group if it overruns."""
    proc = subprocess.Popen([sys.executable, "-m", "vmrt", "up", str(config), "--no-table",
                             "--set", f"grace_s={TEST_GRACE_S}", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"vmrt up {config.name} did not end within {timeout} s:\n{out[-3000:]}")
    return proc.returncode, out


def stamps(rec: Recording, suffix: str) -> np.ndarray:
    return np.array([msg.stamp for r, msg in rec.decoded([suffix])])


def rate(ts: np.ndarray) -> float:
    """Messages per second of session time over the span (after the first second)."""
    ts = ts[ts > ts[0] + 1.0]
    return (len(ts) - 1) / (ts[-1] - ts[0])


def torso_xy(rec: Recording) -> np.ndarray:
    return np.array([msg.position[:2] for _r, msg in rec.decoded(["ground_truth/torso_pose"])])


def assert_clean_exit(code: int, out: str) -> None:
    assert code == 0, out[-3000:]
    assert not session_trouble(out), "\n".join(session_trouble(out)) + "\n...\n" + out[-3000:]


def test_scripted_walk_with_every_node_as_a_process(tmp_path):
    """configs/scripted_walk.yaml: the sim (dynamic physics, lockstep) and the walking MPC really
    run: images at the camera rate, joint targets at the controller rate, the torso walked
    forward and nobody fell."""
    rec_path = tmp_path / "default.mcap"
    code, out = vmrt_up(CONFIGS / "scripted_walk.yaml", "--duration", "25", "--record", str(rec_path), timeout=150)
    assert_clean_exit(code, out)
    rec = Recording(rec_path)
    assert rec.finalized
    assert rate(stamps(rec, "camera/top/image")) == pytest.approx(10.0, rel=0.05)
    assert rate(stamps(rec, "joint_targets")) == pytest.approx(100.0, rel=0.05)
    events = [msg.kind for _r, msg in rec.decoded(["sim/events"])]
    assert "fall" not in events, events
    xy = torso_xy(rec)
    assert xy[-1, 0] - xy[0, 0] > 0.5, f"walked {xy[-1] - xy[0]} m"
    for node in ("sim", "locomotion", "commander", "recorder"):
        assert f"{node}: running (pid" in out
