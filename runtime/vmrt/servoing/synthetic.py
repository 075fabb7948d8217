"""Exact measurements for tests of servoing laws and followers (no matching, no estimation).

``exact_pose`` builds the RelativePose a perfect estimator would return for 3D points and
a key camera pose, in vmrt.vision's conventions (docs/vision.md): the matches are the
projections, the plane is the virtual plane through three reference points, and the
decomposition is the true (R_a_b, t_a_b / d_a, n_a).
"""

from __future__ import annotations

import numpy as np

from vmrt.errors import VmrtError
from vmrt.transforms import log_so3
from vmrt.vision import Decomposition, HomographyEstimate, Matches, RelativePose


def _project(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = X @ K.T
    return p[:, :2] / p[:, 2:3]


def exact_pose(
    X_a: np.ndarray,
    T_a_b: np.ndarray,
    K: np.ndarray,
    *,
    reference: tuple[int, int, int] = (0, 1, 2),
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
    size: tuple[int, int] | None = (640, 480),
) -> tuple[RelativePose, float]:
    """(pose, d_a): the RelativePose of camera C (points ``X_a``, (N, 3) in C) against a key camera at ``T_a_b``.

    Points behind either camera (or outside an image of ``size``, if given) are dropped
    before ``reference`` (indices into the kept points) picks the plane's three points; the
    matches' ``idx_a`` / ``idx_b`` are the rows of ``X_a`` kept.
    ``noise_px`` adds Gaussian pixel noise to both images (needs ``rng``). d_a (m) is the
    plane's distance, the metres per unit of the decomposition's translation.
    """
    X_a = np.asarray(X_a, dtype=float).reshape(-1, 3)
    K = np.asarray(K, dtype=float)
    R, t = np.asarray(T_a_b, dtype=float)[:3, :3], np.asarray(T_a_b, dtype=float)[:3, 3]
    X_b = (X_a - t) @ R  # X_b = R_a_b^T (X_a - t_a_b)
    idx = np.flatnonzero((X_a[:, 2] > 0.05) & (X_b[:, 2] > 0.05))
    pa, pb = _project(X_a[idx], K), _project(X_b[idx], K)
    if size is not None:
        inside = np.all((pa >= 0) & (pa < size) & (pb >= 0) & (pb < size), axis=1)
        pa, pb, idx = pa[inside], pb[inside], idx[inside]
    X_kept = X_a[idx]
    if len(pa) < 3 or max(reference) >= len(pa):
        raise VmrtError(f"exact_pose: only {len(pa)} points are seen by both cameras")
    if noise_px > 0:
        if rng is None:
            raise VmrtError("exact_pose: noise_px needs rng")
        pa = pa + rng.normal(0, noise_px, pa.shape)
        pb = pb + rng.normal(0, noise_px, pb.shape)
    P = X_kept[list(reference)]
    n = np.cross(P[1] - P[0], P[2] - P[0])
    if np.linalg.norm(n) < 1e-12:
        raise VmrtError("exact_pose: the three reference points are collinear")
    n /= np.linalg.norm(n)
    d = float(n @ P[0])
    if d < 0:
        n, d = -n, -d  # the normal points away from C: n_a . X = d_a > 0
    R_b_a, t_b_a = R.T, -R.T @ t
    H_b_a = K @ (R_b_a + np.outer(t_b_a, n) / d) @ np.linalg.inv(K)  # eq. (2), pixels
    theta_u = log_so3(R)
    idx = idx.astype(np.int64)
    matches = Matches(idx, idx.copy(), pa, pb)  # idx: rows of X_a
    est = HomographyEstimate(np.linalg.inv(H_b_a), np.ones(len(pa), bool), "virtual_plane", tuple(reference))
    return RelativePose(matches, est, Decomposition(R.copy(), t / d, n, theta_u)), d
