"""Feature extractors, the key-image cache and feature files (vmrt.vision.features)."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.vision import DEFAULT_METHOD, FeatureCache, Features, load_features, make_extractor
from vmrt.vision.synthetic import textured_image


@pytest.fixture(scope="module")
def image():
    return textured_image(np.random.default_rng(0))


@pytest.mark.parametrize(
    ("method", "dim", "dtype"),
    [("gftt_orb", 32, np.uint8), ("gftt_sift", 128, np.float32), ("orb", 32, np.uint8)],
)
def test_extractors_by_name(image, method, dim, dtype):
    f = make_extractor(method).extract(image)
    assert f.method == method
    assert f.image_size == (640, 480)
    assert 100 <= len(f) <= 500
    assert f.keypoints.shape == (len(f), 2) and f.keypoints.dtype == np.float32
    assert f.descriptors.shape == (len(f), dim) and f.descriptors.dtype == dtype
    assert np.all((f.keypoints >= 0) & (f.keypoints < (640, 480)))


def test_default_and_rgb_input(image):
    assert DEFAULT_METHOD == "gftt_orb"
    ex = make_extractor()
    assert ex.method == "gftt_orb"
    rgb = np.repeat(image[:, :, None], 3, axis=2)
    assert np.array_equal(ex.extract(rgb).keypoints, ex.extract(image).keypoints)
    assert len(make_extractor(max_features=100).extract(image)) <= 100


def test_bad_names_and_images():
    with pytest.raises(VmrtError, match="valid: gftt_orb, gftt_sift, orb"):
        make_extractor("surf")
    ex = make_extractor()
    with pytest.raises(VmrtError, match="uint8"):
        ex.extract(np.zeros((480, 640), np.float32))
    with pytest.raises(VmrtError, match="shape"):
        ex.extract(np.zeros((480, 640, 4), np.uint8))
    with pytest.raises(VmrtError, match="numpy array"):
        ex.extract(None)
    flat = ex.extract(np.full((480, 640), 128, np.uint8))
    assert len(flat) == 0 and flat.descriptors.shape == (0, 32)


def test_cache_computes_each_key_image_once(image):
    cache = FeatureCache(make_extractor(), max_size=2)
    calls = []

    def load():
        calls.append(1)
        return image

    f1 = cache.get("k1", load)
    assert cache.get("k1", load) is f1
    assert len(calls) == 1 and cache.hits == 1 and cache.misses == 1
    cache.get("k2", image)
    cache.get("k3", image)  # evicts k1, the least recently used
    assert "k1" not in cache and "k3" in cache and len(cache) == 2
    with pytest.raises(VmrtError, match="gftt_sift"):
        cache.put("k4", make_extractor("gftt_sift").extract(image))


def test_save_load_roundtrip_and_corrupt_file(image, tmp_path):
    f = make_extractor().extract(image)
    f.save(tmp_path / "k.npz")
    g = load_features(tmp_path / "k.npz")
    assert g.method == f.method and g.image_size == f.image_size
    assert np.array_equal(g.keypoints, f.keypoints) and np.array_equal(g.descriptors, f.descriptors)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(VmrtError, match="bad.npz"):
        load_features(tmp_path / "bad.npz")
    with pytest.raises(VmrtError, match="missing.npz"):
        load_features(tmp_path / "missing.npz")
    with pytest.raises(VmrtError, match="do not match"):
        Features(np.zeros((3, 2), np.float32), np.zeros((2, 32), np.uint8), "orb", (640, 480))


def test_detect_corners_limit_and_mask(image):
    ex = make_extractor()
    full = ex.detect_corners(image)
    assert 0 < len(full) <= 300 and full.dtype == np.float32
    assert np.array_equal(ex.detect_corners(image, max_corners=40), full[:40])  # strongest first
    assert ex.detect_corners(image, max_corners=0).shape == (0, 2)  # not OpenCV's "no limit"
    mask = np.zeros(image.shape, np.uint8)
    mask[:, :320] = 255
    left = ex.detect_corners(image, mask=mask)
    assert len(left) > 0 and (left[:, 0] < 320 + 3).all()  # whole-pixel corners in the mask, then refined


def test_refine_corners_lands_on_the_corner():
    from vmrt.vision.features import refine_corners

    img = np.zeros((200, 200), np.uint8)
    img[100:, 100:] = 255  # one corner, between pixels 99 and 100: at (99.5, 99.5)
    pts = np.array([[101.0, 98.0], [98.5, 101.5]])
    q = refine_corners(img, pts)
    assert q.dtype == np.float32 and q.shape == (2, 2)
    assert np.abs(q - 99.5).max() < 0.1
    assert np.array_equal(pts, [[101.0, 98.0], [98.5, 101.5]])  # the input is left as it was
    assert refine_corners(img, np.zeros((0, 2))).shape == (0, 2)


def test_extract_describes_its_corners_with_describe(image):
    for method in ("gftt_orb", "gftt_sift"):
        ex = make_extractor(method)
        f = ex.extract(image)
        corners = ex.detect_corners(image)
        idx, desc = ex.describe(image, corners)
        assert np.array_equal(f.keypoints, corners[idx]) and np.array_equal(f.descriptors, desc)
        assert ex.describes_points
