"""Synthetic features without rendering: 3D landmarks with fixed descriptors, projected.

For tests and benchmarks of the memory pipeline (matching, homography, Algorithm 2,
retrieval, building) where rendering would be too slow: a world is a cloud of 3D
landmarks (on corridor-like walls plus clutter), each with its own random binary
descriptor (ORB-sized, 32 bytes). A camera pose gives :class:`Features` of method
``gftt_orb``: the landmarks in front of the camera inside the image, projected with K,
with pixel noise and a few flipped descriptor bits. No occlusion is modelled.

Camera: the optical frame (z forward, x right, y down) at height ``height`` above the
ground, looking horizontally along the base yaw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmrt.transforms import R_BODY_OPTICAL, planar_pose

DEFAULT_K = np.array([[554.0, 0.0, 320.0], [0.0, 554.0, 240.0], [0.0, 0.0, 1.0]])


def T_world_camera_at(x: float, y: float, yaw: float, height: float = 0.5) -> np.ndarray:
    """Optical-frame pose of a camera on a base at (x, y, yaw) (world z up), looking along
    the base's x axis: ``planar_pose(x, y, yaw, height)`` with the optical axes."""
    T = planar_pose(x, y, yaw, height)
    T[:3, :3] = T[:3, :3] @ R_BODY_OPTICAL
    return T


@dataclass
class LandmarkWorld:
    """3D landmarks (world frame, m) with one 32-byte descriptor each."""

    points: np.ndarray       # (P, 3)
    descriptors: np.ndarray  # (P, 32) uint8
    saliency: np.ndarray | None = None  # (P,) detector response; the strongest are kept

    def __post_init__(self) -> None:
        if self.saliency is None:
            self.saliency = np.random.default_rng(len(self.points)).random(len(self.points))

    @classmethod
    def corridor(cls, length: float = 12.0, width: float = 3.0, n: int = 6000, seed: int = 0,
                 x0: float = -2.0) -> LandmarkWorld:
        """Points on two side walls, an end wall and scattered clutter."""
        rng = np.random.default_rng(seed)
        n_wall = int(n * 0.4)
        xs = rng.uniform(x0, x0 + length, n_wall)
        zs = rng.uniform(0.0, 2.5, n_wall)
        side = np.where(rng.random(n_wall) < 0.5, -width / 2, width / 2)
        walls = np.stack([xs, side, zs], 1)
        n_end = int(n * 0.1)
        ends = np.stack([np.where(rng.random(n_end) < 0.5, x0, x0 + length),
                         rng.uniform(-width / 2, width / 2, n_end), rng.uniform(0, 2.5, n_end)], 1)
        n_cl = n - n_wall - n_end
        clutter = np.stack([rng.uniform(x0, x0 + length, n_cl),
                            rng.uniform(-width / 2, width / 2, n_cl), rng.uniform(0, 2.5, n_cl)], 1)
        # keep clutter off the robot's strip around y = 0 up to 1.2 m height
        keep = (np.abs(clutter[:, 1]) > 0.6) | (clutter[:, 2] > 1.2)
        pts = np.concatenate([walls, ends, clutter[keep]])
        desc = rng.integers(0, 256, (len(pts), 32), dtype=np.uint8)
        return cls(pts, desc)

    @classmethod
    def room(cls, size: float = 8.0, n: int = 6000, seed: int = 0) -> LandmarkWorld:
        """Points on four walls of a square room centred at the origin, plus a few pillars."""
        rng = np.random.default_rng(seed)
        h = size / 2
        t = rng.uniform(-h, h, n)
        z = rng.uniform(0.0, 2.5, n)
        wall = rng.integers(0, 4, n)
        pts = np.where(wall[:, None] == 0, np.stack([t, np.full(n, h), z], 1),
              np.where(wall[:, None] == 1, np.stack([t, np.full(n, -h), z], 1),
              np.where(wall[:, None] == 2, np.stack([np.full(n, h), t, z], 1),
                       np.stack([np.full(n, -h), t, z], 1))))
        desc = rng.integers(0, 256, (len(pts), 32), dtype=np.uint8)
        return cls(pts, desc)

    def features(self, T_world_camera: np.ndarray, K: np.ndarray = DEFAULT_K, *,
                 rng: np.random.Generator, max_features: int = 500, noise_px: float = 0.3,
                 flip_bits: int = 6, size: tuple[int, int] = (640, 480)):
        """Features seen from ``T_world_camera`` (see the module docstring)."""
        from vmrt.vision.features import Features

        R, t = T_world_camera[:3, :3], T_world_camera[:3, 3]
        pc = (self.points - t) @ R  # camera frame: R^T (p - t)
        front = pc[:, 2] > 0.2
        uvw = pc[front] @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        w, h = size
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        idx = np.flatnonzero(front)[inside]
        uv = uv[inside]
        depth = pc[idx, 2]
        near = depth < 8.0
        idx, uv = idx[near], uv[near]
        if len(idx) > max_features:  # like a corner detector: the strongest responses
            sal = self.saliency[idx] / (1.0 + 0.1 * pc[idx, 2])
            sel = np.sort(np.argsort(-sal, kind="stable")[:max_features])
            idx, uv = idx[sel], uv[sel]
        kp = (uv + rng.normal(0, noise_px, uv.shape)).astype(np.float32)
        desc = self.descriptors[idx].copy()
        if flip_bits:
            bits = np.unpackbits(desc, axis=1)
            for r in range(len(bits)):
                bits[r, rng.choice(256, flip_bits, replace=False)] ^= 1
            desc = np.packbits(bits, axis=1)
        return Features(kp, desc, "gftt_orb", (w, h))


@dataclass
class SyntheticFrame:
    """A teach frame carrying precomputed features (no image)."""

    stamp: float
    features: object
    K: np.ndarray
    branch: str
    T_world_camera: np.ndarray
    image: None = None


def teach_frames(world: LandmarkWorld, waypoints: list[tuple[float, float, float]], *,
                 branch: str, step: float = 0.1, seed: int = 0, t0: float = 0.0,
                 K: np.ndarray = DEFAULT_K) -> list[SyntheticFrame]:
    """Frames every ``step`` metres along a polyline of (x, y, yaw) waypoints."""
    rng = np.random.default_rng(seed)
    out = []
    stamp = t0
    for (xa, ya, ya_), (xb, yb, yb_) in zip(waypoints, waypoints[1:]):
        dist = float(np.hypot(xb - xa, yb - ya))
        n = max(1, int(np.ceil(dist / step)))
        for i in range(n):
            s = i / n
            T = T_world_camera_at(xa + s * (xb - xa), ya + s * (yb - ya), ya_ + s * (yb_ - ya_))
            out.append(SyntheticFrame(stamp, world.features(T, K, rng=rng), K, branch, T))
            stamp += 0.2
    xb, yb, yawb = waypoints[-1]
    T = T_world_camera_at(xb, yb, yawb)
    out.append(SyntheticFrame(stamp, world.features(T, K, rng=rng), K, branch, T))
    return out
