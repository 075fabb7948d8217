"""Building a visual memory from a teach run (the paper assumes it given; we build it).

Input: teach frames in capture order, each with an image, the intrinsics K, a stamp, the
branch it was taught on and optionally a ground-truth pose (kept for evaluation only).
Any object with attributes ``stamp, image, K, branch`` (and optionally
``T_world_camera``, and ``D``: the image's distortion, whose keypoints are then undistorted with
:func:`undistort_points`, as perception's points are) works: ``vmrt_sim.teach.TeachFrame``, or :class:`Frame` from
:func:`frames_from_folder`. A frame with a non-None ``features`` attribute is used as is
(no extraction; ``image`` may then be None).

1. Key-image selection, per branch: the first frame is a key image; then every frame is
   matched against the last key image and, when the matched fraction
   n_matches / min(N_key, N_frame) falls under ``keyframe_fraction`` (or the matches fall
   to ``min_matches`` or fewer), the frame BEFORE it becomes the next key image (so that
   consecutive key images still overlap by at least the threshold), or the frame itself
   if it directly follows the last key image. The last frame closes the branch.
2. Chaining: consecutive key images of a branch get a ``chain`` edge, measured (matches,
   homography decomposition -> theta_u_y) for eq. (1).
3. Junction matching: a branch's first key image is entered from the best-matching key
   image of every other branch (edge other -> first) and its last key image leads into the
   best-matching key image of every other branch (edge last -> other), when that pair has
   at least ``junction_min_matches`` verified matches, a matched fraction of at least
   ``junction_min_fraction``, and the edge can be walked (its end
   is not behind its start: t_z >= -0.25 ||t||; of the 3 best-matching, the first that
   passes). These are the ``junction`` edges.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from vmrt.errors import VmrtError

from .graph import EdgeMeasurement, KeyImage, VisualMemory
from .localization import compare_features, safe_match


@dataclass
class Frame:
    """One teach frame (the fields the builder reads)."""

    stamp: float
    image: np.ndarray
    K: np.ndarray
    branch: str = "main"
    T_world_camera: np.ndarray | None = None
    D: tuple[float, ...] = ()  # distortion (plumb_bob k1 k2 p1 p2 k3) of ``image``; empty = none


def undistort_points(points: np.ndarray, K: np.ndarray, D: Sequence[float]) -> np.ndarray:
    """Distorted pixels -> the pinhole pixels of ``K`` ((N, 2) float64), for OpenCV's plumb_bob
    ``D`` = (k1, k2, p1, p2, k3) (empty or zeros: unchanged). The vision core works on pinhole
    points: the key images' keypoints (frames with a ``D``) and perception's points both go
    through this one function, so they agree."""
    import cv2

    P = np.asarray(points, np.float64).reshape(-1, 2)
    if len(P) == 0 or not any(D):
        return P.copy()
    K = np.asarray(K, np.float64).reshape(3, 3)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-8)  # to convergence (px), not 5 steps
    return cv2.undistortPoints(P.reshape(-1, 1, 2), K, np.asarray(D, np.float64), P=K, criteria=crit).reshape(-1, 2)


@dataclass(frozen=True)
class BuildParams:
    """Parameters of :func:`build_memory`.

    Attributes:
        feature_method: extractor name (``vmrt.vision.features.make_extractor``).
        keyframe_fraction: matched fraction to the last key image under which a new key
            image is taken.
        min_matches: a new key image is also taken when matches fall to this or fewer.
        mu: matches needed to compute a homography for an edge (paper: > 8).
        junction_min_matches: verified matches needed for a junction edge.
        junction_min_fraction: and matched fraction n / min(N_a, N_b) needed (guards
            against look-alike views far apart).
        keep_images: store the key images themselves (for plotting, servoing displays).
        homography_method: "virtual_plane" or "planar" for the edge measurements.
    """

    feature_method: str = "gftt_orb"
    keyframe_fraction: float = 0.45
    min_matches: int = 40
    mu: int = 8
    junction_min_matches: int = 25
    junction_min_fraction: float = 0.3
    keep_images: bool = True
    homography_method: str = "virtual_plane"


def _group_by_branch(frames: Sequence[Any]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for i, f in enumerate(frames):
        for attr in ("image", "K", "stamp"):
            if attr == "image" and getattr(f, "features", None) is not None:
                continue
            if not hasattr(f, attr):
                raise VmrtError(f"teach frame {i}: missing attribute {attr!r}")
        out.setdefault(str(getattr(f, "branch", "main") or "main"), []).append(f)
    return out


def select_key_frames(feats: Sequence[Any], *, keyframe_fraction: float, min_matches: int,
                      match: Callable[[Any, Any], int]) -> list[int]:
    """Indices of the key frames of one branch (step 1 of the module docstring)."""
    if not feats:
        return []
    keys = [0]
    i = 1
    while i < len(feats):
        last = keys[-1]
        n = match(feats[i], feats[last])
        denom = max(1, min(len(feats[i].keypoints), len(feats[last].keypoints)))
        if n / denom < keyframe_fraction or n <= min_matches:
            pick = i - 1 if i - 1 > last else i
            keys.append(pick)
            i = pick + 1
            continue
        i += 1
    if keys[-1] != len(feats) - 1:
        keys.append(len(feats) - 1)
    return keys


def build_memory(frames: Sequence[Any], params: BuildParams | None = None, *,
                 extractor: Any | None = None, meta: dict[str, Any] | None = None,
                 log: Callable[[str], None] | None = None,
                 progress: Callable[[int, int], None] | None = None) -> VisualMemory:
    """A visual memory from teach frames (see the module docstring); ``progress(done,
    total)`` is called as the frames' features are extracted (the bulk of the time)."""
    from vmrt.vision.features import make_extractor

    params = params or BuildParams()
    if not frames:
        raise VmrtError("memory build: no teach frames")
    extractor = extractor or make_extractor(params.feature_method)
    t0 = time.perf_counter()
    say = log or (lambda s: None)
    mem = VisualMemory(extractor.method, meta={
        **(meta or {}),
        "build": {**params.__dict__, "frames": len(frames)},
    })
    groups = _group_by_branch(frames)

    def count(fa: Any, fb: Any) -> int:
        return safe_match(fa, fb).count

    done = 0

    def features_of(f: Any) -> Any:
        nonlocal done
        out = f.features if getattr(f, "features", None) is not None else extractor.extract(np.asarray(f.image))
        D = getattr(f, "D", None)
        if getattr(f, "features", None) is None and D is not None and np.any(np.asarray(D, float)):
            out = replace(out, keypoints=undistort_points(out.keypoints, f.K, D).astype(np.float32))
        done += 1
        if progress is not None:
            progress(done, len(frames))
        return out

    for branch, fr in groups.items():
        feats = [features_of(f) for f in fr]
        idx = select_key_frames(feats, keyframe_fraction=params.keyframe_fraction,
                                min_matches=params.min_matches, match=count)
        prev: int | None = None
        for j, i in enumerate(idx):
            f = fr[i]
            T = getattr(f, "T_world_camera", None)
            k = mem.add_key_image(KeyImage(
                id=mem.next_id(), branch=branch, index=j, features=feats[i], K=np.asarray(f.K),
                image=np.asarray(f.image) if params.keep_images and f.image is not None else None,
                stamp=float(f.stamp), T_world_camera=None if T is None else np.asarray(T),
            ))
            if prev is not None:
                mem.add_edge(prev, k.id, measure_edge(mem, prev, k.id, params, "chain"))
            prev = k.id
        say(f"branch {branch}: {len(fr)} frames -> {len(idx)} key images")
    n_j = connect_junctions(mem, params)
    say(f"junctions: {n_j} edges")
    mem.meta["build"]["seconds"] = round(time.perf_counter() - t0, 3)
    return mem


def measure_edge(mem: VisualMemory, a: int, b: int, params: BuildParams, kind: str) -> EdgeMeasurement:
    """Matches and theta_u_y between key images a (current-image role) and b, for eq. (1)."""
    ka, kb = mem.key(a), mem.key(b)
    p = compare_features(ka.features, kb.features, kb.K, key_id=b, mu=params.mu,
                         method=params.homography_method)
    theta = p.theta_u_y if np.isfinite(p.theta_u_y) else 0.0
    return EdgeMeasurement(n_matches=p.n_matches, theta_u_y=float(theta), kind=kind, t_a_b=p.t_a_b)


def _followable(m: EdgeMeasurement) -> bool:
    """b is not substantially behind a: t_z >= -0.25 ||t|| (sideways steps are fine)."""
    if m.t_a_b is None:
        return False
    t = np.asarray(m.t_a_b)
    return bool(t[2] >= -0.25 * np.linalg.norm(t))


def connect_junctions(mem: VisualMemory, params: BuildParams) -> int:
    """Step 3 of the module docstring; returns the number of junction edges added."""
    branches = mem.branches()
    added = 0
    for name, ids in branches.items():
        ends = [(ids[0], "enter"), (ids[-1], "leave")] if len(ids) > 1 else [(ids[0], "enter"), (ids[0], "leave")]
        for other, oids in branches.items():
            if other == name:
                continue
            for end, role in ends:
                fe = mem.key(end).features
                counts = [safe_match(fe, mem.key(o).features).count for o in oids]
                for j in np.argsort(counts, kind="stable")[::-1][:3]:
                    denom = max(1, min(len(fe.keypoints), len(mem.key(oids[int(j)]).features.keypoints)))
                    if counts[j] < params.junction_min_matches:
                        break
                    if counts[j] / denom < params.junction_min_fraction:
                        continue
                    o = oids[int(j)]
                    a, b = (o, end) if role == "enter" else (end, o)
                    if mem.graph.has_edge(a, b):
                        break
                    m = measure_edge(mem, a, b, params, "junction")
                    if not _followable(m):
                        continue  # b is behind a: not a junction one can walk through
                    mem.add_edge(a, b, m)
                    added += 1
                    break
    return added


_NUM = re.compile(r"(\d+(?:\.\d+)?)")


def frames_from_folder(folder: str | Path, K: np.ndarray, *, branch: str | None = None,
                       fps: float | None = None) -> list[Frame]:
    """Teach frames from a folder of images (PNG/JPG), sorted by name.

    Stamps: the last number in the file name (e.g. ``frame_12.350.png`` -> 12.35 s), or
    index / fps when ``fps`` is given. Sub-folders are branches (one level), otherwise the
    whole folder is one branch named ``branch`` or the folder's name.
    """
    import cv2

    folder = Path(folder)
    if not folder.is_dir():
        raise VmrtError(f"{folder}: not a folder of images")
    subdirs = sorted(p for p in folder.iterdir() if p.is_dir())
    groups: Iterable[tuple[str, Path]] = (
        [(p.name, p) for p in subdirs] if subdirs else [(branch or folder.name, folder)]
    )
    frames = []
    for bname, d in groups:
        files = sorted(p for p in d.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
        for i, p in enumerate(files):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise VmrtError(f"{p}: unreadable image")
            if fps:
                stamp = i / fps
            else:
                nums = _NUM.findall(p.stem)
                stamp = float(nums[-1]) if nums else float(i)
            frames.append(Frame(stamp, cv2.cvtColor(img, cv2.COLOR_BGR2RGB), K, bname))
    if not frames:
        raise VmrtError(f"{folder}: no images (.png, .jpg) found")
    return frames
