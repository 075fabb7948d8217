"""The decomposition of a homography into the relative pose: ``Decomposition``,
``decompose_homography``.

``cv2.decomposeHomographyMat`` on the normalized Euclidean ``H_b_a`` gives up to four
solutions of ``H_b_a = R_b_a + t_b_a n_a^T / d_a``; one is kept: the plane in front of C
and the points in front of both cameras; of the two usually left, the one whose epipolar
geometry fits the correspondences clearly better (non-planar scenes), otherwise the one
closest to ``previous``, to ``normal_prior``, preferred by ``motion_prior``, else the plane
facing C. Frame conventions: :mod:`vmrt.vision.pose`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from vmrt.errors import VmrtError
from vmrt.transforms import angle_between, log_so3, rotation_angle, skew
from vmrt.vision.camera import check_K, check_points, det3, focal, inv_K, normalized
from vmrt.vision.epipolar import GroundMotionPrior, sampson_batch, triangulate_depths
from vmrt.vision.planar import normalize_euclidean

EPIPOLAR_SEPARATION = 0.7  # RMS ratio that tells the true decomposition from its twin
DECOMPOSITION_POINTS = 120  # correspondences used to choose among the solutions
D_REFERENCE = "d_a: distance from the plane to the current camera C (image a)"
_Z_RAY = np.array([[0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Decomposition:
    """One physically valid solution of ``H_b_a = R_b_a + t_b_a n_a^T / d_a`` (vmrt.vision.pose).

    R_a_b: rotation taking vectors in C* (b) into C (a).
    t_a_b: (3,) position of C*'s centre in C's frame divided by d_a (unitless).
    n_a: (3,) unit plane normal in C, pointing away from C.
    theta_u: (3,) axis-angle of R_a_b (radians); theta_u[1] = rotation about camera y.
    d_reference: which distance t is divided by.
    """

    R_a_b: np.ndarray
    t_a_b: np.ndarray
    n_a: np.ndarray
    theta_u: np.ndarray
    d_reference: str = D_REFERENCE

    @property
    def key_image_ahead(self) -> bool:
        """t_z > 0: the key image's camera is ahead of C (Sec. IV, t_pm = +1)."""
        return bool(self.t_a_b[2] > 0)

    @property
    def t_direction(self) -> int:
        """Sec. IV t_pm: +1 if the key image is ahead, -1 if behind."""
        return 1 if self.t_a_b[2] > 0 else -1

    @property
    def distance(self) -> float:
        """``||t_a_b||``: the distance to the key camera in units of d_a (Sec. IV)."""
        return float(np.linalg.norm(self.t_a_b))


@dataclass
class _Candidate:
    R_b_a: np.ndarray
    t_b_a: np.ndarray  # divided by d_a
    n_a: np.ndarray
    front: float  # share of rays of a that meet the plane in front of C
    cheir: float  # share of triangulated points in front of both cameras
    rms: float = np.inf  # epipolar RMS error, pixels
    cheir_neg: float = 0.0  # share of points behind both cameras (= cheir of the twin)


def _close_lists(a: list, b: list, tol: float = 1e-9) -> bool:
    """True if two flat lists of floats differ by less than tol everywhere (no numpy)."""
    return max(abs(x - y) for x, y in zip(a, b, strict=True)) < tol


@functools.lru_cache(maxsize=512)
def _even_subset(n: int) -> np.ndarray:
    """DECOMPOSITION_POINTS indices spread evenly over range(n) (cached per n)."""
    keep = np.linspace(0, n - 1, DECOMPOSITION_POINTS).astype(np.int64)
    keep.flags.writeable = False
    return keep


def decompose_homography(
    H_a_b,
    K,
    *,
    pts_a=None,
    pts_b=None,
    normal_prior=None,
    previous: Decomposition | None = None,
    motion_prior: GroundMotionPrior | None = None,
) -> Decomposition:
    """The physically valid (R, t/d, n) of a pixel homography ``p_a ~ H_a_b p_b``.

    Of the (up to) four solutions, keeps those that best put the plane in front of C
    (``n_a . m_a > 0`` for the rays of pts_a; without points, for the principal ray) and the
    triangulated points in front of both cameras. Of the two usually left: with
    correspondences whose epipolar geometry separates them (non-planar scenes, virtual
    plane) the one with the clearly smaller RMS Sampson error; otherwise
    the one closest to ``previous`` (rotation and normal), else the one whose normal is closest
    to ``normal_prior``, else the one ``motion_prior`` (GroundMotionPrior) likes best, else
    the normal closest to (0, 0, 1) (a plane facing C). Conventions: vmrt.vision.pose.
    """
    K = check_K(K)
    H = np.asarray(H_a_b, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)):
        raise VmrtError(f"decompose_homography: H_a_b must be a finite 3x3 matrix, got {H.shape}")
    He = inv_K(K) @ H @ K
    if abs(det3(He)) < 1e-12:
        raise VmrtError("decompose_homography: H_a_b is singular")
    m_a = m_b = None
    if pts_a is not None and pts_b is not None:
        pa, pb = check_points(pts_a, pts_b)
        if len(pa) > DECOMPOSITION_POINTS:  # an even subset tells the solutions apart as well
            keep = _even_subset(len(pa))
            pa, pb = pa[keep], pb[keep]
        if len(pa):
            m_a, m_b = normalized(pa, K), normalized(pb, K)
    H_b_a = normalize_euclidean(np.linalg.inv(He), m_b, m_a)
    if H_b_a is None:
        raise VmrtError("decompose_homography: degenerate homography")
    try:
        _, Rs, ts, ns = cv2.decomposeHomographyMat(H_b_a, np.eye(3))
    except cv2.error:
        raise VmrtError("decompose_homography: OpenCV could not decompose H_a_b") from None
    cands: list[_Candidate] = []
    flat_R: list[list] = []  # each candidate's R_b_a and -t_b_a as lists, for the twin tests
    flat_negt: list[list] = []
    rays = m_a if m_a is not None else _Z_RAY
    n_rays = len(rays)
    with_points = m_a is not None and len(m_a) >= 5
    for R_b_a, t_b_a, n_a in zip(Rs, ts, ns, strict=True):
        n_a = n_a.ravel()
        nn = math.sqrt(float(n_a @ n_a))
        n_a = n_a / nn if nn > 1e-12 else _Z_RAY[0].copy()  # no translation: any n
        t_b_a = t_b_a.ravel()
        R_list, t_list = R_b_a.ravel().tolist(), t_b_a.tolist()
        front = np.count_nonzero(rays @ n_a > 0) / n_rays  # rays of a meet the plane in front
        cheir = front  # without points: visibility only
        if with_points:
            # cheirality: triangulated points in front of both cameras; the twin (R, -t, -n)
            # of a solution already seen has the depths of opposite sign
            twin = next(
                (
                    c
                    for c, R_c, negt_c in zip(cands, flat_R, flat_negt, strict=True)
                    if _close_lists(R_c, R_list) and _close_lists(negt_c, t_list)
                ),
                None,
            )
            if twin is not None:
                cheir = twin.cheir_neg
                neg = twin.cheir
            else:
                z_a, z_b = triangulate_depths(R_b_a, t_b_a, m_a, m_b)
                cheir = np.count_nonzero((z_a > 0) & (z_b > 0)) / n_rays
                neg = np.count_nonzero((z_a < 0) & (z_b < 0)) / n_rays
        else:
            neg = 1.0 - front
        cands.append(_Candidate(R_b_a, t_b_a, n_a, front, cheir, cheir_neg=neg))
        flat_R.append(R_list)
        flat_negt.append([-x for x in t_list])
    choice = None
    if len(cands) > 2 and m_a is not None and len(m_a) >= 8:
        # off-plane points (non-planar scene, virtual plane): the epipolar geometry of only
        # one rotation family fits them; RMS Sampson error (pixels) per candidate
        f = focal(K)
        todo, Es, alias = [], [], {}
        for i, c in enumerate(cands):
            tn = math.sqrt(float(c.t_b_a @ c.t_b_a))
            if tn < 1e-9:
                c.rms = np.inf
                continue
            j = next((j for j in range(i) if _close_lists(flat_R[j], flat_R[i])), None)
            if j is not None and (np.isfinite(cands[j].rms) or j in todo):
                alias[i] = j  # E = [t]x R and [-t]x R fit the points equally
                continue
            todo.append(i)
            Es.append(skew(c.t_b_a / tn) @ c.R_b_a)
        if Es:
            r = sampson_batch(np.array(Es), m_b, m_a) * f
            for i, rms in zip(todo, np.sqrt(np.mean(r * r, axis=1)), strict=True):
                cands[i].rms = float(rms)
        for i, j in alias.items():
            cands[i].rms = cands[j].rms
        order = sorted(cands, key=lambda c: c.rms)
        best = order[0]
        other = next((c for c in order if angle_between(c.R_b_a, best.R_b_a) > 1e-6), None)
        if (
            other is not None
            and np.isfinite(best.rms)
            and best.rms < EPIPOLAR_SEPARATION * other.rms
        ):
            same = [c for c in cands if angle_between(c.R_b_a, best.R_b_a) <= 1e-6]
            choice = max(same, key=lambda c: c.cheir + 0.5 * c.front)
    if choice is None:
        best_score = max(c.front + c.cheir for c in cands)
        cands = [c for c in cands if c.front + c.cheir >= best_score - 0.25]
    if choice is None and len(cands) > 1:
        if previous is not None:
            cost = [
                rotation_angle(c.R_b_a @ previous.R_a_b)
                + np.arccos(np.clip(c.n_a @ previous.n_a, -1, 1))
                for c in cands
            ]
        elif normal_prior is None and motion_prior is not None:
            cost = [
                float(np.sum(motion_prior.residuals(c.R_b_a.T, -c.R_b_a.T @ c.t_b_a) ** 2))
                for c in cands
            ]
        else:
            prior = _Z_RAY[0] if normal_prior is None else np.asarray(normal_prior, float)
            if prior.shape != (3,) or np.linalg.norm(prior) < 1e-12:
                raise VmrtError(
                    f"decompose_homography: normal_prior must be a non-zero 3-vector, got {prior!r}"
                )
            prior = prior / np.linalg.norm(prior)
            cost = [-(c.n_a @ prior) for c in cands]
        choice = cands[int(np.argmin(cost))]
    if choice is None:
        choice = cands[0]
    R_a_b = choice.R_b_a.T
    t_a_b = -R_a_b @ choice.t_b_a
    return Decomposition(R_a_b, t_a_b, choice.n_a.copy(), log_so3(R_a_b), D_REFERENCE)
