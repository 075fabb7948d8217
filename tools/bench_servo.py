"""Latency of the visual servo loop across the real processes: camera image -> cmd/com_velocity.

Run:  python tools/bench_servo.py            (about 3 minutes; ~40 s more if the memory is not cached)
      python tools/bench_servo.py --quick    (under a minute: 10 Hz, PBVS, 6 s, a small memory)

What it measures (issue 13's benchmark). The ``perception`` and ``pbvs`` / ``ibvs`` plugins
run as separate processes started by :class:`vmrt.launcher.Launcher`, as ``vmrt up`` starts
them, on local Zenoh peers, with no clock publisher (wall time). This process is the
camera: a node of the session that publishes 640 x 480 RGB ``camera/top/image`` at 10 Hz
or 30 Hz on a fixed schedule, ``joint_states`` (head angles 0) at the simulator's 100 Hz,
and the path on ``servo/path`` (latched). It subscribes to ``perception/features``,
``cmd/com_velocity`` and ``servo/state``; each image's stamp is the time.monotonic() of
its send, echoed by the features, the command and the state, so one clock times both
ends. Per frame: latency = the command's arrival (in Zenoh's callback, here) minus the
image's send, split into the perception leg (to the features' arrival) and the servo leg
(this process subscribing to the features costs perception one more delivery). A frame
is answered when a command with its stamp arrives; a node's latest-only queue drops the
frames it cannot keep up with (its ``NodeStatus`` counts them: the "dropped" column).
Sustained = at least 99 % of the frames answered. CPU = utime + stime of each node's
process over the timed frames (and their last 1.5 s), per frame sent.

Frames: a following sequence, rendered BEFORE any timing. The memory is the default
config's (``configs/default.yaml``: corridor/one_turn, keyframe_fraction 0.6; its cache in
``~/.cache/vmrt/memories`` is reused only if taught from exactly that spec, else it is
taught into a temporary folder); quick mode teaches route first_leg fast (0.3 m/s, 2
frames/s). The kinematic simulator (with the gait sway) starts 0.3 m left of a key image
and 10 degrees off, at the route's turn (one_turn turns on the spot at its corner, a key
image every ~10 degrees), and the in-process pipeline (PBVS) drives it along the rest of
the path in closed loop at the highest rate asked; its images are kept, and a lower rate
takes every n-th one. Both laws get the same images (which key image a frame is measured
against does not depend on the law).

Baseline in the same run, paired: the same pipeline in ONE process, no bus
(``vmrt_plugins.perception.Perception.process`` then ``vmrt_plugins.servoing.Servo.on_features``),
paced at the same rate with a latest-only camera (a frame due while the loop is busy
replaces the waiting one; the skipped ones are "dropped"). The frames of a run are cut
into ``--rounds`` consecutive segments; for each, the in-process pipeline and the bus
pipeline take turns on it (alternating which goes first), both starting from the same
state: the path re-sent from the key image the closed-loop run was at there (a fresh
subtask; the bus node's handshake sends the segment's first frame, which the in-process
pass takes untimed too), the trackers continuing. ``vs_baseline`` = the median over
rounds of bus median / in-process median: what the process split costs, with both under
the same machine load (this 2-core machine is shared; the load average is printed).
Stage costs come from the in-process passes: perception's ``timings_ms`` (gray, track,
detect, describe), then, inside the servo step, timing wrappers (in this process only,
restored after) around ``candidate_matches`` (matching), ``estimate_homography``,
``decompose_homography``, ``metric_scale``, the law, and the camera mount's eq. (3)-(4)
(``com_velocity``, ``planar_jacobian``); ``rest`` = the servo step minus those (eq. 8,
messages, bookkeeping).

Target on this machine (issue 13): median <= 15 ms, p99 <= 40 ms, the 30 Hz rate sustained.
The very last stdout line is one JSON object of headline figures; the launcher's lines and
the nodes' logs go to stderr.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import logging
import math
import os
import shutil
import signal
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vmrt import codec
from vmrt import messages as m
from vmrt.errors import VmrtError

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO / "configs" / "default.yaml"
W, H = 640, 480
TARGET_MEDIAN_MS, TARGET_P99_MS, SUSTAINED_SHARE = 15.0, 40.0, 0.99
START_LEFT_M, START_YAW_DEG = 0.3, -10.0  # the start: left of a key image, turned right (towards the path)
CAMERA_AHEAD_M = 0.06  # the camera is ~6 cm ahead of the robot origin (docs/servoing.md)
DRAIN_S = 1.5  # after the last frame of a segment: its answers, then a NodeStatus that counts it
LOG = logging.getLogger("bench_servo")
PROVIDED = ("camera/top/image", "joint_states", "servo/path")  # published by this process


# ------------------------------------------------------------------------------ memory and frames

def memory_folder(quick: bool, tmp: Path, console) -> Path:
    """The visual memory to follow: the default config's (its cache if taught from the same
    spec, else taught into ``tmp``), or in quick mode a small one taught into ``tmp``."""
    from vmrt.config import MemoryConfig, TeachSpec, load_config
    from vmrt.memory.storage import MANIFEST, load_manifest
    from vmrt_sim.taught_memory import ensure_memory

    if quick:
        spec = TeachSpec(world="corridor", route="first_leg", speed=0.3, frame_hz=2.0, keyframe_fraction=0.6)
        return ensure_memory(MemoryConfig(path=str(tmp / "memory-first_leg"), teach=spec), console=console)
    want = load_config(DEFAULT_CONFIG).memory
    if want.teach is None:
        raise VmrtError(f"{DEFAULT_CONFIG}: memory.teach is not set; the benchmark teaches the main job's memory")
    cached = want.folder()
    if cached is not None and (cached / MANIFEST).is_file():
        if (load_manifest(cached).get("meta") or {}).get("teach") == want.teach.model_dump():
            console.print(f"[bench_servo] memory {cached}: the default config's, reused", markup=False)
            return cached
    return ensure_memory(MemoryConfig(path=str(tmp / "memory"), teach=want.teach), console=console)


def _robot_under(T_world_camera: np.ndarray) -> tuple[float, float, float]:
    """(x, y, yaw) of the robot under a camera: yaw of the optical axis, origin behind the camera."""
    z = T_world_camera[:3, 2]
    yaw = math.atan2(z[1], z[0])
    x, y = T_world_camera[0, 3], T_world_camera[1, 3]
    return x - CAMERA_AHEAD_M * math.cos(yaw), y - CAMERA_AHEAD_M * math.sin(yaw), yaw


def start_and_path(mem, start_key: int | None) -> tuple[int, tuple[float, float, float], list[int]]:
    """The start key image's index in the (first) branch, the start pose (0.3 m left of it,
    10 degrees off) and the path (the key images after it, to the branch's end).

    Default start: 3 key images before the largest heading change over 3 key images (the
    turn); the second key image when the route turns less than 20 degrees."""
    ids = next(iter(mem.branches().values()))
    poses = [_robot_under(mem.key(i).T_world_camera) for i in ids]
    if start_key is None:
        turn = [abs(math.remainder(poses[min(i + 3, len(ids) - 1)][2] - poses[i][2], 2 * math.pi))
                for i in range(len(ids))]
        i_turn = int(np.argmax(turn))
        start_key = max(0, i_turn - 3) if math.degrees(turn[i_turn]) >= 20 else 1
    if start_key < 0:
        start_key += len(ids)
    if not 0 <= start_key < len(ids) - 1:
        raise VmrtError(f"--start-key {start_key}: the branch has {len(ids)} key images; the path needs one after it")
    x, y, yaw = poses[start_key]
    start = (x - START_LEFT_M * math.sin(yaw), y + START_LEFT_M * math.cos(yaw), yaw + math.radians(START_YAW_DEG))
    return start_key, start, list(ids[start_key + 1:])


def make_servo(registry, law: str, folder: Path, mem):
    """The servoing plugin's own per-node object (``Servo``), with the plugin's default parameters."""
    from vmrt_plugins.servoing import Servo

    p = registry.plugins[law].params_model().model_validate({"memory": str(folder)})
    return Servo(mem, p.memory, p.law, p.follower, LOG)


def make_perception():
    from vmrt_plugins.perception import Params, Perception

    return Perception(Params(), LOG)


def joint_state() -> m.JointState:
    """All joints at 0 (head angles 0), as the simulator publishes them."""
    from vmrt_sim.model import JOINT_NAMES

    z = np.zeros(len(JOINT_NAMES))
    return m.JointState(names=list(JOINT_NAMES), position=z, velocity=z.copy(), effort=z.copy())


@dataclass
class Sequence:
    """Images of a closed-loop following run at ``hz``, and what that run did."""

    hz: float
    images: list  # vmrt.messages.Image, 640 x 480 rgb8
    keys: list[int]  # per image: the key image it was measured against
    statuses: collections.Counter
    travelled_m: float
    render_s: float

    @property
    def key_images(self) -> list[int]:
        """The key images measured against, in order, without repeats."""
        return [k for i, k in enumerate(self.keys) if k >= 0 and (i == 0 or self.keys[i - 1] != k)]


def follow_sequence(world: str, seed: int, registry, folder: Path, mem, path: list[int],
                    start: tuple[float, float, float], hz: float, n: int) -> Sequence:
    """Render ``n`` images at ``hz`` while the in-process pipeline (PBVS) drives the kinematic
    simulator (with the gait sway) along ``path``: a following sequence, as the robot sees it."""
    from vmrt_sim.core import Simulation

    perception, servo = make_perception(), make_servo(registry, "pbvs", folder, mem)
    why = servo.on_path(m.FollowRequest(path=path, memory=str(folder)))
    if why:
        raise VmrtError(f"bench_servo: {why}")
    images, keys, statuses = [], [], collections.Counter()
    render_s = travelled = 0.0
    with Simulation(world, mode="kinematic", width=W, height=H, seed=seed, sway=True, start=start) as sim:
        K = sim.camera_intrinsics()
        for k in range(n):
            t0 = time.perf_counter()
            rgb = sim.render_camera()
            render_s += time.perf_counter() - t0
            img = m.Image.from_array(rgb, K, stamp=(k + 1) / hz)
            img.seq = k
            f = perception.process(img)
            cmd, _, st = servo.on_features(f) if f is not None else (m.VelocityCommand(), None, None)
            images.append(img)
            keys.append(st.key_image if st is not None else -1)
            statuses[st.status if st is not None else "no features"] += 1
            x0, y0, _ = sim.base_pose()
            sim.set_base_velocity(cmd.vx, cmd.vy, cmd.wz)
            sim.step(1.0 / hz)
            x1, y1, _ = sim.base_pose()
            travelled += math.hypot(x1 - x0, y1 - y0)
    return Sequence(hz, images, keys, statuses, travelled, render_s)


# ------------------------------------------------------------------------------ results

@dataclass
class Run:
    """One pipeline (``bus`` or ``inproc``), law and camera rate, over all its segments."""

    path: str
    law: str
    hz: float
    sent: int = 0
    latency_ms: list[float] = field(default_factory=list)  # per answered frame
    perception_ms: list[float] = field(default_factory=list)  # bus: send -> features arrival
    servo_ms: list[float] = field(default_factory=list)  # bus: features arrival -> command arrival
    round_medians: list[float] = field(default_factory=list)
    statuses: collections.Counter = field(default_factory=collections.Counter)
    dropped: dict[str, int] = field(default_factory=dict)  # node -> frames its latest-only queue dropped
    cpu_s: dict[str, float] = field(default_factory=lambda: collections.defaultdict(float))  # process -> s
    stages: dict[str, list[float]] = field(default_factory=lambda: collections.defaultdict(list))

    @property
    def answered(self) -> int:
        return len(self.latency_ms)

    @property
    def share(self) -> float:
        return self.answered / self.sent if self.sent else float("nan")

    @property
    def answer_hz(self) -> float:
        """Answers per second of camera time."""
        return self.answered * self.hz / self.sent if self.sent else float("nan")

    @property
    def sustained(self) -> bool:
        return self.share >= SUSTAINED_SHARE

    def cpu_ms_per_frame(self) -> dict[str, float]:
        return {k: 1e3 * v / self.sent for k, v in self.cpu_s.items()} if self.sent else {}

    def q(self, p: float, xs: list[float] | None = None) -> float:
        xs = self.latency_ms if xs is None else xs
        return float(np.percentile(xs, p)) if xs else float("nan")


# ------------------------------------------------------------------------------ in-process baseline

class _Stopwatch:
    """Per-frame seconds by stage, from wrappers around the functions the servo step calls.
    A call made inside another timed call counts for the outer one only (no double count)."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = collections.defaultdict(float)
        self._inside = False

    def wrap(self, fn, stage: str):
        def timed(*a, **k):
            if self._inside:
                return fn(*a, **k)
            self._inside = True
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.acc[stage] += time.perf_counter() - t0
                self._inside = False

        return timed


class _TimedLaw:
    """A ServoLaw (a name and a __call__) timing the law it wraps."""

    def __init__(self, law, watch: _Stopwatch) -> None:
        self.name = law.name
        self._call = watch.wrap(law, "law")

    def __call__(self, inp):
        return self._call(inp)


SERVO_STAGES = ("matching", "homography", "decomposition", "scale", "law", "eq34")


@contextlib.contextmanager
def stage_clocks(servo):
    """Time the stages of ``servo``'s step: functions patched in this process only, restored after."""
    import vmrt.servoing.follower as follower_mod
    import vmrt.vision.pose as pose_mod

    watch = _Stopwatch()
    patches = [(pose_mod, "candidate_matches", "matching"), (pose_mod, "estimate_homography", "homography"),
               (pose_mod, "decompose_homography", "decomposition"), (follower_mod, "metric_scale", "scale")]
    gone = [f"{mod.__name__}.{name}" for mod, name, _ in patches if not hasattr(mod, name)]
    if gone:
        raise VmrtError(f"bench_servo: {', '.join(gone)} no longer exist(s): update stage_clocks to time the stages")
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patches]
    fol = servo.follower
    law, mount = fol.law, fol.mount
    try:
        for mod, name, stage in patches:
            setattr(mod, name, watch.wrap(getattr(mod, name), stage))
        fol.law = _TimedLaw(law, watch)
        mount.com_velocity = watch.wrap(mount.com_velocity, "eq34")  # instance attributes shadow the methods
        mount.planar_jacobian = watch.wrap(mount.planar_jacobian, "eq34")
        yield watch
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
        fol.law = law
        mount.__dict__.pop("com_velocity", None)
        mount.__dict__.pop("planar_jacobian", None)


def _sleep_until(t: float) -> None:
    while (d := t - time.monotonic()) > 0:
        time.sleep(d)


class InProcess:
    """Perception.process then Servo.on_features in this process, paced, latest-only camera."""

    def __init__(self, run: Run, registry, folder: Path, mem) -> None:
        self.run, self.folder = run, folder
        self.perception = make_perception()
        self.servo = make_servo(registry, run.law, folder, mem)
        self.servo.on_joint_states(joint_state())

    def segment(self, images: list, path: list[int]) -> list[float]:
        """Follow ``path`` (a fresh subtask) over ``images``: the first one untimed (the bus
        handshake's frame), the others at the run's rate; the latencies, ms."""
        run, hz = self.run, self.run.hz
        self.servo.on_path(m.FollowRequest(path=path, memory=str(self.folder)))
        self.servo.on_features(self.perception.process(images[0]))
        lat: list[float] = []
        run.sent += len(images) - 1
        cpu0 = time.process_time()
        with stage_clocks(self.servo) as watch:
            t0 = time.monotonic() + 0.05
            i, n = 1, len(images)
            while i < n:
                due = t0 + (i - 1) / hz
                if time.monotonic() < due:  # on time: the frame is "published" when the loop wakes for it
                    _sleep_until(due)
                    j, arrived = i, time.monotonic()
                else:  # behind: the latest frame already due replaces those before it
                    j = min(n - 1, i + int((time.monotonic() - due) * hz))
                    arrived = t0 + (j - 1) / hz
                watch.acc.clear()
                a = time.perf_counter()
                f = self.perception.process(images[j])
                b = time.perf_counter()
                out = self.servo.on_features(f) if f is not None else None
                c = time.perf_counter()
                lat.append(1e3 * (time.monotonic() - arrived))
                run.statuses[out[2].status if out is not None else "no features"] += 1
                st = run.stages
                for k, v in self.perception.timings_ms.items():
                    st[k].append(v)
                st["features"].append(1e3 * (b - a))
                for s in SERVO_STAGES:
                    st[s].append(1e3 * watch.acc.get(s, 0.0))
                st["servo"].append(1e3 * (c - b))
                st["rest"].append(1e3 * (c - b - sum(watch.acc.values())))
                st["total"].append(1e3 * (c - a))
                i = j + 1
        run.cpu_s["process"] += time.process_time() - cpu0
        run.latency_ms += lat
        run.round_medians.append(med(lat))
        run.dropped = {"inproc": run.sent - run.answered}
        return lat


# ------------------------------------------------------------------------------ the bus pipeline

def _camera_spec():
    from vmrt.plugin import Output, plugin

    @plugin(name="bench_camera", outputs={
        "image": Output("camera/top/image", m.Image),
        "joint_states": Output("joint_states", m.JointState),
        "path": Output("servo/path", m.FollowRequest, latched=True)})
    def spec(node, params):  # pragma: no cover - never run: this process drives the node
        pass

    return spec


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def session_config(ns: str, law: str, folder: Path, registry):
    """The session: perception and the servoing plugin with their defaults, as in configs/default.yaml."""
    from vmrt.config import Config, validate

    cfg = Config.model_validate({
        "namespace": ns, "sim_time": False, "grace_s": 2.0,
        "nodes": [{"name": "perception", "plugin": "perception", "restart": "never"},
                  {"name": "servoing", "plugin": law, "restart": "never", "params": {"memory": str(folder)}}]})
    problems = [p for p in validate(cfg, registry) if not any(f"({k})" in p for k in PROVIDED)]
    if problems:
        raise VmrtError("bench_servo: session config: " + "; ".join(problems))
    return cfg


def _recorder(store: list):
    """A Zenoh callback keeping (arrival time, header bytes): decoded later, off the clock."""
    def on_sample(sample) -> None:
        att = sample.attachment
        store.append((time.monotonic(), att.to_bytes() if att is not None else b""))

    return on_sample


def _decoded(items):
    for t, header in items:
        try:
            yield t, codec.decode_header(header)
        except Exception:  # noqa: BLE001 - not ours to judge: the receiving node counts it
            continue


class BusSession:
    """perception + servoing launched as ``vmrt up`` launches them; this process is their camera."""

    def __init__(self, run: Run, registry, folder: Path, joint_hz: float, console) -> None:
        self.run, self.registry, self.folder, self.console = run, registry, folder, console
        self.joint_period = 1.0 / joint_hz if joint_hz > 0 else None
        self.ns = f"benchservo{os.getpid()}"
        self.launcher = None
        self.session = self.node = None
        self.feats: list = []
        self.cmds: list = []
        self.states: list = []
        self._subs: list = []

    def __enter__(self) -> BusSession:
        from vmrt import bus
        from vmrt.launcher import Launcher
        from vmrt.node import ZenohNode

        cfg = session_config(self.ns, self.run.law, self.folder, self.registry)
        self.launcher = Launcher(cfg, self.registry, live_table=False, console=self.console, log_level="WARNING")
        try:
            self.launcher.start()
            t_end = time.monotonic() + 60
            while not all(n.state == "running" for n in self.launcher.nodes.values()):
                bad = [n.cfg.name for n in self.launcher.nodes.values() if n.state in ("failed", "exited")]
                if bad or time.monotonic() > t_end:
                    raise VmrtError(f"bench_servo: node(s) {', '.join(bad) or 'not all'} did not start "
                                    "(their log is on stderr)")
                self.launcher.wait(0.1)
            self.session = bus.open_session(self.launcher.node_settings())
            for k, store in (("perception/features", self.feats), ("cmd/com_velocity", self.cmds),
                             ("servo/state", self.states)):
                self._subs.append(self.session.declare_subscriber(bus.key(self.ns, k), _recorder(store)))
            self.node = ZenohNode(_camera_spec(), "bench_camera", self.session, namespace=self.ns)
            self.joints = joint_state()
            self.next_joint = time.monotonic()
            self.pids = {name: n.proc.pid for name, n in self.launcher.nodes.items()}
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        self._subs = []
        if self.node is not None:
            self.node.close()
            self.node = None
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()
            self.session = None
        if self.launcher is not None:
            self.launcher.shutdown()  # SIGTERM, then SIGKILL after grace_s; returns when all are reaped
            self.launcher = None

    def check_nodes(self) -> None:
        """A node that has ended is an error (the launcher would restart none: restart never)."""
        dead = [f"{name} (exit code {n.proc.poll()})" for name, n in self.launcher.nodes.items()
                if n.proc is not None and n.proc.poll() is not None]
        if dead:
            raise VmrtError(f"bench_servo: node(s) {', '.join(dead)} ended during the run (their log is on stderr)")

    # -- the camera ---------------------------------------------------------------------
    def pace(self, until: float) -> None:
        """Wait until ``until``, publishing joint states whenever they are due."""
        while True:
            now = time.monotonic()
            if self.joint_period is not None and now >= self.next_joint:
                self.joints.stamp = 0.0  # node.send stamps it now
                self.node.send("joint_states", self.joints)
                self.next_joint += self.joint_period * max(1, math.ceil((now - self.next_joint) / self.joint_period))
                continue
            if now >= until:
                return
            time.sleep(max(0.0, (until if self.joint_period is None else min(until, self.next_joint)) - now))

    def send_image(self, img) -> float:
        img.stamp = t = time.monotonic()  # unique, and the send time: echoed by features, command, state
        self.node.send("image", img)
        return t

    def handshake(self, img0, path: list[int], goal: int, timeout: float = 90.0) -> None:
        """Until the servo follows ``path`` as goal ``goal`` (nodes started, memory loaded,
        subscriptions propagated: ``img0`` resent every 0.3 s), then as goal ``goal + 1``
        (set_path again: a fresh subtask) having seen ``img0`` once."""
        seen = len(self.states)
        for g, retry in ((goal, 0.3), (goal + 1, 5.0)):
            self.node.send("path", m.FollowRequest(path=path, memory=str(self.folder), goal_id=g))
            t_end = time.monotonic() + timeout
            ok = False
            while not ok:
                self.check_nodes()
                if time.monotonic() > t_end:
                    raise VmrtError(f"bench_servo: no servo/state for goal {g} within {timeout:g} s "
                                    "(the nodes' log is on stderr)")
                self.pace(time.monotonic() + 0.05)
                self.send_image(img0)
                t_retry = time.monotonic() + retry
                while time.monotonic() < t_retry and not ok:
                    self.pace(time.monotonic() + 0.01)
                    new = self.states[seen:]
                    seen += len(new)
                    ok = any(isinstance(st, m.ServoState) and st.goal_id == g and st.status != "idle"
                             for _, st in _decoded(new))

    def segment(self, images: list, path: list[int], goal: int) -> list[float]:
        """``images[0]`` through the handshake, the others on the run's schedule; the latencies, ms."""
        run = self.run
        self.handshake(images[0], path, goal)
        n_feats, n_cmds, n_states = len(self.feats), len(self.cmds), len(self.states)
        cpu0 = {name: _cpu_s(pid) for name, pid in self.pids.items()}
        sent: list[float] = []
        t0 = time.monotonic() + 0.1
        for i, img in enumerate(images[1:]):
            self.pace(t0 + i / run.hz)
            sent.append(self.send_image(img))
        self.pace(time.monotonic() + DRAIN_S)
        self.check_nodes()
        for name, pid in self.pids.items():
            run.cpu_s[name] += _cpu_s(pid) - cpu0[name]
        ours = set(sent)
        f_at: dict[float, float] = {}
        c_at: dict[float, float] = {}
        for store, n0, at in ((self.feats, n_feats, f_at), (self.cmds, n_cmds, c_at)):
            for t, msg in _decoded(store[n0:]):
                if msg.stamp in ours and msg.stamp not in at:
                    at[msg.stamp] = t
        for _, st in _decoded(self.states[n_states:]):
            if isinstance(st, m.ServoState) and st.image_stamp in ours:
                run.statuses[st.status] += 1
        lat = []
        for t in sent:
            if t in c_at:
                lat.append(1e3 * (c_at[t] - t))
                if t in f_at:
                    run.perception_ms.append(1e3 * (f_at[t] - t))
                    run.servo_ms.append(1e3 * (c_at[t] - f_at[t]))
        run.sent += len(sent)
        run.latency_ms += lat
        run.round_medians.append(med(lat))
        for name, key in (("perception", "camera/top/image"), ("servoing", "perception/features")):
            st = self.launcher.nodes[name].status  # published once a second: the drain covers it
            run.dropped[name] = int(st.dropped.get(key, 0)) if st is not None else -1
        return lat


def measure(seq: Sequence, hz: float, law: str, rounds: int, path: list[int], registry, folder: Path, mem,
            joint_hz: float, console) -> tuple[Run, Run]:
    """The bus pipeline and its in-process baseline, taking turns on ``rounds`` segments."""
    step = int(round(seq.hz / hz))
    idx = list(range(0, len(seq.images), step))
    bus_run, base_run = Run("bus", law, hz), Run("inproc", law, hz)
    inproc = InProcess(base_run, registry, folder, mem)
    with BusSession(bus_run, registry, folder, joint_hz, console) as session:
        for r, seg in enumerate(np.array_split(np.array(idx), rounds)):
            images = [seq.images[i] for i in seg]
            key = seq.keys[seg[0]]
            seg_path = path[path.index(key):] if key in path else path
            for which in ("inproc", "bus") if r % 2 == 0 else ("bus", "inproc"):  # turns, alternating
                if which == "bus":
                    session.segment(images, seg_path, goal=2 * r + 1)
                else:
                    inproc.segment(images, seg_path)
            print(f"  {law} {hz:g} Hz round {r + 1}/{rounds} (key image {key}, {len(images) - 1} frames): "
                  f"bus median {bus_run.round_medians[-1]:.2f} ms, in-process {base_run.round_medians[-1]:.2f} ms",
                  flush=True)
    return bus_run, base_run


# ------------------------------------------------------------------------------ report

def med(xs) -> float:
    return statistics.median(xs) if len(xs) else float("nan")


def finite(obj):
    """``obj`` with NaN and infinities as None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def paired_ratio(bus: Run, base: Run) -> float:
    """Median over rounds of bus median / in-process median (the same frames, taking turns)."""
    return med([b / a for b, a in zip(bus.round_medians, base.round_medians, strict=True) if a > 0])


def latency_table(pairs: list[tuple[Run, Run]]):
    from rich.table import Table

    t = Table(title="image published -> cmd/com_velocity published, 640 x 480, ms per frame (wall clock)")
    for c in ("law", "Hz", "pipeline", "frames", "answered", "answers/s", "median", "p90", "p99", "max",
              "percep. leg", "servo leg", "dropped", "CPU ms/frame", "following", "vs_baseline"):
        t.add_column(c, justify="left" if c in ("law", "pipeline", "dropped", "CPU ms/frame") else "right")
    for bus, base in pairs:
        for r in (bus, base):
            cpu = r.cpu_ms_per_frame()
            follow = r.statuses.get("following", 0) / max(1, sum(r.statuses.values()))
            t.add_row(r.law, f"{r.hz:g}", "bus, 2 processes" if r is bus else "in-process",
                      str(r.sent), f"{100 * r.share:.1f} %", f"{r.answer_hz:.1f}", f"{med(r.latency_ms):.2f}",
                      f"{r.q(90):.2f}", f"{r.q(99):.2f}", f"{r.q(100):.2f}",
                      f"{med(r.perception_ms):.2f}" if r.perception_ms else "-",
                      f"{med(r.servo_ms):.2f}" if r.servo_ms else "-",
                      " ".join(f"{k} {v}" for k, v in r.dropped.items()),
                      " ".join(f"{k} {v:.1f}" for k, v in cpu.items()), f"{100 * follow:.0f} %",
                      f"{paired_ratio(bus, base):.2f}" if r is bus else "")
    return t


STAGE_COLUMNS = (("gray", "gray"), ("track", "LK track"), ("detect", "detect*"), ("describe", "describe"),
                 ("features", "features"), ("matching", "matching"), ("homography", "homography"),
                 ("decomposition", "decomp."), ("scale", "scale"), ("law", "law"), ("eq34", "eq. 3-4"),
                 ("rest", "rest"), ("servo", "servo step"), ("total", "total"))


def _stage(r: Run, key: str) -> float:
    xs = r.stages.get(key, [])
    return float(np.mean(xs)) if key == "detect" and xs else med(xs)  # detection: on some frames only


def stage_table(pairs: list[tuple[Run, Run]]):
    from rich.table import Table

    t = Table(title="stage costs in-process, same frames, ms per frame: median (p99); "
                    "* detect: mean per frame (re-detection runs on some frames only)")
    t.add_column("law")
    t.add_column("Hz", justify="right")
    for _, label in STAGE_COLUMNS:
        t.add_column(label, justify="right")
    for _, r in pairs:
        cells = [f"{_stage(r, k):.2f}" if k == "detect" else f"{_stage(r, k):.2f} ({r.q(99, r.stages[k]):.1f})"
                 for k, _ in STAGE_COLUMNS]
        t.add_row(r.law, f"{r.hz:g}", *cells)
    return t


def headline(pairs: list[tuple[Run, Run]], seq: Sequence, memory: Path, path: list[int], took: float,
             load: tuple) -> dict:
    out: dict = {"runs": {}}
    for bus, base in pairs:
        out["runs"][f"{bus.law}@{bus.hz:g}"] = {
            "median_ms": round(med(bus.latency_ms), 2), "p99_ms": round(bus.q(99), 2),
            "max_ms": round(bus.q(100), 2), "answered": round(bus.share, 4), "answers_hz": round(bus.answer_hz, 2),
            "sustained": bus.sustained, "perception_leg_ms": round(med(bus.perception_ms), 2),
            "servo_leg_ms": round(med(bus.servo_ms), 2), "dropped": bus.dropped,
            "cpu_ms_per_frame": {k: round(v, 2) for k, v in bus.cpu_ms_per_frame().items()},
            "inproc_median_ms": round(med(base.latency_ms), 2), "inproc_p99_ms": round(base.q(99), 2),
            "inproc_answered": round(base.share, 4),
            "inproc_cpu_ms_per_frame": round(base.cpu_ms_per_frame().get("process", float("nan")), 2),
            "vs_baseline": round(paired_ratio(bus, base), 3),
            "round_ratios": [round(b / a, 3) for b, a in zip(bus.round_medians, base.round_medians, strict=True)],
            "stages_ms": {k: round(_stage(base, k), 3) for k, _ in STAGE_COLUMNS if base.stages.get(k)},
        }
    buses = [b for b, _ in pairs]
    worst_med, worst_p99 = max(med(b.latency_ms) for b in buses), max(b.q(99) for b in buses)
    top = max(b.hz for b in buses)
    out.update({
        "median_ms": round(worst_med, 2), "p99_ms": round(worst_p99, 2),
        "target_median_met": worst_med <= TARGET_MEDIAN_MS, "target_p99_met": worst_p99 <= TARGET_P99_MS,
        "top_rate_hz": top, "top_rate_sustained": all(b.sustained for b in buses if b.hz == top),
        "vs_baseline": round(med([paired_ratio(b, a) for b, a in pairs]), 3),
        "memory": str(memory), "path_key_images": len(path), "sequence_key_images": seq.key_images,
        "sequence_travelled_m": round(seq.travelled_m, 2), "seconds": round(took, 1),
        "loadavg_start": [round(v, 2) for v in load], "loadavg_end": [round(v, 2) for v in os.getloadavg()],
    })
    return out


# ------------------------------------------------------------------------------ main

def _interrupt(signum, frame):
    """SIGINT and SIGTERM raise KeyboardInterrupt, so that every finally (the launcher's shutdown) runs,
    even when SIGINT came in ignored (a background job)."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 Hz, PBVS, 6 s, 1 round, a small memory (under a minute)")
    ap.add_argument("--rates", default=None,
                    help="camera rates, Hz, comma separated; each must divide the highest (default 10,30; quick 10)")
    ap.add_argument("--laws", default=None, help="servoing plugins, comma separated (default pbvs,ibvs; quick pbvs)")
    ap.add_argument("--seconds", type=float, default=None, help="seconds of camera per run (default 15; quick 6)")
    ap.add_argument("--rounds", type=int, default=None,
                    help="segments the bus and in-process pipelines take turns on (default 3; quick 1)")
    ap.add_argument("--start-key", type=int, default=None,
                    help="branch index of the key image the start is next to (default: 3 before the turn)")
    ap.add_argument("--joint-hz", type=float, default=100.0, help="joint_states rate (the simulator's state_hz)")
    a = ap.parse_args(argv)
    rates = [float(v) for v in (a.rates or ("10" if a.quick else "10,30")).split(",")]
    laws = (a.laws or ("pbvs" if a.quick else "pbvs,ibvs")).split(",")
    seconds = a.seconds or (6.0 if a.quick else 15.0)
    rounds = a.rounds or (1 if a.quick else 3)
    top = max(rates)
    if any(abs(top / r - round(top / r)) > 1e-9 for r in rates):
        ap.error(f"--rates: each rate must divide the highest ({top:g} Hz)")
    if seconds * min(rates) < 2 * rounds:
        ap.error(f"--seconds {seconds:g} at {min(rates):g} Hz is too short for {rounds} rounds")

    from rich.console import Console

    from vmrt.memory import load_memory
    from vmrt.memory.storage import load_manifest
    from vmrt.registry import discover

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _interrupt)
    err = Console(stderr=True, highlight=False)
    load = os.getloadavg()
    t_start = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="vmrt-bench-servo-"))
    try:
        registry = discover()
        unknown = [law for law in laws if law not in registry.plugins]
        if unknown:
            ap.error(f"--laws: unknown plugin(s) {unknown}")
        folder = memory_folder(a.quick, tmp, err)
        mem = load_memory(folder, load_images=False)
        teach = load_manifest(folder)["meta"]["teach"]
        start_key, start, path = start_and_path(mem, a.start_key)
        n = int(round(seconds * top)) + 1
        print(f"servo benchmark: memory {folder} ({len(mem)} key images); start 0.3 m left of key image "
              f"index {start_key}, 10 deg off, a path of {len(path)}; {n} images at {top:g} Hz; laws "
              f"{', '.join(laws)}; rates {', '.join(f'{r:g}' for r in rates)} Hz; {rounds} round(s); "
              f"load average {load[0]:.2f} on {os.cpu_count()} cores", flush=True)
        seq = follow_sequence(teach["world"], int(teach.get("seed") or 0), registry, folder, mem, path, start,
                              top, n)
        print(f"sequence: {len(seq.images)} images (rendering {seq.render_s:.1f} s), {seq.travelled_m:.2f} m "
              f"past key images {seq.key_images}; closed-loop PBVS statuses {dict(seq.statuses)}", flush=True)
        pairs = [measure(seq, hz, law, rounds, path, registry, folder, mem, a.joint_hz, err)
                 for law in laws for hz in rates]
        out = Console(highlight=False, width=230)
        out.print(latency_table(pairs))
        out.print(stage_table(pairs))
        head = headline(pairs, seq, folder, path, time.perf_counter() - t_start, load)
        print(f"targets: median {head['median_ms']:.2f} ms (<= {TARGET_MEDIAN_MS:g}: "
              f"{'met' if head['target_median_met'] else 'NOT met'}), p99 {head['p99_ms']:.2f} ms "
              f"(<= {TARGET_P99_MS:g}: {'met' if head['target_p99_met'] else 'NOT met'}), {head['top_rate_hz']:g} Hz "
              f"{'sustained' if head['top_rate_sustained'] else 'NOT sustained'} (worst of the bus runs); "
              f"bus / in-process median {head['vs_baseline']:.2f}; load average now "
              f"{head['loadavg_end'][0]:.2f}; {head['seconds']:.0f} s")
        print(json.dumps(finite(head)))
        return 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("bench_servo: interrupted; every node stopped", file=sys.stderr)
        sys.exit(130)
    except VmrtError as e:
        print(e, file=sys.stderr)
        sys.exit(1)
