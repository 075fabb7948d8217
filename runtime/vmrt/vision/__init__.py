"""vmrt.vision: features, matching, homographies (planar and virtual-plane) and decomposition.

A pure library (numpy + OpenCV, no bus). Frame conventions are stated once, in
:mod:`vmrt.vision.pose` (the front door: ``relative_pose``), and repeated in docs/vision.md.
Modules, bottom up: features, matching, camera, planar, epipolar, virtual_plane, homography,
decomposition, pose; tracking and synthetic beside them.
"""

from vmrt.vision.decomposition import Decomposition, decompose_homography
from vmrt.vision.epipolar import GroundMotionPrior
from vmrt.vision.features import (
    DEFAULT_METHOD,
    FeatureCache,
    FeatureExtractor,
    Features,
    load_features,
    make_extractor,
)
from vmrt.vision.homography import HomographyEstimate, estimate_homography
from vmrt.vision.matching import Matches, match_features
from vmrt.vision.pose import (
    RelativePose,
    constant_plane_poses,
    estimate_with_constant_plane,
    relative_pose,
)
from vmrt.vision.tracking import PointTracker, Tracks

__all__ = [
    "DEFAULT_METHOD",
    "Decomposition",
    "FeatureCache",
    "FeatureExtractor",
    "Features",
    "GroundMotionPrior",
    "HomographyEstimate",
    "Matches",
    "PointTracker",
    "RelativePose",
    "Tracks",
    "constant_plane_poses",
    "decompose_homography",
    "estimate_homography",
    "estimate_with_constant_plane",
    "load_features",
    "make_extractor",
    "match_features",
    "relative_pose",
]
