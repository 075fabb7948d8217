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
        max_features: int = 300,
        quality_level: float = 0.005,
        min_distance: float = 7.0,
        block_size: int = 5,
        subpixel: bool = True,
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

    def detect_corners(self, gray: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners, (N, 2) float32, strongest first."""
        g = self.gftt
        pts = cv2.goodFeaturesToTrack(
            gray,
            maxCorners=g.max_corners,
            qualityLevel=g.quality_level,
            minDistance=g.min_distance,
            blockSize=g.block_size,
        )
        if pts is None:
            return np.zeros((0, 2), np.float32)
        pts = pts.reshape(-1, 1, 2).astype(np.float32)
        if g.subpixel:  # goodFeaturesToTrack returns whole pixels: refine to ~0.1 px
            cv2.cornerSubPix(gray, pts, (3, 3), (-1, -1), _SUBPIX_CRITERIA)
        return pts.reshape(-1, 2)

    def extract(self, image: np.ndarray) -> Features:
        """Features of one uint8 gray or RGB image."""
        gray = to_gray(image, f"{self.method} extractor input")
        h, w = gray.shape
        if self.method == "orb":
            kps, desc = self._describer.detectAndCompute(gray, None)
        else:
            corners = self.detect_corners(gray)
            kps = [cv2.KeyPoint(float(x), float(y), self.keypoint_size, 0.0) for x, y in corners]
            kps, desc = self._describer.compute(gray, kps)
        dim, dtype = (128, np.float32) if self.method == "gftt_sift" else (32, np.uint8)
        if desc is None or len(kps) == 0:
            return Features(
                np.zeros((0, 2), np.float32), np.zeros((0, dim), dtype), self.method, (w, h)
            )
        pts = np.array([kp.pt for kp in kps], dtype=np.float32).reshape(-1, 2)
        return Features(pts, np.ascontiguousarray(desc, dtype=dtype), self.method, (w, h))


BUILTIN_METHODS = ("gftt_orb", "gftt_sift", "orb")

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
