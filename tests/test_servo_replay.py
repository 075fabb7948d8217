"""Issue 13's replay regression, as a user runs it: a following run recorded with
`vmrt up configs/kinematic.yaml` (overridden to be short: the corridor's last leg as the
memory, tests/assets/navigation/corridor_end.yaml, and a start three key images from the
goal), then `vmrt replay RUN --check CONFIG` re-runs perception and the servoing node on its
camera images, joint states and path and compares their outputs with the recorded ones.

Tolerance: |a - b| <= 1e-6 + 1e-6 |b| on every number (velocities in m/s and rad/s, twist,
servo state, feature points). The loop is deterministic given its inputs in the same order,
which the check's lockstep replay guarantees: measured, the re-run is bit for bit the
recording (largest difference 0). The margin allows float reassociation (another OpenCV or
BLAS build), and is far below what a law change moves: the second check, with lambda_t 3 %
above its default, differs by up to 2.5e-3 m/s and must fail.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from vmrt.recording.check import start_gaps
from vmrt.recording.reader import Recording

ROOT = Path(__file__).parent.parent
ASSETS = Path(__file__).parent / "assets" / "navigation"
NS = f"servoreplay{os.getpid()}"
#: the corridor with its last leg as the only route: taught in a third of one_turn's time
WORLD = str(ASSETS / "corridor_end.yaml")
TEACH = {"world": WORLD, "route": "last_leg", "keyframe_fraction": 0.6}
START = "sim.params.start=[9.1, 4.3, 1.5]"  # 0.1 m and 4 degrees off, three key images from the goal
TOLERANCE = ("--atol", "1e-6", "--rtol", "1e-6")
COMPARED = ("cmd/base_velocity", "perception/features", "servo/camera_twist", "servo/state")


def vmrt(*args: str, cwd: Path, timeout: float) -> tuple[int, str]:
    """`python -m vmrt ARGS` in its own process group (killed as a group on timeout)."""
    proc = subprocess.Popen([sys.executable, "-m", "vmrt", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=cwd, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"`vmrt {' '.join(args)}` did not end within {timeout} s:\n{out[-4000:]}")
    return proc.returncode, out


@pytest.fixture(scope="module")
def memory(tmp_path_factory) -> str:
    """A memory of the corridor's last leg, taught in a temporary folder."""
    from vmrt.config import MemoryConfig
    from vmrt_sim.taught_memory import ensure_memory

    path = tmp_path_factory.mktemp("memory") / "corridor_end-last_leg"
    return str(ensure_memory(MemoryConfig.model_validate({"path": str(path), "teach": TEACH})))


@pytest.fixture(scope="module")
def run(memory, tmp_path_factory) -> Path:
    """A short following run of the kinematic navigation, recorded. The session's start
    races (the simulator's first images go out while the recorder and perception join): a
    recording that missed the first image perception handled, or in which perception dropped
    one, cannot be reproduced (its tracks carry over from image to image) and is made again,
    at most twice."""
    why = ""
    for _attempt in range(3):
        tmp = tmp_path_factory.mktemp("run")
        overrides = [f"namespace={NS}", f"memory.path={memory}", f"servoing.params.memory={memory}",
                     *(f"memory.teach.{k}={v}" for k, v in TEACH.items()), f"sim.params.world={WORLD}",
                     "mission.params.target=last_leg:end", START, f"recording.path={tmp}/run.mcap",
                     f"mission.params.report_dir={tmp}/report"]
        code, out = vmrt("up", str(ROOT / "configs" / "kinematic.yaml"), "--no-table",
                         *(a for o in overrides for a in ("--set", o)), cwd=tmp, timeout=300)
        assert "taught before, reused" in out, out[-3000:]  # the fixture's memory
        assert code == 0 and "Traceback" not in out, out[-4000:]
        report = json.loads((tmp / "report" / "mission.json").read_text())
        assert report["outcome"] == "arrived" and len(report["path"]) >= 3, report
        rec = Recording(tmp / "run.mcap")
        states = [msg for _r, msg in rec.decoded(["servo/state"])]
        followed = {s.key_image for s in states if s.status == "following"}
        assert len(followed) >= 2, (followed, [s.status for s in states][-20:], out[-3000:])  # a switch on the way
        gaps = start_gaps(rec, ["camera/top/image"], list(COMPARED))
        if not gaps:
            return tmp / "run.mcap"
        why = gaps[0]
        print(f"recording again: {why}")
    pytest.fail(f"three recordings in a row could not be reproduced from their start ({why})")


def check_config(tmp: Path, asset: str, memory: str) -> Path:
    """``asset`` for this test's namespace and memory (the recorded session's)."""
    p = tmp / asset
    p.write_text(f"extends: {ASSETS / asset}\nnamespace: {NS}\nmemory: {{path: {memory}}}\n")
    return p


def table(out: str) -> dict[str, list[str]]:
    """The check's table: key -> its cells (recorded, re-run, shift, unpaired, differing,
    max |diff|, fields, result)."""
    rows = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip("│").split("│")]
        if cells and cells[0] in COMPARED:
            rows[cells[0]] = cells[1:]
    return rows


def test_replayed_run_reproduces_the_servo_loop_within_the_tolerance(run, memory, tmp_path):
    """Every compared output of the re-run perception and pbvs matches its recorded
    counterpart within 1e-6, hundreds of messages per key, through the key-image switches."""
    cfg = check_config(tmp_path, "replay_check.yaml", memory)
    code, out = vmrt("replay", str(run), "--check", str(cfg), "--rate", "20", *TOLERANCE, cwd=tmp_path, timeout=300)
    print(out[-3000:])
    assert code == 0, out[-4000:]
    assert "4 of 4 keys reproduced" in out and "lockstep" in out
    assert "not produced anew" not in out, out[-4000:]  # the lockstep never had to give up
    rows = table(out)
    assert set(rows) == set(COMPARED), out[-3000:]
    for key, cells in rows.items():
        recorded, rerun, unpaired, differing = int(cells[0]), int(cells[1]), cells[3], cells[4]
        assert recorded >= 100 and abs(rerun - recorded) <= 1, (key, cells)  # the last image, at most
        assert sum(int(n) for n in unpaired.split("/")) <= 1 and differing == "0", (key, cells)


def test_a_changed_servoing_law_fails_the_check(run, memory, tmp_path):
    """The same check with lambda_t 0.31 instead of 0.3: perception still reproduces, the
    servoing node's outputs do not, and the check exits 1."""
    cfg = check_config(tmp_path, "replay_check_gain.yaml", memory)
    code, out = vmrt("replay", str(run), "--check", str(cfg), "--rate", "20", *TOLERANCE, cwd=tmp_path, timeout=300)
    print(out[-3000:])
    assert code == 1, out[-4000:]
    differences = re.search(r"differences on (.*)", out)
    assert differences, out[-3000:]
    assert {"cmd/base_velocity", "servo/camera_twist"} <= set(differences.group(1).split(", ")), out[-3000:]
    rows = table(out)
    assert rows["perception/features"][-1] == "same"  # the images are handled as recorded
    cmd = rows["cmd/base_velocity"]
    assert int(cmd[4]) >= int(cmd[0]) // 2, rows  # most velocity references move
    largest = re.match(r"([0-9.e+-]+) \((\w+)\)", cmd[5])
    assert largest and float(largest.group(1)) > 1e-4, rows  # a hundred times the tolerance, at least


# -- the pieces, without processes --------------------------------------------------------------


def test_the_lockstep_holds_each_period_until_the_outputs_before_it_are_produced():
    import threading

    from vmrt_plugins.replay import OutputGate

    # images at 100 ... 400 ns; an output recorded at 50 (before the first image) is never awaited
    gate = OutputGate([100, 200, 300, 400], {"f": [50, 100, 200, 300]}, timeout_s=0.05)
    assert gate.behind(40) == {} and gate.behind(100) == {} and gate.behind(199) == {}
    assert gate.behind(200) == {"f": 1} and gate.behind(300) == {"f": 2}
    gate.produced("f", 100)
    assert gate.behind(200) == {} and gate.behind(300) == {"f": 1}
    stop = threading.Event()
    threading.Timer(0.01, gate.produced, ("f", 200)).start()
    gate.wait(300, stop)  # returns when the output arrives, nothing given up
    assert gate.given_up == {"f": 0} and gate.waits == 1
    assert gate.behind(399) == {} and gate.behind(400) == {"f": 1}
    gate.wait(450, stop)  # the output for 300 never comes: given up after the timeout
    assert gate.given_up == {"f": 1} and gate.behind(10_000) == {}


def test_the_lockstep_publisher_waits_by_the_stamp_in_the_header():
    import threading

    from vmrt import codec
    from vmrt import messages as m
    from vmrt_plugins.replay import OutputGate

    image, s = "camera/top/image", int(1e9)
    gate = OutputGate([s, 2 * s, 3 * s], {"cmd": [s, 2 * s]}, timeout_s=5.0, on={image})
    sent = []
    publish = gate.publisher(lambda suffix, h, p: sent.append(suffix), threading.Event())

    def send(key, stamp):
        msg = m.Image(width=0, height=0, encoding="rgb8") if key == image else m.JointState(names=[], position=[])
        msg.stamp = stamp
        publish(key, *codec.encode(msg))

    send(image, 1.0)  # the first period: nothing to wait for
    send("joint_states", 1.5)
    # stamped two periods ahead, recorded before the second image (a node stamping ahead of
    # the simulator): it waits for nothing beyond the first image's outputs, not for ever
    threading.Timer(0.05, gate.produced, ("cmd", s)).start()
    send("mission/state", 3.0)
    assert sent == [image, "joint_states", "mission/state"] and gate.waits == 1
    threading.Timer(0.05, gate.produced, ("cmd", 2 * s)).start()
    send(image, 2.0)
    send(image, 3.0)  # waits for the second image's cmd
    assert sent[-2:] == [image, image] and gate.waits == 2 and gate.given_up == {"cmd": 0}


def test_the_comparison_reports_how_close_the_runs_are():
    from vmrt import messages as m
    from vmrt.recording.compare import compare_streams

    rec = [m.VelocityCommand(vx=0.05, vy=0.01, wz=0.0, stamp=0.1 * i) for i in range(4)]
    fresh = [m.VelocityCommand(vx=0.05 + 4e-7, vy=0.01, wz=0.0, stamp=0.1 * i) for i in range(4)]
    (d,) = compare_streams({"cmd": rec}, {"cmd": fresh}, atol=1e-6, rtol=0.0)
    assert d.ok and d.largest[0] == "vx" and d.largest[1] == pytest.approx(4e-7)
    assert d.max_abs["vy"] == 0.0 and "stamp" not in d.max_abs
    (d,) = compare_streams({"cmd": rec}, {"cmd": fresh}, atol=1e-7, rtol=0.0)
    assert not d.ok and d.differing == 4 and d.fields == {"vx": 4}
