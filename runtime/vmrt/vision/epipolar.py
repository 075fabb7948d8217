"""The epipolar fit: essential matrix, Sampson error, Gauss-Newton pose refinement, depths.

``fit_epipolar`` estimates (R_a_b, direction of t_a_b) from pixel correspondences: a robust
essential matrix from pixels and K (OpenCV USAC), the motion with most points in front of
both cameras, then Gauss-Newton refinement of (R, t) on the Sampson error of the inliers,
started also from the two motions of the dominant homography when a plane holds 70 % of the
matches (there RANSAC may pick a wrong near-equivalent motion; the best fit wins).
``GroundMotionPrior`` optionally adds a soft flat-ground motion prior. E = [t]x R with
``m_a^T E m_b = 0`` for the normalized rays m of a correspondence. Frame conventions:
:mod:`vmrt.vision.pose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vmrt.transforms import angle_between, exp_so3, log_so3, skew
from vmrt.vision.camera import det3, focal, normalized
from vmrt.vision.matching import pair_well_spread
from vmrt.vision.planar import dominant_homography, homography_motions

EPIPOLAR_THRESHOLD_PX = 1.0  # max Sampson distance of an epipolar inlier, pixels
SIGMA_FLOOR = 0.02 / 544.0  # smallest noise level assumed for the prior weighting
ESSENTIAL_MIN_POINTS = 5  # the five-point minimum of an essential matrix

_GENERATORS = np.array([skew(e) for e in np.eye(3)])  # so(3) basis
_FD_EPS = 1e-7  # forward-difference step of refine_pose
_FD_ROTATIONS = np.eye(3) + _FD_EPS * _GENERATORS  # the three rotation increments
_W_ESSENTIAL = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class EpipolarFit:
    """A fitted epipolar geometry over M correspondences.

    R_a_b, t_a_b: the motion, t_a_b a unit vector. inliers: (M,) bool. m_a, m_b: (M, 3)
    normalized rays of all the correspondences. H_dominant: the homography of the dominant
    plane of the inliers, if one holds DOMINANT_SHARE of them.
    """

    R_a_b: np.ndarray
    t_a_b: np.ndarray
    inliers: np.ndarray
    m_a: np.ndarray
    m_b: np.ndarray
    H_dominant: np.ndarray | None = None

    @property
    def E(self) -> np.ndarray:
        return skew(self.t_a_b) @ self.R_a_b


def sampson(E: np.ndarray, m_a: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """Signed Sampson residuals of m_a^T E m_b = 0 (normalized units)."""
    Eb = m_b @ E.T  # rows E m_b
    Ea = m_a @ E  # rows E^T m_a
    num = np.einsum("ij,ij->i", m_a, Eb)
    den = Eb[:, 0] ** 2 + Eb[:, 1] ** 2 + Ea[:, 0] ** 2 + Ea[:, 1] ** 2
    return num / np.sqrt(np.maximum(den, 1e-300))


def sampson_batch(Es: np.ndarray, m_a: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """Signed Sampson residuals (K, N) of K essential matrices (K, 3, 3) at once.

    One (N, 3) x (3, 3K) product per image instead of K batched ones (~35 % faster)."""
    n, k = len(m_a), len(Es)
    Eb = (m_b @ Es.transpose(2, 0, 1).reshape(3, 3 * k)).reshape(n, k, 3)  # E_k m_b
    Ea = (m_a @ Es.transpose(1, 0, 2).reshape(3, 3 * k)).reshape(n, k, 3)  # E_k^T m_a
    num = np.einsum("nki,ni->kn", Eb, m_a)
    den = (Eb[..., 0] ** 2 + Eb[..., 1] ** 2 + Ea[..., 0] ** 2 + Ea[..., 1] ** 2).T
    return num / np.sqrt(np.maximum(den, 1e-300))


def triangulate_depths(R_b_a, t_b_a, m_a, m_b):
    """Depths (z_a, z_b) of rays m_a, m_b (z = 1) with X_b = R_b_a X_a + t_b_a (least squares)."""
    u = m_a @ R_b_a.T
    w = m_b
    uu = np.einsum("ij,ij->i", u, u)
    ww = np.einsum("ij,ij->i", w, w)
    uw = np.einsum("ij,ij->i", u, w)
    ut = u @ t_b_a
    wt = w @ t_b_a
    det = uu * ww - uw**2
    det = np.where(np.abs(det) < 1e-15, 1e-15, det)
    # z_a u - z_b w = -t
    z_a = (-ut * ww + uw * wt) / det
    z_b = (uu * wt - uw * ut) / det
    return z_a, z_b


def depths_in_a(pa, pb, K, fit: EpipolarFit) -> np.ndarray:
    """Depths along C's optical axis of the correspondences (scale: |t_a_b| = 1)."""
    m_a, m_b = normalized(pa, K), normalized(pb, K)
    z_a, _ = triangulate_depths(fit.R_a_b.T, -fit.R_a_b.T @ fit.t_a_b, m_a, m_b)
    return z_a


@dataclass(frozen=True)
class GroundMotionPrior:
    """Soft prior for a camera carried over flat ground: it turns about the vertical and
    translates horizontally (a walking robot with a fixed head).

    up: the vertical in the camera optical frame (either sign; default: camera y, a camera
    looking horizontally). sigma_t: expected vertical component of the unit translation
    direction; sigma_rot (rad): expected tilt of the rotation axis, i.e. pitch and roll.
    Weighted against the epipolar residuals at their noise level, it decides only where the
    images cannot (nearly planar scenes, small parallax), which is where two-view geometry
    otherwise returns a near-equivalent but wrong motion.
    """

    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    sigma_t: float = 0.05
    sigma_rot: float = 0.02

    def residuals(self, R_a_b: np.ndarray, t_a_b: np.ndarray) -> np.ndarray:
        """(4,) prior residuals in units of their sigma (zero for ground motion)."""
        v = np.asarray(self.up, float)
        v = v / np.linalg.norm(v)
        w = log_so3(R_a_b)
        w_tilt = w - (w @ v) * v
        return np.r_[(t_a_b @ v) / (np.linalg.norm(t_a_b) * self.sigma_t), w_tilt / self.sigma_rot]

    def project(self, R_a_b: np.ndarray, t_a_b: np.ndarray):
        """The nearest ground motion: rotation about ``up`` only, horizontal translation."""
        v = np.asarray(self.up, float)
        v = v / np.linalg.norm(v)
        w = log_so3(R_a_b)
        t = t_a_b - (t_a_b @ v) * v
        n = np.linalg.norm(t)
        return exp_so3((w @ v) * v), (t / n if n > 1e-9 else t_a_b)


def refine_pose(R, t, m_a, m_b, iterations: int = 4, prior: GroundMotionPrior | None = None):
    """Gauss-Newton on the Sampson residuals of E = [t]x R over (rotation, direction of t).

    Five parameters: a rotation increment (left-multiplied) and a step of t in the tangent
    plane of the unit sphere. The Jacobian is a forward difference, all five columns in one
    vectorized evaluation. Huber-like weights damp the few borderline inliers. With a
    ``prior``, its residuals join the data's, the data weighted by their noise level.
    Returns (R, t, cost): cost is the weighted sum of squares at the start of the last step.
    """
    t = np.asarray(t, dtype=np.float64)
    t = t / math.sqrt(float(t @ t))
    eps = _FD_EPS
    cost = np.inf
    Es = np.empty((6, 3, 3))
    for _ in range(iterations):
        # tangent basis of the unit sphere at t: u1 = t x e_x (or t x e_y), u2 = t x u1
        t0, t1, t2 = float(t[0]), float(t[1]), float(t[2])
        n1 = math.hypot(t1, t2)
        if n1 < 0.1:
            n1 = math.hypot(t2, t0)
            u1 = (-t2 / n1, 0.0, t0 / n1)
        else:
            u1 = (0.0, t2 / n1, -t1 / n1)
        u2 = (t1 * u1[2] - t2 * u1[1], t2 * u1[0] - t0 * u1[2], t0 * u1[1] - t1 * u1[0])
        Tx = np.array([[0.0, -t2, t1], [t2, 0.0, -t0], [-t1, t0, 0.0]])
        TxR = Tx @ R
        Es[0] = TxR
        Es[1:4] = TxR + eps * (Tx @ _GENERATORS @ R)  # [t]x (I + eps G_k) R
        U = np.array(
            [
                [[0.0, -u1[2], u1[1]], [u1[2], 0.0, -u1[0]], [-u1[1], u1[0], 0.0]],
                [[0.0, -u2[2], u2[1]], [u2[2], 0.0, -u2[0]], [-u2[1], u2[0], 0.0]],
            ]
        )
        Es[4:] = TxR + eps * (U @ R)  # [t + eps u]x R
        r = sampson_batch(Es, m_a, m_b)
        r0 = r[0]
        J = ((r[1:] - r0) * (1.0 / eps)).T
        a0 = np.abs(r0)
        s = 1.2533 * float(a0.sum()) / max(len(a0), 1) + 1e-12  # ~ sigma for Gaussian residuals
        w = np.minimum(1.0, 2.0 * s / np.maximum(a0, 1e-300))  # Huber-like weights
        JW = J * w[:, None]
        A = JW.T @ J
        g = JW.T @ r0
        cost = float(w @ (r0 * r0))
        if prior is not None:
            sig = max(s, SIGMA_FLOOR)
            A, g, cost = A / sig**2, g / sig**2, cost / sig**2
            Rs = [R, *(_FD_ROTATIONS @ R), R, R]
            ts = [t, t, t, t, t + eps * np.asarray(u1), t + eps * np.asarray(u2)]
            p = np.array([prior.residuals(Rs[k], ts[k]) for k in range(6)])
            Jp = ((p[1:] - p[0]) / eps).T
            A = A + Jp.T @ Jp
            g = g + Jp.T @ p[0]
            cost += float(p[0] @ p[0])
        A.flat[::6] += 1e-12  # the diagonal
        try:
            step = -np.linalg.solve(A, g)
        except np.linalg.LinAlgError:
            break
        s0, s1, s2, s3, s4 = step.tolist()
        R = exp_so3((s0, s1, s2)) @ R
        t = np.array(
            [
                t0 + s3 * u1[0] + s4 * u2[0],
                t1 + s3 * u1[1] + s4 * u2[1],
                t2 + s3 * u1[2] + s4 * u2[2],
            ]
        )
        t = t / math.sqrt(float(t @ t))
        if math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3 + s4 * s4) < 1e-9:
            break
    return R, t, cost


def pose_from_essential(E, m_a, m_b):
    """(R_a_b, unit t_a_b) of E = [t]x R with most points in front of both cameras."""
    U, _, Vt = np.linalg.svd(E)
    if det3(U) < 0:
        U = -U
    if det3(Vt) < 0:
        Vt = -Vt
    W = _W_ESSENTIAL
    best, best_n = None, -1
    t = U[:, 2]
    # X_a = R X_b + t: depths of b then a (triangulate_depths(R, t, m_b, m_a) with the
    # terms that do not depend on R computed once); -t flips the sign of both
    ww = np.einsum("ij,ij->i", m_a, m_a)
    wt = m_a @ t
    for R in (U @ W @ Vt, U @ W.T @ Vt):
        u = m_b @ R.T
        uu = np.einsum("ij,ij->i", u, u)
        uw = np.einsum("ij,ij->i", u, m_a)
        ut = u @ t
        det = uu * ww - uw**2
        det = np.where(np.abs(det) < 1e-15, 1e-15, det)
        z_b = (-ut * ww + uw * wt) / det
        z_a = (uu * wt - uw * ut) / det
        n_pos = int(np.count_nonzero((z_a > 0) & (z_b > 0)))
        n_neg = int(np.count_nonzero((z_a < 0) & (z_b < 0)))
        for n, tt in ((n_pos, t), (n_neg, -t)):
            if n > best_n:
                best, best_n = (R, tt.copy()), n
    return best


def fit_epipolar(
    pts_a: np.ndarray,
    pts_b: np.ndarray,
    K: np.ndarray,
    use: np.ndarray,
    prior: GroundMotionPrior | None = None,
) -> EpipolarFit | None:
    """Robust (R_a_b, t_a_b) from the correspondences selected by the bool mask ``use``
    (module docstring); None if they are too few or degenerate."""
    idx = np.flatnonzero(use)
    if idx.size <= ESSENTIAL_MIN_POINTS:
        return None
    pa, pb = pts_a[idx], pts_b[idx]
    if not pair_well_spread(pa, pb, ESSENTIAL_MIN_POINTS + 1):
        return None  # too few distinct points, or all on one line: no epipolar geometry
    f = focal(K)
    thr = EPIPOLAR_THRESHOLD_PX
    try:
        E, mask = cv2.findEssentialMat(pb, pa, K, cv2.USAC_DEFAULT, 0.999, thr)
    except cv2.error:  # degenerate correspondences (OpenCV finds no model)
        return None
    if E is None or mask is None or E.shape[0] < 3:
        return None
    E = E[:3]
    m_a, m_b = normalized(pts_a, K), normalized(pts_b, K)
    inl = np.zeros(len(pts_a), bool)
    inl[idx] = mask.ravel().astype(bool)
    if inl.sum() < ESSENTIAL_MIN_POINTS:
        return None
    sub = np.flatnonzero(inl)[:: max(1, int(inl.sum()) // 60)]  # cheirality: ~60 points do
    R, t = pose_from_essential(E, m_a[sub], m_b[sub])
    ma, mb = m_a[inl], m_b[inl]
    # Multi-start: in a nearly degenerate scene (one dominant plane, little parallax) RANSAC
    # may land near the wrong one of two near-equivalent motions. The motions of the
    # dominant homography's decompositions (and, with a prior, the nearest ground motion)
    # are refined too; the lowest robust cost on one common noise scale wins.
    keep = mask.ravel() > 0
    H_dom = dominant_homography(pa[keep], pb[keep])
    starts = [(R, t)]
    for R_h, t_h in homography_motions(H_dom, K):
        # a start near one already there would refine to the same motion
        if all(angle_between(R_h, R0) > 0.01 or t_h @ t0 < 0.995 for R0, t0 in starts):
            starts.append((R_h, t_h))
    if prior is not None:
        starts.append(prior.project(R, t))
    r0 = sampson(skew(t) @ R, ma, mb)
    sigma = max(1.2533 * float(np.abs(r0).sum()) / len(r0), SIGMA_FLOOR)
    best = None
    for R0, t0 in starts:
        R1, t1, _ = refine_pose(R0, t0, ma, mb, 1, prior)
        r1 = sampson(skew(t1) @ R1, ma, mb) / sigma
        c = float(np.minimum(r1 * r1, 9.0).sum())
        if prior is not None:
            p1 = prior.residuals(R1, t1)
            c += float(p1 @ p1)
        if best is None or c < best[2] - 1e-9:
            best = (R1, t1, c)
    R, t = best[0], best[1]
    # re-classify with the refined model, then polish once more on the final inlier set
    E = skew(t) @ R
    res = np.abs(sampson(E, m_a, m_b)) * f
    inl = use & (res < 2.0 * thr)
    if inl.sum() < ESSENTIAL_MIN_POINTS:
        return None
    R, t, _ = refine_pose(R, t, m_a[inl], m_b[inl], 1, prior)
    return EpipolarFit(R, t, inl, m_a, m_b, H_dom)
