"""The planar fit: a robust pixel homography ``p_a ~ H_a_b p_b`` and its refinement.

Robust homography by OpenCV USAC MAGSAC++, then least squares + Levenberg-Marquardt on the
inliers, re-classified until stable: exact for planar scenes. Also the dominant plane of a
set of epipolar inliers (the planarity test and the starting points of the epipolar fit),
the Euclidean normalization of a calibrated homography and the motions of its
decompositions. Frame conventions: :mod:`vmrt.vision.pose`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vmrt.vision.camera import det3, inv_K
from vmrt.vision.matching import pair_well_spread

PLANAR_THRESHOLD_PX = 2.0  # max transfer error of a homography inlier, pixels
DOMINANT_SHARE = 0.7  # a plane holding this share of the matches may fool the epipolar fit


def transfer_error(H: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """|p_a - H p_b| in pixels (inf where H sends p_b to infinity)."""
    proj = pb @ H[:2, :2].T + H[:2, 2]
    w = pb @ H[2, :2] + H[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.hypot(proj[:, 0] / w - pa[:, 0], proj[:, 1] / w - pa[:, 1])
    return np.nan_to_num(err, nan=np.inf)


def refine_planar(H, pa, pb, inl) -> tuple[np.ndarray, np.ndarray]:
    """(H_a_b, inliers): least squares + Levenberg-Marquardt on the inliers, re-classifying
    until stable."""
    for _ in range(3):
        if not pair_well_spread(pa[inl], pb[inl], 4):
            break
        try:
            H2, _m = cv2.findHomography(pb[inl], pa[inl], 0)
        except cv2.error:
            break
        if H2 is None:
            break
        H = H2
        new = transfer_error(H, pa, pb) < PLANAR_THRESHOLD_PX
        if new.sum() < 4 or np.array_equal(new, inl):
            break
        inl = new
    return H, inl


def estimate_planar(pa: np.ndarray, pb: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(H_a_b, inliers) of the robust planar fit, None for degenerate correspondences."""
    if not pair_well_spread(pa, pb, 4):
        return None  # too few distinct points, or all on one line: no homography
    try:
        H, mask = cv2.findHomography(
            pb, pa, cv2.USAC_MAGSAC, PLANAR_THRESHOLD_PX, maxIters=2000, confidence=0.999
        )
    except cv2.error:  # degenerate correspondences
        return None
    if H is None or mask is None:
        return None
    inl = mask.ravel().astype(bool)
    if inl.sum() < 4:
        return None
    return refine_planar(H, pa, pb, inl)


def dominant_homography(pa: np.ndarray, pb: np.ndarray) -> np.ndarray | None:
    """The homography of the dominant plane among (already epipolar-consistent) matches,
    least-squares refined on its inliers; None if none explains DOMINANT_SHARE of them."""
    if not pair_well_spread(pa, pb, 8):
        return None
    try:
        H, mask = cv2.findHomography(
            pb, pa, cv2.USAC_FAST, PLANAR_THRESHOLD_PX, maxIters=60, confidence=0.99
        )
    except cv2.error:
        return None
    if H is None or mask is None or mask.sum() < DOMINANT_SHARE * len(pa):
        return None
    keep = mask.ravel() > 0
    H2 = None
    if pair_well_spread(pa[keep], pb[keep], 4):
        try:
            H2, _m = cv2.findHomography(pb[keep], pa[keep], 0)
        except cv2.error:  # last resort (guarded above)
            H2 = None
    return H if H2 is None else H2


def normalize_euclidean(H: np.ndarray, m_a=None, m_b=None) -> np.ndarray | None:
    """Scale a calibrated homography so its middle singular value is 1, with a positive sign.

    The sign makes ``m_a ~ +H m_b`` for the given rays (depth ratio positive), or, without
    rays, det(H) > 0 (both cameras on the same side of the plane).
    """
    s = np.linalg.svd(H, compute_uv=False).tolist()
    if not all(map(math.isfinite, s)) or s[1] < 1e-12:
        return None
    H = H / s[1]
    if m_a is not None and m_b is not None:
        if np.sum(np.einsum("ij,ij->i", m_a, m_b @ H.T)) < 0:
            H = -H
    elif det3(H) < 0:
        H = -H
    return H


def homography_motions(H: np.ndarray | None, K: np.ndarray) -> list:
    """(R_a_b, unit t_a_b) of the valid decompositions of a pixel homography H_a_b (none
    without one): starting points for the epipolar refinement."""
    if H is None:
        return []
    He = inv_K(K) @ H @ K
    H_b_a = normalize_euclidean(np.linalg.inv(He))
    if H_b_a is None:
        return []
    try:
        _, Rs, ts, ns = cv2.decomposeHomographyMat(H_b_a, np.eye(3))
    except cv2.error:
        return []
    out = []
    for R_b_a, t_b_a, n_a in zip(Rs, ts, ns, strict=True):
        t_b_a = t_b_a.ravel()
        if float(n_a[2, 0]) <= 0 or math.sqrt(float(t_b_a @ t_b_a)) < 1e-9:
            continue  # keep one of each (R, t) / (R, -t) pair: plane in front of C
        R_a_b = R_b_a.T
        t_a_b = -R_a_b @ t_b_a
        out.append((R_a_b, t_a_b / math.sqrt(float(t_a_b @ t_a_b))))
    return out
