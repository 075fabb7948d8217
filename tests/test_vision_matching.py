"""Descriptor matching with ratio test, cross-check and RANSAC (vmrt.vision.matching)."""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.transforms import rot_y
from vmrt.vision import make_extractor, match_features
from vmrt.vision.synthetic import NAO_K, textured_image, warp

K = NAO_K


@pytest.fixture(scope="module")
def pair():
    """A textured wall 2 m ahead, seen again after a 0.2 m step and a 3 deg turn."""
    img_a = textured_image(np.random.default_rng(1))
    R_b_a = rot_y(np.radians(3.0))
    t_b_a = np.array([0.05, 0.0, -0.2])
    n_a, d_a = np.array([0.0, 0.0, 1.0]), 2.0
    H_b_a = K @ (R_b_a + np.outer(t_b_a, n_a) / d_a) @ np.linalg.inv(K)
    return img_a, warp(img_a, H_b_a), H_b_a


@pytest.mark.parametrize("method", ["gftt_orb", "gftt_sift", "orb"])
def test_matches_follow_the_true_homography(pair, method):
    img_a, img_b, H_b_a = pair
    ex = make_extractor(method)
    fa, fb = ex.extract(img_a), ex.extract(img_b)
    m = match_features(fa, fb)
    assert m.count >= 80
    assert m.pts_a.dtype == np.float64 and m.pts_a.shape == (m.count, 2)
    assert np.allclose(m.pts_a, fa.keypoints[m.idx_a]) and np.allclose(
        m.pts_b, fb.keypoints[m.idx_b]
    )
    proj = np.c_[m.pts_a, np.ones(m.count)] @ H_b_a.T
    err = np.linalg.norm(proj[:, :2] / proj[:, 2:] - m.pts_b, axis=1)
    # verified matches are nearly all right; the epipolar check cannot reject a wrong match
    # lying along its epipolar line, and a planar scene leaves F under-determined
    assert np.mean(err < 3.0) > 0.9


def test_ratio_cross_check_and_verify_only_remove(pair):
    img_a, img_b, _ = pair
    ex = make_extractor()
    fa, fb = ex.extract(img_a), ex.extract(img_b)
    raw = match_features(fa, fb, ratio=1.0, cross_check=False, verify=False)
    ratio = match_features(fa, fb, cross_check=False, verify=False)
    both = match_features(fa, fb, verify=False)
    full = match_features(fa, fb)
    assert raw.count == len(fa)
    assert raw.count >= ratio.count >= both.count >= full.count > 0
    assert len(set(both.idx_b.tolist())) == both.count  # mutual: one-to-one


def test_mismatched_features_raise(pair):
    img_a, _, _ = pair
    fa = make_extractor("gftt_orb").extract(img_a)
    fs = make_extractor("gftt_sift").extract(img_a)
    with pytest.raises(VmrtError, match="cannot match"):
        match_features(fa, fs)
    empty = make_extractor().extract(np.full((480, 640), 7, np.uint8))
    assert match_features(fa, empty).count == 0
