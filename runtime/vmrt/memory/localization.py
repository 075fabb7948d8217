"""Localization against the visual memory: localizeRobot, Algorithm 2 of the paper.

Two layers:

- :func:`select_key_image`: the decision logic of Algorithm 2 (lines 3 and 11-29) over
  precomputed pair results D[j] (matches, direction t_pm, distance ||t||, confidence), with
  the constant-plane distances, the path costs and the chain neighbours given as callables.
  Pure, testable on synthetic data.
- :class:`Localizer`: the whole algorithm on an image: check the camera, extract features,
  (optionally) shortlist key images by retrieval, match + homography + decomposition per key
  image (lines 1-10), then :func:`select_key_image`.

Conventions: a = current image / camera C, b = key image / camera C*; t_a_b is the
position of C*'s centre in C's frame divided by a plane distance (``vmrt.vision``), so
t_z > 0 means the key image was taken ahead of the robot (direction t_pm = +1, "forward").

Beyond the paper (all of it off with ``LocalizerParams(acceptance=False)``, which with
``mode="exhaustive", lazy=False`` is Algorithm 2 as written):

- ``coincident_distance``: a key image whose ||t|| is below it counts as forward whatever the
  sign of t_z (at the same pose the sign is noise);
- the acceptance test: a pair that passed mu is kept only if its confidence (a logistic model
  of the evidence of the comparison, :class:`AcceptanceModel`, fitted on the tuning worlds of
  ``tools/bench_localization_robustness.py``) reaches ``min_confidence``; nothing kept is "not
  localized";
- a forward key image joins the forward set only with at least ``forward_ratio`` times the
  matches of the best kept key image (a weak forward candidate does not beat a strong
  backward one);
- the chain walk: from the decided key image, at most ``walk_steps`` steps along its branch
  towards the robot while the constant virtual plane puts the neighbour closer (a backward
  neighbour only when it is closer by ``backward_factor``);
- the fallback (``fallback``, retrieval mode): when nothing in the shortlist is kept, the
  rest of the memory is compared before "not localized", a key image found that way needing
  ``fallback_confidence``;
- ahead of the closest (``ahead_of_closest``): when the key image decided (after the walk) is
  behind the camera, or (``ahead_when_passed``) in front of it but already passed along its own
  optical axis (:func:`has_passed`), and a chain successor of it is kept and ahead, that
  successor is the answer, again while it is passed too (a robot servos towards a key image
  ahead, never back to one behind it).

docs/memory.md says why each is there and what it is measured to do.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from vmrt.errors import VmrtError

from .costs import CostParams
from .graph import VisualMemory
from .planning import make_planner

RULES = (
    "single_candidate",          # one key image passed the mu test in the chosen set
    "same_branch_closest",       # lines 20-24: smaller ||t|| with a constant virtual plane
    "same_branch_most_matches",  # lines 20-24 fallback: constant plane not computable
    "different_branch_shortest_path",  # lines 25-28: shorter eq. (1) path to the target
    "different_branch_most_matches",   # lines 25-28 without a target / both unreachable
    "chain_closer",              # beyond the paper: a chain neighbour of the decided key image is closer
    "ahead_of_closest",          # beyond the paper: the kept forward chain successor of a key image behind
    "not_localized",             # no key image with more than mu matches (and, with acceptance, confident)
)


# -- the evidence of one comparison and the acceptance model ------------------------------
COVERAGE_GRID = (8, 6)  # cells across x down of the key image in which matches are counted


@dataclass(frozen=True)
class PairEvidence:
    """How much a comparison (current image against one key image) can be trusted.

    Attributes:
        n_candidates: ratio-tested, cross-checked matches before the epipolar check.
        n_key: features of the key image.
        coverage: share of the key image's ``COVERAGE_GRID`` cells holding a verified match.
        off_axis: rotation about axes other than the camera's vertical, |(theta_u_x, theta_u_z)|
            (rad): a robot on flat ground turns about the vertical only.
        t_vertical: |t_y| / ||t||: the key camera above or below the current one (0: level).
        log_cond: log of the condition number of the Euclidean homography K^-1 H K.
    """

    n_candidates: int
    n_key: int
    coverage: float
    off_axis: float
    t_vertical: float
    log_cond: float


@dataclass(frozen=True)
class AcceptanceModel:
    """confidence = 1 / (1 + exp(-(bias + sum_i weight_i x_i))) over the features of
    :meth:`features` (a logistic model; ``tools/bench_localization_robustness.py --calibrate``
    fits it on the tuning worlds and prints the literal to paste here)."""

    weights: tuple[tuple[str, float], ...]
    bias: float
    fitted_on: str = ""

    FEATURES = ("log_matches", "key_fraction", "inlier_ratio", "coverage", "off_axis", "t_vertical", "log_cond")

    @staticmethod
    def features(n_matches: int, ev: PairEvidence) -> dict[str, float]:
        return {
            "log_matches": math.log(max(n_matches, 1)),
            "key_fraction": n_matches / max(ev.n_key, 1),
            "inlier_ratio": n_matches / max(ev.n_candidates, n_matches, 1),
            "coverage": ev.coverage,
            "off_axis": ev.off_axis,
            "t_vertical": ev.t_vertical,
            "log_cond": ev.log_cond,
        }

    def confidence(self, n_matches: int, ev: PairEvidence) -> float:
        x = self.features(n_matches, ev)
        z = self.bias + sum(w * x[name] for name, w in self.weights)
        return 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0


#: the shipped acceptance model (``--calibrate`` of tools/bench_localization_robustness.py)
ACCEPTANCE = AcceptanceModel(
    weights=(("log_matches", 0.8352), ("key_fraction", 1.8693), ("inlier_ratio", 4.5668), ("coverage", 2.5227),
             ("off_axis", -0.9114), ("t_vertical", -3.0204), ("log_cond", -0.5973)),
    bias=-4.0157,
    fitted_on="tuning seeds 0-5, every 2 query, 2026-12-16",  # 10177 pairs, 6765 right
)


def pair_evidence(pts_b: np.ndarray, n_candidates: int, n_key: int, key_size: tuple[int, int],
                  H_a_b: np.ndarray, K: np.ndarray, theta_u: np.ndarray, t_a_b: np.ndarray) -> PairEvidence:
    """The evidence of a comparison from its verified matches (key-image pixels ``pts_b``),
    its homography and its decomposition."""
    nx, ny = COVERAGE_GRID
    w, h = max(int(key_size[0]), 1), max(int(key_size[1]), 1)
    cx = np.clip((pts_b[:, 0] * (nx / w)).astype(np.int64), 0, nx - 1)
    cy = np.clip((pts_b[:, 1] * (ny / h)).astype(np.int64), 0, ny - 1)
    coverage = len(np.unique(cy * nx + cx)) / (nx * ny)
    He = np.linalg.solve(K, H_a_b @ K)  # K^-1 H K
    s = np.linalg.svd(He, compute_uv=False)
    log_cond = float(math.log(s[0] / s[2])) if s[2] > 1e-12 * s[0] else 50.0
    nt = float(np.linalg.norm(t_a_b))
    return PairEvidence(
        n_candidates=int(n_candidates), n_key=int(n_key), coverage=float(coverage),
        off_axis=float(math.hypot(theta_u[0], theta_u[2])),
        t_vertical=abs(float(t_a_b[1])) / nt if nt > 1e-9 else 0.0,
        log_cond=log_cond,
    )


@dataclass(frozen=True)
class PairResult:
    """D[j] of Algorithm 2 (lines 2-8): the current image against key image ``key_id``.

    Attributes:
        key_id: the key image.
        n_matches: verified matches with the current image.
        direction: t_pm (line 6): +1 forward (t_z > 0, key image ahead), -1 backward, 0 when
            no homography was computed (n_matches <= mu or estimation failed).
        distance: ||t|| (line 7), up to the plane-distance scale; nan if not computed.
        t_a_b: translation of the decomposition, or None.
        theta_u_y: rotation about the camera's vertical axis (rad), or nan.
        n_candidates: tentative matches before the epipolar check (0 when not known).
        evidence: the acceptance test's evidence (with the homography), or None.
        confidence: the acceptance model's confidence in this pair (with the homography), or nan.
    """

    key_id: int
    n_matches: int
    direction: int = 0
    distance: float = math.nan
    t_a_b: tuple[float, float, float] | None = None
    theta_u_y: float = math.nan
    n_candidates: int = 0
    evidence: PairEvidence | None = None
    confidence: float = math.nan


@dataclass(frozen=True)
class Decision:
    """The outcome of Algorithm 2's decision (lines 11-29)."""

    key_id: int | None
    rule: str
    direction_set: Literal["forward", "backward"] | None
    candidates: tuple[int, ...]
    constant_plane_distances: dict[int, float] | None = None
    path_costs: dict[int, float] | None = None
    walked: tuple[int, ...] = ()  # the chain walk (and the step ahead): the key images it moved through, in order

    @property
    def localized(self) -> bool:
        return self.key_id is not None


def classify_direction(t_a_b: Sequence[float], coincident_distance: float = 0.0) -> int:
    """computeDirection (line 6): +1 if t_z > 0 (forward), -1 if t_z < 0 (backward).

    A key image closer than ``coincident_distance`` (||t||) is counted forward.
    """
    t = np.asarray(t_a_b, dtype=float)
    if float(np.linalg.norm(t)) < coincident_distance:
        return 1
    return 1 if t[2] > 0 else -1


def is_kept(p: PairResult, mu: int, min_confidence: float | None) -> bool:
    """Line 3 (more than mu matches, a homography computed) and, with ``min_confidence``, the
    acceptance test."""
    if p.n_matches <= mu or p.direction == 0:
        return False
    return min_confidence is None or (p.confidence >= min_confidence)


def select_key_image(
    pairs: Sequence[PairResult],
    *,
    mu: int,
    same_branch: Callable[[int, int], bool],
    closest: Callable[[int, int], tuple[float, float] | None],
    path_cost: Callable[[int], float] | None,
    min_confidence: float | None = None,
    forward_ratio: float = 0.0,
    walk_steps: int = 0,
    toward: Callable[[int, int], list[int]] | None = None,
    pair_of: Callable[[int], PairResult] | None = None,
    backward_factor: float = 0.0,
    ahead_of_closest: bool = False,
    passed_margin: float | None = None,
) -> Decision:
    """Algorithm 2, lines 3 and 11-29, over precomputed D.

    Args:
        pairs: one PairResult per compared key image (any order).
        mu: keep key images with more than mu matches (line 3).
        same_branch: whether two key images are on the same branch (line 20).
        closest: (c1, c2) -> (||t_1||, ||t_2||) recomputed with a constant virtual plane
            (lines 21-23), or None when that is not possible.
        path_cost: key id -> eq. (1) cost of its shortest path to the target image
            (lines 26-27; inf if unreachable), or None when no target is given.
        min_confidence: beyond the paper, the acceptance test: also keep only pairs with at
            least this confidence (None: line 3 alone).
        forward_ratio: a forward key image joins the forward set (line 11) only with at least
            this share of the matches of the best kept key image (0: the paper, any).
        walk_steps, toward, pair_of, backward_factor: the chain walk after the decision:
            ``toward(k, direction)`` lists the chain neighbours of k towards the robot (its
            predecessors for a forward k, successors for a backward one), ``pair_of(k)`` is
            D[k] (computed on demand); the decided key image is replaced by such a neighbour
            while the neighbour is kept, the constant plane puts it closer, and at most
            ``walk_steps`` times; a neighbour in the other direction only if it is closer by
            the factor ``backward_factor`` (0: never), and the walk stops there.
        ahead_of_closest: after the decision and the walk, a key image behind the camera
            (direction -1) is replaced by its chain successor (``toward(k, -1)``) that is kept
            and forward, the one with the most matches if several (False: keep it).
        passed_margin: with ``ahead_of_closest``, also step from a key image in front of the
            camera that the robot has passed: :func:`has_passed` by more than this (None: t_z only).
    """
    kept = [p for p in pairs if is_kept(p, mu, min_confidence)]
    if not kept:
        return Decision(None, "not_localized", None, ())
    n_best = max(p.n_matches for p in kept)
    forward = [p for p in kept if p.direction > 0 and p.n_matches >= forward_ratio * n_best]  # line 11
    backward = [p for p in kept if p.direction < 0]  # line 12
    chosen, which = (forward, "forward") if forward else (backward, "backward")  # lines 13-16
    # selectTwoCandidates (line 19): the two with the most matches; ties -> lower id.
    ranked = sorted(chosen, key=lambda p: (-p.n_matches, p.key_id))
    if len(ranked) == 1:
        dec = Decision(ranked[0].key_id, "single_candidate", which, (ranked[0].key_id,))
    else:
        dec = _most_similar(ranked[0].key_id, ranked[1].key_id, which, same_branch, closest, path_cost)
    if walk_steps > 0 and toward is not None and pair_of is not None:
        dec = _walk(dec, walk_steps, toward, pair_of, closest, backward_factor, mu, min_confidence)
    if ahead_of_closest and toward is not None and pair_of is not None:
        dec = _ahead(dec, toward, pair_of, mu, min_confidence, passed_margin)
    return dec


def _most_similar(c1: int, c2: int, which: Literal["forward", "backward"],
                  same_branch: Callable[[int, int], bool],
                  closest: Callable[[int, int], tuple[float, float] | None],
                  path_cost: Callable[[int], float] | None) -> Decision:
    """selectMostSimilar, lines 20-28, for the two candidates c1 (most matches) and c2."""
    if same_branch(c1, c2):  # lines 20-24
        d = closest(c1, c2)
        if d is None or not all(math.isfinite(x) for x in d):
            return Decision(c1, "same_branch_most_matches", which, (c1, c2))
        pick = c1 if d[0] <= d[1] else c2  # selectTheClosest
        return Decision(pick, "same_branch_closest", which, (c1, c2),
                        constant_plane_distances={c1: float(d[0]), c2: float(d[1])})
    # lines 25-28: the candidate with the shorter path to the target
    if path_cost is None:
        return Decision(c1, "different_branch_most_matches", which, (c1, c2))
    costs = {c1: float(path_cost(c1)), c2: float(path_cost(c2))}
    if not any(math.isfinite(c) for c in costs.values()):
        return Decision(c1, "different_branch_most_matches", which, (c1, c2), path_costs=costs)
    pick = c1 if costs[c1] <= costs[c2] else c2
    return Decision(pick, "different_branch_shortest_path", which, (c1, c2), path_costs=costs)


def _walk(dec: Decision, steps: int, toward: Callable[[int, int], list[int]],
          pair_of: Callable[[int], PairResult], closest: Callable[[int, int], tuple[float, float] | None],
          backward_factor: float, mu: int, min_confidence: float | None) -> Decision:
    """The chain walk of :func:`select_key_image` (beyond the paper)."""
    pick, which = dec.key_id, dec.direction_set
    assert pick is not None and which is not None
    walked: list[int] = []
    dists = dict(dec.constant_plane_distances or {})
    for _ in range(steps):
        step = None
        for nb in toward(pick, 1 if which == "forward" else -1):
            p = pair_of(nb)
            if not is_kept(p, mu, min_confidence):
                continue
            d = closest(pick, nb)
            if d is None or not all(math.isfinite(x) for x in d):
                continue
            same = (p.direction > 0) == (which == "forward")
            if d[1] < (1.0 if same else backward_factor) * d[0]:
                step = (nb, same, d)
                break
        if step is None:
            break
        nb, same, d = step
        dists[pick], dists[nb] = float(d[0]), float(d[1])
        walked.append(nb)
        pick = nb
        if not same:
            which = "backward" if which == "forward" else "forward"
            break
    if not walked:
        return dec
    return replace(dec, key_id=pick, rule="chain_closer", direction_set=which,  # type: ignore[arg-type]
                   constant_plane_distances=dists, walked=tuple(walked))


def has_passed(p: PairResult, margin: float = 0.0) -> bool:
    """Whether the current camera C is ahead of key image p's camera C* along C*'s optical axis
    by more than ``margin`` (plane-distance units, as ||t||): z of C's centre in C*'s frame,
    -(R_a_b^T t_a_b)_z, with R_a_b the rotation theta_u_y about the vertical. On the path the
    robot has then gone past the key image, even when it is still in front of the camera
    (turned towards the path from its side)."""
    if p.t_a_b is None or not math.isfinite(p.theta_u_y):
        return False
    tx, _, tz = p.t_a_b
    s, c = math.sin(p.theta_u_y), math.cos(p.theta_u_y)
    return -(s * tx + c * tz) > margin  # R_y(theta)^T t, its z


def _ahead(dec: Decision, toward: Callable[[int, int], list[int]], pair_of: Callable[[int], PairResult],
           mu: int, min_confidence: float | None, passed_margin: float | None = None) -> Decision:
    """The step ahead of :func:`select_key_image` (beyond the paper): from a decided key image
    behind the camera (or passed, with ``passed_margin``) to its kept, forward chain successor,
    again while that one is passed too."""
    pick = dec.key_id
    assert pick is not None
    steps: list[int] = []
    while True:
        p0 = pair_of(pick)
        if p0.direction >= 0 and not (passed_margin is not None and has_passed(p0, passed_margin)):
            break  # ahead (or coincident, classify_direction) and not passed
        ahead = [p for p in (pair_of(nb) for nb in toward(pick, -1))
                 if p.key_id not in steps and p.key_id != dec.key_id and p.direction > 0
                 and is_kept(p, mu, min_confidence)]
        if not ahead:
            break
        pick = min(ahead, key=lambda p: (-p.n_matches, p.key_id)).key_id
        steps.append(pick)
    if not steps:
        return dec
    return replace(dec, key_id=pick, rule="ahead_of_closest", direction_set="forward",
                   walked=dec.walked + tuple(steps))


def verified_matches(fa: Any, fb: Any, ratio: float = 0.8) -> tuple[int, Any]:
    """(tentative match count, verified matches) of ``vmrt.vision.matching``: ratio test and
    cross-check, then the epipolar check (never raises for degenerate correspondences: those
    give no matches)."""
    from vmrt.vision.matching import candidate_matches, verify_epipolar

    cand = candidate_matches(fa, fb, ratio=ratio, cross_check=True)
    return cand.count, verify_epipolar(cand)


def safe_match(fa: Any, fb: Any, ratio: float = 0.8) -> Any:
    """``vmrt.vision.matching.match_features`` (verified matches; never raises for
    degenerate correspondences: those give no matches)."""
    return verified_matches(fa, fb, ratio)[1]


def compare_features(fa: Any, fb: Any, K: np.ndarray, *, key_id: int = -1, mu: int = 8,
                     ratio: float = 0.8, method: str = "virtual_plane",
                     coincident_distance: float = 0.0, matches: Any | None = None,
                     n_candidates: int | None = None,
                     model: AcceptanceModel | None = None) -> PairResult:
    """Algorithm 2, lines 2-8, for image a (current) against image b (key image ``key_id``).

    Matches (verified), and when there are more than ``mu``: the homography H_a_b, its
    decomposition, the direction t_pm and the distance ||t||, with the evidence of the
    comparison and, given an acceptance ``model``, its confidence. Also used between two key
    images to measure an edge (n_matches and theta_u_y of eq. 1). ``matches`` (and
    ``n_candidates``): the already computed :func:`verified_matches`, to skip matching.
    """
    from vmrt.vision import decompose_homography, estimate_homography

    if matches is None:
        n_candidates, m = verified_matches(fa, fb, ratio=ratio)
    else:
        m = matches
    n = int(m.count)
    n_cand = int(n_candidates) if n_candidates is not None else n
    if n <= mu:
        return PairResult(key_id, n, n_candidates=n_cand)
    # estimate_homography returns None (never raises) for degenerate geometry, and an
    # estimate it returns is decomposable
    # two robust stages on purpose (docs/memory.md, "One or two robust stages"): the cheap
    # fundamental-matrix check on every shortlisted key image, then the essential matrix on
    # its inliers (clean data: a few iterations) for the few compared ones
    est = estimate_homography(m.pts_a, m.pts_b, K, method=method,
                              rng=np.random.default_rng(max(key_id, 0)))
    if est is None and method != "planar":
        # the virtual plane needs epipolar geometry, undefined without translation (an
        # image taken at the key image's pose): a planar fit still gives R and t ~ 0
        est = estimate_homography(m.pts_a, m.pts_b, K, method="planar")
    if est is None:
        return PairResult(key_id, n, n_candidates=n_cand)
    inl = np.asarray(est.inliers, dtype=bool)
    dec = decompose_homography(est.H_a_b, K, pts_a=m.pts_a[inl], pts_b=m.pts_b[inl])
    t = np.asarray(dec.t_a_b, dtype=float)
    if not np.all(np.isfinite(t)):
        return PairResult(key_id, n, n_candidates=n_cand)
    theta_u = np.asarray(dec.theta_u, dtype=float)
    ev = pair_evidence(m.pts_b, n_cand, len(fb), fb.image_size, est.H_a_b, np.asarray(K, float), theta_u, t)
    return PairResult(
        key_id, n,
        direction=classify_direction(t, coincident_distance),
        distance=float(np.linalg.norm(t)),
        t_a_b=(float(t[0]), float(t[1]), float(t[2])),
        theta_u_y=float(theta_u[1]),
        n_candidates=n_cand,
        evidence=ev,
        confidence=model.confidence(n, ev) if model is not None else math.nan,
    )


# -- the camera check ------------------------------------------------------------------
ASPECT_TOLERANCE = 0.01  # relative difference of width / height under which two images share an aspect ratio


@dataclass(frozen=True)
class Camera:
    """The camera of a visual memory: intrinsics K (3x3, px) and image size (width, height)."""

    K: np.ndarray
    size: tuple[int, int]


def memory_camera(memory: VisualMemory) -> Camera:
    """The camera of the memory's key images (the most common K and size if they differ)."""
    seen: dict[tuple, list] = {}
    for k in memory:
        size = (int(k.features.image_size[0]), int(k.features.image_size[1]))
        entry = seen.setdefault((size, tuple(np.round(k.K, 6).ravel().tolist())), [0, Camera(k.K, size)])
        entry[0] += 1
    return max(seen.values(), key=lambda e: e[0])[1]


def scaled_K(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """K of the same camera after its images are resized by (sx, sy) (pixel centres at integers)."""
    out = np.array(K, dtype=np.float64)
    out[0, 0], out[0, 1], out[0, 2] = K[0, 0] * sx, K[0, 1] * sx, (K[0, 2] + 0.5) * sx - 0.5
    out[1, 1], out[1, 2] = K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5
    return out


def camera_map(size: tuple[int, int], K: np.ndarray | None, cam: Camera, where: str = "localize") -> np.ndarray | None:
    """The 2x3 affine map from the pixels of an image of ``size`` (width, height) with
    intrinsics ``K`` to the pixels of the memory's camera ``cam``; None when they are the same.

    Without K the image is taken to come from the memory's camera at another resolution (its
    K scaled). VmrtError (one line) for an empty image, or one whose aspect ratio is not the
    memory's: another camera, which no rescaling makes comparable."""
    w, h = int(size[0]), int(size[1])
    W, H = cam.size
    if w <= 0 or h <= 0:
        raise VmrtError(f"{where}: empty image ({w} x {h} pixels)")
    if abs(w * H - h * W) > ASPECT_TOLERANCE * w * H:
        raise VmrtError(f"{where}: the image is {w} x {h} pixels, the memory's camera {W} x {H}: another aspect "
                        f"ratio ({w / h:.3f} vs {W / H:.3f}); give images of the memory's camera or build a "
                        "memory with this one")
    K_img = scaled_K(cam.K, w / W, h / H) if K is None else np.asarray(K, dtype=np.float64)
    if K_img.shape != (3, 3) or not np.all(np.isfinite(K_img)) or K_img[0, 0] <= 0 or K_img[1, 1] <= 0:
        raise VmrtError(f"{where}: the image's intrinsics K must be a finite 3x3 matrix with fx, fy > 0")
    A = (cam.K @ np.linalg.inv(K_img))[:2]  # pinhole to pinhole: pixels map affinely
    if (w, h) == (W, H) and np.allclose(A, [[1, 0, 0], [0, 1, 0]], atol=1e-3):
        return None
    return A


def rescale_image(image: np.ndarray, A: np.ndarray, cam: Camera) -> np.ndarray:
    """The image seen through the memory's camera: resized to its size (area averaging when
    shrinking), then, if the intrinsics differ by more than that, warped by the rest of A."""
    import cv2

    h, w = image.shape[:2]
    W, H = cam.size
    img = cv2.resize(image, (W, H), interpolation=cv2.INTER_AREA if W * H < w * h else cv2.INTER_LINEAR)
    sx, sy = W / w, H / h
    resize = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5]])
    # rest = A o resize^-1, in the resized image's pixels
    R = np.vstack([resize, [0, 0, 1]])
    rest = (np.vstack([A, [0, 0, 1]]) @ np.linalg.inv(R))[:2]
    if np.allclose(rest, [[1, 0, 0], [0, 1, 0]], atol=1e-3):
        return img
    return cv2.warpAffine(img, rest, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


# -- the localizer ---------------------------------------------------------------------
@dataclass
class LocalizerParams:
    """Parameters of :class:`Localizer`.

    Attributes:
        mu: minimum matches, strictly more are needed (paper: mu > 8).
        mode: "exhaustive" (the paper: every key image) or "retrieval" (shortlist first).
        shortlist: key images verified in retrieval mode.
        ratio: Lowe ratio of the descriptor matcher.
        homography_method: "virtual_plane" (paper, [16]) or "planar".
        coincident_distance: ||t|| under which a key image counts as forward.
        planner: planner name for the different-branch rule (see vmrt.memory.planning).
        cost: eq. (1) weights for that planner.
        expand: retrieval mode also verifies the graph successors of this many of the
            best-ranked key images.
        lazy: compute homographies only as far as the decision needs (same result, see
            ``Localizer._compare_all``); False computes all, as the paper does.
        acceptance: our additions to the decision (the module docstring): the acceptance
            test, the forward set's ratio, the chain walk, the step ahead and
            ``coincident_distance``; False:
            lines 3, 6 and 11-29 exactly as the paper writes them.
        min_confidence: the acceptance test's threshold on a pair's confidence.
        forward_ratio: share of the best kept key image's matches a forward key image needs to
            join the forward set.
        walk_steps: the chain walk's most steps towards the robot (0: no walk).
        ahead_of_closest: a decided key image behind the camera gives way to its chain
            successor when that one is kept and ahead (the paper: off).
        ahead_when_passed: with ``ahead_of_closest``, so does a key image in front of the
            camera that the robot has passed along the key image's optical axis by more than
            ``coincident_distance`` (:func:`has_passed`).
        backward_factor: the walk takes a neighbour on the other side (backward from a forward
            key image) only if the constant plane puts it at most this share as far.
        views: retrieval mode: bag-of-words views per key image and query compared (1: the
            whole image; 3: also its left and right parts, for a robot turned off the path).
        fallback: retrieval mode: when nothing in the shortlist is kept, compare the rest of
            the memory too before answering "not localized" (False: the shortlist's answer).
        fallback_confidence: the confidence a key image found only by the fallback needs (at
            least ``min_confidence``): more comparisons, more chances for a look-alike.
        model: the acceptance model (confidence of a pair).
    """

    mu: int = 8
    mode: Literal["exhaustive", "retrieval"] = "retrieval"
    shortlist: int = 8
    ratio: float = 0.8
    homography_method: str = "virtual_plane"
    coincident_distance: float = 0.02  # on the tuning worlds 0.05 cost sign accuracy (docs/memory.md)
    planner: str = "dijkstra"
    cost: CostParams = field(default_factory=CostParams)
    lazy: bool = True
    expand: int = 2
    acceptance: bool = True
    min_confidence: float = 0.5
    forward_ratio: float = 0.5
    walk_steps: int = 3
    backward_factor: float = 0.5
    ahead_of_closest: bool = True
    ahead_when_passed: bool = True
    views: int = 3
    fallback: bool = True
    fallback_confidence: float = 0.7  # on the tuning worlds 0.5 let a look-alike through (docs/memory.md)
    model: AcceptanceModel = field(default_factory=lambda: ACCEPTANCE)

    @classmethod
    def paper(cls, **overrides: Any) -> LocalizerParams:
        """Algorithm 2 as published: every key image, every homography, none of our additions."""
        return cls(**{"mode": "exhaustive", "lazy": False, "acceptance": False, "ahead_of_closest": False,
                      **overrides})


@dataclass
class LocalizationResult:
    """What localizeRobot returns: the key image I_1* and how it was chosen.

    Attributes:
        key_id: the chosen key image, None when not localized.
        rule: which rule of Algorithm 2 decided (one of RULES).
        direction_set: "forward" / "backward" set the choice came from.
        candidates: the two (or one) candidates of selectMostSimilar.
        pairs: D, one entry per verified key image (sorted by matches, most first).
        constant_plane_distances / path_costs: the numbers the deciding rule compared.
        shortlist: key images proposed by retrieval (None in exhaustive mode).
        target: the target key image given, or None.
        timings_ms: "extract", "retrieve", "verify", "decide", "total" (milliseconds).
        confidence: the acceptance model's confidence in the chosen key image; when not
            localized, the best confidence of any pair that passed mu (0 if none did).
        walked: the key images the chain walk and the step ahead moved through (empty: neither moved).
        rescaled_from: the query's (width, height) when it was rescaled to the memory's camera.
    """

    key_id: int | None
    rule: str
    direction_set: str | None
    candidates: tuple[int, ...]
    pairs: list[PairResult]
    constant_plane_distances: dict[int, float] | None
    path_costs: dict[int, float] | None
    shortlist: list[int] | None
    target: int | None
    mode: str
    timings_ms: dict[str, float]
    confidence: float = 0.0
    walked: tuple[int, ...] = ()
    rescaled_from: tuple[int, int] | None = None

    @property
    def localized(self) -> bool:
        return self.key_id is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (for the CLI and the localization plugin's reply)."""
        d = asdict(self)
        d["localized"] = self.localized
        d["candidates"] = list(self.candidates)
        d["walked"] = list(self.walked)
        if d["rescaled_from"] is not None:
            d["rescaled_from"] = list(d["rescaled_from"])
        for k in ("constant_plane_distances", "path_costs"):
            if d[k] is not None:  # JSON keys are strings; unreachable (inf) -> None
                d[k] = {str(a): (b if math.isfinite(b) else None) for a, b in d[k].items()}
        for p in d["pairs"]:
            if p["t_a_b"] is not None:
                p["t_a_b"] = list(p["t_a_b"])
            for k in ("distance", "theta_u_y", "confidence"):  # strict JSON: no NaN
                if not math.isfinite(p[k]):
                    p[k] = None
        return d


class Localizer:
    """localizeRobot (Algorithm 2) over one visual memory.

    ``index``: a retrieval index (``vmrt.memory.retrieval.BowIndex``) for mode
    "retrieval"; built from the memory on first use when not given (or when it holds fewer
    views than ``params.views``).
    """

    def __init__(self, memory: VisualMemory, params: LocalizerParams | None = None, *,
                 extractor: Any | None = None, index: Any | None = None) -> None:
        if len(memory) == 0:
            raise VmrtError("localize: the visual memory is empty")
        self.memory = memory
        self.params = p = params or LocalizerParams()
        if p.mode not in ("exhaustive", "retrieval"):
            raise VmrtError(f"localize: mode must be 'exhaustive' or 'retrieval', got {p.mode!r}")
        mu = p.mu
        if isinstance(mu, bool) or not isinstance(mu, int) or mu < 0:
            raise VmrtError(f"localize: mu must be a non-negative integer (more than mu matches needed), got {mu!r}")
        for name, lo, hi in (("min_confidence", 0.0, 1.0), ("forward_ratio", 0.0, 1.0), ("backward_factor", 0.0, 1.0)):
            v = getattr(p, name)
            if not lo <= v <= hi:
                raise VmrtError(f"localize: {name} must be in [{lo:g}, {hi:g}], got {v!r}")
        if p.walk_steps < 0 or p.views not in (1, 3):
            raise VmrtError(f"localize: walk_steps must be >= 0 and views 1 or 3, got {p.walk_steps!r}, {p.views!r}")
        self._extractor = extractor
        self._index = index if index is None or getattr(index, "n_views", 1) >= p.views else None
        self._planner = make_planner(p.planner, memory, p.cost)
        self._costs_to: dict[int, dict[int, float]] = {}
        self.camera = memory_camera(memory)
        # the decision's knobs: ours, or the paper's lines 3, 6 and 11-16 (acceptance off)
        self._min_confidence = p.min_confidence if p.acceptance else None
        self._forward_ratio = p.forward_ratio if p.acceptance else 0.0
        self._walk_steps = p.walk_steps if p.acceptance else 0
        self._coincident = p.coincident_distance if p.acceptance else 0.0
        self._ahead = p.ahead_of_closest and p.acceptance
        self._passed_margin = self._coincident if p.ahead_when_passed and self._ahead else None

    # -- lazily built parts ------------------------------------------------------------
    @property
    def extractor(self) -> Any:
        if self._extractor is None:
            from vmrt.vision.features import make_extractor

            self._extractor = make_extractor(self.memory.feature_method)
        return self._extractor

    @property
    def index(self) -> Any:
        if self._index is None:
            from .retrieval import BowIndex

            self._index = BowIndex.build(self.memory)
        return self._index

    def path_cost(self, key_id: int, target: int) -> float:
        """eq. (1) cost of the best path key_id -> target (inf if unreachable)."""
        if target not in self._costs_to:
            self._costs_to[target] = self._planner.costs_to(target)
        return self._costs_to[target].get(key_id, math.inf)

    # -- Algorithm 2, lines 2-8 ----------------------------------------------------------
    def compare(self, fq: Any, key_id: int, matches: tuple[int, Any] | None = None) -> PairResult:
        """match, computeHomography, decomposeHomography, computeDirection/Distance, and the
        evidence and confidence of the pair. ``matches``: its :func:`verified_matches`."""
        key = self.memory.key(key_id)
        p = self.params
        n_cand, m = matches if matches is not None else (None, None)
        return compare_features(fq, key.features, key.K, key_id=key_id, mu=p.mu, ratio=p.ratio,
                                method=p.homography_method, coincident_distance=self._coincident,
                                matches=m, n_candidates=n_cand, model=p.model)

    def _kept(self, p: PairResult) -> bool:
        return is_kept(p, self.params.mu, self._min_confidence)

    def _compare_all(self, fq: Any, ids: Sequence[int], matches: dict[int, tuple[int, Any]] | None = None,
                     computed: set[int] | None = None) -> dict[int, PairResult]:
        """Lines 1-10 over ``ids``; ``matches`` (if given) receives the verified matches.

        With ``params.lazy`` the homographies are computed in decreasing order of matches and
        only as far as the decision (lines 11-29) can still change: it looks at the two
        forward key images with the most matches among those with at least ``forward_ratio``
        of the best kept key image's matches, else at the two backward ones with the most;
        so once two such forward ones are known, or the matches fall under that share with
        one forward or two backward ones known, the rest cannot change it and keep
        direction 0. The result is the one of computing all of them (the chain walk computes
        what it needs itself). ``computed`` (if given) receives the key images compared.
        """
        matches = {} if matches is None else matches
        computed = set() if computed is None else computed
        for k in ids:
            matches[k] = verified_matches(fq, self.memory.key(k).features, ratio=self.params.ratio)
        if not self.params.lazy:
            computed.update(ids)
            return {k: self.compare(fq, k, matches[k]) for k in ids}
        counts = {k: int(matches[k][1].count) for k in ids}
        out = {k: PairResult(k, n, n_candidates=matches[k][0]) for k, n in counts.items()}
        rho = self._forward_ratio
        n_best: int | None = None
        n_forward = n_backward = 0
        for k in sorted(ids, key=lambda k: (-counts[k], k)):
            n = counts[k]
            if n <= self.params.mu or n_forward >= 2:
                break
            if n_best is not None and n < rho * n_best and (n_forward >= 1 or n_backward >= 2):
                break
            out[k] = p = self.compare(fq, k, matches[k])
            computed.add(k)
            if not self._kept(p):
                continue
            if n_best is None:
                n_best = n
            if p.direction > 0 and n >= rho * n_best:
                n_forward += 1
            elif p.direction < 0:
                n_backward += 1
        return out

    def shortlist(self, features: Any) -> list[int]:
        """Retrieval stage: the ``shortlist`` best bag-of-words key images (over ``views``
        views), plus the graph successors of the ``expand`` best (the key images just ahead of
        the robot, which the forward preference of Algorithm 2 looks for, when retrieval ranks
        them lower than the ones it stands by)."""
        top = [k for k, _ in self.index.query(features, self.params.shortlist, views=self.params.views)]
        out = list(top)
        for k in top[: self.params.expand]:
            for nxt in sorted(self.memory.graph.successors(k)):
                if nxt not in out:
                    out.append(nxt)
        return out

    def chain_toward(self, key_id: int, direction: int) -> list[int]:
        """The chain neighbours of a key image towards the robot: its chain predecessors when
        it is ahead (direction +1), its chain successors when it is behind (-1)."""
        g = self.memory.graph
        if direction > 0:
            return sorted(a for a in g.predecessors(key_id) if g.edges[a, key_id]["m"].kind == "chain")
        return sorted(b for b in g.successors(key_id) if g.edges[key_id, b]["m"].kind == "chain")

    def constant_plane_distances(self, fq: Any, c1: int, c2: int,
                                 matches: dict[int, Any] | None = None) -> tuple[float, float] | None:
        """Lines 21-23: ||t_1||, ||t_2|| with the same three reference points of I.

        ``matches``: the verified matches of fq with c1 and c2 already computed (``Matches`` or
        :func:`verified_matches` pairs; reused: no new matching, and the epipolar fits run on
        verified inliers). Both pairs need more than ``params.mu`` matches and epipolar inliers,
        as in lines 2-3."""
        from vmrt.vision import estimate_with_constant_plane

        k1, k2 = self.memory.key(c1), self.memory.key(c2)
        pair = None
        if matches is not None and c1 in matches and c2 in matches:
            pair = tuple(m[1] if isinstance(m, tuple) else m for m in (matches[c1], matches[c2]))
        out = estimate_with_constant_plane(fq, k1.features, k2.features, k1.K, matches=pair,
                                           mu=self.params.mu, ratio=self.params.ratio)
        if out is None:  # degenerate geometry: the caller falls back to the most matches
            return None
        d1, d2 = out
        return float(np.linalg.norm(d1.t_a_b)), float(np.linalg.norm(d2.t_a_b))

    # -- the camera ----------------------------------------------------------------------
    def to_memory_camera(self, image: np.ndarray | None = None, features: Any | None = None,
                         K: np.ndarray | None = None) -> tuple[Any, tuple[int, int] | None]:
        """The image (or features) as the memory's camera sees it, and the size the image had when
        it was rescaled (None: it was not). See :func:`camera_map`. Features must come from an
        image of the memory's size (descriptors do not rescale); their points are mapped when
        only the intrinsics differ."""
        if features is not None:
            size = (int(features.image_size[0]), int(features.image_size[1]))
            A = camera_map(size, K, self.camera)
            if A is None:
                return features, None
            if size != self.camera.size:  # descriptors are not scale invariant: points alone cannot be rescaled
                W, H = self.camera.size
                raise VmrtError(f"localize: features of a {size[0]} x {size[1]} image, the memory's key images are "
                                f"{W} x {H}: extract them from the image rescaled to {W} x {H} (or give the image)")
            pts = np.asarray(features.keypoints, np.float64) @ A[:, :2].T + A[:, 2]
            return replace(features, keypoints=pts.astype(np.float32)), None
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
            raise VmrtError(f"localize: image must be uint8 (H,W) or (H,W,3), got {image.dtype} {image.shape}")
        size = (int(image.shape[1]), int(image.shape[0]))
        A = camera_map(size, K, self.camera)
        if A is None:
            return image, None
        return rescale_image(image, A, self.camera), size

    # -- the whole algorithm -----------------------------------------------------------
    def localize(self, image: np.ndarray | None = None, *, features: Any | None = None,
                 target: int | None = None, mode: str | None = None, K: np.ndarray | None = None) -> LocalizationResult:
        """Algorithm 2 on ``image`` (or precomputed ``features``) with optional target.

        ``K``: the intrinsics of the image (or of the image the features come from); without
        it, the memory's camera is assumed, at the image's resolution. An image of another
        size is rescaled to the memory's camera when the aspect ratio matches, refused
        (VmrtError) otherwise. Never raises for "nothing matches": that is a result with
        ``localized == False``.
        """
        t0 = time.perf_counter()
        mode = mode or self.params.mode
        if target is not None and target not in self.memory:
            raise VmrtError(f"localize: target {target!r} is not a key image of the memory")
        if features is None:
            if image is None:
                raise VmrtError("localize: give an image or its features")
            image, rescaled = self.to_memory_camera(image=image, K=K)
            features = self.extractor.extract(image)
        elif getattr(features, "method", self.memory.feature_method) != self.memory.feature_method:
            raise VmrtError(
                f"localize: query features are {features.method!r}, memory uses {self.memory.feature_method!r}"
            )
        else:
            features, rescaled = self.to_memory_camera(features=features, K=K)
        t1 = time.perf_counter()
        if mode == "retrieval":
            shortlist = self.shortlist(features)
            ids = shortlist
        elif mode == "exhaustive":
            shortlist = None
            ids = self.memory.ids
        else:
            raise VmrtError(f"localize: mode must be 'exhaustive' or 'retrieval', got {mode!r}")
        t2 = time.perf_counter()
        matches: dict[int, tuple[int, Any]] = {}
        computed: set[int] = set()
        D = self._compare_all(features, ids, matches, computed)  # lines 1-10
        t3 = time.perf_counter()

        def pair_of(k: int) -> PairResult:  # D[k], computed now if it was not (the chain walk)
            if k not in matches:
                matches[k] = verified_matches(features, self.memory.key(k).features, ratio=self.params.ratio)
            if k not in computed:
                D[k] = self.compare(features, k, matches[k])
                computed.add(k)
            return D[k]

        def closest(a: int, b: int) -> tuple[float, float] | None:
            return self.constant_plane_distances(features, a, b, matches)

        def decide(min_confidence: float | None) -> Decision:
            return select_key_image(
                list(D.values()), mu=self.params.mu, same_branch=self.memory.same_branch, closest=closest,
                path_cost=None if target is None else (lambda k: self.path_cost(k, target)),
                min_confidence=min_confidence, forward_ratio=self._forward_ratio,
                walk_steps=self._walk_steps, toward=self.chain_toward, pair_of=pair_of,
                backward_factor=self.params.backward_factor, ahead_of_closest=self._ahead,
                passed_margin=self._passed_margin,
            )

        dec = decide(self._min_confidence)
        if dec.key_id is None and mode == "retrieval" and self.params.fallback:  # the shortlist missed
            D.update(self._compare_all(features, [k for k in self.memory.ids if k not in D], matches, computed))
            floor = self._min_confidence
            dec = decide(None if floor is None else max(floor, self.params.fallback_confidence))
        t4 = time.perf_counter()
        if dec.key_id is not None:
            confidence = D[dec.key_id].confidence
        else:
            confidence = max((p.confidence for p in D.values() if math.isfinite(p.confidence)), default=0.0)

        def ms(a: float, b: float) -> float:
            return 1000.0 * (b - a)

        return LocalizationResult(
            key_id=dec.key_id, rule=dec.rule, direction_set=dec.direction_set,
            candidates=dec.candidates,
            pairs=sorted(D.values(), key=lambda p: (-p.n_matches, p.key_id)),
            constant_plane_distances=dec.constant_plane_distances, path_costs=dec.path_costs,
            shortlist=shortlist, target=target, mode=mode,
            timings_ms={"extract": ms(t0, t1), "retrieve": ms(t1, t2), "verify": ms(t2, t3),
                        "decide": ms(t3, t4), "total": ms(t0, t4)},
            confidence=float(confidence) if math.isfinite(confidence) else 0.0,
            walked=dec.walked, rescaled_from=rescaled,
        )
