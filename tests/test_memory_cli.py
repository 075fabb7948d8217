"""`vmrt memory build --images`, `vmrt localize`, `vmrt plan`, `vmrt memory info/plot`."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import typer
from typer.testing import CliRunner

os.environ.setdefault("MUJOCO_GL", "egl")

from vmrt.cli.memory import localize, memory_app, plan
from vmrt.errors import VmrtError


def _app() -> typer.Typer:
    app = typer.Typer()
    app.add_typer(memory_app, name="memory")
    app.command("localize")(localize)
    app.command("plan")(plan)
    return app


@pytest.fixture(scope="module")
def image_folder(tmp_path_factory):
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    root = tmp_path_factory.mktemp("teach")
    sim = Simulation(build_world("corridor", seed=0), mode="kinematic")
    K = sim.camera_intrinsics()
    (root / "frames").mkdir()
    for i, x in enumerate(np.arange(1.0, 4.01, 0.1)):
        img, _ = sim.render_at(x, 1.0, 0.0)
        cv2.imwrite(str(root / "frames" / f"frame_{0.2 * i:07.3f}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    q, _ = sim.render_at(2.05, 1.1, 0.05)
    cv2.imwrite(str(root / "query.png"), cv2.cvtColor(q, cv2.COLOR_RGB2BGR))
    sim.close()
    return root, K


def test_build_localize_plan(image_folder, tmp_path):
    root, K = image_folder
    app, run = _app(), CliRunner().invoke
    mem = tmp_path / "mem"
    k = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
    r = run(app, ["memory", "build", str(mem), "--images", str(root / "frames"), "--K", k])
    assert r.exit_code == 0, r.output
    man = json.loads((mem / "memory.json").read_text())
    n = len(man["nodes"])
    assert n >= 3 and man["branches"] == {"frames": list(range(n))}
    assert man["nodes"][1]["stamp"] > 0  # stamps from the file names
    r = run(app, ["localize", str(mem), str(root / "query.png"), "--target", str(n - 1), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["localized"] and res["key_id"] in range(n) and res["shortlist"] is not None
    r = run(app, ["localize", str(mem), str(root / "query.png"), "--mode", "exhaustive"])
    assert r.exit_code == 0 and f"key image {res['key_id']}" in r.output
    r = run(app, ["plan", str(mem), "0", str(n - 1), "--planner", "astar", "--json"])
    assert json.loads(r.output)["path"] == list(range(n))
    r = run(app, ["plan", str(mem), str(n - 1), "0"])
    assert r.exit_code == 1 and "no path" in r.output
    r = run(app, ["memory", "info", str(mem), "--json"])
    info = json.loads(r.output)
    assert info["key_images"] == n and info["images_kept"] == n  # stored images, though info loads none


def test_localize_exit_status_and_camera_check(image_folder, tmp_path):
    """`vmrt localize`: exit 1 when not localized, with or without --json; an image of another
    aspect ratio is a one-line VmrtError; half the resolution is rescaled; the paper's procedure
    is selectable."""
    root, K = image_folder
    app, run = _app(), CliRunner().invoke
    mem = tmp_path / "mem"
    k = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
    assert run(app, ["memory", "build", str(mem), "--images", str(root / "frames"), "--K", k]).exit_code == 0
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640, 3), 127, np.uint8))
    r = run(app, ["localize", str(mem), str(blank), "--json"])
    assert r.exit_code == 1 and json.loads(r.output)["localized"] is False
    r = run(app, ["localize", str(mem), str(blank)])
    assert r.exit_code == 1 and "not localized" in r.output
    q = cv2.imread(str(root / "query.png"))
    cv2.imwrite(str(tmp_path / "wide.png"), q[60:420])
    r = run(app, ["localize", str(mem), str(tmp_path / "wide.png")])
    assert isinstance(r.exception, VmrtError) and "aspect ratio" in str(r.exception)
    cv2.imwrite(str(tmp_path / "small.png"), cv2.resize(q, (320, 240), interpolation=cv2.INTER_AREA))
    r = run(app, ["localize", str(mem), str(tmp_path / "small.png")])
    assert r.exit_code == 0 and "rescaled 320 x 240 -> 640 x 480" in r.output and "confidence" in r.output
    r = run(app, ["localize", str(mem), str(root / "query.png"), "--mode", "exhaustive", "--no-lazy",
                  "--no-acceptance", "--json"])
    res = json.loads(r.output)
    assert r.exit_code == 0 and res["mode"] == "exhaustive" and res["shortlist"] is None and res["walked"] == []


def test_errors_are_vmrt_errors(image_folder, tmp_path):
    root, _ = image_folder
    app, run = _app(), CliRunner().invoke
    r = run(app, ["memory", "build", str(tmp_path / "m"), "--images", str(root / "frames"), "--K", "1,2"])
    assert isinstance(r.exception, VmrtError) and "--K" in str(r.exception)
    r = run(app, ["localize", str(tmp_path / "nothing"), str(root / "query.png")])
    assert isinstance(r.exception, VmrtError) and "no such visual memory" in str(r.exception)


def test_build_from_simulator_teach_run(tmp_path):
    """`vmrt memory build --world --route`: the simulator's teach driver (with gait sway)."""
    from vmrt.memory import Localizer, load_memory
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    app, run = _app(), CliRunner().invoke
    r = run(app, ["memory", "build", str(tmp_path / "m"), "--world", "corridor", "--route", "first_leg",
                  "--speed", "0.5", "--frame-hz", "4"])
    assert r.exit_code == 0, r.output
    mem = load_memory(tmp_path / "m")
    assert 5 <= len(mem) <= 40 and all(k.image is not None for k in mem)
    assert "simulator world corridor" in mem.meta["source"]
    sim = Simulation(build_world("corridor", seed=0), mode="kinematic")
    img, T = sim.render_at(4.0, 1.2, 0.05)
    sim.close()
    res = Localizer(mem).localize(img)
    pos = np.array([k.T_world_camera[:2, 3] for k in mem])
    near = int(np.argmin(np.linalg.norm(pos - T[:2, 3], axis=1)))
    assert res.key_id in (mem.ids[near], mem.ids[near] + 1)


def test_build_from_recording(tmp_path):
    """`vmrt memory build --recording`: camera images (and poses) from an MCAP recording."""
    from vmrt import codec
    from vmrt import messages as m
    from vmrt.recording.frames import frames_from_recording
    from vmrt.recording.writer import Recorder
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    sim = Simulation(build_world("corridor", seed=0), mode="kinematic")
    K = sim.camera_intrinsics()
    rec = Recorder(tmp_path / "run.mcap", namespace="nao")
    poses = []
    for i, x in enumerate(np.arange(1.0, 3.01, 0.1)):
        img, T = sim.render_at(x, 1.0, 0.0)
        poses.append(T)
        t = 0.2 * i
        for key, msg in (("vmrt/nao/sim/camera_pose", m.Pose.from_matrix(T, stamp=t)),
                         ("vmrt/nao/camera/top/image", m.Image.from_array(img, K, stamp=t))):
            msg.seq = i
            rec.write(key, *codec.encode(msg), int((1 + t) * 1e9))
    rec.close()
    sim.close()
    fr = frames_from_recording(tmp_path / "run.mcap", pose_topic="sim/camera_pose")
    assert len(fr) == 21 and fr[3].stamp == pytest.approx(0.6)
    np.testing.assert_allclose(fr[3].T_world_camera, poses[3], atol=1e-9)
    r = CliRunner().invoke(_app(), ["memory", "build", str(tmp_path / "m"), "--recording", str(tmp_path / "run.mcap")])
    assert r.exit_code == 0, r.output
    assert "key images" in r.output
    with pytest.raises(VmrtError, match="no vmrt.Image messages"):
        frames_from_recording(tmp_path / "run.mcap", topic="camera/bottom/image")


def test_ensure_memory_teaches_once_then_reuses_and_never_overwrites_a_foreign_one(tmp_path):
    """The main job's cache: the memory described by the config's memory.teach is taught
    when missing, reused when present, and a folder holding another memory is refused."""
    from vmrt.config import MemoryConfig
    from vmrt.memory import load_memory
    from vmrt.memory.storage import MANIFEST
    from vmrt_sim.taught_memory import ensure_memory

    cfg = MemoryConfig.model_validate({"path": str(tmp_path / "m"),
                                       "teach": {"world": "corridor", "route": "first_leg", "speed": 0.5,
                                                 "frame_hz": 2.0}})
    folder = ensure_memory(cfg)
    mem = load_memory(folder, load_images=False)
    assert len(mem) >= 3 and mem.meta["teach"]["route"] == "first_leg"
    stamp = (folder / MANIFEST).stat().st_mtime_ns
    assert ensure_memory(cfg) == folder and (folder / MANIFEST).stat().st_mtime_ns == stamp  # reused
    other = MemoryConfig.model_validate({"path": str(folder), "teach": {"world": "corridor", "route": "middle_s"}})
    import json

    man = json.loads((folder / MANIFEST).read_text())
    del man["meta"]["teach"]  # as if built by hand from images
    (folder / MANIFEST).write_text(json.dumps(man))
    with pytest.raises(VmrtError, match="not taught from memory.teach"):
        ensure_memory(other)


def _memory_of(n: int):
    """A chain of ``n`` key images with random features (enough to save and load)."""
    from vmrt.memory import EdgeMeasurement, KeyImage, VisualMemory
    from vmrt.vision.features import Features

    rng = np.random.default_rng(0)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    mem = VisualMemory("gftt_orb")
    for i in range(n):
        f = Features(rng.uniform(0, 600, (5, 2)).astype(np.float32), rng.integers(0, 256, (5, 32), dtype=np.uint8),
                     "gftt_orb", (640, 480))
        mem.add_key_image(KeyImage(i, "route", i, f, K))
    for i in range(n - 1):
        mem.add_edge(i, i + 1, EdgeMeasurement(50, 0.0, "chain"))
    return mem


def test_two_processes_wanting_the_same_memory_teach_it_once(tmp_path, monkeypatch):
    """Two sessions started together on an empty cache: the second waits for the first's
    teach and reuses it (no two writers in one folder)."""
    import threading
    import time

    import vmrt_sim.taught_memory as tm
    from vmrt.config import MemoryConfig
    from vmrt.memory.storage import save_memory

    taught = []

    def slow_teach(folder, spec, console=None, **_kw):
        taught.append(threading.get_ident())
        mem = _memory_of(3)
        mem.meta["teach"] = spec.model_dump()
        time.sleep(0.5)  # long enough for the other caller to arrive meanwhile
        save_memory(mem, folder)
        return mem

    monkeypatch.setattr(tm, "teach_memory", slow_teach)
    cfg = MemoryConfig.model_validate({"path": str(tmp_path / "cache" / "m"),
                                       "teach": {"world": "corridor", "route": "first_leg"}})
    out: list = []
    threads = [threading.Thread(target=lambda: out.append(tm.ensure_memory(cfg))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert len(taught) == 1 and out == [cfg.folder(), cfg.folder()]


@pytest.mark.parametrize("override, key", [
    ("memory.teach.world=nowhere", "memory.teach.world: unknown world 'nowhere'"),
    ("memory.teach.route=one_turn,nope", "memory.teach.route: world 'corridor' has no route 'nope'"),
    ('memory.teach.camera={"blur": {"step_px": -1}}', "memory.teach.camera.blur.step_px"),
])
def test_check_refuses_a_teach_spec_that_cannot_be_taught(override, key):
    """`vmrt check` knows before launching that a memory.teach cannot be taught: exit 2, one line."""
    import subprocess
    import sys

    cfg = Path(__file__).parent.parent / "configs" / "default.yaml"
    r = subprocess.run([sys.executable, "-m", "vmrt", "check", str(cfg), "--set", override],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_the_teach_drive_sees_through_the_spec_camera():
    """memory.teach.camera reaches the simulator of the teach drive (a real robot teaches with
    its own camera): its frames carry the camera model's noise."""
    from vmrt.config import TeachSpec
    from vmrt_sim.taught_memory import teach_camera

    assert teach_camera(TeachSpec(world="corridor", route="one_turn")) is None
    cam = teach_camera(TeachSpec(world="corridor", route="one_turn", camera={"noise": {"enabled": True}}))
    assert cam is not None and cam.noise.enabled and not cam.blur.enabled
