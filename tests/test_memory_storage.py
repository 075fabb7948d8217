"""On-disk format of the visual memory: exact round trip, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.memory import EdgeMeasurement, KeyImage, VisualMemory, load_memory, save_memory
from vmrt.memory.retrieval import BowIndex
from vmrt.memory.storage import load_retrieval_arrays
from vmrt.vision.features import Features


def make_memory(method: str = "gftt_orb", n: int = 6) -> VisualMemory:
    rng = np.random.default_rng(3)
    mem = VisualMemory(method, meta={"source": "synthetic", "seed": 3})
    for i in range(n):
        nf = int(rng.integers(20, 60))
        desc = (rng.integers(0, 256, (nf, 32), dtype=np.uint8) if method == "gftt_orb"
                else rng.random((nf, 128), dtype=np.float32))
        f = Features(rng.uniform(0, 640, (nf, 2)).astype(np.float32), desc, method, (64, 48))
        img = rng.integers(0, 256, (48, 64, 3) if i % 2 else (48, 64), dtype=np.uint8)
        T = np.eye(4)
        T[:3, 3] = rng.normal(size=3)
        mem.add_key_image(KeyImage(i, "a" if i < 4 else "b", i if i < 4 else i - 4, f,
                                   np.array([[500.1, 0, 320.3], [0, 499.7, 240.9], [0, 0, 1]]),
                                   image=img, stamp=0.1 * i + 1e-9, T_world_camera=T if i != 2 else None))
    for i in range(3):
        mem.add_edge(i, i + 1, EdgeMeasurement(int(rng.integers(10, 90)), float(rng.normal()), "chain",
                                               tuple(float(x) for x in rng.normal(size=3))))
    mem.add_edge(4, 5, EdgeMeasurement(40, 0.1234567890123))
    mem.add_edge(1, 4, EdgeMeasurement(33, -0.3, "junction"))
    return mem


def assert_same(m1: VisualMemory, m2: VisualMemory) -> None:
    assert m1.feature_method == m2.feature_method and m1.meta == m2.meta
    assert m1.ids == m2.ids
    for k1, k2 in zip(m1, m2):
        assert (k1.id, k1.branch, k1.index, k1.stamp) == (k2.id, k2.branch, k2.index, k2.stamp)
        np.testing.assert_array_equal(k1.K, k2.K)
        assert (k1.T_world_camera is None) == (k2.T_world_camera is None)
        if k1.T_world_camera is not None:
            np.testing.assert_array_equal(k1.T_world_camera, k2.T_world_camera)
        np.testing.assert_array_equal(k1.image, k2.image)
        assert k1.features.method == k2.features.method
        assert k1.features.image_size == k2.features.image_size
        for name in ("keypoints", "descriptors"):
            a, b = getattr(k1.features, name), getattr(k2.features, name)
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
    assert list(m1.edges()) == list(m2.edges())


@pytest.mark.parametrize("method", ["gftt_orb", "gftt_sift"])
def test_round_trip_exact(tmp_path, method):
    mem = make_memory(method)
    save_memory(mem, tmp_path / "m")
    assert_same(mem, load_memory(tmp_path / "m"))
    # saved twice (overwrite) is still the same
    save_memory(load_memory(tmp_path / "m"), tmp_path / "m")
    assert_same(mem, load_memory(tmp_path / "m"))
    man = json.loads((tmp_path / "m" / "memory.json").read_text())
    assert man["format"] == "vmrt.visual_memory" and man["version"] == 1
    assert man["branches"] == {"a": [0, 1, 2, 3], "b": [4, 5]}


def test_retrieval_index_round_trip(tmp_path):
    mem = make_memory()
    idx = BowIndex.build(mem, branching=4)
    save_memory(mem, tmp_path / "m", retrieval=idx)
    idx2 = BowIndex.from_arrays(load_retrieval_arrays(tmp_path / "m"))
    for k in ("idf", "ids", "vectors"):
        np.testing.assert_array_equal(getattr(idx, k), getattr(idx2, k))
    np.testing.assert_array_equal(idx.vocabulary.fine, idx2.vocabulary.fine)
    q = mem.key(3).features
    assert idx2.query(q, 3)[0][0] == 3


def test_truncated_features_file(tmp_path):
    save_memory(make_memory(), tmp_path / "m")
    p = tmp_path / "m" / "features.npz"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(VmrtError, match=r"features\.npz: checksum mismatch") as e:
        load_memory(tmp_path / "m")
    assert "\n" not in str(e.value)


def test_truncated_manifest(tmp_path):
    save_memory(make_memory(), tmp_path / "m")
    p = tmp_path / "m" / "memory.json"
    p.write_text(p.read_text()[:200])
    with pytest.raises(VmrtError, match=r"memory\.json: corrupt or truncated JSON"):
        load_memory(tmp_path / "m")


def test_corrupt_image_and_incompatible_version(tmp_path):
    save_memory(make_memory(), tmp_path / "m")
    (tmp_path / "m" / "images" / "000001.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(VmrtError, match=r"000001\.png: corrupt or truncated PNG"):
        load_memory(tmp_path / "m")
    load_memory(tmp_path / "m", load_images=False)  # features alone still load
    p = tmp_path / "m" / "memory.json"
    man = json.loads(p.read_text())
    man["version"] = 99
    p.write_text(json.dumps(man))
    with pytest.raises(VmrtError, match="incompatible format version 99"):
        load_memory(tmp_path / "m")
    man["format"] = "something_else"
    p.write_text(json.dumps(man))
    with pytest.raises(VmrtError, match="not a vmrt visual memory"):
        load_memory(tmp_path / "m")


def test_missing_paths(tmp_path):
    with pytest.raises(VmrtError, match="no such visual memory"):
        load_memory(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(VmrtError, match=r"memory\.json: missing"):
        load_memory(tmp_path / "empty")
