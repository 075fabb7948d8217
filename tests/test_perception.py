"""The perception plugin (vmrt_plugins.perception) on MockNode with synthetic images."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from vmrt import messages as m
from vmrt.testing import MockNode
from vmrt.vision import Features, make_extractor, match_features
from vmrt.vision.synthetic import NAO_K, textured_image
from vmrt_plugins.perception import Params
from vmrt_plugins.perception import run as spec


def _shift(img, dx, dy):
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def _rgb(gray):
    return np.ascontiguousarray(np.dstack([gray, gray, gray]))


def _image(array, stamp, seq, K=NAO_K):
    img = m.Image.from_array(array, K, stamp=stamp)
    img.seq = seq
    return img


def _run(images, params=None):
    """Feed the images one at a time (the input keeps only the latest); what was sent."""
    node = MockNode(spec, params=params or {})
    node.start()
    try:
        for img in images:
            node.feed("image", img)
            node.advance(0.1)  # returns once the plugin has handled the image
    finally:
        node.join()
    return node.sent["features"]


@pytest.fixture(scope="module")
def gray():
    return textured_image(np.random.default_rng(7))


def _by_id(msg):
    return {int(i): p for i, p in zip(msg.ids, msg.points, strict=True)}


def test_one_message_per_image_with_its_stamp_seq_and_geometry(gray):
    imgs = [_image(_rgb(_shift(gray, k, 0)), stamp=12.5 + 0.1 * k, seq=40 + k) for k in range(3)]
    imgs[1].frame_id = "camera_bottom"
    out = _run(imgs)
    assert len(out) == 3
    for k, f in enumerate(out):
        assert f.stamp == pytest.approx(12.5 + 0.1 * k) and f.image_seq == 40 + k and f.seq == k
        assert (f.width, f.height, f.method) == (640, 480, "gftt_orb")
        assert np.allclose(np.reshape(f.K, (3, 3)), NAO_K)
        n = len(f.ids)
        assert 300 < n <= 1000
        assert f.points.shape == (n, 2) and f.points.dtype == np.float32
        assert f.ids.dtype == np.int64 and f.tracked.dtype == bool and f.tracked.shape == (n,)
        assert len(set(f.ids.tolist())) == n
    assert out[1].frame_id == "camera_bottom"
    assert not out[0].tracked.any() and out[1].tracked.mean() > 0.9


def test_ids_are_stable_across_a_small_shift(gray):
    a, b = _run([_image(_rgb(gray), 1.0, 0), _image(_rgb(_shift(gray, 2.5, -1.5)), 1.1, 1)])
    pa, pb = _by_id(a), _by_id(b)
    common = [i for i in pb if i in pa]
    assert len(common) > 0.85 * len(pa)
    moved = np.array([pb[i] - pa[i] for i in common])
    err = np.linalg.norm(moved - [2.5, -1.5], axis=1)
    assert np.mean(err < 0.5) > 0.9 and np.median(err) < 0.1  # (re-anchored on corners of a resampled image)
    tracked = dict(zip(b.ids.tolist(), b.tracked.tolist(), strict=True))
    assert all(tracked[i] for i in common)


def test_new_points_when_tracks_thin_out(gray):
    other = textured_image(np.random.default_rng(8))  # the view changes: LK loses the tracks
    a, b, c = _run([_image(_rgb(gray), 1.0, 0), _image(_rgb(other), 1.1, 1), _image(_rgb(_shift(other, 1, 1)), 1.2, 2)])
    assert b.tracked.mean() < 0.2 and len(b.ids) > 0.8 * len(a.ids)
    fresh = b.ids[~b.tracked]
    assert fresh.min() > a.ids.max()  # new ids, never reused
    assert np.isin(fresh, c.ids).mean() > 0.85 and c.tracked.mean() > 0.9  # and those are tracked on


def test_tracking_off_detects_with_fresh_ids_every_frame(gray):
    out = _run([_image(_rgb(_shift(gray, k, 0)), 1.0 + k, k) for k in range(3)], {"tracking": False})
    assert len(out) == 3
    for f in out:
        assert len(f.ids) > 300 and not f.tracked.any()
    assert not np.isin(out[1].ids, out[0].ids).any() and not np.isin(out[2].ids, out[1].ids).any()


def test_a_smaller_frame_restarts_tracking(gray):
    a, b, c = _run([_image(_rgb(gray), 1.0, 0), _image(_rgb(gray[:240, :320]), 1.1, 1),
                    _image(_rgb(_shift(gray[:240, :320], 1, 0)), 1.2, 2)])
    assert (b.width, b.height) == (320, 240) and len(b.ids) > 50
    assert not b.tracked.any() and b.ids.min() > a.ids.max()
    assert (b.points[:, 0] < 320).all() and (b.points[:, 1] < 240).all()
    assert c.tracked.mean() > 0.9


@pytest.mark.parametrize("method,dim,dtype", [("gftt_orb", 32, np.uint8), ("gftt_sift", 128, np.float32)])
def test_descriptors_match_the_key_image_descriptors_of_the_same_points(gray, method, dim, dtype):
    img = _rgb(gray)
    (f,) = _run([_image(img, 1.0, 0)], {"method": method})
    assert f.method == method and f.descriptors.shape == (len(f.ids), dim) and f.descriptors.dtype == dtype
    key = make_extractor(method).extract(img)  # how a key image of the memory is described
    cur = Features(f.points, f.descriptors, f.method, (f.width, f.height))
    mt = match_features(cur, key)
    assert mt.count > 0.8 * len(key)
    same = np.linalg.norm(mt.pts_a - mt.pts_b, axis=1) < 0.05  # matched to the very same corner
    assert same.mean() > 0.95
    # at a corner both found, the descriptor is the key image's, bit for bit
    d = np.linalg.norm(key.keypoints[:, None, :] - f.points[None, :, :], axis=2)
    i_key, i_cur = np.nonzero(d < 1e-4)
    assert len(i_key) > 0.8 * len(key)
    assert np.array_equal(key.descriptors[i_key], f.descriptors[i_cur])


def test_tracked_points_keep_descriptors_that_match_the_key_image(gray):
    a, b = _run([_image(_rgb(gray), 1.0, 0), _image(_rgb(_shift(gray, 1.5, 0.5)), 1.1, 1)])
    key = make_extractor().extract(_rgb(_shift(gray, 1.5, 0.5)))
    mt = match_features(Features(b.points, b.descriptors, b.method, (640, 480)), key)
    assert b.tracked.mean() > 0.9 and mt.count > 0.7 * len(key)
    assert np.median(np.linalg.norm(mt.pts_a - mt.pts_b, axis=1)) < 0.2


def test_no_point_without_a_descriptor(gray):
    # a shift towards the border: ORB cannot describe within 31 px of it; no such point is sent
    out = _run([_image(_rgb(_shift(gray, 8.0 * k, 0)), 1.0 + k, k) for k in range(4)])
    for f in out:
        assert len(f.descriptors) == len(f.ids)
        assert (f.points >= 31).all() and (f.points[:, 0] <= 639 - 31).all() and (f.points[:, 1] <= 479 - 31).all()


def test_encodings_give_the_same_points(gray):
    rgb = np.dstack([gray, np.roll(gray, 3, axis=1), np.roll(gray, 5, axis=0)])
    as_rgb = m.Image.from_array(rgb, NAO_K, stamp=1.0)
    as_bgr = m.Image.from_array(rgb[:, :, ::-1].copy(), NAO_K, encoding="bgr8", stamp=1.0)
    mono = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    as_mono = m.Image.from_array(mono, NAO_K, stamp=1.0)
    padded = np.zeros((480, 640 * 3 + 64), np.uint8)  # rows of 1984 bytes, 1920 of them pixels
    padded[:, : 640 * 3] = rgb.reshape(480, -1)
    as_padded = m.Image(width=640, height=480, encoding="rgb8", step=padded.shape[1], data=padded.tobytes(),
                        K=list(NAO_K.ravel()), stamp=1.0)
    f = [_run([img])[0] for img in (as_rgb, as_bgr, as_mono, as_padded)]
    assert len(f[0].ids) > 300
    for g in f[1:]:
        assert np.array_equal(f[0].points, g.points) and np.array_equal(f[0].descriptors, g.descriptors)


def test_bad_images_are_skipped_and_logged_once_per_kind(gray, caplog):
    good = _image(_rgb(gray), 2.0, 9)
    short = _image(_rgb(gray), 1.0, 1)
    short.data = short.data[:1000]
    bad = [
        m.Image(width=640, height=480, encoding="yuv422", step=1280, data=bytes(640 * 480 * 2), stamp=1.0),
        m.Image(width=640, height=480, encoding="yuv422", step=1280, data=bytes(640 * 480 * 2), stamp=1.1),
        m.Image(width=0, height=0, stamp=1.2),
        m.Image(width=640, height=480, step=1920, data=b"", stamp=1.3),
        _image(_rgb(gray[:40, :40]), 1.4, 4),
        short,
        _image(np.zeros((480, 640, 3), np.uint8), 1.5, 5),  # flat: no corner at all, still a message
    ]
    with caplog.at_level(logging.WARNING):
        out = _run([*bad, good])
    skips = [r.getMessage() for r in caplog.records if "skipping an image" in r.getMessage()]
    assert len(skips) == 4  # encoding, empty, small, data: once each
    assert {s.split("(")[1].split(")")[0] for s in skips} == {"encoding", "empty", "small", "data"}
    assert [f.image_seq for f in out] == [5, 9]
    assert len(out[0].ids) == 0 and out[0].descriptors.shape == (0, 32)
    assert len(out[1].ids) > 300


def test_params():
    from vmrt.vision import DEFAULT_METHOD

    assert Params().method == DEFAULT_METHOD
    assert spec.inputs["image"].key == "camera/top/image" and spec.inputs["image"].queue == 1
    assert spec.outputs["features"].key == "perception/features" and spec.outputs["features"].type is m.Features
    with pytest.raises(ValueError, match="min_tracks"):
        Params(max_features=100, min_tracks=200)
    with pytest.raises(ValueError, match="'orb' cannot be tracked"):
        Params(method="orb")  # a built-in method that does not describe given points
    with pytest.raises(ValueError, match="unknown feature method 'surf'.*valid: gftt_orb"):
        Params(method="surf")
    assert Params(method="gftt_sift").method == "gftt_sift"
    for name, field in Params.model_fields.items():
        assert field.description, name


def test_method_is_checked_against_the_feature_registry():
    from vmrt.vision.features import FEATURE_METHODS, FeatureExtractor, register_feature_method

    class OwnKeypointsOnly:  # an extractor with only the registry's minimum: method, extract
        method = "own_keypoints"

        def extract(self, image):
            raise NotImplementedError

    register_feature_method("gftt_orb_dense", lambda **kw: FeatureExtractor("gftt_orb", min_distance=4.0, **kw))
    register_feature_method("own_keypoints", lambda **kw: OwnKeypointsOnly())
    try:
        assert Params(method="gftt_orb_dense").method == "gftt_orb_dense"
        with pytest.raises(ValueError, match="'own_keypoints' cannot be tracked"):
            Params(method="own_keypoints")
    finally:
        del FEATURE_METHODS["gftt_orb_dense"], FEATURE_METHODS["own_keypoints"]
