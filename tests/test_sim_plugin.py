"""The mujoco_sim plugin through vmrt.testing.MockNode (no Zenoh)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from vmrt import messages as m
from vmrt.testing import MockNode
from vmrt_plugins.sim_mujoco import run as spec
from vmrt_sim.model import JOINT_NAMES, STAND_POSTURE


def _run(params, feed=()):
    node = MockNode(spec, params={"realtime_factor": 0, **params})
    for port, msg in feed:
        if port == "reset":
            node.request(port, msg)
        else:
            node.feed(port, msg)
    node.start()
    node._thread.join(120)
    assert not node._thread.is_alive()
    if node.error:
        raise node.error
    return node


def test_spec_ports():
    assert spec.name == "mujoco_sim" and spec.clock
    assert spec.outputs["image"].key == "camera/top/image"
    assert spec.inputs["base_velocity"].key == "cmd/base_velocity"
    assert spec.services["reset"].key == "sim/reset"


def test_kinematic_node_moves_and_publishes():
    node = _run({"world": "open_room", "mode": "kinematic", "duration": 1.0, "cmd_timeout": 10.0,
                 "start": [2.0, 5.0, 0.0], "sway": False},
                feed=[("base_velocity", m.VelocityCommand(vx=0.2))])
    imgs = node.sent["image"]
    assert len(imgs) == 11  # 10 Hz over 1 s, t = 0 .. 1
    a = imgs[-1].array()
    assert a.shape == (480, 640, 3) and imgs[-1].K_matrix()[0, 0] == pytest.approx(543.6, abs=1)
    torso = node.sent["torso_pose"][-1]
    assert torso.position[0] == pytest.approx(2.2, abs=0.003) and torso.position[1] == pytest.approx(5.0, abs=1e-6)
    assert node.now() == pytest.approx(1.0)
    js = node.sent["joint_states"][-1]
    assert js.names == JOINT_NAMES and len(js.position) == len(JOINT_NAMES)
    stamps = [p.stamp for p in node.sent["camera_pose"]]
    assert stamps == sorted(stamps)
    assert [e.kind for e in node.sent["events"]] == ["started"]


def test_dynamic_node_reset_service_and_targets():
    targets = m.JointTargets(names=list(STAND_POSTURE), position=np.array(list(STAND_POSTURE.values())))
    node = _run({"world": "open_room", "mode": "dynamic", "duration": 0.5, "camera_hz": 0},
                feed=[("joint_targets", targets), ("reset", m.ResetRequest(x=3.0, y=4.0, yaw=1.0))])
    assert node.replies and node.replies[0].ok
    assert "image" not in node.sent
    p = node.sent["torso_pose"][-1].position
    assert p[0] == pytest.approx(3.0, abs=0.03) and p[1] == pytest.approx(4.0, abs=0.03) and p[2] > 0.28
    assert [e.kind for e in node.sent["events"]] == ["started", "reset"]


def test_lockstep_waits_for_the_controller():
    """A controller thread answering each clock tick with targets: the sim never runs ahead."""
    import threading

    node = MockNode(spec, params={"realtime_factor": 0, "world": "open_room", "mode": "dynamic", "camera_hz": 0,
                                  "duration": 0.3, "lockstep": True, "lockstep_timeout": 5.0})
    names, pos = list(STAND_POSTURE), np.array(list(STAND_POSTURE.values()))
    lags = []
    stop = threading.Event()

    def controller():
        last = -1.0
        node.feed("joint_targets", m.JointTargets(names=names, position=pos, stamp=0.0))
        while not stop.is_set():
            clocks = node.sent.get("clock", [])
            if clocks and clocks[-1].stamp > last:
                last = clocks[-1].stamp
                lags.append(len(clocks))
                node.feed("joint_targets", m.JointTargets(names=names, position=pos, stamp=last))
            stop.wait(0.001)

    th = threading.Thread(target=controller, daemon=True)
    th.start()
    node.start()
    node._thread.join(60)
    t_end = time.monotonic() + 2.0  # let the controller see the last tick before stopping it
    while len(lags) < len(node.sent["clock"]) and time.monotonic() < t_end:
        time.sleep(0.001)
    stop.set()
    th.join(5)
    assert node.error is None and node.now() == pytest.approx(0.3)
    # every published clock tick was answered before the next one: no tick skipped by the controller
    assert len(node.sent["clock"]) == 30 and sorted(set(lags)) == list(range(1, 31))


def test_sim_command_runs_the_node_through_the_launcher():
    """`python -m vmrt_sim run`: options are SimParams fields; the node is launched as
    `vmrt up` launches it and ends with its simulated duration; a bad value is exit 2."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "vmrt_sim", "run", "--world", "corridor", "--duration", "1.0",
                        "--camera-hz", "2", "--realtime-factor", "0", "--no-sway"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "sim: running (pid" in r.stdout and "sim ended, exit code 0" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "vmrt_sim", "run", "--mode", "flying"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "nodes.sim.params.mode" in bad.stderr and "Traceback" not in bad.stderr


def test_camera_lockstep_waits_for_the_vision_loop_then_runs_free_when_it_is_gone():
    """A slow vision loop acknowledging each image (ServoState.image_stamp): the camera
    renders the next image only after the previous one was handled; when the loop stops
    answering, the camera goes on after the timeout instead of freezing the session."""
    import threading

    node = MockNode(spec, params={"realtime_factor": 0, "world": "open_room", "camera_hz": 10, "duration": 3.0,
                                  "camera_lockstep": True, "camera_lockstep_timeout": 0.3})
    stop = threading.Event()
    handled = []

    def vision():
        while not stop.is_set():
            imgs = node.sent.get("image", [])
            if imgs and (not handled or imgs[-1].stamp > handled[-1]) and len(handled) < 12:
                time.sleep(0.05)  # 50 ms of work per image, far slower than the free-running sim
                handled.append(imgs[-1].stamp)
                node.feed("camera_ack", m.ServoState(image_stamp=imgs[-1].stamp))
            stop.wait(0.001)

    th = threading.Thread(target=vision, daemon=True)
    th.start()
    node.start()
    node._thread.join(120)
    stop.set()
    th.join(5)
    assert node.error is None
    stamps = [i.stamp for i in node.sent["image"]]
    assert len(stamps) >= 30 and stamps[-1] > 2.9  # 3 s at 10 Hz: it went on after the loop stopped at 12
    # while the loop answered, every image was handled before the next one was rendered (the
    # lockstep starts with the first acknowledgement: a loaded machine may render one or two
    # images before the vision thread answers the first)
    i0 = stamps.index(handled[0])
    assert i0 <= 3 and handled[:11] == stamps[i0:i0 + 11]


def _runner(**params):
    """A SimRunner without a node: what it publishes by output, what it rejects by reason."""
    import collections

    from vmrt_sim.params import SimParams
    from vmrt_sim.runner import SimRunner

    sent, rejected = collections.defaultdict(list), collections.Counter()
    r = SimRunner(SimParams(realtime_factor=0, camera_hz=0, **params), publish=lambda k, msg: sent[k].append(msg),
                  reject=lambda what, detail="": rejected.update([what]))
    return r, sent, rejected


def test_base_velocity_is_finite_and_saturated_where_it_enters():
    """A NaN or infinite command is refused (the previous one holds), 1000 m/s is scaled
    into the declared limits (its direction kept); each counted; the pose stays finite."""
    from vmrt_sim.runner import BASE_VELOCITY_LIMITS

    r, _sent, rejected = _runner(world="open_room", mode="kinematic", start=[2.0, 5.0, 0.0], sway=False,
                                 cmd_timeout=10.0)
    try:
        r.on_base_velocity(m.VelocityCommand(vx=0.2))
        for _ in range(10):
            r.tick()
        r.on_base_velocity(m.VelocityCommand(vx=float("nan")))
        r.on_base_velocity(m.VelocityCommand(wz=float("inf")))
        for _ in range(10):
            r.tick()
        x, y, yaw = r.sim.base_pose()
        assert (x, y, yaw) == pytest.approx((2.04, 5.0, 0.0), abs=1e-9)  # 0.2 s at the last good command
        assert rejected == {"base_velocity: non-finite, refused": 2}
        r.on_base_velocity(m.VelocityCommand(vx=1000.0, vy=10.0))
        for _ in range(150):
            r.tick()
        x2, y2, _ = r.sim.base_pose()
        assert x2 - x == pytest.approx(1.5 * BASE_VELOCITY_LIMITS[0], rel=1e-6)  # 1.5 s at the limit
        assert (y2 - y) / (x2 - x) == pytest.approx(10.0 / 1000.0, rel=1e-6)  # the direction kept
        assert rejected["base_velocity: over the limits, saturated"] == 1
        assert all(np.isfinite(r.sim.T_world_torso()).ravel())
    finally:
        r.close()


def test_joint_targets_are_finite_known_and_inside_the_joint_limits():
    r, _sent, rejected = _runner(world="open_room", mode="kinematic", sway=False)
    try:
        lo, hi = r.joint_limits["HeadYaw"]
        r.on_joint_targets(m.JointTargets(names=["HeadYaw"], position=np.array([0.3])))
        r.on_joint_targets(m.JointTargets(names=["HeadYaw", "HeadPitch"], position=np.array([np.nan, 0.0])))
        r.on_joint_targets(m.JointTargets(names=["Tail"], position=np.array([0.1])))
        r.tick()
        names, q, _ = r.sim.joint_state()
        assert q[names.index("HeadYaw")] == pytest.approx(0.3)  # the refused ones changed nothing
        r.on_joint_targets(m.JointTargets(names=["HeadYaw"], position=np.array([hi + 5.0])))
        r.tick()
        names, q, _ = r.sim.joint_state()
        assert q[names.index("HeadYaw")] == pytest.approx(hi)
        assert rejected == {"joint_targets: non-finite, refused": 1, "joint_targets: unknown joint, refused": 1,
                            "joint_targets: outside the joint limits, saturated": 1}
        r.on_joint_targets(m.JointTargets(names=["HeadYaw"], position=np.array([lo])))  # on the limit: not counted
        assert sum(rejected.values()) == 3
    finally:
        r.close()


def test_reset_poses_are_finite_and_inside_the_world():
    r, sent, rejected = _runner(world="open_room", mode="kinematic")
    try:
        W, H = r.sim.world.spec.size
        nan = r.on_reset(m.ResetRequest(x=float("nan"), y=1.0))
        far = r.on_reset(m.ResetRequest(x=W + 100.0, y=1.0))
        assert not nan.ok and "non-finite" in nan.text
        assert not far.ok and "outside the world 'open_room'" in far.text
        assert "events" not in sent  # nothing was reset
        ok = r.on_reset(m.ResetRequest(x=1.0, y=1.5, yaw=0.5))
        assert ok.ok and r.sim.base_pose() == pytest.approx((1.0, 1.5, 0.5))
        assert rejected == {"reset: non-finite pose, refused": 1, "reset: outside the world, refused": 1}
    finally:
        r.close()


def test_the_sim_node_counts_what_it_rejects_in_its_status():
    node = _run({"world": "open_room", "mode": "kinematic", "duration": 0.3, "camera_hz": 0},
                feed=[("base_velocity", m.VelocityCommand(vx=float("nan"))),
                      ("reset", m.ResetRequest(x=-50.0))])
    assert node.status().rejected == {"base_velocity: non-finite, refused": 1, "reset: outside the world, refused": 1}
    assert node.replies and not node.replies[0].ok
    assert all(np.all(np.isfinite(p.position)) for p in node.sent["torso_pose"])
