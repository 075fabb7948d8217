"""The simulator's camera model (vmrt_sim.camera), measured against its definitions: sensor
noise variance at a gain, motion blur length against the head's speed and the exposure time,
auto-exposure, distortion round trip and its agreement between perception and the memory."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vmrt_sim.camera import (
    CameraModel,
    ExposureState,
    add_sensor_noise,
    auto_exposure_step,
    distort_points,
    noise_variance,
    quantize,
    undistort_points,
)
from vmrt_sim.params import NAO_FULL_WELL_E, NAO_READ_NOISE_E, CameraParams, ExposureParams, SimParams

K = np.array([[543.6, 0, 319.5], [0, 543.6, 239.5], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def world():
    from vmrt_sim.worlds import build_world

    return build_world("corridor", seed=0)


def test_everything_is_off_unless_asked(world):
    from vmrt_sim.core import Simulation

    assert SimParams().camera is None and not CameraParams().active
    with Simulation(world, mode="kinematic", camera=CameraParams()) as a, Simulation(world, mode="kinematic") as b:
        assert a.camera is None and a.camera_distortion() == []
        assert np.array_equal(a.render_at(3, 1, 0)[0], b.render_at(3, 1, 0)[0])


def test_nao_noise_figures_come_from_its_published_snr_and_dynamic_range():
    assert 10 * math.log10(NAO_FULL_WELL_E) == pytest.approx(37.0)  # SNR_max = sqrt(full well)
    assert 20 * math.log10(NAO_FULL_WELL_E / NAO_READ_NOISE_E) == pytest.approx(70.0)


@pytest.mark.parametrize("gain,level", [(1.0, 100.0), (4.0, 60.0), (8.0, 20.0)])
def test_noise_variance_at_a_gain_matches_its_definition(gain, level):
    """var = G g1 s + (G g1 sigma_read)^2 with g1 = 255 / full well; + 1/12 from rounding."""
    rng = np.random.default_rng(0)
    flat = np.full((400, 400, 3), level, np.float32)
    out = quantize(add_sensor_noise(flat, gain, NAO_FULL_WELL_E, NAO_READ_NOISE_E, rng)).astype(float)
    g = gain * 255 / NAO_FULL_WELL_E
    want = g * level + (g * NAO_READ_NOISE_E) ** 2 + 1 / 12
    assert want == pytest.approx(float(noise_variance(level, gain, NAO_FULL_WELL_E, NAO_READ_NOISE_E)) + 1 / 12)
    assert out.mean() == pytest.approx(level, abs=0.05)
    assert out.var() == pytest.approx(want, rel=0.03)


def test_noise_is_deterministic_for_a_seed_and_scales_with_the_exposure_gain():
    flat = np.full((120, 160, 3), 80, np.uint8)
    p = CameraParams(noise={"enabled": True}, exposure={"enabled": True, "gain": 4.0, "time_s": 1 / 240})
    a, b = CameraModel(p, K, (160, 120), seed=3), CameraModel(p, K, (160, 120), seed=3)
    c = CameraModel(p, K, (160, 120), seed=4)
    ia, ib, ic = a.finish(flat), b.finish(flat), c.finish(flat)
    assert np.array_equal(ia, ib) and not np.array_equal(ia, ic)
    # exposure: signal = render x (T / T_ref) x G = 80 x 0.25 x 4; the noise at gain 4
    assert ia.mean() == pytest.approx(80.0, abs=0.2)
    assert ia.astype(float).var() == pytest.approx(float(noise_variance(80.0, 4.0, NAO_FULL_WELL_E,
                                                                        NAO_READ_NOISE_E)) + 1 / 12, rel=0.08)
    assert np.array_equal(CameraModel(p.model_copy(update={"seed": 7}), K, (160, 120), seed=3).finish(flat),
                          CameraModel(p.model_copy(update={"seed": 7}), K, (160, 120), seed=99).finish(flat))


def test_auto_exposure_settles_on_its_target_time_first_then_gain():
    p = ExposureParams(enabled=True, auto=True, target=100.0, speed=0.5)
    s = ExposureState(p.time_s, 1.0)
    render_mean = 25.0  # a dark room: 2 EV short of the target at the start exposure
    seen = []
    for _ in range(20):
        mean = min(255.0, render_mean * s.scale(p))
        s = auto_exposure_step(s, mean, p)
        seen.append(s)
    assert render_mean * s.scale(p) == pytest.approx(100.0, rel=0.01)
    assert s.time_s == pytest.approx(p.max_time_s) and s.gain == pytest.approx(2.0, rel=0.02)
    assert all(x.gain == 1.0 for x in seen if x.time_s < p.max_time_s - 1e-12)
    # brighter than the target: shorter exposures at gain 1
    s = auto_exposure_step(ExposureState(p.time_s, 1.0), 200.0, p)
    assert s.time_s < p.time_s and s.gain == 1.0


def _fit_box_length(sharp: np.ndarray, blurred: np.ndarray, region) -> tuple[float, float]:
    """The horizontal box length (px) whose blur of ``sharp`` best matches ``blurred`` in
    ``region`` (rows, cols), either direction; returns (length, rms error)."""
    a = cv2.cvtColor(sharp, cv2.COLOR_RGB2GRAY).astype(np.float32)
    b = cv2.cvtColor(blurred, cv2.COLOR_RGB2GRAY).astype(np.float32)
    best = (0.0, float("inf"))
    for sign in (-1.0, 1.0):
        for L in np.arange(0.0, 16.01, 0.25):
            acc = np.zeros_like(a)
            shifts = np.linspace(0.0, L, 41)
            for s in shifts:
                M = np.float32([[1, 0, sign * s], [0, 1, 0]])
                acc += cv2.warpAffine(a, M, (a.shape[1], a.shape[0]), flags=cv2.INTER_LINEAR)
            err = float(np.sqrt(np.mean((acc[region] / len(shifts) - b[region]) ** 2)))
            if err < best[1]:
                best = (float(L), err)
    return best


def test_blur_length_follows_the_head_speed_and_the_exposure_time(world):
    """Turning in place at wz, the image at the centre moves f wz T during an exposure of T s:
    the blurred image is the sharp one smeared by a box of that length (fitted to 0.75 px)."""
    from vmrt_sim.core import Simulation

    wz = 0.5
    region = (slice(200, 280), slice(240, 400))
    lengths = {}
    for T in (1 / 60, 1 / 30):
        cam = CameraParams(blur={"enabled": True}, exposure={"time_s": T, "max_time_s": 1 / 30})
        with Simulation(world, mode="kinematic", sway=False, camera=cam) as sim:
            sim.reset(5.0, 1.0, 0.0)
            sim.set_base_velocity(0.0, 0.0, wz)
            for _ in range(20):
                sim.step(0.01)
            blurred = sim.render_camera()
            motion, n = sim.last_blur
            x, y, yaw = sim.base_pose()
        with Simulation(world, mode="kinematic", sway=False) as ref:
            sharp = ref.render_at(x, y, yaw)[0]
        want = K[0, 0] * wz * T
        L, err = _fit_box_length(sharp, blurred, region)
        assert n >= 3 and motion >= want
        assert L == pytest.approx(want, abs=0.75), (T, L, want, err)
        lengths[T] = L
    assert lengths[1 / 30] / lengths[1 / 60] == pytest.approx(2.0, rel=0.2)


def test_render_at_blurs_with_the_given_walk_and_is_still_otherwise(world):
    from vmrt_sim.core import Simulation

    cam = CameraParams(blur={"enabled": True})
    with Simulation(world, mode="kinematic", camera=cam) as sim, Simulation(world, mode="kinematic") as ref:
        still = sim.render_at(3, 1, 0)[0]
        assert sim.last_blur[1] == 1 and np.array_equal(still, ref.render_at(3, 1, 0)[0])
        walking, T = sim.render_at(3, 1, 0, sway_phase=0.5, velocity=(0.1, 0.0, 0.3))
        assert sim.last_blur[1] > 1 and not np.array_equal(walking, still)
        assert np.allclose(T, ref.render_at(3, 1, 0, sway_phase=0.5)[1])  # the pose at the exposure's end


@pytest.mark.parametrize("D", [(-0.06, 0.01, 0, 0, 0), (-0.25, 0.08, 0.001, -0.001, 0.0), (0.1, 0.0, 0, 0, 0)])
def test_distortion_round_trip_within_a_tenth_of_a_pixel(D):
    rng = np.random.default_rng(1)
    p = np.c_[rng.uniform(0, 639, 2000), rng.uniform(0, 479, 2000)]
    assert np.abs(undistort_points(distort_points(p, K, D), K, D) - p).max() < 0.1
    assert np.abs(distort_points(undistort_points(p, K, D), K, D) - p).max() < 0.1
    corner = distort_points(np.array([[0.0, 0.0]]), K, D)[0]
    assert np.linalg.norm(corner) > 1.0  # the corners move


def test_distorted_image_puts_the_scene_where_its_D_says(world):
    """Corners of the pinhole render, distorted with D, are found in the distorted render."""
    from vmrt_sim.core import Simulation

    cam = CameraParams(distortion={"enabled": True, "coefficients": (-0.2, 0.05, 0, 0, 0)})
    with Simulation(world, mode="kinematic", camera=cam) as sim, Simulation(world, mode="kinematic") as ref:
        D = sim.camera_distortion()
        assert D == [-0.2, 0.05, 0.0, 0.0, 0.0]
        img_d = sim.render_at(3, 1, 0.2)[0]
        img_u = ref.render_at(3, 1, 0.2)[0]
    c_u = cv2.goodFeaturesToTrack(cv2.cvtColor(img_u, cv2.COLOR_RGB2GRAY), 300, 0.01, 8).reshape(-1, 2)
    c_d = cv2.goodFeaturesToTrack(cv2.cvtColor(img_d, cv2.COLOR_RGB2GRAY), 600, 0.01, 8).reshape(-1, 2)
    want = distort_points(c_u, K, D)
    moved = np.linalg.norm(want - c_u, axis=1)
    nearest = np.min(np.linalg.norm(want[:, None, :] - c_d[None, :, :], axis=2), axis=1)
    found = nearest < 3.0
    assert found.mean() > 0.6 and np.median(nearest[found]) < 0.75, (found.mean(), np.median(nearest[found]))
    pinhole = np.min(np.linalg.norm(c_u[:, None, :] - c_d[None, :, :], axis=2), axis=1)
    assert np.mean(pinhole < 0.75) < 0.5 * np.mean(nearest < 0.75)  # where the pinhole render had them, mostly not
    assert np.percentile(moved, 90) > 8.0


def test_perception_points_and_key_images_are_undistorted_alike(world):
    """The same distorted image, with D: perception's points and the memory's key-image
    keypoints are the undistorted points of the image's corners, by the same function."""
    from vmrt import messages as m
    from vmrt.memory.build import BuildParams, Frame, build_memory
    from vmrt.memory.build import undistort_points as vision_undistort
    from vmrt_plugins.perception import Params, Perception
    from vmrt_sim.core import Simulation

    D = (-0.2, 0.05, 0.0, 0.0, 0.0)
    with Simulation(world, mode="kinematic", camera=CameraParams(distortion={"enabled": True,
                                                                             "coefficients": D})) as sim:
        img = sim.render_at(3, 1, 0.2)[0]
    msg = m.Image.from_array(img, K)
    raw = Perception(Params(tracking=False)).process(msg)
    msg.D = list(D)
    und = Perception(Params(tracking=False)).process(msg)
    assert np.allclose(und.points, vision_undistort(raw.points, K, D), atol=1e-3)
    assert np.abs(und.points - raw.points).max() > 5
    params = BuildParams(keep_images=False)
    k_raw = build_memory([Frame(0.0, img, K)], params).key(0).features.keypoints
    k_und = build_memory([Frame(0.0, img, K, D=D)], params).key(0).features.keypoints
    assert np.allclose(k_und, vision_undistort(k_raw, K, D), atol=1e-3)
    assert np.array_equal(np.asarray(undistort_points(raw.points, K, D)), vision_undistort(raw.points, K, D))


def test_the_sim_node_applies_the_camera_model_and_carries_D():
    from vmrt.testing import MockNode
    from vmrt_plugins.sim_mujoco import run as spec

    def images(camera):
        node = MockNode(spec, params={"world": "open_room", "realtime_factor": 0, "duration": 0.1,
                                      "camera": camera})
        node.start()
        node._thread.join(120)
        assert not node._thread.is_alive() and node.error is None, node.error
        return node.sent["image"]

    plain = images(None)
    assert all(i.D == [] for i in plain)
    dist = images({"distortion": {"enabled": True}, "noise": {"enabled": True}})
    assert [i.D for i in dist] == [[-0.06, 0.01, 0.0, 0.0, 0.0]] * len(plain)
    assert not np.array_equal(dist[-1].array(), plain[-1].array())


def test_every_effect_together_is_deterministic_for_a_seed(world):
    """Blur, distortion, exposure and noise in one Simulation: the same seed, the same image."""
    from vmrt_sim.core import Simulation

    def image(seed: int) -> np.ndarray:
        cam = CameraParams(noise={"enabled": True}, blur={"enabled": True}, exposure={"enabled": True, "auto": True},
                           distortion={"enabled": True}, seed=seed)
        with Simulation(world, mode="kinematic", camera=cam) as sim:
            return sim.render_at(3, 1, 0.2, sway_phase=0.3, velocity=(0.1, 0.0, 0.2))[0]

    a, b, c = image(5), image(5), image(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.5 < np.abs(a.astype(float) - c).mean() < 8  # only the noise differs
