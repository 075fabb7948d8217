"""Ground-truth tests of the homography estimators and the decomposition (vmrt.vision).

Scenes are seeded synthetic point sets seen from known poses (0.5 px noise, 30% outliers),
plus the Middlebury motorcycle pair shipped by scikit-image (pure sideways translation).
"""

from __future__ import annotations

import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.transforms import rot_xyz, rot_y
from vmrt.vision import (
    constant_plane_poses,
    decompose_homography,
    estimate_homography,
    estimate_with_constant_plane,
    make_extractor,
    match_features,
    relative_pose,
)
from vmrt.vision.synthetic import (
    NAO_K,
    features_of_view,
    plane_points_in_view,
    point_descriptors,
    points_in_view,
    pose_errors_deg,
    twelve_point_triplet,
    two_views,
)

K = NAO_K
ROT_TOL_DEG = 0.5
DIR_TOL_DEG = 3.0


def _motion(rng: np.random.Generator, lateral: float, yaw: float):
    """A forward or backward step of 10-40 cm with some sideways motion and a turn."""
    tz = rng.choice([-1.0, 1.0]) * rng.uniform(0.10, 0.40)
    t = np.array([rng.uniform(-lateral, lateral), rng.uniform(-0.02, 0.02), tz])
    R = rot_xyz(rng.uniform(-0.02, 0.02), rng.uniform(-yaw, yaw), rng.uniform(-0.02, 0.02))
    return R, t


def _nonplanar_case(seed: int):
    """Points at 1.2-4.5 m (depth ratio > 3:1)."""
    rng = np.random.default_rng(seed)
    X = points_in_view(rng, 250, K, (1.2, 4.5))
    R, t = _motion(rng, lateral=0.15, yaw=0.3)
    return two_views(rng, X, R, t, K, noise_px=0.5, outlier_ratio=0.3)


def _planar_case(seed: int):
    """A wall seen obliquely (40-60 deg), 1.5-3 m away; also returns a rough normal prior.

    A planar homography has two physically valid decompositions; the prior (the true normal
    10 deg off, what a robot knows of "a wall on my left") picks one. Walking
    straight at a fronto-parallel wall makes the two nearly coincide (t parallel to n): that
    case is ill-conditioned for any planar decomposition and is left to the virtual plane.
    """
    rng = np.random.default_rng(1000 + seed)
    a = np.radians(rng.uniform(40, 60)) * rng.choice([-1, 1])
    b = np.radians(rng.uniform(-10, 10))
    n = np.array([np.sin(a), np.sin(b), np.cos(a)])
    n /= np.linalg.norm(n)
    X = plane_points_in_view(rng, 300, K, n, rng.uniform(1.5, 3.0))
    R, t = _motion(rng, lateral=0.10, yaw=0.17)
    tv = two_views(rng, X, R, t, K, noise_px=0.5, outlier_ratio=0.3)
    axis = np.cross(n, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    prior = np.cos(np.radians(10)) * n + np.sin(np.radians(10)) * axis  # 10 deg off
    return tv, prior


def _solve(tv, method, normal_prior=None, seed=0):
    est = estimate_homography(tv.pts_a, tv.pts_b, K, method=method, rng=seed)
    assert est is not None
    dec = decompose_homography(
        est.H_a_b,
        K,
        pts_a=tv.pts_a[est.inliers],
        pts_b=tv.pts_b[est.inliers],
        normal_prior=normal_prior,
    )
    return est, dec


NONPLANAR_SEEDS = range(12)
PLANAR_SEEDS = range(12)


@pytest.mark.parametrize("seed", NONPLANAR_SEEDS)
def test_virtual_plane_recovers_pose_of_nonplanar_scene(seed):
    tv = _nonplanar_case(seed)
    est, dec = _solve(tv, "virtual_plane", seed=seed)
    assert est.method == "virtual_plane" and est.reference_idx is not None
    rot, dirn = pose_errors_deg(dec.R_a_b, dec.t_a_b, tv.R_a_b, tv.t_a_b)
    assert rot <= ROT_TOL_DEG
    assert dirn <= DIR_TOL_DEG
    assert dec.key_image_ahead == (tv.t_a_b[2] > 0)
    # inliers are (nearly) the true correspondences
    assert np.mean(est.inliers[tv.outlier]) < 0.05
    assert np.mean(est.inliers[~tv.outlier]) > 0.9


@pytest.mark.parametrize("method", ["planar", "virtual_plane"])
@pytest.mark.parametrize("seed", PLANAR_SEEDS)
def test_estimators_recover_pose_of_planar_scene(seed, method):
    tv, prior = _planar_case(seed)
    _, dec = _solve(tv, method, normal_prior=prior, seed=seed)
    rot, dirn = pose_errors_deg(dec.R_a_b, dec.t_a_b, tv.R_a_b, tv.t_a_b)
    assert rot <= ROT_TOL_DEG
    assert dirn <= DIR_TOL_DEG
    assert dec.key_image_ahead == (tv.t_a_b[2] > 0)


def test_virtual_plane_beats_planar_on_nonplanar_scenes():
    errs = {"planar": [], "virtual_plane": []}
    for seed in NONPLANAR_SEEDS:
        tv = _nonplanar_case(seed)
        for method in errs:
            _, dec = _solve(tv, method, seed=seed)
            errs[method].append(pose_errors_deg(dec.R_a_b, dec.t_a_b, tv.R_a_b, tv.t_a_b))
    vp, pl = np.array(errs["virtual_plane"]), np.array(errs["planar"])
    assert np.median(vp[:, 0]) < 0.5 * np.median(pl[:, 0])
    assert np.median(vp[:, 1]) < 0.5 * np.median(pl[:, 1])
    assert vp.max(axis=0)[1] < pl.max(axis=0)[1]


def test_decomposition_of_exact_homography_and_conventions():
    """H_b_a = R_b_a + t_b_a n_a^T / d_a built by hand comes back exactly, with C's d."""
    R_a_b = rot_xyz(0.02, 0.15, -0.01)  # key camera turned right (theta_u[1] > 0)
    t_a_b = np.array([0.1, 0.0, 0.5])  # key camera 0.5 m ahead
    n_a, d_a = np.array([0.3, -0.1, 1.0]) / np.linalg.norm([0.3, -0.1, 1.0]), 2.0
    R_b_a, t_b_a = R_a_b.T, -R_a_b.T @ t_a_b
    He_b_a = R_b_a + np.outer(t_b_a, n_a) / d_a
    H_a_b = K @ np.linalg.inv(He_b_a) @ np.linalg.inv(K)
    rng = np.random.default_rng(0)
    X = plane_points_in_view(rng, 50, K, n_a, d_a)
    tv = two_views(rng, X, R_a_b, t_a_b, K, noise_px=0.0, outlier_ratio=0.0)
    dec = decompose_homography(H_a_b * 3.7, K, pts_a=tv.pts_a, pts_b=tv.pts_b, normal_prior=n_a)
    assert np.allclose(dec.R_a_b, R_a_b, atol=1e-6)
    assert np.allclose(dec.t_a_b, t_a_b / d_a, atol=1e-6)
    assert np.allclose(dec.n_a, n_a, atol=1e-6)
    assert dec.key_image_ahead and dec.t_direction == 1
    assert dec.theta_u[1] > 0.14
    assert dec.d_reference.startswith("d_a")
    # the twin solution is chosen when the prior says so, and continuity keeps the choice
    again = decompose_homography(H_a_b, K, pts_a=tv.pts_a, pts_b=tv.pts_b, previous=dec)
    assert np.allclose(again.R_a_b, R_a_b, atol=1e-6)


def test_too_few_matches_gives_none_and_bad_input_raises():
    tv = _nonplanar_case(0)
    good = ~tv.outlier
    assert estimate_homography(tv.pts_a[good][:8], tv.pts_b[good][:8], K) is None
    assert estimate_homography(tv.pts_a[good][:9], tv.pts_b[good][:9], K) is not None
    assert estimate_homography(tv.pts_a[:3], tv.pts_b[:3], K, method="planar") is None
    with pytest.raises(VmrtError, match="unknown homography method"):
        estimate_homography(tv.pts_a, tv.pts_b, K, method="dlt")
    with pytest.raises(VmrtError, match="pts_a and pts_b"):
        estimate_homography(tv.pts_a, tv.pts_b[:-1], K)
    with pytest.raises(VmrtError, match="intrinsics"):
        estimate_homography(tv.pts_a, tv.pts_b, np.eye(2))
    with pytest.raises(VmrtError, match="reference_idx"):
        estimate_homography(tv.pts_a, tv.pts_b, K, reference_idx=(0, 0, 1))
    with pytest.raises(VmrtError, match="3x3"):
        decompose_homography(np.eye(4), K)


def test_fixed_reference_points_are_used():
    tv = _nonplanar_case(3)
    good = np.flatnonzero(~tv.outlier)
    refs = (int(good[0]), int(good[5]), int(good[10]))
    est = estimate_homography(tv.pts_a, tv.pts_b, K, reference_idx=refs, rng=0)
    assert est.reference_idx == refs
    # the three references are transferred by the virtual-plane homography (~ noise level)
    pb = np.c_[tv.pts_b[list(refs)], np.ones(3)] @ est.H_a_b.T
    err = np.linalg.norm(pb[:, :2] / pb[:, 2:] - tv.pts_a[list(refs)], axis=1)
    assert np.all(err < 2.0)
    dec = decompose_homography(
        est.H_a_b, K, pts_a=tv.pts_a[est.inliers], pts_b=tv.pts_b[est.inliers]
    )
    rot, dirn = pose_errors_deg(dec.R_a_b, dec.t_a_b, tv.R_a_b, tv.t_a_b)
    assert rot <= ROT_TOL_DEG and dirn <= DIR_TOL_DEG


# ----------------------------------------------------------------------------- constant plane


def _line_world(seed: int):
    """Points 2-7 m ahead of a 1 m straight path along the optical axis (z)."""
    rng = np.random.default_rng(seed)
    n = 600
    X = np.c_[rng.uniform(-3, 3, n), rng.uniform(-1.2, 1.0, n), rng.uniform(2.0, 7.0, n)]
    return rng, X, point_descriptors(rng, n)


@pytest.mark.parametrize("s", [0.15, 0.35, 0.45, 0.6, 0.8])
def test_constant_virtual_plane_orders_the_two_key_images(s):
    rng, X, desc = _line_world(int(s * 100))
    R_key = rot_y(0.0)
    f_key1 = features_of_view(rng, X, desc, R_key, np.array([0.0, 0.0, 0.0]), outlier_ratio=0.3)
    f_key2 = features_of_view(
        rng, X, desc, rot_y(0.03), np.array([0.02, 0.0, 1.0]), outlier_ratio=0.3
    )
    f_cur = features_of_view(
        rng, X, desc, rot_y(-0.05), np.array([0.05, 0.01, s]), outlier_ratio=0.0
    )
    out = estimate_with_constant_plane(f_cur, f_key1, f_key2, K)
    assert out is not None
    d1, d2 = out
    assert not d1.key_image_ahead and d2.key_image_ahead
    true_ratio = np.hypot(0.05, s) / np.hypot(0.03, 1.0 - s)
    assert (d1.distance < d2.distance) == (true_ratio < 1.0)
    assert d1.distance / d2.distance == pytest.approx(true_ratio, rel=0.25)
    poses = constant_plane_poses(f_cur, f_key1, f_key2, K)
    ref1 = poses[0].matches.idx_a[list(poses[0].homography.reference_idx)]
    ref2 = poses[1].matches.idx_a[list(poses[1].homography.reference_idx)]
    assert np.array_equal(ref1, ref2)  # the same three current-image points


def test_relative_pose_with_synthetic_features_and_reference():
    rng, X, desc = _line_world(7)
    f_key = features_of_view(rng, X, desc, rot_y(0.1), np.array([0.1, 0.0, 0.5]), outlier_ratio=0.3)
    f_cur = features_of_view(rng, X, desc, np.eye(3), np.zeros(3))
    rp = relative_pose(f_cur, f_key, K)
    assert rp is not None and rp.n_matches > 100
    R_true = rot_y(0.1).T  # R_a_b with R_world_b = rot_y(0.1)^T ... X_b = rot_y(0.1) X_w
    t_true = np.array([0.1, 0.0, 0.5])
    rot, dirn = pose_errors_deg(rp.R_a_b, rp.t_a_b, R_true, t_true)
    assert rot <= ROT_TOL_DEG and dirn <= DIR_TOL_DEG
    assert rp.key_image_ahead
    assert rp.theta_u[1] == pytest.approx(-0.1, abs=0.01)
    ref = tuple(int(i) for i in rp.matches.idx_a[list(rp.homography.reference_idx)])
    again = relative_pose(f_cur, f_key, K, reference=ref)
    assert again is not None
    assert tuple(again.matches.idx_a[list(again.homography.reference_idx)]) == ref
    assert relative_pose(f_cur, f_key, K, reference=(10**6, 0, 1)) is None
    few = features_of_view(rng, X[:8], desc[:8], np.eye(3), np.zeros(3))
    assert relative_pose(few, f_key, K) is None


# ----------------------------------------------------------------------------- real images


@pytest.fixture(scope="module")
def motorcycle():
    from skimage import data
    left, right, _disp = data.stereo_motorcycle()
    return left, right


def test_motorcycle_pair_sideways_translation(motorcycle):
    """Middlebury pair, rectified: R = I, the right camera 193 mm to the right (t ~ +x)."""
    left, right = motorcycle
    f, cx, cy, dcx = 994.978, 311.193, 254.877, 31.086
    K_left = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    ex = make_extractor()  # the defaults: gftt_orb, 300 corners
    fa = ex.extract(left)
    fb = ex.extract(right)
    # the right camera's principal point is dcx further right: express its pixels in K_left
    fb = type(fb)(
        fb.keypoints - np.array([dcx, 0], np.float32), fb.descriptors, fb.method, fb.image_size
    )
    rp = relative_pose(fa, fb, K_left)
    assert rp is not None and rp.n_matches > 50
    rot, dirn = pose_errors_deg(rp.R_a_b, rp.t_a_b, np.eye(3), np.array([1.0, 0.0, 0.0]))
    assert rot <= 1.0
    assert dirn <= 5.0


def test_pure_rotation_and_identical_images():
    """No translation: the epipolar geometry is degenerate, the planar fallback takes over."""
    from vmrt.vision.synthetic import textured_image, warp

    img = textured_image(np.random.default_rng(5))
    ex = make_extractor()
    fa = ex.extract(img)
    same = relative_pose(fa, fa, K)
    assert same is not None and same.homography.method == "planar"
    assert np.allclose(same.R_a_b, np.eye(3), atol=1e-6) and np.linalg.norm(same.t_a_b) < 1e-6
    # identical pixels: no epipolar geometry at all, the planar estimate stands in
    pts = fa.keypoints.astype(np.float64)
    est = estimate_homography(pts, pts, K)
    assert est is not None and est.method == "planar"
    assert np.allclose(est.H_a_b / est.H_a_b[2, 2], np.eye(3), atol=1e-6)
    R_b_a = rot_y(0.05)  # the key camera turned 0.05 rad left of the current one
    fb = ex.extract(warp(img, K @ R_b_a @ np.linalg.inv(K)))
    rp = relative_pose(fa, fb, K)
    assert rp is not None
    assert rp.theta_u[1] == pytest.approx(-0.05, abs=0.003)
    assert np.linalg.norm(rp.t_a_b) < 0.01


def test_ground_motion_prior():
    from vmrt.vision import GroundMotionPrior

    prior = GroundMotionPrior()
    R, t = rot_y(0.2), np.array([0.3, 0.0, 1.0])
    assert np.allclose(prior.residuals(R, t), 0.0, atol=1e-12)
    R_tilt = rot_xyz(0.05, 0.2, 0.0)
    t_up = np.array([0.3, 0.2, 1.0])
    assert np.linalg.norm(prior.residuals(R_tilt, t_up)) > 3.0
    R_g, t_g = prior.project(R_tilt, t_up)
    assert np.allclose(prior.residuals(R_g, t_g), 0.0, atol=1e-9)
    # on scenes that satisfy it (small tilts only) the prior does no harm
    for seed in range(6):
        tv = _nonplanar_case(seed)
        est = estimate_homography(tv.pts_a, tv.pts_b, K, rng=seed, motion_prior=prior)
        dec = decompose_homography(
            est.H_a_b,
            K,
            pts_a=tv.pts_a[est.inliers],
            pts_b=tv.pts_b[est.inliers],
            motion_prior=prior,
        )
        rot, dirn = pose_errors_deg(dec.R_a_b, dec.t_a_b, tv.R_a_b, tv.t_a_b)
        assert rot <= ROT_TOL_DEG and dirn <= DIR_TOL_DEG


@pytest.mark.parametrize("seed", range(3))
def test_mu_decides_the_constant_plane_step(seed):
    """Algorithm 2 lines 21-23 need more than mu matches in both pairs: the configured mu."""
    f_cur, f_key1, f_key2, true_ratio = twelve_point_triplet(np.random.default_rng(seed))
    assert match_features(f_cur, f_key1).count == 12 and match_features(f_cur, f_key2).count == 12
    out = estimate_with_constant_plane(f_cur, f_key1, f_key2, K)  # the paper's mu = 8
    assert out is not None
    assert out[0].distance / out[1].distance == pytest.approx(true_ratio, rel=0.15)
    assert constant_plane_poses(f_cur, f_key1, f_key2, K, mu=11) is not None
    assert constant_plane_poses(f_cur, f_key1, f_key2, K, mu=12) is None  # 12 is not more than 12
    assert estimate_with_constant_plane(f_cur, f_key1, f_key2, K, mu=15) is None
    assert relative_pose(f_cur, f_key1, K, mu=8) is not None
    assert relative_pose(f_cur, f_key1, K, mu=15) is None
    with pytest.raises(VmrtError, match="mu must be"):
        relative_pose(f_cur, f_key1, K, mu=-1)
