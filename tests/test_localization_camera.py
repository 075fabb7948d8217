"""The camera check of the localizer: an image of another size is rescaled to the memory's
camera when the aspect ratio matches, refused with one VmrtError line otherwise; an empty
image is the project's error, never a raw cv2.error."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from vmrt.errors import VmrtError
from vmrt.memory import Localizer
from vmrt.memory.build import Frame, build_memory
from vmrt.memory.localization import camera_map, memory_camera, scaled_K


@pytest.fixture(scope="module")
def corridor():
    """A straight corridor memory (31 frames every 0.1 m) and a query 5 cm and 0.05 rad off it."""
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    sim = Simulation(build_world("corridor", seed=0), mode="kinematic")
    K = sim.camera_intrinsics()
    frames = []
    for i, x in enumerate(np.arange(1.0, 4.01, 0.1)):
        img, T = sim.render_at(x, 1.0, 0.0)
        frames.append(Frame(0.2 * i, img, K, "leg", T))
    query, _ = sim.render_at(2.05, 1.1, 0.05)
    sim.close()
    mem = build_memory(frames)
    return mem, query, K


def test_memory_camera_and_the_map_of_a_resolution():
    from vmrt.memory.graph import KeyImage, VisualMemory
    from vmrt.vision import Features

    K = np.array([[540.0, 0, 319.5], [0, 540.0, 239.5], [0, 0, 1]])
    mem = VisualMemory("gftt_orb")
    f = Features(np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8), "gftt_orb", (640, 480))
    mem.add_key_image(KeyImage(0, "a", 0, f, K))
    cam = memory_camera(mem)
    assert cam.size == (640, 480) and np.allclose(cam.K, K)
    assert camera_map((640, 480), None, cam) is None and camera_map((640, 480), K, cam) is None
    A = camera_map((320, 240), None, cam)  # the same camera at half the resolution
    assert np.allclose(A, [[2, 0, 0.5], [0, 2, 0.5]])
    assert np.allclose(scaled_K(K, 0.5, 0.5), [[270, 0, 159.5], [0, 270, 119.5], [0, 0, 1]])  # centre (w - 1) / 2
    # a principal point elsewhere: the map moves the pixels onto the memory's
    K2 = K.copy()
    K2[0, 2] += 10
    A = camera_map((640, 480), K2, cam)
    assert np.allclose(A, [[1, 0, -10], [0, 1, 0]])
    for size, what in (((640, 360), "aspect"), ((0, 480), "empty"), ((480, 640), "aspect")):
        with pytest.raises(VmrtError, match=what) as e:
            camera_map(size, None, cam)
        assert "\n" not in str(e.value)


def test_other_resolutions_of_the_same_camera_localize_alike(corridor):
    mem, query, K = corridor
    loc = Localizer(mem)
    ref = loc.localize(query)
    assert ref.localized and ref.rescaled_from is None
    for w, h in ((320, 240), (1280, 960)):
        img = cv2.resize(query, (w, h), interpolation=cv2.INTER_AREA if w < 640 else cv2.INTER_LINEAR)
        r = loc.localize(img)
        assert r.rescaled_from == (w, h) and r.key_id == ref.key_id, (w, h, r.key_id, ref.key_id)
        r = loc.localize(img, K=scaled_K(K, w / 640, h / 480))  # the same, with its intrinsics given
        assert r.key_id == ref.key_id
    # features (the perception node's) must come from an image of the memory's size: descriptors
    # do not rescale; with the intrinsics alone differing, their points are mapped
    small = cv2.resize(query, (320, 240), interpolation=cv2.INTER_AREA)
    with pytest.raises(VmrtError, match="features of a 320 x 240 image, the memory's key images are 640 x 480"):
        loc.localize(features=loc.extractor.extract(small))
    f = loc.extractor.extract(query)
    K2 = K.copy()
    K2[0, 2] -= 4.0  # the principal point 4 px to the left: every point must move 4 px right
    shifted = type(f)(f.keypoints - np.float32([4.0, 0.0]), f.descriptors, f.method, f.image_size)
    r = loc.localize(features=shifted, K=K2)
    assert r.key_id == ref.key_id and r.rescaled_from is None


def test_another_aspect_ratio_or_an_empty_image_is_refused(corridor):
    mem, query, _ = corridor
    loc = Localizer(mem)
    with pytest.raises(VmrtError, match=r"640 x 360 pixels, the memory's camera 640 x 480"):
        loc.localize(np.ascontiguousarray(query[60:420]))
    for empty in (np.zeros((0, 640, 3), np.uint8), np.zeros((480, 0), np.uint8), np.zeros((0, 0), np.uint8)):
        with pytest.raises(VmrtError, match="empty image"):
            loc.localize(empty)
    with pytest.raises(VmrtError, match="uint8"):
        loc.localize(np.zeros((480, 640, 4), np.uint8))
    # a blank image of the right size: nothing to match, a result
    r = loc.localize(np.zeros((480, 640, 3), np.uint8))
    assert not r.localized and r.confidence == 0.0
