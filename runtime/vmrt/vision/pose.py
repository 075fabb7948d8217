"""The relative pose of the current image against key images: match, homography, decomposition.

``relative_pose`` (Algorithm 2 lines 2-5 for one key image, and the servo loop's measure) and
``constant_plane_poses`` / ``estimate_with_constant_plane`` (Algorithm 2 lines 21-23: two
key images against one virtual plane). ``mu`` is the paper's threshold: a pose needs more
than ``mu`` matches (Sec. IV, mu = 8 by default; ``LocalizerParams.mu`` passes the
configured one).

Frame conventions (the one place they are stated; docs/vision.md repeats them)
-----------------------------------------------------------------------------
* Image/camera **a** is the current image, camera C. Image/camera **b** is a key image,
  camera C*. Camera optical frames: z forward along the viewing direction, x right, y down.
* ``H_a_b`` is the pixel homography with ``p_a ~ H_a_b p_b`` (p homogeneous pixels).
* ``R_a_b`` takes vectors expressed in C* into C, ``t_a_b`` is the position of C*'s centre in
  C's frame: a point X satisfies ``X_a = R_a_b X_b + t_a_b`` (``vmrt.transforms`` naming).
* The plane pi is ``n_a . X_a = d_a`` with ``n_a`` its unit normal in C pointing away from the
  camera (so ``n_a . m > 0`` for the ray m of any point of pi that C sees) and ``d_a > 0`` the
  distance from pi to C. The Euclidean homography, written from C to C* (eq. 2 with the roles
  of the cameras named), is ``H_b_a = R_b_a + t_b_a n_a^T / d_a``; the decomposition returns
  ``t_a_b / d_a = -R_a_b t_b_a / d_a``. Dividing by the CURRENT camera's distance d_a is what
  makes translations estimated against two key images comparable when they share the plane
  (constant virtual plane, Algorithm 2 lines 22-23): ``||t_a_b1|| / ||t_a_b2||`` is then the
  ratio of the true distances from C to the two key cameras.
* ``t_a_b[2] > 0`` (t_z > 0, ``t_pm = +1`` in Sec. IV) means the key image's camera is AHEAD
  of the current camera along its viewing direction: the robot must move forward.
* ``theta_u`` is the axis-angle vector of ``R_a_b``: C* is C rotated by theta about u
  (u in C). ``theta_u[1]`` is the rotation about the camera y axis (down), the robot's
  vertical: ``theta_u[1] > 0`` means the key camera looks to the right of the current one
  (clockwise seen from above).

Layers below (each its own module): :mod:`vmrt.vision.planar` (robust homography),
:mod:`vmrt.vision.epipolar` (essential matrix, refinement, ground-motion prior),
:mod:`vmrt.vision.virtual_plane` (Malis et al. 2000), :mod:`vmrt.vision.homography`
(``estimate_homography``), :mod:`vmrt.vision.decomposition` (``decompose_homography``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmrt.errors import VmrtError
from vmrt.vision.camera import check_K
from vmrt.vision.decomposition import Decomposition, decompose_homography
from vmrt.vision.epipolar import EpipolarFit, GroundMotionPrior, depths_in_a, fit_epipolar, refine_pose
from vmrt.vision.features import Features
from vmrt.vision.homography import HomographyEstimate, estimate_homography, virtual_plane_estimate
from vmrt.vision.matching import Matches, candidate_matches
from vmrt.vision.virtual_plane import largest_triangle, reference_candidates

MU = 8  # the paper's mu (Sec. IV): a pose needs more than mu matches; the default of ``mu``
DEPTH_CHECK_MIN = 8  # shared references this many or more: drop those with inconsistent depths


@dataclass(frozen=True)
class RelativePose:
    """Matches + homography + decomposition of the current image a against a key image b.

    matches: the inlier correspondences used (n_matches of them); ``homography.inliers`` and
    ``homography.reference_idx`` index these matches.
    """

    matches: Matches
    homography: HomographyEstimate
    decomposition: Decomposition

    @property
    def n_matches(self) -> int:
        return self.matches.count

    @property
    def R_a_b(self) -> np.ndarray:
        return self.decomposition.R_a_b

    @property
    def t_a_b(self) -> np.ndarray:
        return self.decomposition.t_a_b

    @property
    def theta_u(self) -> np.ndarray:
        return self.decomposition.theta_u

    @property
    def key_image_ahead(self) -> bool:
        return self.decomposition.key_image_ahead


def _check_mu(mu: int, where: str) -> int:
    if isinstance(mu, bool) or not isinstance(mu, (int, np.integer)) or mu < 0:
        raise VmrtError(f"{where}: mu must be a non-negative integer (matches needed: more than mu), got {mu!r}")
    return int(mu)


def _pose_of_inliers(
    m: Matches, est: HomographyEstimate, K, previous=None, motion_prior=None
) -> RelativePose:
    """Decompose, and re-index the estimate over the inlier matches kept in the pose."""
    inl = m.subset(est.inliers)
    refs = None
    if est.reference_idx is not None:
        pos = np.cumsum(est.inliers) - 1
        refs = tuple(int(pos[r]) for r in est.reference_idx)
    est = HomographyEstimate(est.H_a_b, np.ones(inl.count, bool), est.method, refs)
    dec = decompose_homography(
        est.H_a_b,
        K,
        pts_a=inl.pts_a,
        pts_b=inl.pts_b,
        previous=previous,
        motion_prior=motion_prior,
    )
    return RelativePose(inl, est, dec)


def relative_pose(
    fa: Features,
    fb: Features,
    K,
    *,
    method: str = "virtual_plane",
    reference: tuple[int, int, int] | None = None,
    ratio: float = 0.8,
    previous: Decomposition | None = None,
    motion_prior: GroundMotionPrior | None = None,
    mu: int = MU,
) -> RelativePose | None:
    """Match current features fa with key features fb, estimate and decompose (Alg. 2 l. 2-5).

    The matches are ratio-tested and cross-checked, then made geometric by the estimator
    itself (its inliers, no separate RANSAC pass). reference: 3 indices into ``fa.keypoints``
    (current-image features) that define the virtual plane; None if any of them is not
    matched. Returns None if there are ``mu`` matches or fewer, before or after the
    estimator's inlier test (the virtual plane also needs more than 8 whatever mu).
    """
    K = check_K(K)
    mu = _check_mu(mu, "relative_pose")
    m = candidate_matches(fa, fb, ratio=ratio, cross_check=True)
    if m.count <= mu:
        return None
    refs = None
    if reference is not None:
        if method != "virtual_plane":
            raise VmrtError("relative_pose: reference is for method='virtual_plane'")
        pos = {int(i): k for k, i in enumerate(m.idx_a)}
        if any(int(r) not in pos for r in reference):
            return None
        refs = tuple(pos[int(r)] for r in reference)
    est = estimate_homography(
        m.pts_a,
        m.pts_b,
        K,
        method=method,
        reference_idx=refs,
        motion_prior=motion_prior if method == "virtual_plane" else None,
    )
    if est is None or est.inliers.sum() <= mu:
        return None
    return _pose_of_inliers(m, est, K, previous, motion_prior)


def constant_plane_poses(
    fa: Features,
    fb1: Features,
    fb2: Features,
    K,
    *,
    ratio: float = 0.8,
    motion_prior: GroundMotionPrior | None = None,
    matches: tuple[Matches, Matches] | None = None,
    mu: int = MU,
) -> tuple[RelativePose, RelativePose] | None:
    """Algorithm 2 lines 21-23: poses of key images b1 and b2 w.r.t. a with one virtual plane.

    The epipolar geometry of each pair is fitted first; the 3 references are current-image
    features that are inliers in BOTH pairs (largest triangle in image a), so both
    homographies belong to the same 3D plane and both t are divided by the same d_a.
    None if either pair has ``mu`` or fewer matches or epipolar inliers, or fewer than 3
    shared inliers. ``matches``: the pairs' ``match_features(fa, fb1)`` and
    ``match_features(fa, fb2)`` when already computed (verified matches: the epipolar fits
    run on clean data, no new matching).
    """
    K = check_K(K)
    mu = _check_mu(mu, "constant_plane_poses")
    pairs = []
    given = (None, None) if matches is None else tuple(matches)
    if len(given) != 2:
        raise VmrtError("constant_plane_poses: matches must be a pair (with fb1, with fb2)")
    for fb, m in zip((fb1, fb2), given, strict=True):
        if m is None:
            m = candidate_matches(fa, fb, ratio=ratio, cross_check=True)
        if m.count <= mu:
            return None
        fit = fit_epipolar(m.pts_a, m.pts_b, K, np.ones(m.count, bool), motion_prior)
        if fit is None or fit.inliers.sum() <= mu:
            return None
        pairs.append((m, fit))
    (m1, f1), (m2, f2) = pairs
    ok1 = np.zeros(m1.count, bool)
    ok1[reference_candidates(m1.pts_a, m1.pts_b, K, f1, f1.inliers)] = True
    ok2 = np.zeros(m2.count, bool)
    ok2[reference_candidates(m2.pts_a, m2.pts_b, K, f2, f2.inliers)] = True
    pos2 = {int(i): k for k, i in enumerate(m2.idx_a) if ok2[k]}
    common = [k for k, i in enumerate(m1.idx_a) if ok1[k] and int(i) in pos2]
    if len(common) >= DEPTH_CHECK_MIN:
        # a point matched correctly in both pairs has the same depth in C from both pairs, up
        # to the pairs' scale ratio: drop those whose depth ratio is off the median
        k2 = [pos2[int(m1.idx_a[k])] for k in common]
        z1 = depths_in_a(m1.pts_a[common], m1.pts_b[common], K, f1)
        z2 = depths_in_a(m2.pts_a[k2], m2.pts_b[k2], K, f2)
        lr = np.log(np.maximum(z1, 1e-12) / np.maximum(z2, 1e-12))
        good = np.abs(lr - np.median(lr)) < 0.1
        if good.sum() >= 3:
            common = [k for k, g in zip(common, good, strict=True) if g]
    if len(common) < 3:
        return None
    tri = largest_triangle(m1.pts_a, np.asarray(common, np.int64))
    if tri is None:
        return None
    refs1 = tri
    refs2 = tuple(pos2[int(m1.idx_a[k])] for k in tri)
    out = []
    for m, fit, refs in ((m1, f1, refs1), (m2, f2, refs2)):
        use = fit.inliers.copy()
        use[list(refs)] = False
        R, t, _ = refine_pose(fit.R_a_b, fit.t_a_b, fit.m_a[use], fit.m_b[use], 2, motion_prior)
        refit = EpipolarFit(R, t, fit.inliers, fit.m_a, fit.m_b)
        est = virtual_plane_estimate(m.pts_a, m.pts_b, K, refit, refs)
        if est is None:
            return None
        out.append(_pose_of_inliers(m, est, K, motion_prior=motion_prior))
    return out[0], out[1]


def estimate_with_constant_plane(
    fa: Features,
    fb1: Features,
    fb2: Features,
    K,
    *,
    ratio: float = 0.8,
    motion_prior: GroundMotionPrior | None = None,
    matches: tuple[Matches, Matches] | None = None,
    mu: int = MU,
) -> tuple[Decomposition, Decomposition] | None:
    """Decompositions of b1 and b2 w.r.t. a sharing one virtual plane (see constant_plane_poses).

    ``decomposition.distance`` (= ||t_a_b||, in units of the shared d_a) then orders the two
    key images by their distance to the current camera (Algorithm 2 line 24).
    """
    poses = constant_plane_poses(
        fa, fb1, fb2, K, ratio=ratio, motion_prior=motion_prior, matches=matches, mu=mu
    )
    if poses is None:
        return None
    return poses[0].decomposition, poses[1].decomposition
