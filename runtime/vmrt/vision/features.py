"""Interest points with descriptors (paper Sec. VI: Shi-Tomasi corners + a descriptor).

The paper detects corners with ``goodFeaturesToTrack`` (Shi and Tomasi 1994) and attaches a
SURF descriptor to each. SURF is not in the OpenCV wheels, so the extractors offered are:

``gftt_orb`` (default)
    Shi-Tomasi corners, ORB (rBRIEF) descriptors computed on them, upright (angle 0):
    binary, 32 bytes, matched with the Hamming distance. The fastest to match.
``gftt_sift``
    Shi-Tomasi corners, upright SIFT descriptors (128 float32) computed on them.
``orb``
    ORB's own oriented FAST detector over an image pyramid + ORB descriptors.

The two ``gftt_*`` methods (``CORNER_METHODS``) also describe points they did not detect
(:meth:`FeatureExtractor.describe`, what a tracker needs for its tracks); ``orb`` only
describes its own multi-scale keypoints.

All three are tuned for 640 x 480 images (at most 300 points by default: enough for
the paper's mu > 8 with margin, and one key-image comparison stays within 3 ms). Pixel
coordinates are float, x right, y down, origin at the centre of the top-left pixel.

A key image is compared with many current images, so its features are computed once:
:class:`FeatureCache` is an LRU cache keyed by key-image id.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vmrt.errors import VmrtError

DEFAULT_METHOD = "gftt_orb"
CORNER_METHODS = ("gftt_orb", "gftt_sift")  # Shi-Tomasi corners + a descriptor computed at given points
BUILTIN_METHODS = (*CORNER_METHODS, "orb")
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03)


@dataclass(frozen=True)
class Features:
    """Keypoints and their descriptors for one image.

    keypoints: (N, 2) float32 pixel coordinates (x right, y down).
    descriptors: (N, D) uint8 (binary: ORB) or float32 (SIFT), row i describes keypoint i.
    method: the extractor name that produced them (features of different methods do not match).
    image_size: (width, height) in pixels of the source image.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    method: str
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        kp, desc = self.keypoints, self.descriptors
        if kp.ndim != 2 or kp.shape[1] != 2:
            raise VmrtError(f"Features({self.method}): keypoints must be (N, 2), got {kp.shape}")
        if desc.ndim != 2 or desc.shape[0] != kp.shape[0]:
            raise VmrtError(
                f"Features({self.method}): descriptors {desc.shape} do not match "
                f"{kp.shape[0]} keypoints"
            )

    def __len__(self) -> int:
        return int(self.keypoints.shape[0])

    @property
    def binary(self) -> bool:
        """True for binary descriptors (Hamming distance), False for float ones (L2)."""
        return self.descriptors.dtype == np.uint8

    def save(self, path: str | Path) -> None:
        """Write to a ``.npz`` file (read back with :func:`load_features`)."""
        np.savez(
            Path(path),
            keypoints=self.keypoints,
            descriptors=self.descriptors,
            method=np.array(self.method),
            image_size=np.array(self.image_size, dtype=np.int64),
        )


def load_features(path: str | Path) -> Features:
    """Read features written by :meth:`Features.save`; VmrtError if missing or corrupt."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            w, h = (int(v) for v in z["image_size"])
            return Features(
                keypoints=np.ascontiguousarray(z["keypoints"], dtype=np.float32),
                descriptors=np.ascontiguousarray(z["descriptors"]),
                method=str(z["method"]),
                image_size=(w, h),
            )
    except VmrtError:
        raise
    except Exception as exc:  # OSError, KeyError, ValueError, zipfile errors...
        raise VmrtError(f"{path}: not a readable features file ({exc})") from None


def to_gray(image: np.ndarray, where: str = "image") -> np.ndarray:
    """uint8 (H, W) gray from (H, W) gray or (H, W, 3) RGB; VmrtError for anything else."""
    if not isinstance(image, np.ndarray):
        raise VmrtError(f"{where}: expected a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise VmrtError(f"{where}: expected uint8 pixels, got {image.dtype}")
    if image.ndim == 2:
        gray = image
    elif image.ndim == 3 and image.shape[2] == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    else:
        raise VmrtError(f"{where}: expected (H, W) gray or (H, W, 3) RGB, got shape {image.shape}")
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise VmrtError(f"{where}: image too small ({gray.shape[1]} x {gray.shape[0]})")
    return np.ascontiguousarray(gray)


def refine_corners(gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The corner nearest to each of (N, 2) points of a uint8 gray image, to ~0.1 px
    (``cornerSubPix``, 7 x 7 window): what detection does to ``goodFeaturesToTrack``'s whole
    pixels, and what moves a track back onto its corner. A new (N, 2) float32 array."""
    q = np.array(pts, dtype=np.float32).reshape(-1, 1, 2)
    if len(q):
        cv2.cornerSubPix(gray, q, (3, 3), (-1, -1), _SUBPIX_CRITERIA)
    return q.reshape(-1, 2)


@dataclass(frozen=True)
class GfttParams:
    """Shi-Tomasi (``goodFeaturesToTrack``) settings, defaults for 640 x 480."""

    max_corners: int = 300
    quality_level: float = 0.005
    min_distance: float = 7.0
    block_size: int = 5
    subpixel: bool = True


class FeatureExtractor:
    """Detects keypoints and computes descriptors; build one with :func:`make_extractor`."""

    method: str

    def __init__(
        self,
        method: str,
        *,
        max_features: int = GfttParams.max_corners,
        quality_level: float = GfttParams.quality_level,
        min_distance: float = GfttParams.min_distance,
        block_size: int = GfttParams.block_size,
        subpixel: bool = GfttParams.subpixel,
        keypoint_size: float | None = None,
        orb_levels: int = 8,
        orb_scale: float = 1.2,
        fast_threshold: int = 12,
    ) -> None:
        if method not in BUILTIN_METHODS:
            raise VmrtError(
                f"FeatureExtractor: {method!r} is not a built-in method ({', '.join(BUILTIN_METHODS)}); "
                "make_extractor builds the registered ones"
            )
        if max_features < 1:
            raise VmrtError(f"feature extractor {method}: max_features must be >= 1")
        self.method = method
        self.gftt = GfttParams(max_features, quality_level, min_distance, block_size, subpixel)
        # the patch a descriptor sees: ORB's 31 px; for SIFT a smaller size keeps its
        # scale space shallow (cost grows fast with size) and still matches well
        if keypoint_size is None:
            keypoint_size = 12.0 if method == "gftt_sift" else 31.0
        self.keypoint_size = float(keypoint_size)
        self._dim, self._dtype = (128, np.float32) if method == "gftt_sift" else (32, np.uint8)
        if method == "gftt_orb":
            # on given corners ORB only computes descriptors: one level, 31 px patch
            self._describer = cv2.ORB_create(
                nfeatures=max_features, nlevels=1, edgeThreshold=31, patchSize=31
            )
        elif method == "gftt_sift":
            self._describer = cv2.SIFT_create()
        else:
            self._describer = cv2.ORB_create(
                nfeatures=max_features,
                scaleFactor=orb_scale,
                nlevels=orb_levels,
                fastThreshold=fast_threshold,
            )

    @property
    def describes_points(self) -> bool:
        """True if :meth:`describe` can describe given points (the ``CORNER_METHODS``)."""
        return self.method in CORNER_METHODS

    @property
    def margin(self) -> int:
        """The border (px) inside which a point cannot be described: ORB's edge threshold
        (31), 0 for SIFT (it describes up to the image border)."""
        d = self._describer
        return int(d.getEdgeThreshold()) if isinstance(d, cv2.ORB) else 0

    def detect_corners(self, gray: np.ndarray, max_corners: int | None = None,
                       mask: np.ndarray | None = None) -> np.ndarray:
        """Shi-Tomasi corners of a uint8 gray image with the extractor's settings (``gftt``),
        (N, 2) float32, strongest first: at most ``max_corners`` (default ``gftt.max_corners``;
        below 1, none), only where ``mask`` (uint8, the image's size) is non-zero, refined to
        sub-pixel (:func:`refine_corners`) if ``gftt.subpixel``."""
        g = self.gftt
        n = g.max_corners if max_corners is None else int(max_corners)
        if n < 1:  # goodFeaturesToTrack reads 0 as "no limit"
            return np.zeros((0, 2), np.float32)
        pts = cv2.goodFeaturesToTrack(
            gray,
            maxCorners=n,
            qualityLevel=g.quality_level,
            minDistance=g.min_distance,
            mask=mask,
            blockSize=g.block_size,
        )
        if pts is None:
            return np.zeros((0, 2), np.float32)
        if g.subpixel:  # goodFeaturesToTrack returns whole pixels: refine to ~0.1 px
            return refine_corners(gray, pts)
        return pts.reshape(-1, 2).astype(np.float32)

    def describe(self, gray: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Descriptors at given (N, 2) points of a uint8 gray image, computed as
        :meth:`extract` computes them for its own corners (same describer, keypoint size,
        upright). Returns ``(kept_index, descriptors)``: the int64 indices of the points that
        could be described (not those within :attr:`margin` of the border) and their
        (len(kept_index), D) descriptors (uint8 for ORB, float32 for SIFT), row i for point
        kept_index[i]. VmrtError for a method that cannot (``describes_points`` False)."""
        if not self.describes_points:
            raise VmrtError(f"feature extractor {self.method}: describes its own multi-scale keypoints, not "
                            f"given points; use one of {', '.join(CORNER_METHODS)}")
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 2)
        none = np.zeros(0, np.int64), np.zeros((0, self._dim), self._dtype)
        if len(pts) == 0:
            return none
        kps = cv2.KeyPoint_convert(pts, size=self.keypoint_size)
        for kp in kps:  # upright (KeyPoint_convert sets angle -1)
            kp.angle = 0.0
        kps, desc = self._describer.compute(gray, kps)
        if desc is None or len(kps) == 0:
            return none
        desc = np.ascontiguousarray(desc, dtype=self._dtype)
        if len(kps) == len(pts):
            return np.arange(len(pts), dtype=np.int64), desc
        # the describer dropped border points and kept the others in order, at their positions
        kept = cv2.KeyPoint_convert(kps).reshape(-1, 2).astype(np.float32)
        idx = np.flatnonzero(np.isin(pts.view(np.uint64).ravel(), kept.view(np.uint64).ravel()))
        if len(idx) != len(kept):  # not a subsequence of the input (an OpenCV change): refuse
            raise VmrtError(f"feature extractor {self.method}: the describer returned {len(kept)} keypoints "
                            f"that are not a subset of the {len(pts)} given")
        return idx.astype(np.int64), desc

    def extract(self, image: np.ndarray) -> Features:
        """Features of one uint8 gray or RGB image."""
        gray = to_gray(image, f"{self.method} extractor input")
        h, w = gray.shape
        if self.method == "orb":
            kps, desc = self._describer.detectAndCompute(gray, None)
            if desc is None or len(kps) == 0:
                kps, desc = (), np.zeros((0, self._dim), self._dtype)
            pts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
            return Features(pts, np.ascontiguousarray(desc, dtype=self._dtype), self.method, (w, h))
        corners = self.detect_corners(gray)
        idx, desc = self.describe(gray, corners)
        return Features(np.ascontiguousarray(corners[idx]), desc, self.method, (w, h))


#: method name -> factory(**params) of an extractor (an object with ``method`` and
#: ``extract(image) -> Features``); a package adds one with :func:`register_feature_method`
#: or the ``vmrt_feature_methods`` hook
FEATURE_METHODS: dict[str, Callable[..., FeatureExtractor]] = {
    m: (lambda method: lambda **params: FeatureExtractor(method, **params))(m) for m in BUILTIN_METHODS
}


def register_feature_method(name: str, factory: Callable[..., FeatureExtractor]) -> None:
    """Make ``make_extractor(name, **params)`` return ``factory(**params)`` (the last one wins)."""
    FEATURE_METHODS[name] = factory


def available_methods() -> list[str]:
    """The names :func:`make_extractor` accepts (built-in and registered)."""
    return list(FEATURE_METHODS)


def check_method_name(name: str) -> None:
    """VmrtError naming the valid feature methods if ``name`` is not one."""
    if name not in FEATURE_METHODS:
        raise VmrtError(f"unknown feature method {name!r} (valid: {', '.join(FEATURE_METHODS)})")


def make_extractor(method: str = DEFAULT_METHOD, **params) -> FeatureExtractor:
    """An extractor by name: ``gftt_orb`` (default), ``gftt_sift``, ``orb`` or a registered one.

    ``params`` are the factory's keyword arguments (for the built-in ones those of
    :class:`FeatureExtractor`: ``max_features``, ``quality_level``, ``min_distance``, ...).
    Unknown name -> VmrtError listing the valid ones.
    """
    check_method_name(method)
    return FEATURE_METHODS[method](**params)


@dataclass
class FeatureCache:
    """LRU cache of key-image features keyed by key-image id (computed once, compared often).

    ``get(key_id, image)`` extracts on a miss; ``image`` may be an array or a zero-argument
    callable returning one (so the image is only loaded on a miss).
    """

    extractor: FeatureExtractor
    max_size: int = 512
    _store: OrderedDict = field(default_factory=OrderedDict, repr=False)
    hits: int = 0
    misses: int = 0

    def get(self, key_id: Hashable, image: np.ndarray | Callable[[], np.ndarray]) -> Features:
        feats = self._store.get(key_id)
        if feats is not None:
            self._store.move_to_end(key_id)
            self.hits += 1
            return feats
        self.misses += 1
        img = image() if callable(image) else image
        feats = self.extractor.extract(img)
        self.put(key_id, feats)
        return feats

    def put(self, key_id: Hashable, feats: Features) -> None:
        if feats.method != self.extractor.method:
            raise VmrtError(
                f"FeatureCache: key image {key_id!r} has {feats.method} features, "
                f"cache holds {self.extractor.method}"
            )
        self._store[key_id] = feats
        self._store.move_to_end(key_id)
        while len(self._store) > self.max_size:
            self._store.popitem(last=False)

    def __contains__(self, key_id: Hashable) -> bool:
        return key_id in self._store

    def __len__(self) -> int:
        return len(self._store)

    def clear(self) -> None:
        self._store.clear()
