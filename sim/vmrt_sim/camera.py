"""The simulated camera's imperfections: sensor noise, motion blur, exposure and gain (fixed or
automatic), lens distortion. Pure functions on images and points, and :class:`CameraModel`, the
per-session state (auto-exposure, the noise generator, the distortion maps) that
:class:`vmrt_sim.core.Simulation` puts every rendered image through. Parameters:
:class:`vmrt_sim.params.CameraParams` (docs/sim.md, "The camera model").

One image, in the order a sensor sees the light:

1. motion: the scene rendered at n camera poses spread evenly over the exposure [t - T, t]
   (the head's real motion, from the simulation), averaged: E = 1/n sum_k R_k (the exposure's
   box integral; n from the image motion, :func:`blur_sample_count`);
2. optics: distortion moves every pixel, I(p_d) = E(undistort(p_d)) (OpenCV's plumb_bob
   model, :func:`distort_points`); the renders are wider than the image by a margin so that
   the distorted image has no empty border;
3. exposure: the signal s = E * (T / T_ref) * G * light, in DN (MuJoCo's lighting is linear,
   so a dimmer room is a scaled render);
4. noise: e = s / (G g1) electrons, g1 = 255 / full_well DN per electron at gain 1;
   DN = G g1 (e + n_shot + n_read), so var(DN) = G g1 s + (G g1 sigma_read)^2
   (:func:`noise_variance`; Poisson shot noise taken as Gaussian of variance e);
5. the converter: rounded and clipped to 0..255;
6. auto-exposure, from this image for the next: log2(T G) += speed log2(target / mean),
   the exposure time first (up to max_time), then the gain (up to max_gain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vmrt.errors import VmrtError

from .params import CameraParams, ExposureParams


# ---------------------------------------------------------------------------- noise
def noise_variance(signal: np.ndarray | float, gain: float, full_well_e: float, read_noise_e: float):
    """Variance (DN^2) of a pixel of noiseless value ``signal`` DN at analog ``gain``: shot + read noise."""
    g = gain * 255.0 / full_well_e  # DN per electron at this gain
    return g * np.maximum(signal, 0.0) + (g * read_noise_e) ** 2


def add_sensor_noise(signal: np.ndarray, gain: float, full_well_e: float, read_noise_e: float,
                     rng: np.random.Generator) -> np.ndarray:
    """``signal`` (float32 DN) plus shot and read noise of :func:`noise_variance` (float32)."""
    sd = np.sqrt(noise_variance(signal, gain, full_well_e, read_noise_e)).astype(np.float32)
    return signal + sd * rng.standard_normal(signal.shape, dtype=np.float32)


def quantize(signal: np.ndarray) -> np.ndarray:
    """The analog-to-digital converter: round, clip to 0..255, uint8."""
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------- exposure
@dataclass(frozen=True)
class ExposureState:
    """The exposure of the next image: time (s) and analog gain."""

    time_s: float
    gain: float

    def scale(self, p: ExposureParams) -> float:
        """Signal per rendered DN: (T / T_ref) G light."""
        return self.time_s / p.reference_time_s * self.gain * p.light


def auto_exposure_step(state: ExposureState, mean: float, p: ExposureParams) -> ExposureState:
    """One auto-exposure update from an image of mean gray ``mean`` (DN) taken at ``state``.

    The exposure product E = T G moves by ``speed`` of the error in EV (log2(target / mean)),
    then is split: time up to ``max_time_s``, the rest as gain (1 .. ``max_gain``).
    """
    ev_error = math.log2(p.target / max(mean, 0.5))
    e = state.time_s * state.gain * 2.0 ** (p.speed * ev_error)
    e_min, e_max = 1e-5, p.max_time_s * p.max_gain
    e = min(max(e, e_min), e_max)
    t = min(e, p.max_time_s)
    return ExposureState(t, max(1.0, e / t))


# ---------------------------------------------------------------------------- distortion
def distort_points(pts: np.ndarray, K: np.ndarray, D) -> np.ndarray:
    """Pinhole pixels -> distorted pixels with plumb_bob D = (k1, k2, p1, p2, k3) (OpenCV's model)."""
    k1, k2, p1, p2, k3 = (list(D) + [0.0] * 5)[:5]
    P = np.asarray(pts, np.float64).reshape(-1, 2)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x, y = (P[:, 0] - cx) / fx, (P[:, 1] - cy) / fy
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def undistort_points(pts: np.ndarray, K: np.ndarray, D) -> np.ndarray:
    """Distorted pixels -> pinhole pixels (the inverse of :func:`distort_points`), (N, 2) float64."""
    from vmrt.memory.build import undistort_points as undistort  # the one the vision inputs use

    return undistort(pts, K, D)


def distortion_margin(K: np.ndarray, D, size: tuple[int, int]) -> int:
    """Pixels the pinhole render must extend beyond the image so that every distorted pixel
    sees a rendered one."""
    w, h = size
    xs, ys = np.arange(0, w, 4.0), np.arange(0, h, 4.0)
    border = np.concatenate([np.stack([xs, np.zeros_like(xs)], 1), np.stack([xs, np.full_like(xs, h - 1)], 1),
                             np.stack([np.zeros_like(ys), ys], 1), np.stack([np.full_like(ys, w - 1), ys], 1),
                             [[w - 1, h - 1]]])
    u = undistort_points(border, K, D)
    over = max(0.0, float(-u.min(axis=0).min()), float(u[:, 0].max() - (w - 1)), float(u[:, 1].max() - (h - 1)))
    return int(math.ceil(over)) + 2


def distortion_maps(K: np.ndarray, D, size: tuple[int, int], margin: int) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps: for every pixel of the distorted (w, h) image, where it lies in the pinhole
    render that extends ``margin`` px beyond the image on every side."""
    w, h = size
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    u = undistort_points(np.stack([gx.ravel(), gy.ravel()], 1), K, D) + margin
    return u[:, 0].reshape(h, w).astype(np.float32), u[:, 1].reshape(h, w).astype(np.float32)


# ---------------------------------------------------------------------------- blur
def exposure_offsets(exposure_s: float, n: int) -> np.ndarray:
    """Times (s, <= 0, relative to the image's stamp at the exposure's end) of n sub-renders
    spread evenly over the exposure, the first at its start and the last at its end."""
    if n <= 1:
        return np.zeros(1)
    return -exposure_s * (1.0 - np.arange(n) / (n - 1))


def image_motion_px(T_a: np.ndarray, T_b: np.ndarray, K: np.ndarray, size: tuple[int, int],
                    depth: float = 1.0) -> float:
    """Largest displacement (px) between camera poses T_a and T_b (world <- optical) of the points
    seen by camera a at ``depth`` m through the image's corners, edge midpoints and centre."""
    w, h = size
    px = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1], [w / 2, 0], [w / 2, h - 1], [0, h / 2],
                   [w - 1, h / 2], [w / 2, h / 2]], float)
    rays = np.c_[(px[:, 0] - K[0, 2]) / K[0, 0], (px[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(px))] * depth
    X = (T_a[:3, :3] @ rays.T).T + T_a[:3, 3]
    Xb = (T_b[:3, :3].T @ (X - T_b[:3, 3]).T).T
    if np.any(Xb[:, 2] <= 1e-6):
        return float("inf")
    pb = np.c_[K[0, 0] * Xb[:, 0] / Xb[:, 2] + K[0, 2], K[1, 1] * Xb[:, 1] / Xb[:, 2] + K[1, 2]]
    return float(np.max(np.linalg.norm(pb - px, axis=1)))


def blur_sample_count(motion_px: float, step_px: float, max_samples: int) -> int:
    """Renders for an exposure whose image moves ``motion_px``: at most ``step_px`` apart, 1 for
    a still image, at most ``max_samples``."""
    if not math.isfinite(motion_px):
        return max_samples
    if motion_px < 0.25 * step_px:
        return 1
    return int(min(max_samples, max(2, math.ceil(motion_px / step_px) + 1)))


# ---------------------------------------------------------------------------- the model
class CameraModel:
    """A session's camera: turns the averaged render of one exposure into the published image.

    ``K`` and ``size`` (w, h) are the pinhole camera of the image (the distortion model's K);
    renders handed to :meth:`finish` must be ``render_size`` (wider by ``margin`` on every side
    when distortion is on). ``seed`` seeds the noise: the same seed and the same renders give the
    same images.
    """

    def __init__(self, params: CameraParams, K: np.ndarray, size: tuple[int, int], seed: int = 0) -> None:
        self.params = params
        self.K = np.asarray(K, float)
        self.size = (int(size[0]), int(size[1]))
        self.rng = np.random.default_rng([19, int(seed if params.seed is None else params.seed)])
        e = params.exposure
        self.state = ExposureState(e.time_s, e.gain)
        self.margin = 0
        self._maps = None
        if params.distortion.enabled:
            D = params.distortion.coefficients
            self.margin = distortion_margin(self.K, D, self.size)
            if self.margin > max(self.size):
                raise VmrtError(f"camera.distortion: coefficients {tuple(D)} bend the image too far "
                                f"(the render would need a {self.margin} px margin)")
            self._maps = distortion_maps(self.K, D, self.size, self.margin)

    @property
    def D(self) -> list[float]:
        """The distortion coefficients of the images (plumb_bob k1 k2 p1 p2 k3); empty = none."""
        return [float(c) for c in self.params.distortion.coefficients] if self.params.distortion.enabled else []

    @property
    def render_size(self) -> tuple[int, int]:
        return self.size[0] + 2 * self.margin, self.size[1] + 2 * self.margin

    @property
    def exposure_time(self) -> float:
        """The current exposure time (s): the blur's length in time."""
        return self.state.time_s

    def finish(self, render: np.ndarray) -> np.ndarray:
        """The image (uint8 RGB, ``size``) from the mean render of its exposure (``render_size``,
        any dtype), then the auto-exposure update for the next image."""
        p = self.params
        img = np.asarray(render, np.float32)
        if self._maps is not None:
            img = cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if p.exposure.enabled:
            img = img * np.float32(self.state.scale(p.exposure))
        if p.noise.enabled:
            img = add_sensor_noise(img, self.state.gain if p.exposure.enabled else 1.0, p.noise.full_well_e,
                                   p.noise.read_noise_e, self.rng)
        out = quantize(img)
        if p.exposure.enabled and p.exposure.auto:
            self.state = auto_exposure_step(self.state, float(out.mean()), p.exposure)
        return out
