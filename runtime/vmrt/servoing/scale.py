"""Metric scale of the translation: t_a_b is known only over the plane distance d_a.

The decomposition gives ``t_a_b / d_a`` (docs/vision.md), and ``d_a`` is the distance of
a virtual plane through three reference points that change from frame to frame, so a
raw ``t_a_b / d_a`` jumps with the reference choice. Triangulating the inlier matches
with the same ``(R_a_b, t_a_b / d_a)`` gives their depths in the same unit ``d_a``; the
ratio of t to the median depth is therefore independent of the reference (both scale
with d_a), and an assumed scene depth Z_s turns it into metres:

    t [m] = Z_s * (t_a_b / d_a) / median_i(Z*_i / d_a)

with ``Z*_i`` the depth of match i in the KEY camera C* (a key image's true depths do
not change while the robot servos to it, so the factor is constant over a subtask). A
wrong Z_s only rescales the gain (the error stays proportional to the true one). Points
with too little parallax (near the epipole, or when t is tiny at convergence) carry no
depth; if fewer than ``min_depths`` remain, the median depth of the plane along the
inlier rays, ``1 / (n_a . m_a)`` (t-independent), is used instead (``source == "plane"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmrt.errors import VmrtError
from vmrt.vision import RelativePose

SCENE_DEPTH = 3.0  # Z_s, m: assumed median depth of the scene seen from a key image
MIN_PARALLAX = 1e-3  # rad: a match with less parallax carries no depth (~0.5 px at 544 px)
MIN_DEPTHS = 8  # fewer triangulated depths than this: use the plane's depths


def normalized(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) homogeneous normalized image points m = K^-1 (u, v, 1) of (N, 2) pixels."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    Kinv = np.linalg.inv(np.asarray(K, dtype=float))
    return np.c_[pts, np.ones(len(pts))] @ Kinv.T


@dataclass(frozen=True)
class Depths:
    """Depths of the inlier matches, in units of d_a (the decomposition's unit).

    z_a, z_b: (N,) depth in the current camera C and in the key camera C*; nan where the
    match has too little parallax or triangulates behind a camera (valid False).
    """

    z_a: np.ndarray
    z_b: np.ndarray
    valid: np.ndarray


def triangulate(pose: RelativePose, K: np.ndarray, min_parallax: float = MIN_PARALLAX) -> Depths:
    """Depths of ``pose.matches`` from ``X_a = R_a_b X_b + t_a_b`` (midpoint-free, 1 unknown).

    With ``X_b = z_b m_b`` and ``m_a x X_a = 0``: ``z_b (m_a x R m_b) = -(m_a x t)``, solved in
    least squares: ``z_b = -(c . e) / |c|^2``, c = m_a x R m_b, e = m_a x t; ``z_a = (z_b R m_b + t)_z``.
    """
    m_a = normalized(pose.matches.pts_a, K)
    m_b = normalized(pose.matches.pts_b, K)
    R, t = pose.R_a_b, pose.t_a_b
    rm_b = m_b @ R.T
    c = np.cross(m_a, rm_b)
    e = np.cross(m_a, t)
    cc = np.einsum("ij,ij->i", c, c)
    sin_par = np.sqrt(cc) / (np.linalg.norm(m_a, axis=1) * np.linalg.norm(rm_b, axis=1))
    ok = sin_par >= min_parallax
    z_b = np.full(len(m_a), np.nan)
    z_b[ok] = -np.einsum("ij,ij->i", c[ok], e[ok]) / cc[ok]
    z_a = z_b * rm_b[:, 2] + t[2]
    valid = ok & (z_b > 0) & (z_a > 0) & np.isfinite(z_b)
    z_a = np.where(valid, z_a, np.nan)
    z_b = np.where(valid, z_b, np.nan)
    return Depths(z_a, z_b, valid)


def plane_depths(pose: RelativePose, K: np.ndarray) -> np.ndarray:
    """(N,) depth in C of the plane along each current inlier ray, units of d_a: Z/d_a = 1/(n_a . m_a).

    nan where the ray does not meet the plane in front of C (n_a . m_a <= 0).
    """
    m_a = normalized(pose.matches.pts_a, K)
    s = m_a @ pose.decomposition.n_a
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 1e-9, 1.0 / s, np.nan)


@dataclass(frozen=True)
class MetricScale:
    """Metres per unit of d_a for one frame.

    scale: multiply ``t_a_b`` (or a depth in units of d_a) by it to get metres.
    median_depth: the median key-camera depth used, units of d_a.
    n_depths: how many matches were triangulated.
    source: "triangulated" or "plane" (fallback, see the module doc).
    """

    scale: float
    median_depth: float
    n_depths: int
    source: str


def metric_scale(
    pose: RelativePose,
    K: np.ndarray,
    scene_depth: float = SCENE_DEPTH,
    *,
    min_parallax: float = MIN_PARALLAX,
    min_depths: int = MIN_DEPTHS,
    depths: Depths | None = None,
) -> MetricScale | None:
    """The factor Z_s / median(Z*_i / d_a) of the module doc; None if no depth is measurable."""
    if not scene_depth > 0:
        raise VmrtError(f"servoing scale: scene_depth must be > 0 m, got {scene_depth}")
    d = depths if depths is not None else triangulate(pose, K, min_parallax)
    n = int(d.valid.sum())
    if n >= min_depths:
        rho, source = float(np.median(d.z_b[d.valid])), "triangulated"
    else:
        zp = plane_depths(pose, K)
        zp = zp[np.isfinite(zp)]
        if len(zp) == 0:
            return None
        rho, source = float(np.median(zp)), "plane"
    if not (np.isfinite(rho) and rho > 0):
        return None
    return MetricScale(scene_depth / rho, rho, n, source)
