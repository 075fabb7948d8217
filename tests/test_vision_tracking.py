"""Pyramidal Lucas-Kanade tracking with forward-backward check (vmrt.vision.tracking)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vmrt.errors import VmrtError
from vmrt.vision import PointTracker
from vmrt.vision.synthetic import textured_image


def _shift(img, dx, dy):
    import cv2

    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(
        img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )


@pytest.fixture(scope="module")
def image():
    return textured_image(np.random.default_rng(3))


def test_tracks_follow_a_known_shift(image):
    tr = PointTracker(max_corners=200)
    t0 = tr.start(image)
    assert t0.count > 100 and t0.n_redetected == t0.count
    t1 = tr.update(_shift(image, 3.5, -2.0))
    kept = t1.status
    assert kept.sum() > 0.8 * t0.count
    start = {i: p for i, p in zip(t0.ids, t0.pts, strict=True)}
    d = np.array([t1.pts[k] - start[i] for k, i in enumerate(t1.ids) if kept[k]])
    assert np.median(np.abs(d - [3.5, -2.0]), axis=0).max() < 0.1
    assert len(set(t1.ids.tolist())) == t1.count


def test_forward_backward_check_drops_bad_tracks_and_redetects(image):
    tr = PointTracker(max_corners=200, min_tracks=150)
    t0 = tr.start(image)
    other = textured_image(np.random.default_rng(99))  # a different scene: LK cannot follow
    t1 = tr.update(other)
    assert t1.status.sum() < 0.2 * t0.count  # most tracks fail the forward-backward check
    assert t1.n_redetected > 0 and (~t1.status).sum() == t1.n_redetected
    assert t1.ids[~t1.status].min() > t0.ids.max()  # new ids


def test_tracker_takes_the_extractor_settings(image):
    from vmrt.vision import make_extractor

    tr = PointTracker(make_extractor(max_features=120))
    assert tr.max_corners == 120 and tr.min_tracks == 60
    assert tr.start(image).count <= 120


def test_given_points_and_bad_input(image):
    tr = PointTracker()
    pts = np.array([[100.0, 100.0], [300.0, 200.0]], np.float32)
    t0 = tr.start(image, pts)
    assert t0.count == 2 and np.array_equal(t0.pts, pts)
    with pytest.raises(VmrtError, match=r"\(N, 2\)"):
        tr.start(image, np.zeros((3, 3)))


def test_a_frame_of_another_size_restarts_tracking(image):
    tr = PointTracker(max_corners=150)
    t0 = tr.start(image)
    t1 = tr.update(image[:240, :320])  # no error: tracking starts over on the new size
    assert t1.count > 0 and not t1.status.any() and t1.n_redetected == t1.count
    assert t1.ids.min() > t0.ids.max()
    assert (t1.pts[:, 0] <= 319).all() and (t1.pts[:, 1] <= 239).all()
    t2 = tr.update(_shift(image[:240, :320], 1.0, 0.0))
    assert t2.status.sum() > 0.8 * t1.count  # and it tracks on at that size


def test_tracks_stay_describable_inside_the_extractor_margin(image):
    from vmrt.vision import make_extractor

    ex = make_extractor(max_features=400)
    tr = PointTracker(ex)
    assert tr.margin == ex.margin == 31 and tr.detector is ex and tr.max_corners == 400
    tracks = [tr.start(image)]
    for k in range(1, 6):  # drift right: points reach the border margin and end there
        tracks.append(tr.update(_shift(image, 6.0 * k, 0.0)))
    for t in tracks:
        assert 0 < t.count <= 400
        assert (t.pts >= 31).all() and (t.pts[:, 0] <= 639 - 31).all() and (t.pts[:, 1] <= 479 - 31).all()
    last = _shift(image, 30.0, 0.0)
    idx, desc = ex.describe(last, tracks[-1].pts)
    assert len(idx) == tracks[-1].count and desc.shape == (tracks[-1].count, 32) and desc.dtype == np.uint8
    assert not np.isin(tracks[0].ids, tracks[-1].ids).all()  # some tracks ended at the margin


@pytest.mark.parametrize("method,dim,dtype", [("gftt_orb", 32, np.uint8), ("gftt_sift", 128, np.float32)])
def test_describe_computes_what_extract_computes(image, method, dim, dtype):
    from vmrt.vision import make_extractor

    ex = make_extractor(method)
    f = ex.extract(image)
    idx, desc = ex.describe(image, f.keypoints)
    assert np.array_equal(idx, np.arange(len(f))) and desc.dtype == dtype and desc.shape == (len(f), dim)
    assert np.array_equal(desc, f.descriptors)  # the same descriptors at the same points


def test_describe_drops_border_points_and_says_which():
    from vmrt.vision import make_extractor

    img = textured_image(np.random.default_rng(5))
    ex = make_extractor()
    assert ex.margin == 31 and make_extractor("gftt_sift").margin == 0
    pts = np.array([[5.0, 5.0], [320.5, 240.25], [630.0, 100.0], [100.0, 200.0], [50.0, 470.0]], np.float32)
    idx, desc = ex.describe(img, pts)
    assert idx.tolist() == [1, 3] and desc.shape == (2, 32)
    ref_idx, ref = ex.describe(img, pts[[1, 3]])
    assert np.array_equal(desc, ref)
    idx, desc = ex.describe(img, np.zeros((0, 2), np.float32))
    assert idx.shape == (0,) and desc.shape == (0, 32)
    orb = make_extractor("orb")
    assert not orb.describes_points and ex.describes_points
    with pytest.raises(VmrtError, match="orb"):
        orb.describe(img, pts)


def test_start_detects_the_corners_the_extractor_finds(image):
    from vmrt.vision import make_extractor

    ex = make_extractor()  # what a key image gets: 300 corners, refined, described inside 31 px
    f = ex.extract(image)
    t = PointTracker(ex).start(image)
    d = np.linalg.norm(f.keypoints[:, None, :] - t.pts[None, :, :], axis=2).min(axis=1)
    assert np.mean(d < 0.01) > 0.9  # the same sub-pixel corners, up to the margin's effect


def test_redetection_keeps_survivors_and_avoids_them(image):
    tr = PointTracker(max_corners=200, min_tracks=180, min_distance=8.0)
    t0 = tr.start(image)
    changed = image.copy()
    changed[:, 320:] = textured_image(np.random.default_rng(11))[:, 320:]  # the right half changes
    t1 = tr.update(changed)
    kept = t1.status
    assert 0 < kept.sum() < t0.count and t1.n_redetected > 0 and t1.count <= 200
    assert set(t1.ids[kept].tolist()) <= set(t0.ids.tolist())
    new, old = t1.pts[~kept], t1.pts[kept]
    gap = np.linalg.norm(new[:, None, :] - old[None, :, :], axis=2).min(axis=1)
    assert gap.min() >= 8.0 - 1.0  # the disc mask is drawn on whole pixels
    t2 = tr.update(changed)  # enough tracks now: no re-detection, the same ids
    assert t2.n_redetected == 0 and np.array_equal(t2.ids, t1.ids)


def test_the_number_of_tracks_is_bounded(image):
    tr = PointTracker(max_corners=120, min_tracks=110)
    counts = [tr.start(image).count]
    for k in range(6):
        img = image if k % 2 else textured_image(np.random.default_rng(20 + k))
        counts.append(tr.update(img).count)
    assert max(counts) <= 120 and min(counts) > 60
    pts = np.random.default_rng(0).uniform(40, 400, (500, 2))
    assert tr.start(image, pts).count == 120


def test_bad_settings_are_refused():
    with pytest.raises(VmrtError, match="min_tracks"):
        PointTracker(max_corners=10, min_tracks=11)
    with pytest.raises(VmrtError, match="min_tracks"):
        PointTracker(min_tracks=0)
    with pytest.raises(VmrtError, match="margin"):
        PointTracker(margin=-1)
    with pytest.raises(VmrtError, match="win_size"):
        PointTracker(win_size=1)


def _zoom(img, s, dx=0.0):
    h, w = img.shape[:2]
    M = cv2.getRotationMatrix2D((w / 2 + dx, h / 2), 0.0, s)
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _refined(img, pts):
    """Where detection's sub-pixel refinement puts the corner nearest to each point."""
    from vmrt.vision.features import refine_corners

    return refine_corners(img, pts)


def test_reanchored_tracks_stay_on_their_corners(image):
    from vmrt.vision import make_extractor

    ex = make_extractor(max_features=300)
    frames = [_zoom(image, 1.0 + 0.01 * k) for k in range(12)]  # walking towards a wall
    off_corner = {}
    for reanchor in (0.0, 1.0):
        tr = PointTracker(ex, reanchor_px=reanchor)
        tr.start(frames[0])
        for f in frames[1:]:
            t = tr.update(f)
        old = t.pts[t.status]
        assert len(old) > 150
        off_corner[reanchor] = np.median(np.linalg.norm(_refined(frames[-1], old) - old, axis=1))
    assert off_corner[1.0] < 0.05 and off_corner[0.0] > 0.15  # pure LK drifts off them


def test_a_track_that_leaves_its_corner_ends():
    img = np.zeros((200, 200), np.uint8)
    img[60:140, 60:140] = 200  # a square
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    on = _refined(img, [[59.5, 59.5]])[0]  # its top-left corner
    corner = _refined(img, [[139.5, 59.5]])[0]  # its top-right corner
    off = corner + [2.0, 2.0]  # 2.8 px from it
    for reanchor, survivors in ((1.0, 1), (4.0, 2)):
        tr = PointTracker(max_corners=10, min_tracks=1, reanchor_px=reanchor)
        t0 = tr.start(img, np.array([on, off], np.float32))
        t1 = tr.update(img)
        assert t1.count == survivors and t1.ids[0] == t0.ids[0] and t1.status.all()
        assert np.linalg.norm(t1.pts[0] - on) < 0.02
        if survivors == 2:  # kept, and moved onto the corner
            assert np.linalg.norm(t1.pts[1] - corner) < 0.05


def test_coverage_redetects_where_tracks_left(image):
    wide = textured_image(np.random.default_rng(4), (1000, 480))
    frames = [np.ascontiguousarray(wide[:, 20 * k : 20 * k + 640]) for k in range(8)]  # a pan: view moves right
    redetected = {}
    for cov in (0.0, 0.9):
        tr = PointTracker(max_corners=300, min_tracks=20, min_coverage=cov)
        tr.start(frames[0])
        new_right = 0
        for f in frames[1:]:
            t = tr.update(f)
            new_right += int((t.pts[~t.status, 0] > 480).sum())  # corners found in the part that came in
        redetected[cov] = new_right
        assert t.count <= 300
    assert redetected[0.0] == 0 and redetected[0.9] > 20


def test_coverage_does_not_search_a_blank_area_every_frame():
    img = np.zeros((480, 640), np.uint8)
    for x0, y0 in ((60, 60), (200, 260), (400, 80), (480, 300)):
        img[y0 : y0 + 80, x0 : x0 + 80] = 200  # four squares, 16 corners
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    half = img.copy()
    half[:, 330:] = 0  # the right half turns blank: its tracks end, and no corner is there
    tr = PointTracker(max_corners=300, min_tracks=1, min_coverage=0.9)
    assert tr.start(img).count == 16
    searches = []
    detect = tr._detect
    tr._detect = lambda *a: searches.append(1) or detect(*a)
    t = tr.update(half)
    assert len(searches) == 1 and t.count == 8 and t.n_redetected == 0  # coverage dropped: one search
    for _ in range(3):
        t = tr.update(half)
    assert len(searches) == 1 and t.count == 8  # and not again while nothing changes
