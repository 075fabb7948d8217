"""Localization against the visual memory: localizeRobot, Algorithm 2 of the paper.

Two layers:

- :func:`select_key_image`: the decision logic of Algorithm 2 (lines 3 and 11-29) over
  precomputed pair results D[j] (matches, direction t_pm, distance ||t||), with the
  constant-plane distances and the path costs given as callables. Pure, testable on
  synthetic data.
- :class:`Localizer`: the whole algorithm on an image: extract features, (optionally)
  shortlist key images by retrieval, match + homography + decomposition per key image
  (lines 1-10), then :func:`select_key_image`.

Conventions: a = current image / camera C, b = key image / camera C*; t_a_b is the
position of C*'s centre in C's frame divided by a plane distance (``vmrt.vision``), so
t_z > 0 means the key image was taken ahead of the robot (direction t_pm = +1, "forward").
Beyond the paper: ``coincident_distance`` counts a key image whose ||t|| is below it as
forward whatever the sign of t_z, since at (almost) the same pose the sign of t_z is
noise and the key image the robot stands on is the best localization there is.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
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
    "not_localized",             # no key image with more than mu matches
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
    """

    key_id: int
    n_matches: int
    direction: int = 0
    distance: float = math.nan
    t_a_b: tuple[float, float, float] | None = None
    theta_u_y: float = math.nan


@dataclass(frozen=True)
class Decision:
    """The outcome of Algorithm 2's decision (lines 11-29)."""

    key_id: int | None
    rule: str
    direction_set: Literal["forward", "backward"] | None
    candidates: tuple[int, ...]
    constant_plane_distances: dict[int, float] | None = None
    path_costs: dict[int, float] | None = None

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


def select_key_image(
    pairs: Sequence[PairResult],
    *,
    mu: int,
    same_branch: Callable[[int, int], bool],
    closest: Callable[[int, int], tuple[float, float] | None],
    path_cost: Callable[[int], float] | None,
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
    """
    kept = [p for p in pairs if p.n_matches > mu and p.direction != 0]
    if not kept:
        return Decision(None, "not_localized", None, ())
    forward = [p for p in kept if p.direction > 0]   # line 11
    backward = [p for p in kept if p.direction < 0]  # line 12
    chosen, which = (forward, "forward") if forward else (backward, "backward")  # lines 13-16
    # selectTwoCandidates (line 19): the two with the most matches; ties -> lower id.
    ranked = sorted(chosen, key=lambda p: (-p.n_matches, p.key_id))
    if len(ranked) == 1:
        return Decision(ranked[0].key_id, "single_candidate", which, (ranked[0].key_id,))
    c1, c2 = ranked[0].key_id, ranked[1].key_id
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


def safe_match(fa: Any, fb: Any, ratio: float = 0.8) -> Any:
    """``vmrt.vision.matching.match_features`` (verified matches; never raises for
    degenerate correspondences: those give no matches)."""
    from vmrt.vision.matching import match_features

    return match_features(fa, fb, ratio=ratio)


def compare_features(fa: Any, fb: Any, K: np.ndarray, *, key_id: int = -1, mu: int = 8,
                     ratio: float = 0.8, method: str = "virtual_plane",
                     coincident_distance: float = 0.0, matches: Any | None = None) -> PairResult:
    """Algorithm 2, lines 2-8, for image a (current) against image b (key image ``key_id``).

    Matches (verified), and when there are more than ``mu``: the homography H_a_b, its
    decomposition, the direction t_pm and the distance ||t||. Also used between two key
    images to measure an edge (n_matches and theta_u_y of eq. 1). ``matches``: the
    already computed ``match_features(fa, fb)``, to skip matching.
    """
    from vmrt.vision import decompose_homography, estimate_homography

    m = matches if matches is not None else safe_match(fa, fb, ratio=ratio)
    n = int(m.count)
    if n <= mu:
        return PairResult(key_id, n)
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
        return PairResult(key_id, n)
    inl = np.asarray(est.inliers, dtype=bool)
    dec = decompose_homography(est.H_a_b, K, pts_a=m.pts_a[inl], pts_b=m.pts_b[inl])
    t = np.asarray(dec.t_a_b, dtype=float)
    if not np.all(np.isfinite(t)):
        return PairResult(key_id, n)
    return PairResult(
        key_id, n,
        direction=classify_direction(t, coincident_distance),
        distance=float(np.linalg.norm(t)),
        t_a_b=(float(t[0]), float(t[1]), float(t[2])),
        theta_u_y=float(np.asarray(dec.theta_u)[1]),
    )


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
    """

    mu: int = 8
    mode: Literal["exhaustive", "retrieval"] = "retrieval"
    shortlist: int = 8
    ratio: float = 0.8
    homography_method: str = "virtual_plane"
    coincident_distance: float = 0.05
    planner: str = "dijkstra"
    cost: CostParams = field(default_factory=CostParams)
    lazy: bool = True
    expand: int = 2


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

    @property
    def localized(self) -> bool:
        return self.key_id is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (for the CLI and the localization plugin's reply)."""
        d = asdict(self)
        d["localized"] = self.localized
        d["candidates"] = list(self.candidates)
        for k in ("constant_plane_distances", "path_costs"):
            if d[k] is not None:  # JSON keys are strings; unreachable (inf) -> None
                d[k] = {str(a): (b if math.isfinite(b) else None) for a, b in d[k].items()}
        for p in d["pairs"]:
            if p["t_a_b"] is not None:
                p["t_a_b"] = list(p["t_a_b"])
            for k in ("distance", "theta_u_y"):  # strict JSON: no NaN
                if not math.isfinite(p[k]):
                    p[k] = None
        return d


def _nanfloat(x: Any) -> float:
    return float(x) if x is not None else math.nan


class Localizer:
    """localizeRobot (Algorithm 2) over one visual memory.

    ``index``: a retrieval index (``vmrt.memory.retrieval.BowIndex``) for mode
    "retrieval"; built from the memory on first use when not given.
    """

    def __init__(self, memory: VisualMemory, params: LocalizerParams | None = None, *,
                 extractor: Any | None = None, index: Any | None = None) -> None:
        if len(memory) == 0:
            raise VmrtError("localize: the visual memory is empty")
        self.memory = memory
        self.params = params or LocalizerParams()
        if self.params.mode not in ("exhaustive", "retrieval"):
            raise VmrtError(f"localize: mode must be 'exhaustive' or 'retrieval', got {self.params.mode!r}")
        mu = self.params.mu
        if isinstance(mu, bool) or not isinstance(mu, int) or mu < 0:
            raise VmrtError(f"localize: mu must be a non-negative integer (more than mu matches needed), got {mu!r}")
        self._extractor = extractor
        self._index = index
        self._planner = make_planner(self.params.planner, memory, self.params.cost)
        self._costs_to: dict[int, dict[int, float]] = {}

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
    def compare(self, fq: Any, key_id: int, matches: Any | None = None) -> PairResult:
        """match, computeHomography, decomposeHomography, computeDirection/Distance."""
        key = self.memory.key(key_id)
        p = self.params
        return compare_features(fq, key.features, key.K, key_id=key_id, mu=p.mu, ratio=p.ratio,
                                method=p.homography_method,
                                coincident_distance=p.coincident_distance, matches=matches)

    def _compare_all(self, fq: Any, ids: Sequence[int],
                     matches: dict[int, Any] | None = None) -> list[PairResult]:
        """Lines 1-10 over ``ids``; ``matches`` (if given) receives the verified matches.

        With ``params.lazy`` the homographies are computed in decreasing order of matches
        and stop once two forward key images are found: the decision (lines 11-29) only
        looks at the two forward images with the most matches when there are two, so the
        result is identical to computing all of them; unneeded ones keep direction 0.
        """
        if matches is None:
            matches = {}
        for k in ids:
            matches[k] = safe_match(fq, self.memory.key(k).features, ratio=self.params.ratio)
        if not self.params.lazy:
            return [self.compare(fq, k, matches[k]) for k in ids]
        counts = {k: int(m.count) for k, m in matches.items()}
        out: dict[int, PairResult] = {k: PairResult(k, n) for k, n in counts.items()}
        n_forward = 0
        for k in sorted(ids, key=lambda k: (-counts[k], k)):
            if counts[k] <= self.params.mu or n_forward >= 2:
                break
            out[k] = self.compare(fq, k, matches[k])
            n_forward += out[k].direction > 0
        return [out[k] for k in ids]

    def shortlist(self, features: Any) -> list[int]:
        """Retrieval stage: the ``shortlist`` best bag-of-words key images, plus the graph
        successors of the ``expand`` best (the key images just ahead of the robot, which
        the forward preference of Algorithm 2 looks for, when retrieval ranks them lower
        than the ones it stands by)."""
        top = [k for k, _ in self.index.query(features, self.params.shortlist)]
        out = list(top)
        for k in top[: self.params.expand]:
            for nxt in sorted(self.memory.graph.successors(k)):
                if nxt not in out:
                    out.append(nxt)
        return out

    def constant_plane_distances(self, fq: Any, c1: int, c2: int,
                                 matches: dict[int, Any] | None = None) -> tuple[float, float] | None:
        """Lines 21-23: ||t_1||, ||t_2|| with the same three reference points of I.

        ``matches``: verified matches of fq with c1 and c2 already computed (reused: no new
        matching, and the epipolar fits run on verified inliers). Both pairs need more than
        ``params.mu`` matches and epipolar inliers, as in lines 2-3."""
        from vmrt.vision import estimate_with_constant_plane

        k1, k2 = self.memory.key(c1), self.memory.key(c2)
        pair = None
        if matches is not None and c1 in matches and c2 in matches:
            pair = (matches[c1], matches[c2])
        out = estimate_with_constant_plane(fq, k1.features, k2.features, k1.K, matches=pair,
                                           mu=self.params.mu, ratio=self.params.ratio)
        if out is None:  # degenerate geometry: the caller falls back to the most matches
            return None
        d1, d2 = out
        return float(np.linalg.norm(d1.t_a_b)), float(np.linalg.norm(d2.t_a_b))

    # -- the whole algorithm -----------------------------------------------------------
    def localize(self, image: np.ndarray | None = None, *, features: Any | None = None,
                 target: int | None = None, mode: str | None = None) -> LocalizationResult:
        """Algorithm 2 on ``image`` (or precomputed ``features``) with optional target.

        Never raises for "nothing matches": that is a result with ``localized == False``.
        """
        t0 = time.perf_counter()
        mode = mode or self.params.mode
        if target is not None and target not in self.memory:
            raise VmrtError(f"localize: target {target!r} is not a key image of the memory")
        if features is None:
            if image is None:
                raise VmrtError("localize: give an image or its features")
            image = np.asarray(image)
            if image.dtype != np.uint8 or image.ndim not in (2, 3):
                raise VmrtError(f"localize: image must be uint8 (H,W) or (H,W,3), got {image.dtype} {image.shape}")
            features = self.extractor.extract(image)
        elif getattr(features, "method", self.memory.feature_method) != self.memory.feature_method:
            raise VmrtError(
                f"localize: query features are {features.method!r}, memory uses {self.memory.feature_method!r}"
            )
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
        matches: dict[int, Any] = {}
        pairs = self._compare_all(features, ids, matches)  # lines 1-10
        t3 = time.perf_counter()
        dec = select_key_image(
            pairs, mu=self.params.mu, same_branch=self.memory.same_branch,
            closest=lambda a, b: self.constant_plane_distances(features, a, b, matches),
            path_cost=None if target is None else (lambda k: self.path_cost(k, target)),
        )
        t4 = time.perf_counter()

        def ms(a: float, b: float) -> float:
            return 1000.0 * (b - a)

        return LocalizationResult(
            key_id=dec.key_id, rule=dec.rule, direction_set=dec.direction_set,
            candidates=dec.candidates,
            pairs=sorted(pairs, key=lambda p: (-p.n_matches, p.key_id)),
            constant_plane_distances=dec.constant_plane_distances, path_costs=dec.path_costs,
            shortlist=shortlist, target=target, mode=mode,
            timings_ms={"extract": ms(t0, t1), "retrieve": ms(t1, t2), "verify": ms(t2, t3),
                        "decide": ms(t3, t4), "total": ms(t0, t4)},
        )
