"""The homography estimators: ``estimate_homography`` (planar or virtual plane) and its result.

``planar``: the robust planar fit of :mod:`vmrt.vision.planar`; exact for planar scenes. A
planar homography has two physically valid decompositions; ``decompose_homography`` picks
with ``normal_prior`` or ``previous``. Walking straight at a fronto-parallel wall (t
parallel to n) makes the two nearly coincide: that case is ill-conditioned for any planar
decomposition.

``virtual_plane``: the epipolar fit (:mod:`vmrt.vision.epipolar`), then the homography of
the virtual plane through three reference points (:mod:`vmrt.vision.virtual_plane`,
Malis, Chaumette and Boudet 2000). It needs more than 8 correspondences. Given references
are left out of the epipolar fit ("the remaining ones"); chosen ones are picked after it
(3 of M points: no refit). When one homography explains at least 90 % of the epipolar
inliers at their noise level (a planar scene, or no measurable parallax), the epipolar
geometry is degenerate and the planar estimate is returned instead (``method ==
"planar"``; its inliers include the epipolar inliers off the plane with a moderate
parallax, which tell its two decompositions apart). Frame conventions:
:mod:`vmrt.vision.pose`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vmrt.errors import VmrtError
from vmrt.vision.camera import check_K, check_points, focal
from vmrt.vision.epipolar import EpipolarFit, GroundMotionPrior, fit_epipolar, sampson
from vmrt.vision.planar import PLANAR_THRESHOLD_PX, estimate_planar, refine_planar, transfer_error
from vmrt.vision.virtual_plane import virtual_plane_from_fit

METHODS = ("planar", "virtual_plane")
VIRTUAL_PLANE_MIN_POINTS = 9  # more than 8 correspondences: 3 references + 6 for E
PLANAR_MIN_THRESHOLD_PX = 0.75  # the planarity test's threshold never goes below this
PLANARITY = 0.9  # share of epipolar inliers one homography must explain: planar scene
OFF_PLANE_PARALLAX_PX = 30.0  # largest parallax of an off-plane point kept by the fallback


@dataclass(frozen=True)
class HomographyEstimate:
    """A pixel homography ``p_a ~ H_a_b p_b`` and how it was obtained.

    inliers: (M,) bool over the input correspondences (epipolar inliers for virtual_plane).
    reference_idx: for virtual_plane, the 3 input correspondences that define the plane.
    """

    H_a_b: np.ndarray
    inliers: np.ndarray
    method: str
    reference_idx: tuple[int, int, int] | None


def estimate_homography(
    pts_a,
    pts_b,
    K,
    method: str = "virtual_plane",
    reference_idx: tuple[int, int, int] | None = None,
    rng: np.random.Generator | int | None = None,
    motion_prior: GroundMotionPrior | None = None,
) -> HomographyEstimate | None:
    """Robust homography ``p_a ~ H_a_b p_b`` from pixel correspondences (module docstring).

    pts_a, pts_b: (M, 2) pixels in the current image a and the key image b; K: 3x3 intrinsics.
    method: "planar" (M >= 4) or "virtual_plane" (M > 8). reference_idx (virtual_plane only):
    the 3 correspondences defining the virtual plane (None: chosen among the inliers).
    rng: seeds OpenCV's random sampler (determinism). motion_prior (virtual_plane only): a
    GroundMotionPrior for the epipolar fit. Without an epipolar geometry (no translation)
    virtual_plane returns the planar estimate. Returns None when there are too few
    correspondences or the estimation degenerates; never raises for degenerate geometry.
    """
    if method not in METHODS:
        raise VmrtError(f"unknown homography method {method!r} (valid: {', '.join(METHODS)})")
    K = check_K(K)
    pa, pb = check_points(pts_a, pts_b)
    if rng is not None:
        seed = int(rng.integers(0, 2**31 - 1)) if isinstance(rng, np.random.Generator) else int(rng)
        cv2.setRNGSeed(seed)
    if method == "planar":
        if reference_idx is not None:
            raise VmrtError("estimate_homography: reference_idx is for method='virtual_plane'")
        return _planar_estimate(pa, pb)
    if len(pa) < VIRTUAL_PLANE_MIN_POINTS:
        return None
    use = np.ones(len(pa), bool)
    refs = None
    if reference_idx is not None:
        refs = _check_refs(reference_idx, len(pa))
        use[list(refs)] = False
    fit = fit_epipolar(pa, pb, K, use, motion_prior)
    if fit is None:
        # no epipolar geometry (e.g. no translation at all): the planar estimate still
        # gives R and t ~ 0
        return _planar_estimate(pa, pb)
    planar = _planar_scene(pa, pb, fit, K)
    if planar is not None:
        # keep the epipolar inliers off the plane with a moderate parallax too: they tell the
        # two decompositions apart (a wrong match passing the epipolar test is rarely that close)
        H, inl = planar
        near = fit.inliers & (transfer_error(H, pa, pb) < OFF_PLANE_PARALLAX_PX)
        return _valid(HomographyEstimate(H, inl | near, "planar", None))
    return virtual_plane_estimate(pa, pb, K, fit, refs)


def virtual_plane_estimate(
    pa, pb, K, fit: EpipolarFit, refs: tuple[int, int, int] | None
) -> HomographyEstimate | None:
    """The virtual-plane estimate of a fitted epipolar geometry (references ``refs``, or
    chosen when None); None if it is not decomposable."""
    out = virtual_plane_from_fit(pa, pb, K, fit, refs)
    if out is None:
        return None
    H, inliers, refs = out
    return _valid(HomographyEstimate(H, inliers, "virtual_plane", refs))


def _planar_estimate(pa, pb) -> HomographyEstimate | None:
    fit = estimate_planar(pa, pb)
    return None if fit is None else _valid(HomographyEstimate(fit[0], fit[1], "planar", None))


def _valid(est: HomographyEstimate) -> HomographyEstimate | None:
    """est if its homography is finite and invertible (decomposable), else None."""
    H = est.H_a_b
    if not np.all(np.isfinite(H)):
        return None
    s = np.linalg.svd(H, compute_uv=False)
    if s[2] < 1e-9 * s[0]:
        return None
    return est


def _check_refs(reference_idx, m: int) -> tuple[int, int, int]:
    refs = tuple(int(i) for i in reference_idx)
    if len(refs) != 3 or len(set(refs)) != 3 or min(refs) < 0 or max(refs) >= m:
        raise VmrtError(
            f"estimate_homography: reference_idx must be 3 distinct indices in [0, {m}), "
            f"got {reference_idx!r}"
        )
    return refs  # type: ignore[return-value]


def _median(x: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array (partition, no reduction machinery)."""
    n = len(x)
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    part = np.partition(x, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def _planar_scene(pa, pb, fit: EpipolarFit, K) -> tuple[np.ndarray, np.ndarray] | None:
    """(H_a_b, inliers) of the planar fit if one homography explains the epipolar inliers (a
    planar scene, or a rotation without measurable parallax), where the epipolar geometry is
    degenerate.

    "Explains" is judged at the noise level of the matches, estimated from the epipolar
    residuals: sharp (sub-pixel) corners reveal a parallax of one pixel.
    """
    idx = np.flatnonzero(fit.inliers)
    res = np.abs(sampson(fit.E, fit.m_a[idx], fit.m_b[idx])) * focal(K)
    sigma = 1.4826 * _median(res)
    thr = float(np.clip(4.0 * sigma, PLANAR_MIN_THRESHOLD_PX, PLANAR_THRESHOLD_PX))
    H = fit.H_dominant
    if H is None:
        return None
    ok = transfer_error(H, pa[idx], pb[idx]) < thr
    if ok.sum() < PLANARITY * idx.size:
        return None
    return refine_planar(H, pa, pb, transfer_error(H, pa, pb) < PLANAR_THRESHOLD_PX)
