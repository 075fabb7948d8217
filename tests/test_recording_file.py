"""Recording files without a session: round trip, Foxglove schemas, recovery, comparison."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vmrt import codec
from vmrt import messages as m
from vmrt.config import RecordingSettings
from vmrt.errors import VmrtError
from vmrt.recording import transcode as tc
from vmrt.recording.compare import compare_streams
from vmrt.recording.reader import Recording
from vmrt.recording.recover import recover
from vmrt.recording.writer import Recorder, SeqStats

NS = "nao"
T0 = 1_700_000_000_000_000_000


def _image(i: int, rng, h=48, w=64) -> m.Image:
    img = m.Image.from_array(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), np.diag([500.0, 500.0, 1.0]),
                             stamp=0.1 * i)
    img.seq = i
    return img


def _session_messages(rng, n=20):
    """(suffix, message) pairs of several types, in time order."""
    out = []
    for i in range(n):
        out.append(("camera/top/image", _image(i, rng)))
        out.append(("joint_states", m.JointState(names=["HeadYaw", "HeadPitch"], position=rng.normal(size=2),
                                                 velocity=np.zeros(2), effort=np.zeros(2), stamp=0.1 * i, seq=i)))
        out.append(("ground_truth/torso_pose", m.Pose(frame_id="world", child_frame_id="torso",
                                                      position=[0.01 * i, 0.0, 0.3],
                                                      orientation=[0.0, 0.0, 0.0, 1.0], stamp=0.1 * i, seq=i)))
        out.append(("perception/features", m.Features(points=rng.random((5, 2)).astype(np.float32) * 64,
                                                      ids=np.arange(5, dtype=np.int64), tracked=np.ones(5, bool),
                                                      image_seq=i, stamp=0.1 * i, seq=i)))
        out.append(("cmd/com_velocity", m.VelocityCommand(vx=0.1, vy=float("nan") if i == 3 else 0.0, wz=0.01 * i,
                                                          stamp=0.1 * i, seq=i)))
    out.append(("localization/request", m.LocalizeRequest(target=3, image=_image(99, rng, 8, 8), stamp=2.0, seq=0)))
    return out


def _write(path, msgs, **kw) -> Recorder:
    rec = Recorder(path, namespace=NS, **kw)
    for j, (suffix, msg) in enumerate(msgs):
        rec.write_message(f"vmrt/{NS}/{suffix}", msg, T0 + j * 1_000_000)
    return rec


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    msgs = _session_messages(rng)
    path = tmp_path / "s.mcap"
    _write(path, msgs).close()
    rec = Recording(path)
    assert rec.finalized and rec.namespace == NS
    assert rec.keys() == {s: type(msg).TYPE for s, msg in msgs}
    back = list(rec.messages())
    assert len(back) == len(msgs)
    for (suffix, msg), r in zip(msgs, back):
        assert r.suffix == suffix and r.key == f"vmrt/{NS}/{suffix}"
        header, payload = codec.encode(msg)
        assert (r.header, r.payload) == (header, payload)  # byte for byte what was published
        assert codec.encode(r.message()) == (header, payload)  # (NaN != NaN for ==)
        assert r.sequence == msg.seq and r.publish_time == tc.stamp_ns(msg.stamp)
    stats = rec.recorder_stats()["keys"]
    assert stats[f"vmrt/{NS}/camera/top/image"] == {"count": 20, "first_seq": 0, "last_seq": 19, "gaps": 0,
                                                    "restarts": 0}
    only = list(rec.messages(["camera/**"]))
    assert [r.suffix for r in only] == ["camera/top/image"] * 20


def test_foxglove_schemas_decode_with_the_mcap_tools(tmp_path):
    """Image/pose channels carry Foxglove's exact schema names; other tools decode them."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    rng = np.random.default_rng(1)
    msgs = _session_messages(rng, n=3)
    path = tmp_path / "s.mcap"
    _write(path, msgs).close()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        by_topic = {c.topic: (c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()}
        assert by_topic["/camera/top/image"][1].name == "foxglove.RawImage"
        assert by_topic["/ground_truth/torso_pose"][1].name == "foxglove.PoseInFrame"
        assert by_topic["/tf"][1].name == "foxglove.FrameTransform"
        js, schema = by_topic["/joint_states"]
        assert (js.message_encoding, schema.encoding, schema.name) == ("json", "jsonschema", "vmrt.JointState")
        assert json.loads(schema.data)["properties"]["position"] == {"type": "array"}
        ex, ex_schema = by_topic["/.vmrt/joint_states"]
        assert (ex.message_encoding, ex_schema.encoding, ex_schema.name) == ("protobuf", "protobuf", "vmrt.Exact")
        exact = [d for _s, _c, _m, d in reader.iter_decoded_messages(topics=["/.vmrt/joint_states"])]
        assert exact[1].header == codec.encode(msgs[6][1])[0] and exact[1].payload == b""
        images = [d for _s, c, _m, d in reader.iter_decoded_messages(topics=["/camera/top/image"])]
    assert len(images) == 3
    for i, d in enumerate(images):
        src = msgs[5 * i][1]
        assert (d.width, d.height, d.encoding, d.step) == (64, 48, "rgb8", 192)
        assert d.data == src.data and d.frame_id == "camera_top"
        assert d.timestamp.seconds + d.timestamp.nanos * 1e-9 == pytest.approx(src.stamp)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        poses = [d for _s, _c, _m, d in reader.iter_decoded_messages(topics=["/ground_truth/torso_pose"])]
        tfs = [d for _s, _c, _m, d in reader.iter_decoded_messages(topics=["/tf"])]
        vel = [json.loads(mm.data) for _s, _c, mm in reader.iter_messages(topics=["/cmd/com_velocity"])]
    assert poses[2].pose.position.x == pytest.approx(0.02) and poses[2].frame_id == "world"
    assert (tfs[0].parent_frame_id, tfs[0].child_frame_id) == ("world", "torso")
    assert vel[0]["vx"] == 0.1


def test_json_view_of_nan_and_bytes_is_valid_json():
    rng = np.random.default_rng(2)
    v = json.loads(tc.json_bytes(m.VelocityCommand(vx=float("nan"))))
    assert v["vx"] is None
    req = json.loads(tc.json_bytes(m.LocalizeRequest(image=_image(0, rng, 2, 2))))
    assert isinstance(req["image"]["data"], str)  # base64


def test_truncated_file_recovers_all_but_the_last_chunk(tmp_path):
    rng = np.random.default_rng(3)
    msgs = [("camera/top/image", _image(i, rng, 120, 160)) for i in range(40)]  # 57.6 kB each, incompressible
    path = tmp_path / "s.mcap"
    rec = _write(path, msgs, chunk_size=200_000, compression="lz4")  # ~4 images per chunk
    rec.flush()
    size_at_flush = path.stat().st_size
    cut = tmp_path / "cut.mcap"
    # the file as a SIGKILL leaves it: no summary, and the last chunk half written
    with open(path, "rb") as f:
        data = f.read()
    rec.close()
    cut.write_bytes(data[: size_at_flush - 30_000])
    broken = Recording(cut)
    assert not broken.finalized
    partial = list(broken.messages())
    report = recover(cut, tmp_path / "fixed.mcap")
    assert not report.complete
    fixed = Recording(tmp_path / "fixed.mcap")
    assert fixed.finalized
    back = [r.message() for r in fixed.messages()]
    assert len(back) == len(partial) == report.messages // 2  # view + exact channel per message
    assert 40 - 5 <= len(back) < 40  # at most the last chunk (4-5 images) lost
    assert [b.seq for b in back] == list(range(len(back)))
    assert all(b == msgs[i][1] for i, b in enumerate(back))


def test_bad_files_are_one_line_errors(tmp_path):
    with pytest.raises(VmrtError, match="no such recording"):
        Recording(tmp_path / "missing.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(VmrtError, match="junk.mcap"):
        Recording(junk)
    with pytest.raises(VmrtError, match="not an MCAP"):
        recover(junk, tmp_path / "out.mcap")
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="placeholder"):
        RecordingSettings(path="x-{robot}.mcap")
    assert str(RecordingSettings(path="r/{namespace}.mcap").file(NS)) == "r/nao.mcap"
    assert RecordingSettings(path="/dev/null/x.mcap").unwritable(NS) is not None
    assert RecordingSettings(path=str(tmp_path / "new" / "dir" / "x.mcap")).unwritable(NS) is None


def test_undecodable_samples_are_counted_not_written(tmp_path):
    rec = Recorder(tmp_path / "s.mcap", namespace=NS)
    assert rec.write("vmrt/nao/x", b"garbage", b"", T0) is None
    h, p = codec.encode(m.Event(kind="k", seq=0))
    assert rec.write("vmrt/nao/x", h, p, T0 + 1) is not None
    rec.close()
    r = Recording(tmp_path / "s.mcap")
    assert r.recorder_stats()["undecodable"] == {"vmrt/nao/x": 1}
    assert len(list(r.messages())) == 1


def test_seq_stats_count_gaps_and_restarts():
    s = SeqStats()
    for q in [0, 1, 2, 5, 6, 0, 1]:
        s.add(q)
    assert (s.count, s.gaps, s.restarts, s.last_seq) == (7, 2, 1, 1)


def test_compare_reports_field_differences():
    a = {"k": [m.Features(points=np.zeros((3, 2), np.float32), ids=np.arange(3), method="orb", seq=i)
               for i in range(3)]}
    b = {"k": [m.Features(points=np.zeros((3, 2), np.float32) + (0.5 if i == 1 else 1e-9), ids=np.arange(3),
                          method="orb", seq=i + 10) for i in range(3)]}
    (d,) = compare_streams(a, b)
    assert (d.expected, d.actual, d.differing) == (3, 3, 1) and d.fields == {"points": 1}
    assert not d.ok
    (d2,) = compare_streams(a, {"k": b["k"][:2]}, atol=1.0, max_shift=0)
    assert d2.differing == 0 and d2.unpaired_expected == 1 and not d2.ok  # one message missing
    (d3,) = compare_streams(a, b, atol=1.0)
    assert d3.ok


def test_compare_never_compares_a_message_s_wall_time_fields():
    """``compute_ms`` says how long perception took, not what it found: it differs on every
    run, so it is skipped even when ``ignore`` is given; a field of the same name on a
    message that does not declare it wall time is compared."""
    assert m.Features.WALL_TIME == ("compute_ms",) and m.Event.WALL_TIME == ()
    a = {"k": [m.Features(method="orb", compute_ms=1.0)]}
    b = {"k": [m.Features(method="orb", compute_ms=9.0)]}
    (d,) = compare_streams(a, b, ignore=())
    assert d.ok and d.differing == 0
    (e,) = compare_streams({"k": [m.Event(kind="t", data={"compute_ms": 1.0})]},
                           {"k": [m.Event(kind="t", data={"compute_ms": 9.0})]})
    assert e.differing == 1


def test_compare_aligns_streams_that_start_apart():
    """A recorder that joined late holds a window of the outputs: the shift pairs them."""
    ev = [m.Event(kind="tick", data={"n": n}) for n in range(30)]
    (d,) = compare_streams({"k": ev[2:25]}, {"k": ev[:26]})
    assert (d.shift, d.differing, d.unpaired_actual, d.ok) == (2, 0, 3, True)
    (far,) = compare_streams({"k": ev[10:25]}, {"k": ev[:26]}, max_shift=5)
    assert not far.ok


def _chunk_offsets(path: Path) -> list[int]:
    """Byte offsets of the chunk records of an MCAP file."""
    data = path.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, n = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        if op == 0x06:
            out.append(pos)
        if op == 0x0F:
            break
        pos += 9 + n
    return out


def test_a_corrupt_chunk_is_reported_and_skipped_and_nothing_after_it_is_lost(tmp_path, caplog):
    """One byte flipped inside the 3rd of ~10 chunks: reading reports that chunk and yields
    every message of the others, in order; recovery keeps every intact chunk after it too."""
    rng = np.random.default_rng(3)
    msgs = [("camera/top/image", _image(i, rng, 120, 160)) for i in range(40)]
    path = tmp_path / "s.mcap"
    _write(path, msgs, chunk_size=200_000, compression="lz4").close()
    chunks = _chunk_offsets(path)
    assert len(chunks) >= 8
    data = bytearray(path.read_bytes())
    data[chunks[2] + 200] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rec = Recording(bad)
    with caplog.at_level("WARNING", logger="vmrt.recording"):
        seqs = [r.message().seq for r in rec.messages()]
    assert len(rec.corrupt_chunks) == 1 and rec.corrupt_chunks[0][0] == chunks[2]
    assert any("corrupt chunk at byte" in r.getMessage() for r in caplog.records)
    lost = set(range(40)) - set(seqs)
    assert 1 <= len(lost) <= 6 and seqs == sorted(seqs) and max(seqs) == 39  # the ones after are there
    assert rec.info()["corrupt_chunks"][0]["offset"] == chunks[2]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    report = recover(bad, out_dir)  # a folder: the file goes into it
    assert Path(report.output) == out_dir / "bad.recovered.mcap" and report.corrupt == 1
    fixed = Recording(report.output)
    assert fixed.finalized and [r.message().seq for r in fixed.messages()] == seqs


def test_recover_leaves_nothing_for_a_non_mcap_input_and_bad_statistics_are_ignored(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 1000)
    with pytest.raises(VmrtError, match="not an MCAP file"):
        recover(junk, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists() and not list(tmp_path.glob("*.part"))
    path = tmp_path / "s.mcap"
    rec = _write(path, [("example/ticks", m.Event(kind="t", seq=i)) for i in range(5)])
    rec.close()
    r = Recording(path)
    r.metadata["vmrt.recorder"] = {"stats": "{not json"}
    assert r.recorder_stats() is None
    r.metadata["vmrt.recorder"] = {"stats": '{"keys": {"vmrt/nao/example/ticks": 7}, "dropped_backlog": []}'}
    assert r.info()["channels"]  # odd shapes: no traceback
