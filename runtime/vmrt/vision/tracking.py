"""Frame-to-frame point tracking for the servo loop (paper Sec. VI-B: pyramidal Lucas-Kanade).

:class:`PointTracker` follows points with ``calcOpticalFlowPyrLK`` and keeps a track only if
tracking it back from the new frame lands within ``fb_threshold_px`` of where it started
(forward-backward check). With ``reanchor_px`` > 0 each surviving track is then moved onto
its corner in the new image (:func:`vmrt.vision.features.refine_corners`, as detection refines
corners), so it does not drift, and it ends if that moved it more than ``reanchor_px`` (it no
longer sits on a corner).
When fewer than ``min_tracks`` survive, or the tracks have left part of the image (fewer
than ``min_coverage`` of the grid cells that held one after the last detection still do:
a turn brings in a view no track covers), new Shi-Tomasi corners are detected
(:meth:`FeatureExtractor.detect_corners`) away from the surviving tracks (at least
``min_distance`` px) and get new ids; at
most ``max_corners`` tracks are alive at any time. Every track has a stable integer id, so a
caller can keep the correspondence of each track with a key-image point across frames. A
frame of another size than the previous one restarts tracking (all points new).

Tracks live inside a border of ``margin`` px: built with an extractor, the margin is the
border its descriptor needs (:attr:`FeatureExtractor.margin`: ORB's edge threshold, 31 px;
none for SIFT), so every track can be described with :meth:`FeatureExtractor.describe`, with
the settings the extractor uses for key images.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from vmrt.errors import VmrtError
from vmrt.vision.features import DEFAULT_METHOD, FeatureExtractor, refine_corners, to_gray

COVERAGE_CELL_PX = 80  # side of the grid cells of the coverage test (8 x 6 on 640 x 480)


@dataclass(frozen=True)
class Tracks:
    """The tracks alive after one update.

    ids: (N,) int64 stable track ids. pts: (N, 2) float32 pixel positions in the new image.
    status: (N,) bool, True for points tracked from the previous frame, False for the ones
    detected in this frame. n_redetected: how many were detected in this frame.
    """

    ids: np.ndarray
    pts: np.ndarray
    status: np.ndarray
    n_redetected: int

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])

    def subset(self, idx: np.ndarray) -> Tracks:
        """The tracks selected by an index array or a boolean mask."""
        status = self.status[idx]
        return Tracks(self.ids[idx], self.pts[idx], status, int((~status).sum()))


class PointTracker:
    """Pyramidal LK tracker with forward-backward check and re-detection (module docstring).

    extractor: optional FeatureExtractor that detects the corners (its ``gftt`` settings,
    ``max_corners`` included) and whose descriptor border (:attr:`FeatureExtractor.margin`)
    sets ``margin``; without one the tracker detects with a ``gftt_orb`` extractor of the five
    settings below. max_corners: the most tracks alive (and corners detected at the start).
    quality_level, min_distance, block_size: Shi-Tomasi settings. subpixel: refine detected
    corners with :func:`refine_corners`. win_size, max_level: LK window (px) and pyramid
    levels above the image. fb_threshold_px: max forward-backward error. reanchor_px:
    re-anchor tracks on their corners, ending those moved further (0: off, pure LK).
    min_tracks: re-detect when fewer tracks survive (default: half of max_corners).
    min_coverage: re-detect when fewer than this share of the ``COVERAGE_CELL_PX`` grid cells
    holding a track after the last detection still hold one (0: off). margin: tracks and
    detections stay this many px inside the border (default: the extractor's descriptor
    margin, else 0).
    """

    def __init__(
        self,
        extractor: FeatureExtractor | None = None,
        *,
        max_corners: int = 300,
        quality_level: float = 0.01,
        min_distance: float = 8.0,
        block_size: int = 5,
        subpixel: bool = False,
        win_size: int = 21,
        max_level: int = 3,
        fb_threshold_px: float = 1.0,
        reanchor_px: float = 0.0,
        min_tracks: int | None = None,
        min_coverage: float = 0.0,
        margin: int | None = None,
    ) -> None:
        if extractor is not None:
            max_corners = extractor.gftt.max_corners
            if margin is None:
                margin = extractor.margin
        if max_corners < 1 or win_size < 3 or max_level < 0 or fb_threshold_px <= 0 or reanchor_px < 0:
            raise VmrtError("PointTracker: needs max_corners >= 1, win_size >= 3, max_level >= 0, fb_threshold_px > 0, "
                            f"reanchor_px >= 0 (got {max_corners}, {win_size}, {max_level}, {fb_threshold_px}, "
                            f"{reanchor_px})")
        if extractor is None:  # a detector of its own; its descriptor is never used
            extractor = FeatureExtractor(DEFAULT_METHOD, max_features=max_corners, quality_level=quality_level,
                                         min_distance=min_distance, block_size=block_size, subpixel=subpixel)
        #: detects the corners (:meth:`FeatureExtractor.detect_corners` with its ``gftt`` settings)
        self.detector = extractor
        self.max_corners = int(max_corners)
        self.fb_threshold_px = fb_threshold_px
        self.reanchor_px = float(reanchor_px)
        self.min_tracks = max(1, self.max_corners // 2) if min_tracks is None else int(min_tracks)
        if not 1 <= self.min_tracks <= self.max_corners:
            raise VmrtError(f"PointTracker: min_tracks must be in [1, max_corners = {self.max_corners}], "
                            f"got {self.min_tracks}")
        if not 0.0 <= min_coverage <= 1.0:
            raise VmrtError(f"PointTracker: min_coverage must be in [0, 1], got {min_coverage}")
        self.min_coverage = float(min_coverage)
        self.margin = 0 if margin is None else int(margin)
        if self.margin < 0:
            raise VmrtError(f"PointTracker: margin must be >= 0 px, got {self.margin}")
        self._lk = dict(
            winSize=(win_size, win_size),
            maxLevel=max_level,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        )
        r = max(1, int(round(extractor.gftt.min_distance)))
        self._avoid_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        #: milliseconds of the last update: "track" (LK forward + backward, re-anchoring), "detect" (new corners)
        self.timings_ms: dict[str, float] = {"track": 0.0, "detect": 0.0}
        self._prev: np.ndarray | None = None
        self._pts = np.zeros((0, 2), np.float32)
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0
        self._covered = np.zeros(0, np.intp)  # coverage cells holding a track after the last detection

    def _inside(self, pts: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """(N,) bool: the points at least ``margin`` px inside an image of ``shape``."""
        h, w = shape[:2]
        m = self.margin
        x, y = pts[:, 0], pts[:, 1]
        return (x >= m) & (x <= w - 1 - m) & (y >= m) & (y <= h - 1 - m)

    def _detect(self, gray: np.ndarray, n: int, avoid: np.ndarray) -> np.ndarray:
        """Up to ``n`` Shi-Tomasi corners inside the margin, ``min_distance`` px from ``avoid``."""
        h, w = gray.shape
        m = self.margin
        if n <= 0 or w <= 2 * m or h <= 2 * m:
            return np.zeros((0, 2), np.float32)
        mask = np.full(gray.shape, 255, np.uint8)
        if len(avoid):  # a disc of radius min_distance around each surviving track
            q = np.rint(avoid).astype(np.intp)
            q[:, 0] = np.clip(q[:, 0], 0, w - 1)
            q[:, 1] = np.clip(q[:, 1], 0, h - 1)
            mask[q[:, 1], q[:, 0]] = 0
            mask = cv2.erode(mask, self._avoid_kernel)
        if m:
            mask[:m], mask[h - m:], mask[:, :m], mask[:, w - m:] = 0, 0, 0, 0
        pts = self.detector.detect_corners(gray, n, mask)
        return pts[self._inside(pts, gray.shape)]  # the refinement may move a corner out

    def _cells(self, pts: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        """The indices of the coverage-grid cells holding at least one of ``pts``."""
        h, w = shape[:2]
        nx, ny = max(1, round(w / COVERAGE_CELL_PX)), max(1, round(h / COVERAGE_CELL_PX))
        cx = np.clip((pts[:, 0] * (nx / w)).astype(np.intp), 0, nx - 1)
        cy = np.clip((pts[:, 1] * (ny / h)).astype(np.intp), 0, ny - 1)
        return np.unique(cy * nx + cx)

    def _new_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return ids

    def start(self, image: np.ndarray, points: np.ndarray | None = None) -> Tracks:
        """Begin on ``image`` with the given (N, 2) points (the first ``max_corners`` of
        those inside the margin), or with detected corners. Ids continue from earlier ones."""
        gray = to_gray(image, "PointTracker.start image")
        t0 = time.perf_counter()
        if points is None:
            pts = self._detect(gray, self.max_corners, np.zeros((0, 2)))
        else:
            pts = np.asarray(points, dtype=np.float32)
            if pts.ndim != 2 or pts.shape[1] != 2:
                raise VmrtError(f"PointTracker.start: points must be (N, 2), got {pts.shape}")
            pts = pts[self._inside(pts, gray.shape)][: self.max_corners]
        self._prev = gray
        self._pts = np.ascontiguousarray(pts, dtype=np.float32).copy()
        self._ids = self._new_ids(len(self._pts))
        self._covered = self._cells(self._pts, gray.shape)
        self.timings_ms = {"track": 0.0, "detect": 1e3 * (time.perf_counter() - t0)}
        return Tracks(
            self._ids.copy(), self._pts.copy(), np.zeros(len(self._ids), bool), len(self._ids)
        )

    def update(self, image: np.ndarray) -> Tracks:
        """Track into ``image``; re-detect if tracks thinned out. Starts if not started, and
        restarts (new corners, new ids) on an image of another size than the previous one."""
        gray = to_gray(image, "PointTracker.update image")
        if self._prev is None or gray.shape != self._prev.shape:
            return self.start(gray)
        pts, ids = self._pts, self._ids
        t0 = time.perf_counter()
        if len(pts):
            p0 = pts.reshape(-1, 1, 2)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, gray, p0, None, **self._lk)
            p0r, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev, p1, None, **self._lk)
            fb = np.linalg.norm(p0r.reshape(-1, 2) - pts, axis=1)
            p1 = p1.reshape(-1, 2)
            good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < self.fb_threshold_px)
            good &= self._inside(p1, gray.shape)
            pts, ids = p1[good].astype(np.float32), ids[good]
            if self.reanchor_px > 0 and len(pts):  # back onto the corner: LK's error does not add up
                q = refine_corners(gray, pts)
                on_corner = (np.linalg.norm(q - pts, axis=1) <= self.reanchor_px) & self._inside(q, gray.shape)
                pts, ids = q[on_corner], ids[on_corner]
        status = np.ones(len(ids), bool)
        n_new = 0
        t1 = time.perf_counter()
        thin = len(pts) < self.min_tracks
        if not thin and self.min_coverage > 0 and len(self._covered):
            kept = np.isin(self._covered, self._cells(pts, gray.shape)).mean()  # 1 = all cells still hold a track
            thin = kept < self.min_coverage
        if thin:
            new = self._detect(gray, self.max_corners - len(pts), pts)
            n_new = len(new)
            if n_new:
                pts = np.vstack([pts, new]).astype(np.float32)
                ids = np.concatenate([ids, self._new_ids(n_new)])
                status = np.concatenate([status, np.zeros(n_new, bool)])
            # what this detection covered (also when it found nothing: a blank wall is not
            # searched again every frame for coverage, only while tracks are below min_tracks)
            self._covered = self._cells(pts, gray.shape)
        self._prev, self._pts, self._ids = gray, pts, ids
        self.timings_ms = {"track": 1e3 * (t1 - t0), "detect": 1e3 * (time.perf_counter() - t1)}
        return Tracks(ids.copy(), pts.copy(), status, n_new)
