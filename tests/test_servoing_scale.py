"""The metric scale of t_a_b / d_a: triangulated depths, independence of the virtual plane's reference."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vmrt.errors import VmrtError
from vmrt.servoing import metric_scale, triangulate
from vmrt.servoing.synthetic import exact_pose
from vmrt.vision import relative_pose
from vmrt.vision.synthetic import NAO_K, features_of_view, point_descriptors, points_in_view

K = NAO_K


def _T(theta_u, t):
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.asarray(theta_u, dtype=float))
    T[:3, 3] = t
    return T


def test_triangulate_recovers_the_depths_in_units_of_d_a():
    rng = np.random.default_rng(0)
    X_a = points_in_view(rng, 150, K, (1.0, 6.0))
    T_a_b = _T([0.01, 0.12, -0.02], [0.2, 0.01, 0.35])
    rp, d_a = exact_pose(X_a, T_a_b, K)
    d = triangulate(rp, K)
    assert d.valid.mean() > 0.9
    j = rp.matches.idx_a  # the rows of X_a that both cameras see
    np.testing.assert_allclose(d.z_a[d.valid] * d_a, X_a[j, 2][d.valid], rtol=1e-8)
    X_b = (X_a[j] - T_a_b[:3, 3]) @ T_a_b[:3, :3]
    np.testing.assert_allclose(d.z_b[d.valid] * d_a, X_b[d.valid, 2], rtol=1e-8)


def test_metric_scale_is_exact_with_the_true_scene_depth():
    rng = np.random.default_rng(1)
    X_a = points_in_view(rng, 200, K, (1.5, 5.0))
    T_a_b = _T([0, -0.08, 0], [-0.1, 0.0, 0.4])
    rp, d_a = exact_pose(X_a, T_a_b, K)
    d = triangulate(rp, K)
    z_s = float(np.median(d.z_b[d.valid])) * d_a  # the true median depth from the key camera, m
    s = metric_scale(rp, K, scene_depth=z_s)
    assert s.source == "triangulated" and s.n_depths == int(d.valid.sum())
    np.testing.assert_allclose(s.scale * rp.t_a_b, T_a_b[:3, 3], atol=1e-9)
    # a wrong assumed depth only rescales: half the depth, half the metres
    np.testing.assert_allclose(metric_scale(rp, K, scene_depth=z_s / 2).scale, s.scale / 2)


def test_metric_translation_does_not_jump_with_the_virtual_planes_reference():
    """Two virtual planes (different reference triples) give different d_a, the same metres."""
    rng = np.random.default_rng(2)
    X_w = points_in_view(rng, 400, K, (1.2, 4.5))
    desc = point_descriptors(rng, len(X_w))
    R_a_w, c_a = np.eye(3), np.zeros(3)  # current camera at the origin; key camera 0.3 m ahead, turned
    T_a_b = _T([0, 0.06, 0], [0.05, 0.0, 0.3])
    fa = features_of_view(rng, X_w, desc, R_a_w, c_a, K, noise_px=0.3)
    fb = features_of_view(rng, X_w, desc, T_a_b[:3, :3].T, T_a_b[:3, 3], K, noise_px=0.3)
    first = relative_pose(fa, fb, K)
    idx_a = first.matches.idx_a
    z = (fa.keypoints[idx_a] - (320, 240)) @ np.ones(2)  # pick triples far apart in the image
    order = np.argsort(z)
    refs = [tuple(int(idx_a[i]) for i in order[[0, len(order) // 2, -1]]),
            tuple(int(idx_a[i]) for i in order[[5, len(order) // 3, -8]])]
    poses = [relative_pose(fa, fb, K, reference=r) for r in refs]
    assert all(p is not None for p in poses)
    raw = [np.linalg.norm(p.t_a_b) for p in poses]
    metric = [metric_scale(p, K, scene_depth=3.0).scale * p.t_a_b for p in poses]
    assert abs(raw[0] / raw[1] - 1.0) > 0.1  # the planes differ: a raw t / d_a would jump
    np.testing.assert_allclose(metric[0], metric[1], rtol=0.03, atol=0.003)


def test_no_parallax_falls_back_to_the_planes_depth():
    rng = np.random.default_rng(3)
    X_a = points_in_view(rng, 100, K, (2.0, 4.0))
    rp, _ = exact_pose(X_a, _T([0, 0.1, 0], [0, 0, 0]), K)  # a pure turn: no depth is measurable
    s = metric_scale(rp, K)
    assert s.source == "plane" and s.n_depths == 0 and np.isfinite(s.scale) and s.scale > 0
    with pytest.raises(VmrtError, match="scene_depth"):
        metric_scale(rp, K, scene_depth=0.0)
