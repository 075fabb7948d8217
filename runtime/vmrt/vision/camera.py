"""The pinhole camera of the two-view geometry: intrinsics K, pixels to rays, input checks.

Shared by the planar and epipolar fits, the virtual plane and the decomposition
(frame conventions: :mod:`vmrt.vision.pose`). Scalar arithmetic where numpy's per-call
overhead would dominate (3x3 determinants, the inverse of an upper-triangular K).
"""

from __future__ import annotations

import numpy as np

from vmrt.errors import VmrtError


def det3(M: np.ndarray) -> float:
    """Determinant of a 3x3 matrix (scalar arithmetic)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def check_K(K) -> np.ndarray:
    """K as a float64 array; VmrtError unless it is an invertible finite 3x3 matrix."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or abs(det3(K)) < 1e-12:
        raise VmrtError(
            f"camera intrinsics K must be an invertible finite 3x3 matrix, got {K.shape}"
        )
    return K


def check_points(pts_a, pts_b) -> tuple[np.ndarray, np.ndarray]:
    """Correspondences as two float64 (M, 2) arrays; VmrtError if shapes differ or not finite."""
    a = np.asarray(pts_a, dtype=np.float64)
    b = np.asarray(pts_b, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape != b.shape:
        raise VmrtError(
            f"homography: pts_a and pts_b must both be (M, 2), got {a.shape} and {b.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise VmrtError("homography: correspondences contain NaN or inf")
    return a, b


def inv_K(K: np.ndarray) -> np.ndarray:
    """Inverse of an upper-triangular intrinsics matrix (closed form, no LAPACK call)."""
    fx, s_, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    k22 = K[2, 2]
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0:
        return np.linalg.inv(K)
    return np.array(
        [
            [1 / fx, -s_ / (fx * fy), (s_ * cy - cx * fy) / (fx * fy * k22)],
            [0.0, 1 / fy, -cy / (fy * k22)],
            [0.0, 0.0, 1 / k22],
        ]
    )


def normalized(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(M, 3) rays K^-1 p (z = 1) of (M, 2) pixel points."""
    Kinv = inv_K(K)
    out = np.empty((len(pts), 3))
    out[:, :2] = pts @ Kinv[:2, :2].T + Kinv[:2, 2]
    out[:, 2] = 1.0
    return out


def focal(K: np.ndarray) -> float:
    """Mean focal length (pixels): converts normalized residuals to pixels."""
    return float(0.5 * (K[0, 0] + K[1, 1]))
