"""Recording and replaying real multi-process sessions (vmrt.launcher.Launcher)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from vmrt import bus, codec
from vmrt import messages as m
from vmrt.config import load_config
from vmrt.launcher import Launcher
from vmrt.recording import transcode as tc
from vmrt.recording.check import run_check
from vmrt.recording.reader import Recording
from vmrt.recording.recover import recover
from vmrt.recording.session import Replayer
from vmrt.recording.writer import Recorder
from vmrt.registry import discover
from vmrt.testing import MockNode

ASSETS = Path(__file__).parent / "assets" / "recording"
NS = "rectest"


def _launcher(cfg_name: str, overrides: list[str]) -> Launcher:
    return Launcher(load_config(ASSETS / cfg_name, overrides), discover(), live_table=False)


def _wait_running(launcher: Launcher, timeout: float = 30.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        launcher.wait(0.1)
        if all(n.state == "running" for n in launcher.nodes.values()):
            return
    raise AssertionError(f"nodes did not come up: {[(n.cfg.name, n.state) for n in launcher.nodes.values()]}")


@pytest.fixture(scope="module")
def ticker_recording(tmp_path_factory) -> Path:
    """A 3 s ticker -> relay -> counter session, recorded by the launcher's recorder node."""
    path = tmp_path_factory.mktemp("rec") / "ticker.mcap"
    launcher = _launcher("ticker.yaml", [f"recording.path={path}"])
    try:
        launcher.start()
        _wait_running(launcher)
        launcher.wait(3.0)
    finally:
        launcher.shutdown()
    assert launcher.nodes["recorder"].proc.returncode == 0
    return path


def test_recorded_session_reads_back(ticker_recording):
    rec = Recording(ticker_recording)
    assert rec.finalized and rec.namespace == NS
    assert rec.keys() == {"example/ticks": "vmrt.Event", "example/relayed": "vmrt.Event"}
    views = {c.topic: c for c in rec.view_channels()}
    assert set(views) == {"/example/ticks", "/example/relayed"}
    assert all((c.schema, c.schema_encoding, c.message_encoding) == ("vmrt.Event", "jsonschema", "json")
               for c in views.values())
    stats = rec.recorder_stats()["keys"]
    for suffix in ("example/ticks", "example/relayed"):
        msgs = [r.message() for r in rec.messages([suffix])]
        seqs = [x.seq for x in msgs]
        assert len(msgs) >= 30  # 20 Hz for ~3 s
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # every one published since the first
        assert stats[f"vmrt/{NS}/{suffix}"]["gaps"] == 0
    ticks = [r.message() for r in rec.messages(["example/ticks"])]
    assert [t.data["n"] for t in ticks] == [t.seq for t in ticks]


def _publish_session(session, counts: dict[str, int], rate_hz: float, rng) -> dict[str, list[m.Message]]:
    """Publish ``counts[suffix]`` messages per key at ``rate_hz`` (camera 640x480 RGB)."""
    pubs = {k: session.declare_publisher(bus.key(NS, k)) for k in counts}
    frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    sent: dict[str, list] = {k: [] for k in counts}
    t0 = time.monotonic()
    for i in range(max(counts.values())):
        for k, n in counts.items():
            if i >= n:
                continue
            if k.startswith("camera"):
                msg = m.Image.from_array(frame, np.diag([550.0, 550.0, 1.0]), stamp=i / rate_hz)
            elif k == "joint_states":
                msg = m.JointState(names=["a", "b"], position=rng.normal(size=2), stamp=i / rate_hz)
            else:
                msg = m.Pose(child_frame_id="torso", position=[0.01 * i, 0, 0.3], stamp=i / rate_hz)
            msg.seq = i
            h, p = codec.encode(msg)
            pubs[k].put(p, attachment=h)
            sent[k].append(msg)
        time.sleep(max(0.0, t0 + (i + 1) / rate_hz - time.monotonic()))
    for p in pubs.values():
        p.undeclare()
    return sent


def test_recorder_keeps_every_message_at_camera_rate(tmp_path):
    """30 Hz 640x480 RGB + joint states + poses: the file holds every message (by seq),
    and the image channel decodes as foxglove.RawImage with the right size and encoding."""
    path = tmp_path / "cam.mcap"
    launcher = _launcher("recorder_only.yaml", [f"recording.path={path}"])
    counts = {"camera/top/image": 45, "joint_states": 45, "ground_truth/torso_pose": 45}
    try:
        launcher.start()
        _wait_running(launcher)
        session = bus.open_session(launcher.node_settings())
        time.sleep(1.0)  # the recorder's subscriptions reach us
        try:
            sent = _publish_session(session, counts, 30.0, np.random.default_rng(0))
            time.sleep(0.5)
        finally:
            session.close()
    finally:
        launcher.shutdown()
    rec = Recording(path)
    assert rec.finalized
    for k, n in counts.items():
        got = [r for r in rec.messages([k])]
        assert [r.sequence for r in got] == list(range(n)), k
    imgs = [r for r in rec.messages(["camera/top/image"])]
    assert imgs[7].payload == sent["camera/top/image"][7].data
    views = {c.topic: c for c in rec.view_channels()}
    assert views["/camera/top/image"].schema == "foxglove.RawImage"
    assert views["/ground_truth/torso_pose"].schema == "foxglove.PoseInFrame"
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        _s, _c, raw = next(make_reader(f).iter_messages(topics=["/camera/top/image"]))
    d = tc.decode_raw_image(raw.data)
    assert (d["width"], d["height"], d["encoding"], d["step"], len(d["data"])) == (640, 480, "rgb8", 1920, 921600)


def test_sigkill_recorder_loses_at_most_the_last_chunk(tmp_path):
    path = tmp_path / "killed.mcap"
    launcher = _launcher("recorder_only.yaml", [f"recording.path={path}", "recording.chunk_size=2000000"])
    try:
        launcher.start()
        _wait_running(launcher)
        session = bus.open_session(launcher.node_settings())
        time.sleep(1.0)
        try:
            rng = np.random.default_rng(1)
            _publish_session(session, {"camera/top/image": 30}, 30.0, rng)
            time.sleep(1.8)  # > flush period: everything so far is in finished chunks
            pub = session.declare_publisher(bus.key(NS, "camera/top/image"))
            for i in range(30, 36):  # a chunk in progress
                frame = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
                h, p = codec.encode(_seq(m.Image.from_array(frame), i))
                pub.put(p, attachment=h)
            time.sleep(0.2)
            os.killpg(launcher.nodes["recorder"].proc.pid, signal.SIGKILL)
        finally:
            session.close()
    finally:
        launcher.shutdown()
    assert launcher.nodes["recorder"].proc.returncode == -signal.SIGKILL
    broken = Recording(path)
    assert not broken.finalized
    report = recover(path, tmp_path / "fixed.mcap")
    assert not report.complete
    seqs = [r.sequence for r in Recording(tmp_path / "fixed.mcap").messages()]
    assert seqs == list(range(len(seqs)))
    assert 30 <= len(seqs) <= 36  # lost: at most the chunk that was being filled


def _seq(msg, i):
    msg.seq = i
    return msg


def _synthetic_recording(path: Path, n: int = 41, hz: float = 20.0) -> None:
    with Recorder(path, namespace=NS) as rec:
        for i in range(n):
            rec.write_message(f"vmrt/{NS}/example/ticks", m.Event(kind="tick", data={"n": i}, seq=i, stamp=i / hz),
                              1_700_000_000_000_000_000 + int(i / hz * 1e9))


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_timing_and_bytes(tmp_path, rate):
    """Replay publishes the recorded bytes; the recording's 2 s span takes 2 s / rate (5%)."""
    path = tmp_path / "syn.mcap"
    _synthetic_recording(path)
    rec = Recording(path)
    port = bus.free_tcp_port()
    a = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"]))
    b = bus.open_session(bus.ZenohSettings(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]))
    got, clocks = [], []
    subs = [b.declare_subscriber(bus.key(NS, "example/ticks"), lambda s: got.append(
                (time.monotonic(), s.attachment.to_bytes(), s.payload.to_bytes()))),
            b.declare_subscriber(bus.key(NS, "clock"), lambda s: clocks.append(codec.decode(s.attachment.to_bytes())))]
    try:
        time.sleep(0.5)
        stats = Replayer(bus.RawPublisher(a, NS).put, rec, rate=rate).run()
        time.sleep(0.3)
    finally:
        for s in subs:
            s.undeclare()
        b.close()
        a.close()
    assert len(got) == 41
    assert [(h, p) for _t, h, p in got] == [(r.header, r.payload) for r in rec.messages()]
    span = got[-1][0] - got[0][0]
    assert span == pytest.approx(2.0 / rate, rel=0.05)
    assert stats.clock_synthesized > 0 and clocks
    stamps = [c.stamp for c in clocks]
    assert stamps == sorted(stamps) and stamps[0] == pytest.approx(1_700_000_000.0)


def test_check_reproduces_downstream_outputs(ticker_recording, capsys):
    """`vmrt replay FILE --check CONFIG`: the relay re-run on the recorded ticks gives the
    recorded relayed messages; a relay under another name (text differs) is reported."""
    assert run_check(ticker_recording, ASSETS / "ticker_check.yaml") == 0
    assert "1 of 1 keys reproduced" in capsys.readouterr().out
    assert run_check(ticker_recording, ASSETS / "ticker_check_renamed.yaml") == 1
    out = capsys.readouterr().out
    assert "differences on example/relayed" in out and "text" in out


def test_bag_info_json(ticker_recording, capsys):
    from typer.testing import CliRunner

    from vmrt.cli import app

    res = CliRunner().invoke(app, ["bag", "info", str(ticker_recording), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    ch = {c["topic"]: c for c in info["channels"]}
    assert ch["/example/ticks"]["count"] >= 30 and ch["/example/ticks"]["hz"] == pytest.approx(20.0, rel=0.2)
    assert info["duration_s"] > 1.0 and info["finalized"]
    fixed = ticker_recording.with_suffix(".copy.mcap")
    res = CliRunner().invoke(app, ["bag", "recover", str(ticker_recording), "-o", str(fixed)])
    assert res.exit_code == 0 and "messages from" in res.output, res.output
    assert len(list(Recording(fixed).messages())) == info["messages"]


def test_live_view_advertises_and_streams(tmp_path):
    import websockets

    port = bus.free_tcp_port()
    cfg = tmp_path / "view.yaml"
    cfg.write_text(f"extends: {ASSETS / 'ticker_check.yaml'}\nview: {{enabled: true, port: {port}}}\n")
    launcher = Launcher(load_config(cfg), discover(), live_table=False)

    async def client():
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
            info = json.loads(await asyncio.wait_for(ws.recv(), 5))
            assert info["op"] == "serverInfo"
            channels = {}
            while "/example/ticks" not in channels:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            ch = channels["/example/ticks"]
            assert (ch["encoding"], ch["schemaName"]) == ("json", "vmrt.Event")
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ch["id"]}]}))
            while True:
                data = await asyncio.wait_for(ws.recv(), 5)
                if isinstance(data, bytes) and data[0] == 1:  # MessageData: op, sub id u32, log time u64, payload
                    assert int.from_bytes(data[1:5], "little") == 7
                    return json.loads(data[13:])

    try:
        launcher.start()
        _wait_running(launcher)
        event = None
        for _ in range(20):  # the server starts a moment after the node is alive
            try:
                event = asyncio.run(client())
                break
            except OSError:
                time.sleep(0.25)
    finally:
        launcher.shutdown()
    assert event is not None and event["kind"] == "tick"


def test_live_view_channels_for_camera_points_and_trajectory():
    """In process (no Zenoh): the derived channels are advertised with Foxglove's schemas."""
    import websockets

    from vmrt.memory.graph import KeyImage, VisualMemory
    from vmrt.recording.liveview import LiveView, LiveViewOptions

    view = LiveView(NS, LiveViewOptions(port=bus.free_tcp_port()))
    view.memory = VisualMemory(feature_method="orb")  # what the `memory` param loads
    for i in range(3):
        view.memory.add_key_image(KeyImage(id=i, branch="a", index=i, features=None, K=np.eye(3),
                                           image=np.full((8, 8, 3), i, np.uint8), T_world_camera=np.eye(4)))
    port = view.start()
    try:
        view.handle("servoing/state", m.ServoState(key_image=1))
        img = m.Image.from_array(np.zeros((48, 64, 3), np.uint8), stamp=1.0)
        view.handle("camera/top/image", img)
        view.handle("perception/features", m.Features(points=np.ones((3, 2), np.float32), ids=np.arange(3)))
        for i in range(3):
            view.handle("ground_truth/torso_pose", m.Pose(child_frame_id="torso", position=[0.1 * i, 0, 0.3]))
        view.handle("cmd/com_velocity", m.VelocityCommand(vx=0.1))

        async def advertised():
            async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
                chans = {}
                try:
                    while True:
                        msg = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
                        if msg["op"] == "advertise":
                            chans.update({c["topic"]: c["schemaName"] for c in msg["channels"]})
                except TimeoutError:
                    return chans

        chans = asyncio.run(advertised())
    finally:
        view.stop()
    assert chans == {"/camera/top/image": "foxglove.RawImage", "/perception/features": "vmrt.Features",
                     "/perception/features/annotations": "foxglove.ImageAnnotations",
                     "/ground_truth/torso_pose": "foxglove.PoseInFrame", "/tf": "foxglove.FrameTransform",
                     "/view/trajectory": "foxglove.PosesInFrame", "/cmd/com_velocity": "vmrt.VelocityCommand",
                     "/servoing/state": "vmrt.ServoState", "/view/key_image": "foxglove.RawImage",
                     "/view/memory/key_poses": "foxglove.PosesInFrame"}


def test_vmrt_record_joins_a_running_session(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "cli.mcap"
    launcher = _launcher("ticker_check.yaml", [])
    try:
        launcher.start()
        _wait_running(launcher)
        connect = launcher.endpoints[0]
        res = subprocess.run([sys.executable, "-c", "from vmrt.cli import main; main()", "record", "example/ticks",
                              "-o", str(out), "-N", NS, "-e", connect, "--duration", "2"],
                             capture_output=True, text=True, timeout=60)
    finally:
        launcher.shutdown()
    assert res.returncode == 0, res.stderr
    rec = Recording(out)
    assert rec.keys() == {"example/ticks": "vmrt.Event"}
    assert 20 <= len(list(rec.messages())) <= 60


def test_replay_start_and_topics(tmp_path):
    """--start skips the first seconds; --topics selects keys (no timing asserted here)."""
    path = tmp_path / "syn.mcap"
    _synthetic_recording(path)
    port = bus.free_tcp_port()
    a = bus.open_session(bus.ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"]))
    try:
        rp = Replayer(bus.RawPublisher(a, NS).put, Recording(path), rate=10.0, start_s=1.0, topics=["example/**"])
        published = []
        rp.on_message = lambda r: published.append(r.message().data["n"])
        stats = rp.run()
        none = Replayer(bus.RawPublisher(a, NS).put, Recording(path), rate=10.0, topics=["camera/**"]).run()
    finally:
        a.close()
    assert published == list(range(20, 41)) and stats.published == {"example/ticks": 21}
    assert none.published == {}


def test_recorder_backlog_is_bounded_and_drops_are_counted(tmp_path, caplog):
    """A writer that cannot keep up: the queue stops at max_backlog_bytes, later samples are
    dropped, counted per key (in the file's statistics and `bag info`), and logged once."""
    import threading

    from vmrt.recording.reader import Recording
    from vmrt.recording.session import SessionRecorder

    rec = Recorder(tmp_path / "slow.mcap", namespace=NS)
    gate = threading.Event()
    real_write = rec.write
    rec.write = lambda *a: (gate.wait(10), real_write(*a))[1]  # a disk that stalls
    key = bus.key(NS, "camera/top/image")
    samples = []
    for i in range(20):
        img = m.Image.from_array(np.full((48, 64, 3), i, np.uint8), stamp=float(i))
        img.seq = i
        samples.append(bus.RawSample(key, *codec.encode(img)))
    size = len(samples[0].header) + len(samples[0].payload)
    subscribed = []
    sr = SessionRecorder(lambda pattern, cb: subscribed.append(pattern), rec, namespace=NS, flush_period_s=1.0,
                         max_backlog_bytes=5 * size)
    sr.start()
    with caplog.at_level("WARNING", logger="vmrt.recording"):
        for s in samples:
            sr._on_sample(s)
    assert sr.dropped == {key: 15} and sr.max_backlog == 5
    assert sum("dropping samples on" in r.getMessage() for r in caplog.records) == 1
    gate.set()
    sr.stop()
    r = Recording(tmp_path / "slow.mcap")
    assert [rm.message().seq for rm in r.messages(["camera/top/image"])] == [0, 1, 2, 3, 4]
    assert r.recorder_stats()["dropped_backlog"] == {key: 15}
    view = [c for c in r.info()["channels"] if c["role"] == "view"]
    assert [(c["count"], c["dropped"]) for c in view] == [(5, 15)]


def test_recorder_plugin_through_the_public_node_api(tmp_path):
    """The recorder plugin records what its node's raw subscription delivers (no Zenoh):
    a MockNode feeds raw samples, the file holds them with their types."""
    from vmrt_plugins.recorder import recorder

    path = tmp_path / "mock.mcap"
    node = MockNode(recorder, params={"path": str(path), "topics": ["example/**"], "exclude": ["example/skip"]})
    node.start()
    for i in range(5):
        assert node.feed_raw("example/ticks", *codec.encode(m.Event(kind="tick", seq=i, stamp=0.1 * i))) == 1
    node.feed_raw("example/skip", *codec.encode(m.Event(kind="skip")))
    assert node.feed_raw("camera/top/image", b"", b"x") == 0  # not subscribed
    node.join()
    rec = Recording(path)
    assert rec.finalized and rec.keys() == {"example/ticks": "vmrt.Event"}
    assert [r.message().seq for r in rec.messages()] == [0, 1, 2, 3, 4]


def test_replay_plugin_publishes_raw_and_waits_for_nodes(tmp_path):
    from vmrt_plugins.replay import replay

    path = tmp_path / "syn.mcap"
    _synthetic_recording(path, n=5, hz=100.0)
    node = MockNode(replay, params={"path": str(path), "delay_s": 0.0, "wait_for": ["relay"], "wait_timeout_s": 5},
                    alive={"relay"})
    node.run_until_idle(timeout=20)
    rec = Recording(path)
    ticks = [s for s in node.raw_sent if s.key.endswith("/example/ticks")]
    assert [(s.header, s.payload) for s in ticks] == [(r.header, r.payload) for r in rec.messages()]
    # every key's publisher declared before the first message, blocking on congestion
    assert node.raw_declared == {"example/ticks": True, "clock": True}


def test_the_committed_foxglove_layout_is_the_generated_one():
    """configs/foxglove/navigation.json is what vmrt.recording.layout writes (regenerate it with
    `python -m vmrt.recording.layout > configs/foxglove/navigation.json`), and names only
    topics the live view and recordings carry."""
    import json as _json

    from vmrt.recording.layout import navigation_layout

    committed = (Path(__file__).parent.parent / "configs" / "foxglove" / "navigation.json").read_text()
    assert _json.loads(committed) == _json.loads(navigation_layout())
    text = committed
    for topic in ("/camera/top/image", "/perception/features/annotations", "/view/key_image", "/view/trajectory",
                  "/view/memory/key_poses", "/cmd/com_velocity.vx", "/servo/state.epsilon_px", "/mission/state"):
        assert topic in text, topic


def test_view_gets_the_session_memory(tmp_path):
    from vmrt.config import load_config

    p = tmp_path / "v.yaml"
    p.write_text("memory: {path: /tmp/some/memory}\nview: {enabled: true}\n")
    view = load_config(p).node("view")
    assert view.plugin == "live_view" and view.params == {"port": 8765, "memory": "/tmp/some/memory"}


def _raw_event(**fields) -> bus.RawSample:
    """An Event sample whose header fields may be forged (a stamp of 1e12, a string)."""
    import msgpack

    values = {"stamp": 0.0, "seq": 0, "kind": "", "text": "", "data": {}, **fields}
    header = msgpack.packb(["vmrt.Event", 1, list(values.values())], use_bin_type=True)
    return bus.RawSample(bus.key(NS, "example/ticks"), header, b"")


def test_one_message_never_stops_the_recording(tmp_path, monkeypatch, caplog):
    """Stamps the file could not hold are refused at decode; a message that decodes but
    cannot be transcoded is counted and skipped; the recording goes on and reads back."""
    from vmrt.recording.session import SessionRecorder

    real = tc.to_view
    monkeypatch.setattr(tc, "to_view", lambda msg: (_ for _ in ()).throw(ValueError("poison"))
                        if getattr(msg, "kind", "") == "poison" else real(msg))
    rec = Recorder(tmp_path / "robust.mcap", namespace=NS)
    sr = SessionRecorder(lambda pattern, cb: None, rec, namespace=NS, flush_period_s=0.2, max_backlog_bytes=1 << 20)
    sr.start()
    samples = [_raw_event(seq=0, stamp=1.0), _raw_event(seq=1, stamp=1e12), _raw_event(seq=2, stamp="2.0"),
               _raw_event(seq=3, stamp=float("nan")), _raw_event(seq=4, kind="poison"), _raw_event(seq=5, stamp=6.0)]
    with caplog.at_level("WARNING", logger="vmrt.recording"):
        for s in samples:
            sr._on_sample(s)
        sr.stop()
    assert sr.error is None
    r = Recording(tmp_path / "robust.mcap")
    assert r.finalized
    assert [x.message().seq for x in r.messages(["example/ticks"])] == [0, 5]
    key = bus.key(NS, "example/ticks")
    assert r.recorder_stats()["undecodable"] == {key: 3} and r.recorder_stats()["untranscodable"] == {key: 1}
    assert sum("cannot be written (ValueError: poison)" in x.getMessage() for x in caplog.records) == 1


def test_a_full_disk_stops_the_recorder_with_one_clear_error(tmp_path):
    """/dev/full: the writer thread says so once and stops, on_failure is told, stop() raises
    the error; the recorder plugin then ends at once (its node process exits 1)."""
    import threading

    from vmrt.errors import VmrtError
    from vmrt.recording.session import SessionRecorder
    from vmrt_plugins.recorder import recorder

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this machine")
    failed = threading.Event()
    sr = SessionRecorder(lambda pattern, cb: None, Recorder("/dev/full", namespace=NS), namespace=NS,
                         flush_period_s=0.2, max_backlog_bytes=1 << 20, on_failure=lambda e: failed.set())
    sr.start()
    for i in range(3):
        sr._on_sample(_raw_event(seq=i, stamp=float(i)))
    assert failed.wait(5)
    sr._on_sample(_raw_event(seq=3))  # nothing more is queued
    with pytest.raises(VmrtError, match=r"^recording /dev/full: cannot write \(No space left on device\), nothing "
                                        r"was recorded$"):
        sr.stop()
    node = MockNode(recorder, params={"path": "/dev/full"})
    node.start()
    node.feed_raw("example/ticks", *codec.encode(m.Event(kind="tick", stamp=0.5)))
    node._thread.join(10)
    assert not node._thread.is_alive()  # it stopped by itself
    assert isinstance(node.error, VmrtError) and "No space left on device" in str(node.error)


def test_a_disk_that_fills_up_mid_recording_keeps_what_was_finished(tmp_path):
    """The file limit reached after some messages (RLIMIT_FSIZE in a child process, as a disk
    filling up): the error says how many were written, and the finished chunks recover."""
    import subprocess
    import sys

    path = tmp_path / "full.mcap"
    script = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails with EFBIG instead
resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
from vmrt import messages as m
from vmrt.errors import VmrtError
from vmrt.recording.writer import Recorder
rec = Recorder(sys.argv[1], namespace="rectest", chunk_size=20_000, compression="none")
for i in range(100_000):
    try:
        rec.write_message("vmrt/rectest/example/ticks", m.Event(kind="tick", seq=i, stamp=0.05 * i, text="x" * 400),
                          1_700_000_000_000_000_000 + i * 50_000_000)
    except VmrtError as e:
        print(i, e)
        break
try:
    rec.close()
except VmrtError as e:
    print("close:", e)
"""
    r = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stdout + r.stderr
    first, second = r.stdout.splitlines()
    n = int(first.split()[0])
    assert f"cannot write (File too large), after {n} messages: the recording stopped there" in first, first
    assert second.startswith("close: recording") and "File too large" in second
    recover(path, tmp_path / "fixed.mcap")
    seqs = [x.message().seq for x in Recording(tmp_path / "fixed.mcap").messages()]
    assert seqs == list(range(len(seqs))) and n - 50 <= len(seqs) <= n  # lost: the chunk in progress (~45)
