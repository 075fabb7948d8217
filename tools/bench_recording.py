"""Recording throughput and drops at camera rate: 30 Hz 640x480 RGB plus the other topics.

Run: ``python tools/bench_recording.py [--duration 10] [--compression zstd|lz4|none]``
     ``python tools/bench_recording.py --quick`` (3 s of traffic: about 10 s)

A real session (vmrt.launcher.Launcher with only the ``recorder`` node, its own process)
receives from this process, at the simulator's rates: the camera (30 Hz, 640x480 rgb8,
a textured scene that moves each frame), joint states, two ground-truth poses and the
clock at 100 Hz, features and servo state at 30 Hz, velocity commands at 10 Hz. The
file is then read back and counted by ``seq``. Reported: messages published / recorded /
missing per key, input MB/s, file MB/s, and the recorder process's CPU (utime + stime
from /proc over the run) in cores. The last stdout line is a JSON object of headline
figures. Target: zero drops and at most 0.5 core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vmrt import bus, codec
from vmrt import messages as m


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _scene(rng) -> np.ndarray:
    """A textured 960x1280 RGB scene (smooth blobs + fine detail), cropped per frame."""
    import cv2

    noise = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    big = cv2.resize(noise, (1280, 960), interpolation=cv2.INTER_CUBIC)
    detail = rng.integers(0, 40, (960, 1280, 3), dtype=np.uint8)
    return cv2.add(big, detail)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 s of traffic instead of 10")
    ap.add_argument("--duration", type=float, default=None, help="seconds of traffic (default 10; quick 3)")
    ap.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    args = ap.parse_args()
    if args.duration is None:
        args.duration = 3.0 if args.quick else 10.0

    from rich.console import Console
    from rich.table import Table

    from vmrt.config import Config
    from vmrt.launcher import Launcher
    from vmrt.recording.reader import Recording
    from vmrt.registry import discover

    ns = "benchrec"
    tmp = Path(tempfile.mkdtemp(prefix="vmrt-bench-rec-"))
    path = tmp / "bench.mcap"
    cfg = Config.model_validate({"namespace": ns, "nodes": [], "recording": {
        "enabled": True, "path": str(path), "compression": args.compression}})
    quiet = Console(file=open(os.devnull, "w"))
    launcher = Launcher(cfg, discover(), live_table=False, console=quiet)
    rng = np.random.default_rng(0)
    scene = _scene(rng)
    K = np.array([[550.0, 0, 320], [0, 550.0, 240], [0, 0, 1]])
    joints = [f"J{i}" for i in range(26)]
    # key suffix -> (rate Hz, message factory(i, t))
    topics = {
        "camera/top/image": (30.0, lambda i, t: m.Image.from_array(
            scene[(i * 3) % 480:(i * 3) % 480 + 480, (i * 5) % 640:(i * 5) % 640 + 640], K, stamp=t)),
        "joint_states": (100.0, lambda i, t: m.JointState(names=joints, position=rng.normal(size=26),
                                                          velocity=rng.normal(size=26), effort=rng.normal(size=26),
                                                          stamp=t)),
        "ground_truth/torso_pose": (100.0, lambda i, t: m.Pose(child_frame_id="torso", position=[0.01 * t, 0, 0.3],
                                                               stamp=t)),
        "ground_truth/camera_pose": (100.0, lambda i, t: m.Pose(child_frame_id="camera_top",
                                                                position=[0.01 * t, 0, 0.5], stamp=t)),
        "clock": (100.0, lambda i, t: m.Clock(stamp=t)),
        "perception/features": (30.0, lambda i, t: m.Features(points=rng.random((200, 2)).astype(np.float32) * 640,
                                                               ids=np.arange(200), image_seq=i, stamp=t)),
        "servoing/state": (30.0, lambda i, t: m.ServoState(key_image=i // 90, epsilon_px=3.0, stamp=t)),
        "cmd/com_velocity": (10.0, lambda i, t: m.VelocityCommand(vx=0.1, wz=0.01, stamp=t)),
    }
    sent = {k: 0 for k in topics}
    bytes_in = 0
    try:
        launcher.start()
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and launcher.nodes["recorder"].state != "running":
            launcher.wait(0.1)
        pid = launcher.nodes["recorder"].proc.pid
        session = bus.open_session(launcher.node_settings())
        pubs = {k: session.declare_publisher(bus.key(ns, k)) for k in topics}
        time.sleep(1.0)
        cpu0, w0 = _cpu_s(pid), time.monotonic()
        nxt = {k: w0 for k in topics}
        while True:
            now = time.monotonic()
            if now - w0 >= args.duration:
                break
            for k, (hz, make) in topics.items():
                if now >= nxt[k]:
                    msg = make(sent[k], now - w0)
                    msg.seq = sent[k]
                    h, p = codec.encode(msg)
                    pubs[k].put(p, attachment=h)
                    bytes_in += len(h) + len(p)
                    sent[k] += 1
                    nxt[k] += 1.0 / hz
            time.sleep(max(0.0, min(nxt.values()) - time.monotonic()))
        wall = time.monotonic() - w0
        time.sleep(1.0)  # the recorder drains its queue
        cpu = _cpu_s(pid) - cpu0
        session.close()
    finally:
        launcher.shutdown()
    rec = Recording(path)
    got = {k: 0 for k in topics}
    missing = {}
    for k in topics:
        seqs = [r.sequence for r in rec.messages([k])]
        got[k] = len(seqs)
        missing[k] = sent[k] - len(set(seqs) & set(range(sent[k])))
    size = path.stat().st_size
    t = Table(title=f"recording {args.duration:g} s, compression {args.compression}")
    for c in ("key", "Hz", "published", "recorded", "missing"):
        t.add_column(c, justify="left" if c == "key" else "right")
    for k, (hz, _) in topics.items():
        t.add_row(k, f"{hz:g}", str(sent[k]), str(got[k]), str(missing[k]))
    Console().print(t)
    mbps_in = bytes_in / wall / 1e6
    mbps_file = size / wall / 1e6
    cores = cpu / wall
    drops = sum(missing.values())
    print(f"input {mbps_in:.1f} MB/s, file {mbps_file:.1f} MB/s ({size / 1e6:.0f} MB), recorder CPU {cores:.2f} core, "
          f"{drops} messages missing")
    os.remove(path)
    print(json.dumps({"input_MB_s": round(mbps_in, 2), "file_MB_s": round(mbps_file, 2),
                      "recorder_cores": round(cores, 3), "dropped": drops,
                      "messages": sum(sent.values()), "compression": args.compression}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
