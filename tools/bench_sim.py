"""Real-time factor of the sim node loop (vmrt_sim.runner.SimRunner) with the top camera.

Runs the node loop as fast as possible (realtime_factor 0) for a few simulated seconds in
kinematic and dynamic mode with the 640 x 480 camera at 10 Hz and 30 Hz, building every
message the node publishes (images, joint states, poses, clock) but sending them nowhere,
and prints simulated seconds per wall second (the real-time factor) and per CPU second of
this process (renderer threads included: what the loop would reach on an idle core).
Target: a real-time factor >= 1.0 at 10 Hz in both modes.

The camera model's cost (``SimParams.camera``, vmrt_sim.camera): wall and CPU milliseconds per
image of ``Simulation.render_camera`` for the ideal camera and each effect alone (noise, blur,
auto-exposure, distortion) and all together, the robot walking (0.1 m/s, turning 0.2 rad/s,
swaying), and the renders blur averaged per image.

    python tools/bench_sim.py [--seconds 4] [--world open_room]
    python tools/bench_sim.py --quick      (1 simulated second per configuration: about 5 s)

The last line of stdout is a JSON object of the headline figures.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vmrt_sim.model import STAND_POSTURE
from vmrt_sim.runner import SimParams, SimRunner

CAMERAS = {
    "ideal": None,
    "noise": {"noise": {"enabled": True}},
    "blur": {"blur": {"enabled": True}},
    "exposure": {"exposure": {"enabled": True, "auto": True}},
    "distortion": {"distortion": {"enabled": True}},
    "all": {"noise": {"enabled": True}, "blur": {"enabled": True}, "exposure": {"enabled": True, "auto": True},
            "distortion": {"enabled": True}},
}


def camera_cost(world: str, frames: int) -> list[dict]:
    """ms (wall, CPU) per render_camera image for each camera model, walking at 10 Hz."""
    from vmrt_sim.core import Simulation
    from vmrt_sim.params import CameraParams

    out = []
    for name, cam in CAMERAS.items():
        params = None if cam is None else CameraParams.model_validate(cam)
        with Simulation(world, mode="kinematic", camera=params) as sim:
            sim.set_base_velocity(0.1, 0.0, 0.2)
            for _ in range(30):  # walking, swaying
                sim.step(0.01)
            sim.render_camera()  # warm up the renderer
            wall, cpu, renders = [], [], []
            for _ in range(frames):
                for _ in range(10):
                    sim.step(0.01)
                t0, c0 = time.perf_counter(), time.process_time()
                sim.render_camera()
                wall.append(1e3 * (time.perf_counter() - t0))
                cpu.append(1e3 * (time.process_time() - c0))
                renders.append(sim.last_blur[1])
        out.append({"camera": name, "wall_ms": float(np.median(wall)), "cpu_ms": float(np.median(cpu)),
                    "renders": float(np.mean(renders))})
    return out


def measure(mode: str, camera_hz: float, seconds: float, world: str) -> dict:
    sent: dict[str, int] = {}

    def publish(name, msg):
        sent[name] = sent.get(name, 0) + 1

    p = SimParams(world=world, mode=mode, camera_hz=camera_hz, realtime_factor=0.0, duration=seconds)
    r = SimRunner(p, publish)
    r.sim.set_joint_targets(STAND_POSTURE)
    if mode == "kinematic":
        r.p = p.model_copy(update={"cmd_timeout": 1e9})
        r.sim.set_base_velocity(0.15, 0.0, 0.1)
    r.tick()  # warm up the renderer
    t0, c0, s0 = time.perf_counter(), time.process_time(), r.now
    r.run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rtf = (r.now - s0) / wall
    r.close()
    return {"mode": mode, "camera_hz": camera_hz, "rtf": rtf, "rtf_cpu": (r.now - s0) / cpu,
            "images": sent.get("image", 0), "wall_s": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 simulated second per configuration instead of 4")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds per configuration (default 4)")
    ap.add_argument("--world", default="open_room")
    ap.add_argument("--frames", type=int, default=None, help="images per camera model (default 20; quick 4)")
    a = ap.parse_args()
    if a.seconds is None:
        a.seconds = 1.0 if a.quick else 4.0
    rows = [measure(mode, hz, a.seconds, a.world) for mode in ("kinematic", "dynamic") for hz in (10.0, 30.0)]
    cams = camera_cost(a.world, a.frames or (4 if a.quick else 20))
    try:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"sim node real-time factor ({a.world}, 640 x 480, {a.seconds:g} s simulated)")
        for c in ("mode", "camera Hz", "images", "wall s", "real-time factor", "sim s per CPU s"):
            t.add_column(c, justify="right")
        for r in rows:
            t.add_row(r["mode"], f"{r['camera_hz']:g}", str(r["images"]), f"{r['wall_s']:.2f}", f"{r['rtf']:.2f}",
                      f"{r['rtf_cpu']:.2f}")
        Console().print(t)
        n = a.frames or (4 if a.quick else 20)
        t = Table(title=f"camera model cost per image ({a.world}, 640 x 480, walking; median of {n})")
        for c in ("camera", "wall ms", "CPU ms", "renders per image"):
            t.add_column(c, justify="right")
        for r in cams:
            t.add_row(r["camera"], f"{r['wall_ms']:.1f}", f"{r['cpu_ms']:.1f}", f"{r['renders']:.1f}")
        Console().print(t)
    except ImportError:  # pragma: no cover
        for r in rows + cams:
            print(r)
    head = {f"rtf_{r['mode']}_{int(r['camera_hz'])}hz": round(r["rtf"], 3) for r in rows}
    head.update({f"camera_ms_{r['camera']}": round(r["wall_ms"], 1) for r in cams})
    head.update({f"camera_cpu_ms_{r['camera']}": round(r["cpu_ms"], 1) for r in cams})
    head["target_met"] = all(r["rtf"] >= 1.0 for r in rows if r["camera_hz"] == 10.0)
    print(json.dumps(head))


if __name__ == "__main__":
    main()
