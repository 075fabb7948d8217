"""Synthetic two-view scenes with ground truth, for tests and benchmarks.

Camera a (current, C) sits at the origin looking along +z (optical frame: x right, y down).
Camera b (key, C*) is placed by ``R_a_b, t_a_b`` (``X_a = R_a_b X_b + t_a_b``, t_a_b the
position of b's centre in a), the conventions of :mod:`vmrt.vision.pose`. Rotations:
``vmrt.transforms`` (``rot_y``, ``rot_xyz``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmrt.transforms import angle_between, rot_y

NAO_K = np.array(
    [[544.0, 0.0, 320.0], [0.0, 544.0, 240.0], [0.0, 0.0, 1.0]]
)  # 640 x 480 top camera
IMAGE_SIZE = (640, 480)


def project(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of (N, 3) points in a camera frame."""
    p = X @ K.T
    return p[:, :2] / p[:, 2:3]


def points_in_view(
    rng: np.random.Generator,
    n: int,
    K: np.ndarray,
    depth_range: tuple[float, float],
    size: tuple[int, int] = IMAGE_SIZE,
) -> np.ndarray:
    """(n, 3) points in camera a's frame, uniform over the image, depths uniform in range."""
    u = rng.uniform(0, size[0], n)
    v = rng.uniform(0, size[1], n)
    z = rng.uniform(*depth_range, n)
    rays = np.c_[u, v, np.ones(n)] @ np.linalg.inv(K).T
    return rays * z[:, None]


def points_at_pixels(pixels: np.ndarray, depths: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(n, 3) points in camera a's frame seen at the (n, 2) ``pixels``, at the given depths (z)."""
    px = np.asarray(pixels, dtype=np.float64)
    rays = np.c_[px, np.ones(len(px))] @ np.linalg.inv(K).T
    return rays * np.asarray(depths, dtype=np.float64)[:, None]


def plane_points_in_view(
    rng: np.random.Generator,
    n: int,
    K: np.ndarray,
    n_a: np.ndarray,
    d_a: float,
    size: tuple[int, int] = IMAGE_SIZE,
) -> np.ndarray:
    """(n, 3) points of the plane ``n_a . X = d_a`` seen through uniform image points of a."""
    u = rng.uniform(0, size[0], 4 * n)
    v = rng.uniform(0, size[1], 4 * n)
    rays = np.c_[u, v, np.ones(4 * n)] @ np.linalg.inv(K).T
    s = rays @ n_a
    ok = s > 1e-3
    X = rays[ok] * (d_a / s[ok])[:, None]
    return X[:n]


@dataclass(frozen=True)
class TwoViews:
    """Noisy correspondences with ground truth. outlier: (M,) bool, True for random matches."""

    pts_a: np.ndarray
    pts_b: np.ndarray
    outlier: np.ndarray
    X_a: np.ndarray
    R_a_b: np.ndarray
    t_a_b: np.ndarray


def two_views(
    rng: np.random.Generator,
    X_a: np.ndarray,
    R_a_b: np.ndarray,
    t_a_b: np.ndarray,
    K: np.ndarray = NAO_K,
    noise_px: float = 0.5,
    outlier_ratio: float = 0.3,
    size: tuple[int, int] = IMAGE_SIZE,
) -> TwoViews:
    """Project points visible in both cameras, add Gaussian noise, replace a share by outliers."""
    X_b = (X_a - t_a_b) @ R_a_b  # X_b = R_a_b^T (X_a - t_a_b)
    ok = (X_a[:, 2] > 0.1) & (X_b[:, 2] > 0.1)
    pa, pb = project(X_a[ok], K), project(X_b[ok], K)
    inside = np.all((pa >= 0) & (pa < size) & (pb >= 0) & (pb < size), axis=1)
    pa, pb, X = pa[inside], pb[inside], X_a[ok][inside]
    pa = pa + rng.normal(0, noise_px, pa.shape)
    pb = pb + rng.normal(0, noise_px, pb.shape)
    m = len(pa)
    outlier = np.zeros(m, bool)
    outlier[rng.choice(m, int(round(outlier_ratio * m)), replace=False)] = True
    pb[outlier] = rng.uniform((0, 0), size, (int(outlier.sum()), 2))
    return TwoViews(pa, pb, outlier, X, R_a_b, t_a_b)


def pose_errors_deg(
    R_est: np.ndarray, t_est: np.ndarray, R_true: np.ndarray, t_true: np.ndarray
) -> tuple[float, float]:
    """(rotation error, translation direction error) in degrees."""
    rot = float(np.degrees(angle_between(R_est, R_true)))
    cd = np.clip(t_est @ t_true / (np.linalg.norm(t_est) * np.linalg.norm(t_true)), -1.0, 1.0)
    return rot, float(np.degrees(np.arccos(cd)))


def point_descriptors(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 32) random binary descriptors, one per 3D point (its identity in every view)."""
    return rng.integers(0, 256, (n, 32), dtype=np.uint8)


def features_of_view(
    rng: np.random.Generator,
    X_world: np.ndarray,
    descriptors: np.ndarray,
    R_cam_world: np.ndarray,
    c_world: np.ndarray,
    K: np.ndarray = NAO_K,
    noise_px: float = 0.5,
    outlier_ratio: float = 0.0,
    size: tuple[int, int] = IMAGE_SIZE,
):
    """Features (method "gftt_orb") of the points a camera sees; descriptors name the points.

    The camera has orientation ``R_cam_world`` and centre ``c_world``: X_cam = R (X - c).
    A share ``outlier_ratio`` of the visible points are moved to random pixels, so their
    (perfect) descriptor matches are geometric outliers.
    """
    from vmrt.vision.features import Features

    X = (X_world - c_world) @ R_cam_world.T
    front = X[:, 2] > 0.1
    p = np.full((len(X), 2), -1.0)
    p[front] = project(X[front], K)
    vis = front & np.all((p >= 0) & (p < size), axis=1)
    p = p[vis] + rng.normal(0, noise_px, (int(vis.sum()), 2))
    if outlier_ratio > 0 and len(p):
        bad = rng.random(len(p)) < outlier_ratio
        p[bad] = rng.uniform((0, 0), size, (int(bad.sum()), 2))
    return Features(p.astype(np.float32), descriptors[vis].copy(), "gftt_orb", size)


def twelve_point_triplet(rng: np.random.Generator, s: float = 0.45, K: np.ndarray = NAO_K):
    """(f_cur, f_key1, f_key2, true distance ratio) of 12 points (3-6 m from the current
    camera, away from the epipoles) seen by three cameras on a line, every pair sharing the
    12 matches: key 1 at the origin, key 2 1 m ahead, the current camera ``s`` m ahead (the
    ratio is its distance to key 1 over its distance to key 2). The smallest constant-plane
    case (Algorithm 2 lines 21-23): it passes the paper's mu = 8 and fails mu >= 12."""
    u, v = np.meshgrid([60.0, 180.0, 420.0, 500.0], [70.0, 240.0, 410.0])
    R_cur, c_cur = rot_y(-0.05), np.array([0.05, 0.01, s])
    X = points_at_pixels(np.c_[u.ravel(), v.ravel()], rng.uniform(3.0, 6.0, 12), K) @ R_cur + c_cur
    desc = point_descriptors(rng, 12)
    R_key2, c_key2 = rot_y(0.03), np.array([0.02, 0.0, 1.0])
    f_key1 = features_of_view(rng, X, desc, np.eye(3), np.zeros(3), K, noise_px=0.3)
    f_key2 = features_of_view(rng, X, desc, R_key2, c_key2, K, noise_px=0.3)
    f_cur = features_of_view(rng, X, desc, R_cur, c_cur, K, noise_px=0.3)
    ratio = float(np.linalg.norm(c_cur) / np.linalg.norm(c_key2 - c_cur))
    return f_cur, f_key1, f_key2, ratio


def textured_image(rng: np.random.Generator, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """A (h, w) uint8 image with corners at many scales (blurred noise + random rectangles)."""
    import cv2

    w, h = size
    img = np.zeros((h, w), np.float32)
    for scale, amp in ((4, 60.0), (16, 50.0), (64, 40.0)):
        small = rng.normal(0, 1, (h // scale + 2, w // scale + 2)).astype(np.float32)
        img += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(150):
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        dx, dy = rng.integers(6, 60, 2)
        img[y0 : y0 + dy, x0 : x0 + dx] += rng.uniform(-90, 90)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    return np.clip(img + 128.0, 0, 255).astype(np.uint8)


def warp(image: np.ndarray, H_b_a: np.ndarray) -> np.ndarray:
    """The image seen through ``p_b ~ H_b_a p_a`` (pixels of the result are b's)."""
    import cv2

    h, w = image.shape[:2]
    return cv2.warpPerspective(
        image, H_b_a, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
