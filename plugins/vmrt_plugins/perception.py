"""perception: interest points of every camera image, tracked and described (issue 13).

Input ``camera/top/image`` (``vmrt.Image``, latest only); output ``perception/features``
(``vmrt.Features`` v2), one message per image processed, stamped with the image's stamp
and carrying its seq (``image_seq``), size and intrinsics ``K``.

Points are Shi-Tomasi corners (the extractor of ``method``, with ``max_features`` corners)
followed from frame to frame by pyramidal Lucas-Kanade with a forward-backward check
(:class:`vmrt.vision.tracking.PointTracker`); a tracked point keeps its id and is moved back
onto its corner every frame (``reanchor_px``: LK alone drifts off it, and the poses
estimated from such points against key images were several times worse). New corners,
with new ids, are detected away from the survivors when fewer than ``min_tracks`` survive
or when the tracks have left part of the image (``min_coverage``: a turn brings in a view
that no track covers, and that the next key image sees). Every frame, each point gets the
descriptor that ``method`` computes for key images (same describer, keypoint size,
upright), so a consumer can match the current points against key images by descriptor
and keep the track ids; a point that cannot be described is left out of the message.
With ``tracking: false`` corners are detected in every frame, with fresh ids, ``tracked``
all False. The defaults come from ``tools/bench_perception.py``.

An image whose ``D`` holds distortion coefficients is tracked and described as it is (in its
own pixels), and the points published are undistorted to the pinhole of its ``K``
(:func:`vmrt.memory.build.undistort_points`, the function the memory builder applies to the
key images of a distorted camera): the vision core downstream works on pinhole points.

A bad image (unknown encoding, empty, fewer bytes than its size says, too small) is
skipped and logged once per kind; no input stops the node. Ports and parameters:
docs/vision.md, "The perception plugin".
"""

from __future__ import annotations

import collections
import time

from pydantic import BaseModel, Field, field_validator, model_validator

from vmrt import messages as m
from vmrt.plugin import Input, Output, plugin
from vmrt.vision.features import DEFAULT_METHOD


class Params(BaseModel):
    method: str = Field(DEFAULT_METHOD, description="feature method of the visual memory's key images: one that "
                        "detects corners and describes given points (gftt_orb, gftt_sift or a registered one)")
    max_features: int = Field(500, ge=1, le=5000, description="most points per image (corners detected, tracks "
                              "alive); against 300-corner key images 1000 matched no better than 500")
    tracking: bool = Field(True, description="follow points with LK (stable ids); false: detect in every frame")
    min_tracks: int | None = Field(None, ge=1, description="re-detect when fewer tracks survive "
                                   "(default: half of max_features)")
    min_coverage: float = Field(0.9, ge=0, le=1, description="re-detect when fewer than this share of the image "
                                "cells (80 px) that held a track after the last detection still hold one; 0: off")
    win_size: int = Field(11, ge=5, le=61, description="LK window side, px")
    max_level: int = Field(3, ge=0, le=6, description="LK pyramid levels above the image")
    fb_threshold_px: float = Field(1.0, gt=0, description="largest forward-backward error of a kept track, px")
    reanchor_px: float = Field(1.0, ge=0, description="move each track onto its corner every frame (no LK drift) "
                               "and end it if that moves it further than this, px; 0: pure LK")

    @field_validator("method")
    @classmethod
    def _trackable(cls, v: str) -> str:
        from vmrt.errors import VmrtError
        from vmrt.vision.features import CORNER_METHODS, check_method_name, make_extractor

        try:  # a typo or an untrackable method is caught by `vmrt check`, not by a crash-looping node
            check_method_name(v)
            describes_points = getattr(make_extractor(v), "describes_points", False)
        except VmrtError as e:
            raise ValueError(str(e)) from None
        if not describes_points:
            raise ValueError(f"feature method {v!r} cannot be tracked: perception describes the corners it tracks "
                             f"where they are, and {v!r} describes only keypoints it detects itself "
                             f"(use {' or '.join(CORNER_METHODS)})")
        return v

    @model_validator(mode="after")
    def _min_tracks_fits(self) -> Params:
        if self.min_tracks is not None and self.min_tracks > self.max_features:
            raise ValueError(f"min_tracks ({self.min_tracks}) must not exceed max_features ({self.max_features})")
        return self


class Perception:
    """The plugin's state and per-image work, without the bus: ``process(image)`` returns
    the image's ``vmrt.Features``, or None for a bad image (logged once per kind)."""

    def __init__(self, params: Params, log=None) -> None:
        from vmrt.vision import make_extractor
        from vmrt.vision.tracking import PointTracker

        self.params = params
        self.extractor = make_extractor(params.method, max_features=params.max_features)
        self.tracker = PointTracker(self.extractor, win_size=params.win_size, max_level=params.max_level,
                                    fb_threshold_px=params.fb_threshold_px, reanchor_px=params.reanchor_px,
                                    min_tracks=params.min_tracks, min_coverage=params.min_coverage)
        # a smaller image has no room for a point inside the descriptor's border
        self.min_size = 2 * self.tracker.margin + 16
        self.log = log
        self.skipped: collections.Counter = collections.Counter()  # bad-image kind -> images skipped
        #: milliseconds of the last processed image by stage: gray, track, detect, describe, total
        self.timings_ms: dict[str, float] = {}

    def _bad(self, kind: str, why: str) -> None:
        if not self.skipped[kind] and self.log is not None:
            self.log.warning("perception: skipping an image (%s): %s; further %s images are skipped silently",
                             kind, why, kind)
        self.skipped[kind] += 1

    def gray(self, img: m.Image):
        """The image as uint8 gray (H, W), or None if it is bad (logged once per kind)."""
        import cv2
        import numpy as np

        from vmrt.errors import VmrtError

        if img.encoding not in m.Image.CHANNELS:
            self._bad("encoding", f"encoding {img.encoding!r} (known: {', '.join(m.Image.CHANNELS)})")
            return None
        if img.width <= 0 or img.height <= 0 or not img.data:
            self._bad("empty", f"{img.width} x {img.height}, {len(img.data)} bytes")
            return None
        if img.width < self.min_size or img.height < self.min_size:
            self._bad("small", f"{img.width} x {img.height}, smaller than {self.min_size} px "
                      f"({self.params.method}'s border on both sides + 16)")
            return None
        try:
            a = img.array()
        except VmrtError as e:
            self._bad("data", str(e))
            return None
        if img.encoding == "mono8":
            return np.ascontiguousarray(a)
        return cv2.cvtColor(a, cv2.COLOR_RGB2GRAY if img.encoding == "rgb8" else cv2.COLOR_BGR2GRAY)

    def process(self, img: m.Image) -> m.Features | None:
        import cv2
        import numpy as np

        from vmrt.errors import VmrtError

        t0 = time.perf_counter()
        gray = self.gray(img)
        if gray is None:
            return None
        t1 = time.perf_counter()
        try:
            tracks = self.tracker.update(gray) if self.params.tracking else self.tracker.start(gray)
            t2 = time.perf_counter()
            idx, desc = self.extractor.describe(gray, tracks.pts)
        except (VmrtError, cv2.error) as e:  # not expected on a good image; never fatal
            self._bad("failed", f"{type(e).__name__}: {e}".splitlines()[0])
            return None
        if len(idx) < tracks.count:  # undescribable points stay out of the message
            tracks = tracks.subset(idx)
        pts = tracks.pts
        if any(img.D):  # the vision core's points are pinhole points
            from vmrt.memory.build import undistort_points

            pts = undistort_points(pts, np.asarray(img.K, float).reshape(3, 3), img.D).astype(np.float32)
        t3 = time.perf_counter()
        msg = m.Features(stamp=img.stamp, frame_id=img.frame_id, image_seq=img.seq, method=self.params.method,
                         width=img.width, height=img.height, K=[float(k) for k in img.K],
                         points=pts, ids=tracks.ids, tracked=tracks.status, descriptors=desc)
        t4 = time.perf_counter()
        tm = self.tracker.timings_ms
        self.timings_ms = {"gray": 1e3 * (t1 - t0), "track": tm["track"], "detect": tm["detect"],
                           "describe": 1e3 * (t3 - t2), "total": 1e3 * (t4 - t0)}
        msg.compute_ms = self.timings_ms["total"]
        return msg


@plugin(name="perception",
        inputs={"image": Input("camera/top/image", m.Image, queue=1, doc="camera images, latest only")},
        outputs={"features": Output("perception/features", m.Features,
                                    doc="tracked, described interest points of every processed image")},
        params=Params)
def run(node, params: Params) -> None:
    """Shi-Tomasi points of every image, LK-tracked with stable ids, described for matching."""
    p = Perception(params, node.log)
    node.log.info("perception: %s, %d points, tracking %s", params.method, params.max_features,
                  "on" if params.tracking else "off")
    for ev in node.events():
        if ev.kind == "input" and ev.name == "image":
            msg = p.process(ev.value)
            if msg is not None:
                node.send("features", msg)
    if p.skipped:
        node.log.info("perception: skipped images by kind: %s", dict(p.skipped))
