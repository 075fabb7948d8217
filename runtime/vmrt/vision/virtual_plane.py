"""The virtual-plane homography of Malis, Chaumette and Boudet (2000) (ViSP's HLM).

Given an epipolar geometry (:mod:`vmrt.vision.epipolar`), the homography of the virtual
plane through three reference points is fixed (Hartley-Zisserman result 13.6, in normalized
coordinates): ``H_a_b ~ [e_a]x E + e_a v^T`` with v solving
``v . m_b_i = -(a_i . b_i)/|b_i|^2``, ``a_i = m_a_i x ([e_a]x E m_b_i)``,
``b_i = m_a_i x e_a``, after the three points are moved onto their epipolar lines (Sampson
correction). References, when not given: epipolar inliers with a small residual, away from
both epipoles (where a wrong match passes any epipolar test), at a plausible triangulated
depth, and the largest triangle on their convex hull in image a. Because the homography is
consistent with E by construction, R and the direction of t are those of the epipolar
geometry whatever the plane; the plane fixes n and the scale d_a. Frame conventions:
:mod:`vmrt.vision.pose`.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from vmrt.transforms import skew
from vmrt.vision.camera import focal, inv_K
from vmrt.vision.epipolar import EPIPOLAR_THRESHOLD_PX, EpipolarFit, sampson, triangulate_depths
from vmrt.vision.planar import normalize_euclidean

EPIPOLE_EXCLUSION = 0.15  # no reference within this share of (cx + cy) of an epipole


def _percentiles_10_90(z: np.ndarray) -> tuple[float, float]:
    """``np.percentile(z, [10, 90])`` (linear interpolation) without its overhead."""
    zs = np.sort(z)
    out = []
    for q in (0.1, 0.9):
        pos = q * (len(zs) - 1)
        i = math.floor(pos)
        j = min(i + 1, len(zs) - 1)
        frac = pos - i
        a, b = float(zs[i]), float(zs[j])
        out.append(a + (b - a) * frac if frac < 0.5 else b - (b - a) * (1.0 - frac))
    return out[0], out[1]


def reference_candidates(pa, pb, K, fit: EpipolarFit, mask: np.ndarray) -> np.ndarray:
    """Indices of correspondences fit to define a virtual plane: epipolar inliers with a small
    residual, away from the epipoles (near an epipole any wrong match passes the epipolar
    test, so a reference there could be an undetected outlier)."""
    m_a, m_b = fit.m_a, fit.m_b
    res = np.abs(sampson(fit.E, m_a, m_b)) * focal(K)
    ok = mask & (res < EPIPOLAR_THRESHOLD_PX)
    radius = EPIPOLE_EXCLUSION * (K[0, 2] + K[1, 2])
    for e, p in ((K @ fit.t_a_b, pa), (K @ (-fit.R_a_b.T @ fit.t_a_b), pb)):
        if abs(e[2]) > 1e-9:
            ok &= np.hypot(*(p - e[:2] / e[2]).T) > radius
    # in front of both cameras, at a depth like the other inliers' (an undetected outlier
    # lying along its epipolar line usually triangulates far off)
    z_a, z_b = triangulate_depths(fit.R_a_b.T, -fit.R_a_b.T @ fit.t_a_b, m_a, m_b)
    ok &= (z_a > 0) & (z_b > 0)
    if ok.sum() >= 8:
        lo, hi = _percentiles_10_90(z_a[ok])
        ok &= (z_a > lo / 1.5) & (z_a < hi * 1.5)
    idx = np.flatnonzero(ok)
    return idx if idx.size >= 3 else np.flatnonzero(mask)


@functools.lru_cache(maxsize=64)
def _triples(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All index triples i < j < k < n, as three arrays (cached: hulls are small)."""
    ii, jj, kk = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    sel = (ii < jj) & (jj < kk)
    return ii[sel], jj[sel], kk[sel]


def largest_triangle(pts: np.ndarray, candidates: np.ndarray) -> tuple[int, int, int] | None:
    """Indices (into pts) of the largest-area triangle with vertices among ``candidates``."""
    if candidates.size < 3:
        return None
    sub = pts[candidates].astype(np.float32)
    hull = cv2.convexHull(sub, returnPoints=False).ravel()
    if hull.size < 3:
        return None
    h = candidates[hull]
    P = pts[h]
    ii, jj, kk = _triples(len(h))
    area = 0.5 * np.abs(
        (P[jj, 0] - P[ii, 0]) * (P[kk, 1] - P[ii, 1])
        - (P[kk, 0] - P[ii, 0]) * (P[jj, 1] - P[ii, 1])
    )
    best = int(np.argmax(area))
    if area[best] < 1.0:  # (near) collinear: no plane
        return None
    return int(h[ii[best]]), int(h[jj[best]]), int(h[kk[best]])


def plane_homography(fit: EpipolarFit, m_a_ref: np.ndarray, m_b_ref: np.ndarray) -> np.ndarray | None:
    """Normalized Euclidean H_a_b of the plane through 3 reference rays (HZ result 13.6)."""
    E = fit.E
    e_a = fit.t_a_b  # epipole in a: E^T e_a = 0
    # move the references onto their epipolar lines (Sampson's first-order correction of
    # the optimal triangulation, HZ 12.4, applied twice: exact to far below a pixel);
    # three points: scalar arithmetic
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = E.tolist()
    ma, mb = m_a_ref.tolist(), m_b_ref.tolist()
    for pa_, pb_ in zip(ma, mb, strict=True):
        for _ in range(2):
            xa, ya, za = pa_
            xb, yb, zb = pb_
            eb0 = e00 * xb + e01 * yb + e02 * zb  # E m_b
            eb1 = e10 * xb + e11 * yb + e12 * zb
            eb2 = e20 * xb + e21 * yb + e22 * zb
            ea0 = e00 * xa + e10 * ya + e20 * za  # E^T m_a
            ea1 = e01 * xa + e11 * ya + e21 * za
            num = xa * eb0 + ya * eb1 + za * eb2
            den = eb0 * eb0 + eb1 * eb1 + ea0 * ea0 + ea1 * ea1
            k = num / max(den, 1e-300)
            pa_[0], pa_[1] = xa - k * ea0, ya - k * ea1
            pb_[0], pb_[1] = xb - k * eb0, yb - k * eb1
    A = skew(e_a) @ E
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A.tolist()
    ex, ey, ez = e_a.tolist()
    beta = []
    for (xa, ya, za), (xb, yb, zb) in zip(ma, mb, strict=True):
        q0 = a00 * xb + a01 * yb + a02 * zb  # A m_b
        q1 = a10 * xb + a11 * yb + a12 * zb
        q2 = a20 * xb + a21 * yb + a22 * zb
        # a = m_a x (A m_b), b = m_a x e_a
        c0, c1, c2 = ya * q2 - za * q1, za * q0 - xa * q2, xa * q1 - ya * q0
        b0, b1, b2 = ya * ez - za * ey, za * ex - xa * ez, xa * ey - ya * ex
        bb = b0 * b0 + b1 * b1 + b2 * b2
        if bb < 1e-18:
            return None  # a reference point on the epipole
        beta.append(-(c0 * b0 + c1 * b1 + c2 * b2) / bb)
    ma, mb = np.array(ma), np.array(mb)
    try:
        v = np.linalg.solve(mb, np.array(beta))
    except np.linalg.LinAlgError:
        return None
    H = A + np.outer(e_a, v)
    return normalize_euclidean(H, ma, mb)


def virtual_plane_from_fit(
    pa, pb, K, fit: EpipolarFit, refs: tuple[int, int, int] | None
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]] | None:
    """(pixel H_a_b, inliers, refs) of the virtual plane through the references ``refs``
    (3 indices of the correspondences; None: chosen among the fit's inliers), or None."""
    if refs is None:
        # chosen after the fit: their weight in it (3 of M) is negligible, no refit
        refs = largest_triangle(pa, reference_candidates(pa, pb, K, fit, fit.inliers))
        if refs is None:
            return None
    r = list(refs)
    He = plane_homography(fit, fit.m_a[r], fit.m_b[r])
    if He is None:
        return None
    H = K @ He @ inv_K(K)
    inliers = fit.inliers.copy()
    inliers[r] = True
    return (H / H[2, 2] if abs(H[2, 2]) > 1e-12 else H), inliers, tuple(refs)
