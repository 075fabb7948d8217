"""Procedural, seeded textures for the indoor worlds (numpy + OpenCV drawing).

Every generator takes a ``numpy.random.Generator`` and returns an RGB ``uint8`` array of
shape (h, w, 3). The same generator state gives the same image. The images are meant
to be rich in corners at many scales (posters, posterized noise, bricks with per-brick
colours, irregular tiles, stripes) and never the same twice, so that a place seen by the
camera is not confused with another one.
"""

from __future__ import annotations

import cv2
import numpy as np

Rng = np.random.Generator


def _color(rng: Rng, light: bool | None = None) -> tuple[int, int, int]:
    """A random saturated-ish RGB colour; light=True/False biases the value."""
    h = rng.uniform(0, 180)
    s = rng.uniform(80, 255)
    if light is None:
        v = rng.uniform(60, 255)
    elif light:
        v = rng.uniform(170, 255)
        s = rng.uniform(20, 120)
    else:
        v = rng.uniform(30, 120)
    hsv = np.uint8([[[h, s, v]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def _shapes(img: np.ndarray, rng: Rng, n: int, scale: float) -> None:
    h, w = img.shape[:2]
    for _ in range(n):
        c = _color(rng)
        kind = rng.integers(0, 5)
        cx, cy = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        r = int(rng.uniform(0.03, 0.18) * scale)
        if kind == 0:
            x1, y1 = cx + int(rng.uniform(0.5, 2) * r), cy + int(rng.uniform(0.5, 2) * r)
            cv2.rectangle(img, (cx, cy), (x1, y1), c, -1 if rng.random() < 0.7 else max(2, r // 6))
        elif kind == 1:
            cv2.circle(img, (cx, cy), r, c, -1 if rng.random() < 0.6 else max(2, r // 5))
        elif kind == 2:
            pts = np.array([[cx + rng.uniform(-1.5, 1.5) * r, cy + rng.uniform(-1.5, 1.5) * r] for _ in range(3)],
                           np.int32)
            cv2.fillPoly(img, [pts], c)
        elif kind == 3:
            x1, y1 = cx + int(rng.uniform(-3, 3) * r), cy + int(rng.uniform(-3, 3) * r)
            cv2.line(img, (cx, cy), (x1, y1), c, max(2, r // 4))
        else:
            k = int(rng.integers(4, 8))
            ang = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, 1)
            rad = r * rng.uniform(0.5, 1.3, k)
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1).astype(np.int32)
            cv2.fillPoly(img, [pts], c)


def speckle(img: np.ndarray, rng: Rng, density: float = 1.0) -> None:
    """Many small marks (dots, squares, triangles, dashes) of 3-12 px in random colours.

    ``density`` 1.0 puts one mark per 20 x 20 px on average: fine detail that keeps corners
    in view when the camera is close to a surface.
    """
    h, w = img.shape[:2]
    n = int(density * h * w / 400)
    for _ in range(n):
        c = _color(rng)
        x, y = int(rng.uniform(0, w)), int(rng.uniform(0, h))
        s = int(rng.integers(3, 13))
        k = rng.integers(0, 4)
        if k == 0:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(3, 13))), c, -1)
        elif k == 1:
            cv2.circle(img, (x, y), max(2, s // 2), c, -1)
        elif k == 2:
            pts = np.array([[x, y], [x + s, y + int(rng.integers(-s, s + 1))],
                            [x + int(rng.integers(-s, s + 1)), y + s]],
                           np.int32)
            cv2.fillPoly(img, [pts], c)
        else:
            cv2.line(img, (x, y), (x + int(rng.integers(-2 * s, 2 * s + 1)), y + int(rng.integers(-s, s + 1))), c, 2)


def _text_block(img: np.ndarray, rng: Rng) -> None:
    """Rows of small dark word-like rectangles, as on a printed sheet."""
    h, w = img.shape[:2]
    x0, y0 = int(rng.uniform(0, 0.6) * w), int(rng.uniform(0, 0.7) * h)
    bw, bh = int(rng.uniform(0.25, 0.4) * w), int(rng.uniform(0.15, 0.3) * h)
    cv2.rectangle(img, (x0, y0), (x0 + bw, y0 + bh), _color(rng, light=True), -1)
    c = _color(rng, light=False)
    lh = int(rng.integers(8, 14))
    for y in range(y0 + 6, y0 + bh - lh, lh + 5):
        x = x0 + 6
        while x < x0 + bw - 12:
            wl = int(rng.integers(6, 30))
            cv2.rectangle(img, (x, y), (min(x + wl, x0 + bw - 6), y + lh - 3), c, -1)
            x += wl + int(rng.integers(4, 9))


def poster(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """A light background with many coloured shapes, a frame and a text block."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _color(rng, light=True)
    _shapes(img, rng, int(rng.integers(25, 45)), min(w, h))
    for _ in range(int(rng.integers(1, 3))):
        _text_block(img, rng)
    _shapes(img, rng, int(rng.integers(10, 25)), min(w, h) * 0.4)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), _color(rng, light=False), int(rng.integers(4, 12)))
    return img


def posterized_noise(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """Multi-octave value noise quantized to a few colours: blobs with sharp boundaries."""
    acc = np.zeros((h, w), np.float32)
    for s, a in ((4, 1.0), (8, 0.6), (16, 0.4), (32, 0.25), (64, 0.15)):
        g = rng.random((s, s)).astype(np.float32)
        acc += a * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
    acc = (acc - acc.min()) / max(1e-6, float(acc.max() - acc.min()))
    k = int(rng.integers(4, 7))
    levels = np.minimum((acc * k).astype(int), k - 1)
    palette = np.array([_color(rng) for _ in range(k)], np.uint8)
    img = palette[levels]
    _shapes(img, rng, int(rng.integers(5, 15)), min(w, h) * 0.5)
    return img


def bricks(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """Bricks in offset rows, each with its own tone, mortar lines, a few painted marks."""
    mortar = _color(rng, light=True)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = mortar
    base = np.array(_color(rng), float)
    bh = int(rng.integers(22, 40))
    bw = int(bh * rng.uniform(1.8, 3.0))
    for row, y in enumerate(range(0, h, bh)):
        off = (row % 2) * bw // 2
        for x in range(-off, w, bw):
            tone = np.clip(base * rng.uniform(0.6, 1.3) + rng.normal(0, 15, 3), 0, 255)
            cv2.rectangle(img, (x + 2, y + 2), (x + bw - 2, y + bh - 2), tuple(int(t) for t in tone), -1)
    _shapes(img, rng, int(rng.integers(4, 10)), min(w, h) * 0.6)
    return img


def tiles(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """An irregular grid of tiles with random colours, some carrying a shape."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = _color(rng, light=False)
    xs = np.sort(np.r_[0, rng.uniform(0, w, int(rng.integers(4, 9))), w]).astype(int)
    ys = np.sort(np.r_[0, rng.uniform(0, h, int(rng.integers(4, 9))), h]).astype(int)
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            cv2.rectangle(img, (int(x0) + 3, int(y0) + 3), (int(x1) - 3, int(y1) - 3), _color(rng), -1)
            if rng.random() < 0.4 and x1 - x0 > 20 and y1 - y0 > 20:
                sub = img[y0 + 3 : y1 - 3, x0 + 3 : x1 - 3]
                _shapes(sub, rng, 2, min(sub.shape[:2]) * 2)
    return img


def stripes(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """Stripes of random widths and colours at a random angle, with shapes over them."""
    big = np.empty((2 * h, 2 * w, 3), np.uint8)
    y = 0
    while y < 2 * h:
        sw = int(rng.integers(8, 60))
        big[y : y + sw] = _color(rng)
        y += sw
    M = cv2.getRotationMatrix2D((w, h), float(rng.uniform(-60, 60)), 1.0)
    big = cv2.warpAffine(big, M, (2 * w, 2 * h), flags=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(big[h // 2 : h // 2 + h, w // 2 : w // 2 + w])
    _shapes(img, rng, int(rng.integers(8, 20)), min(w, h) * 0.6)
    return img


def planks(rng: Rng, w: int = 1024, h: int = 1024) -> np.ndarray:
    """A floor of planks of random lengths and tones with grain noise and a few marks."""
    img = np.empty((h, w, 3), np.uint8)
    base = np.array(_color(rng), float) * 0.6 + np.array([150, 110, 70]) * 0.4
    ph = int(rng.integers(40, 70))
    for y in range(0, h, ph):
        x = -int(rng.integers(0, 200))
        while x < w:
            L = int(rng.integers(120, 400))
            tone = np.clip(base * rng.uniform(0.65, 1.25), 0, 255)
            cv2.rectangle(img, (x, y), (x + L, y + ph), tuple(int(t) for t in tone), -1)
            cv2.rectangle(img, (x, y), (x + L, y + ph), (40, 30, 20), 2)
            x += L
    grain = cv2.resize(rng.normal(0, 1, (h // 8, w // 2)).astype(np.float32), (w, h))
    img = np.clip(img.astype(np.float32) + 12 * grain[..., None], 0, 255).astype(np.uint8)
    _shapes(img, rng, int(rng.integers(10, 25)), min(w, h) * 0.25)
    return img


def ceiling(rng: Rng, w: int = 512, h: int = 512) -> np.ndarray:
    """Ceiling tiles with a few lamps."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (90, 90, 95)
    n = 8
    s = w // n
    for i in range(n):
        for j in range(n):
            g = int(rng.uniform(185, 235))
            cv2.rectangle(img, (i * s + 2, j * s + 2), ((i + 1) * s - 2, (j + 1) * s - 2), (g, g, g - 5), -1)
            if rng.random() < 0.12:
                cv2.rectangle(img, (i * s + 8, j * s + 8), ((i + 1) * s - 8, (j + 1) * s - 8), (255, 250, 225), -1)
    return img


WALL_KINDS = {"poster": poster, "noise": posterized_noise, "bricks": bricks, "tiles": tiles, "stripes": stripes}
WALL_WEIGHTS = {"poster": 0.35, "noise": 0.2, "bricks": 0.15, "tiles": 0.15, "stripes": 0.15}


def wall_texture(rng: Rng, w: int = 512, h: int = 512) -> tuple[str, np.ndarray]:
    """A random wall-panel texture: (kind, image)."""
    kinds = list(WALL_WEIGHTS)
    p = np.array([WALL_WEIGHTS[k] for k in kinds])
    kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
    img = WALL_KINDS[kind](rng, w, h)
    speckle(img, rng, float(rng.uniform(1.5, 2.5)))
    return kind, img


def floor_texture(rng: Rng, w: int = 1024, h: int = 1024) -> np.ndarray:
    """Planks or small irregular tiles, with speckles (meant to cover about 2 m x 2 m)."""
    if rng.random() < 0.5:
        img = planks(rng, w, h)
    else:
        img = tiles(rng, w, h)
        for _ in range(2):  # subdivide: smaller tiles
            sub = tiles(rng, w // 2, h // 2)
            y, x = int(rng.integers(0, h // 2)), int(rng.integers(0, w // 2))
            img[y : y + h // 2, x : x + w // 2] = sub
    speckle(img, rng, 1.0)
    return img


def png_bytes(img: np.ndarray) -> bytes:
    """RGB uint8 image -> PNG file bytes."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
    if not ok:  # pragma: no cover
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


# ---------------------------------------------------------------------------- the plain appearance
#: office paints, door leaves, skirting boards, furniture surfaces, floors (RGB)
PAINTS = ((232, 228, 218), (214, 214, 208), (226, 213, 190), (200, 212, 221), (206, 219, 200), (236, 226, 198))
DOOR_COLOURS = ((150, 108, 72), (118, 84, 58), (188, 188, 182), (92, 110, 138))
FRAME_COLOURS = ((236, 236, 230), (84, 84, 84), (170, 130, 90))
SKIRTING_COLOURS = ((62, 56, 50), (236, 236, 230), (122, 92, 62))
FURNITURE_COLOURS = ((202, 202, 196), (142, 106, 70), (92, 96, 102), (172, 176, 182), (62, 72, 92), (150, 40, 40))
FLOOR_COLOURS = ((150, 150, 144), (112, 96, 80), (170, 160, 140), (96, 106, 116))
#: scikit-image's bundled sample photographs (no download), the posters of the plain appearance
PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "hubble_deep_field", "immunohistochemistry", "camera",
          "moon", "coins", "page")


def plain_floor(rng: Rng, colour: tuple[int, int, int], w: int = 512, h: int = 512) -> np.ndarray:
    """Linoleum or carpet: one colour, mottled by a few DN at two scales (few corners)."""
    acc = np.zeros((h, w), np.float32)
    for s, a in ((8, 5.0), (64, 2.5)):
        acc += a * cv2.resize(rng.standard_normal((s, s)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    img = np.asarray(colour, np.float32)[None, None, :] + acc[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def photo(name: str, max_side: int = 512) -> np.ndarray:
    """One of scikit-image's bundled sample photographs (``PHOTOS``) as RGB uint8, the long side
    at most ``max_side`` px."""
    try:
        import skimage.data
    except ImportError:  # pragma: no cover - a dependency of the plain worlds
        from vmrt.errors import VmrtError

        raise VmrtError("the plain worlds' posters are scikit-image's sample photographs: "
                        "pip install scikit-image") from None
    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = np.ascontiguousarray(img[..., :3]).astype(np.uint8)
    s = max_side / max(img.shape[:2])
    if s < 1:
        img = cv2.resize(img, (round(img.shape[1] * s), round(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
    return img


def notice_board(rng: Rng, w: int = 512, h: int = 360) -> np.ndarray:
    """A cork board with a few pinned sheets of printed text."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (176, 138, 96)
    grain = cv2.resize(rng.standard_normal((h // 6, w // 6)).astype(np.float32), (w, h))
    img = np.clip(img.astype(np.float32) + 6 * grain[..., None], 0, 255).astype(np.uint8)
    for _ in range(int(rng.integers(4, 8))):
        sw, sh = int(rng.uniform(0.16, 0.28) * w), int(rng.uniform(0.25, 0.42) * h)
        x0, y0 = int(rng.uniform(0.03, 0.97) * w - sw / 2), int(rng.uniform(0.05, 0.95) * h - sh / 2)
        paper = (246, 246, 240) if rng.random() < 0.7 else _color(rng, light=True)
        cv2.rectangle(img, (x0, y0), (x0 + sw, y0 + sh), paper, -1)
        for y in range(y0 + 10, y0 + sh - 8, 9):
            x = x0 + 8
            while x < x0 + sw - 14:
                wl = int(rng.integers(6, 24))
                cv2.rectangle(img, (x, y), (min(x + wl, x0 + sw - 8), y + 3), (60, 60, 60), -1)
                x += wl + int(rng.integers(4, 8))
        cv2.circle(img, (x0 + sw // 2, y0 + 5), 4, _color(rng), -1)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (120, 100, 80), 10)
    return img


def door_sign(number: int, w: int = 256, h: int = 128) -> np.ndarray:
    """A room-number plate."""
    img = np.full((h, w, 3), 236, np.uint8)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (60, 60, 60), 6)
    cv2.putText(img, f"{number:03d}", (28, 96), cv2.FONT_HERSHEY_SIMPLEX, 2.6, (40, 40, 40), 7)
    return img


def radiator(w: int = 512, h: int = 256) -> np.ndarray:
    """A panel radiator: white, with vertical fins."""
    img = np.full((h, w, 3), 232, np.uint8)
    for x in range(0, w, 16):
        img[:, x:x + 5] = 200
    img[:14], img[-14:] = 214, 214
    return img
