"""Generate a world (MJCF + textures + free-space map) from a WorldSpec and a seed.

Deterministic: the same spec and seed give the same XML and the same texture bytes.

Two appearances (``WorldSpec.appearance``): ``textured`` covers every wall panel, piece of
furniture, the floor and the ceiling with seeded high-contrast textures (posters, speckle,
bricks, tiles); ``plain`` is an ordinary building: painted walls (one colour per face), identical
doors with frames and handles, skirting boards, a few framed photographs (scikit-image's sample
images), furniture in plain colours, a mottled floor, a white ceiling with identical lamp panels
where the lamps are. ``WorldSpec.lighting`` places the lamps; ``WorldSpec.day`` ("another day")
changes the lights and moves a few objects after everything else is generated, so the geometry
and textures of day 1 stay as they were.
Textures are PNG files written once into a cache folder keyed by the hash of
(spec, seed, generator version): ``$VMRT_CACHE/worlds/<key>/`` (default
``~/.cache/vmrt``). The MJCF includes the robot as ``<include file="nao.xml"/>``; the
robot file travels in ``World.assets`` with the textures, so ``World.model()`` compiles
from memory.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from vmrt.errors import VmrtError

from .. import textures as tx
from ..model import NAO_MJCF
from ..routes import Route, RouteGraph
from .spec import Block, Day, Lighting, WorldSpec

GENERATOR_VERSION = 2
GRID_RES = 0.05  # m per cell of the occupancy map
PANEL_MAX = 2.5  # m, wall faces are split into panels at most this wide, each its own texture
TEX_SIZE = 512


@dataclass(frozen=True)
class Face:
    """A visible wall face: the plane ``axis`` = ``v`` (axis "x" or "y"), facing ``sgn`` along
    that axis, spanning [lo, hi] along the other one, ``height`` m tall."""

    axis: str
    v: float
    sgn: int
    lo: float
    hi: float
    height: float

    def point(self, u: float, off: float) -> tuple[float, float]:
        """(x, y) at ``u`` along the face, ``off`` m in front of it."""
        w = self.v + self.sgn * off
        return (u, w) if self.axis == "y" else (w, u)

    def box(self, u: float, z: float, width: float, height: float, off: float, depth: float):
        """(centre xyz, half sizes xyz) of a box on the face: centred at ``u`` and height ``z``,
        from ``off`` to ``off + depth`` m in front of the face."""
        x, y = self.point(u, off + depth / 2)
        half = (width / 2, depth / 2, height / 2) if self.axis == "y" else (depth / 2, width / 2, height / 2)
        return np.array([x, y, z]), np.array(half)

    @property
    def mirrored(self) -> bool:
        """MuJoCo shows a box's 2D texture mirrored on faces facing -x or +y."""
        return (self.axis == "x" and self.sgn < 0) or (self.axis == "y" and self.sgn > 0)


@dataclass(eq=False)
class Decor:
    """A visual box of the plain appearance (door, frame, handle, skirting, poster, lamp)."""

    kind: str
    centre: np.ndarray
    half: np.ndarray
    material: str
    face: int = -1  # index into Geometry.faces, -1 for none
    u: float = 0.0  # position along the face


@dataclass
class Geometry:
    """Everything placed in the world, before textures: blocks, wall panels, furniture."""

    blocks: list[Block]
    furniture: list[Block]
    panels: list[tuple[np.ndarray, np.ndarray]]  # (centre xyz, half size xyz) of thin visual boxes
    faces: list[Face] = field(default_factory=list)
    panel_face: list[int] = field(default_factory=list)  # face of each panel
    n_clutter: int = 0  # furniture[:n_clutter] was placed at random (the rest: small solid blocks)
    decor: list[Decor] = field(default_factory=list)
    moved: list[str] = field(default_factory=list)  # what another day moved (furniture_NNN, poster_NN)


@dataclass
class World:
    """A generated world. ``mjcf_xml`` + ``assets`` compile with ``World.model()``.

    ``occupied``: bool grid (rows = y, cols = x, ``GRID_RES`` m cells, origin (0, 0)) of
    everything solid; ``clearance``: distance (m) of each cell to the nearest solid.
    """

    name: str
    seed: int
    spec: WorldSpec
    mjcf_xml: str
    assets: dict[str, bytes]
    routes: dict[str, Route]
    route_graphs: dict[str, RouteGraph]
    start: tuple[float, float, float]
    occupied: np.ndarray
    clearance: np.ndarray
    geometry: Geometry = field(repr=False, default=None)  # type: ignore[assignment]

    def model(self):
        """Compile the MuJoCo model (robot included)."""
        import mujoco

        try:
            return mujoco.MjModel.from_xml_string(self.mjcf_xml, self.assets)
        except ValueError as e:
            raise VmrtError(f"world {self.name!r} (seed {self.seed}): MuJoCo cannot compile it: {e}") from None

    def clearance_at(self, x: float, y: float) -> float:
        """Distance (m) from (x, y) to the nearest solid; 0 outside the arena."""
        c, r = int(x / GRID_RES), int(y / GRID_RES)
        if not (0 <= r < self.clearance.shape[0] and 0 <= c < self.clearance.shape[1]):
            return 0.0
        return float(self.clearance[r, c])

    def is_free(self, x: float, y: float, clearance: float = 0.35) -> bool:
        return self.clearance_at(x, y) >= clearance

    def sample_free_pose(self, rng: np.random.Generator, clearance: float = 0.5) -> tuple[float, float, float]:
        """A uniformly random base pose (x, y, yaw) at least ``clearance`` m from any solid."""
        rows, cols = np.nonzero(self.clearance >= clearance)
        if len(rows) == 0:
            raise VmrtError(f"world {self.name!r}: no free cell with {clearance} m clearance")
        i = int(rng.integers(len(rows)))
        x = (cols[i] + rng.uniform(0, 1)) * GRID_RES
        y = (rows[i] + rng.uniform(0, 1)) * GRID_RES
        return float(x), float(y), float(rng.uniform(-math.pi, math.pi))


def _route_points(spec: WorldSpec) -> np.ndarray:
    pts = [r.poses(0.05)[:, :2] for r in spec.routes.values()]
    pts += [b.poses(0.05)[:, :2] for g in spec.graphs.values() for b in g.branches.values()]
    if spec.start is not None:
        pts.append(np.array([spec.start[:2]]))
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _place_clutter(spec: WorldSpec, rng: np.random.Generator) -> list[Block]:
    """Furniture-like boxes at random, away from the routes, each other and the walls."""
    kinds = [  # (dx, dy, height) ranges: tables, shelves, cabinets, crates, sofas
        ((1.0, 1.4), (0.6, 0.9), (0.7, 0.8)),
        ((0.35, 0.5), (1.2, 1.8), (1.5, 2.0)),
        ((0.5, 0.8), (0.5, 0.8), (0.9, 1.4)),
        ((0.4, 0.6), (0.4, 0.6), (0.4, 0.7)),
        ((1.6, 2.0), (0.7, 0.9), (0.7, 0.9)),
    ]
    route = _route_points(spec)
    W, H = spec.size
    placed: list[Block] = []
    tries = 0
    while len(placed) < spec.clutter.count and tries < 5000:
        tries += 1
        (ax, bx), (ay, by), (ah, bh) = kinds[int(rng.integers(len(kinds)))]
        dx, dy, h = rng.uniform(ax, bx), rng.uniform(ay, by), rng.uniform(ah, bh)
        if rng.random() < 0.5:
            dx, dy = dy, dx
        x0, y0 = rng.uniform(0.05, W - dx - 0.05), rng.uniform(0.05, H - dy - 0.05)
        b = Block(x0, y0, x0 + dx, y0 + dy, h)
        if _fits(b, route, spec.clutter.keepout, placed + list(spec.blocks), 0.3):
            placed.append(b)
    return placed


def _fits(b: Block, route: np.ndarray, keepout: float, others: list[Block], gap: float) -> bool:
    """``b`` is at least ``keepout`` m from every route point and ``gap`` m from the ``others``."""
    if len(route):
        qx = np.clip(route[:, 0], b.x0, b.x1)
        qy = np.clip(route[:, 1], b.y0, b.y1)
        if np.hypot(route[:, 0] - qx, route[:, 1] - qy).min() < keepout:
            return False
    return not any(b.x0 < o.x1 + gap and o.x0 < b.x1 + gap and b.y0 < o.y1 + gap and o.y0 < b.y1 + gap
                   for o in others)


def _geometry(spec: WorldSpec, rng: np.random.Generator) -> Geometry:
    W, H = spec.size
    t = 0.2
    wh = spec.wall_height
    outer = [Block(-t, -t, W + t, 0.0, wh), Block(-t, H, W + t, H + t, wh),
             Block(-t, 0.0, 0.0, H, wh), Block(W, 0.0, W + t, H, wh)]
    blocks = outer + list(spec.blocks)
    furniture = _place_clutter(spec, rng)
    n_clutter = len(furniture)
    panels: list[tuple[np.ndarray, np.ndarray]] = []
    wall_faces: list[Face] = []
    panel_face: list[int] = []
    eps, th = 0.004, 0.004
    for b in blocks:
        if max(b.x1 - b.x0, b.y1 - b.y0) <= PANEL_MAX and b not in outer:
            furniture.append(b)  # small solids (pillars) are textured as one box
            continue
        faces = [  # (fixed coordinate axis, value, outward sign, lo, hi)
            ("y", b.y0, -1, b.x0, b.x1), ("y", b.y1, +1, b.x0, b.x1),
            ("x", b.x0, -1, b.y0, b.y1), ("x", b.x1, +1, b.y0, b.y1),
        ]
        for axis, v, sgn, lo, hi in faces:
            lo, hi = max(lo, 0.0), min(hi, W if axis == "y" else H)
            lim = H if axis == "y" else W
            if not (0.0 < v < lim) or hi - lo < 0.05:  # on or beyond the arena boundary: not visible
                if not (v in (0.0, lim) and ((v == 0.0 and sgn > 0) or (v == lim and sgn < 0))):
                    continue
            wall_faces.append(Face(axis, float(v), int(sgn), float(lo), float(hi), float(b.height)))
            n = max(1, math.ceil((hi - lo) / PANEL_MAX))
            cuts = np.sort(np.r_[lo, lo + (hi - lo) * np.sort(rng.uniform(0.15, 0.85, n - 1)) if n > 1 else [], hi])
            cuts = np.linspace(lo, hi, n + 1) * 0.5 + cuts * 0.5
            for a0, a1 in zip(cuts[:-1], cuts[1:]):
                c = (a0 + a1) / 2
                off = v + sgn * (eps + th)
                if axis == "y":
                    centre, half = np.array([c, off, b.height / 2]), np.array([(a1 - a0) / 2, th, b.height / 2])
                else:
                    centre, half = np.array([off, c, b.height / 2]), np.array([th, (a1 - a0) / 2, b.height / 2])
                panels.append((centre, half))
                panel_face.append(len(wall_faces) - 1)
    return Geometry(blocks=blocks, furniture=furniture, panels=panels, faces=wall_faces, panel_face=panel_face,
                    n_clutter=n_clutter)


def _occupancy(spec: WorldSpec, geo: Geometry) -> tuple[np.ndarray, np.ndarray]:
    W, H = spec.size
    nx, ny = int(round(W / GRID_RES)), int(round(H / GRID_RES))
    occ = np.zeros((ny, nx), bool)
    for b in geo.blocks + geo.furniture:
        c0, c1 = max(0, int(math.floor(b.x0 / GRID_RES))), min(nx, int(math.ceil(b.x1 / GRID_RES)))
        r0, r1 = max(0, int(math.floor(b.y0 / GRID_RES))), min(ny, int(math.ceil(b.y1 / GRID_RES)))
        occ[r0:r1, c0:c1] = True
    free = np.pad(~occ, 1, constant_values=False).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 5)[1:-1, 1:-1] * GRID_RES
    return occ, dist.astype(np.float32)


# -------------------------------------------------------------------- the plain appearance
PANEL_OFF = 0.012  # m, the wall panels' front surface in front of their wall
DOOR_W, DOOR_H, DOOR_SPACING = 0.9, 2.05, 3.6  # m; doors every DOOR_SPACING m of wall, on average
JAMB = 0.06  # m, door frame width
SKIRT_H = 0.1  # m
LAMP = 0.6  # m, side of a ceiling lamp panel
N_SIGNS = 12  # room-number signs (textures), numbered along the walls
BOARD_W, BOARD_H = 1.0, 0.7  # m, notice boards: one per 10 m of wall
RADIATOR_W, RADIATOR_H = 1.2, 0.5  # m, radiators (identical): on outer walls, one per 5 m


@dataclass(frozen=True)
class PlainStyle:
    """The colours of one plain world (drawn from its seed): a paint per wall face, one door,
    frame, skirting, floor and poster-frame colour for the whole world, a colour per piece of
    furniture, the photographs of the posters."""

    paints: tuple[tuple[int, int, int], ...]
    door: tuple[int, int, int]
    frame: tuple[int, int, int]
    skirting: tuple[int, int, int]
    floor: tuple[int, int, int]
    furniture: tuple[tuple[int, int, int], ...]
    photos: tuple[str, ...]


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _plain_style(geo: Geometry, rng: np.random.Generator) -> PlainStyle:
    base = _pick(rng, tx.PAINTS)
    paints = tuple(base if rng.random() < 0.75 else _pick(rng, tx.PAINTS) for _ in geo.faces)
    photos = tuple(tx.PHOTOS[i] for i in rng.permutation(len(tx.PHOTOS)))
    return PlainStyle(paints, _pick(rng, tx.DOOR_COLOURS), _pick(rng, tx.FRAME_COLOURS),
                      _pick(rng, tx.SKIRTING_COLOURS), _pick(rng, tx.FLOOR_COLOURS),
                      tuple(_pick(rng, tx.FURNITURE_COLOURS) for _ in geo.furniture), photos)


def _door(face: Face, fi: int, u0: float, handle_left: bool, number: int) -> list[Decor]:
    """A door whose leaf spans [u0, u0 + DOOR_W] along ``face``: leaf, frame, handle, a light
    switch and a room-number sign beside it on the handle's side."""
    uc = u0 + DOOR_W / 2
    parts = [Decor("door", *face.box(uc, DOOR_H / 2, DOOR_W, DOOR_H, PANEL_OFF, 0.02), "door", fi, uc)]
    for uj in (u0 - JAMB / 2, u0 + DOOR_W + JAMB / 2):
        parts.append(Decor("frame", *face.box(uj, (DOOR_H + JAMB) / 2, JAMB, DOOR_H + JAMB, PANEL_OFF, 0.035),
                           "door_frame", fi, uj))
    parts.append(Decor("frame", *face.box(uc, DOOR_H + JAMB / 2, DOOR_W, JAMB, PANEL_OFF, 0.035), "door_frame",
                       fi, uc))
    uh = u0 + 0.08 if handle_left else u0 + DOOR_W - 0.08
    parts.append(Decor("handle", *face.box(uh, 1.0, 0.12, 0.025, PANEL_OFF + 0.02, 0.04), "door_handle", fi, uh))
    side = -1 if handle_left else 1
    us = u0 + DOOR_W / 2 + side * (DOOR_W / 2 + JAMB + 0.12)
    parts.append(Decor("switch", *face.box(us, 1.1, 0.08, 0.08, PANEL_OFF, 0.012), "switch", fi, us))
    ug = u0 + DOOR_W / 2 + side * (DOOR_W / 2 + JAMB + 0.2)
    parts.append(Decor(f"sign_{number % N_SIGNS:02d}", *face.box(ug, 1.55, 0.2, 0.1, PANEL_OFF, 0.006),
                       f"sign_{number % N_SIGNS:02d}", fi, ug))
    return parts


def _plain_decor(spec: WorldSpec, geo: Geometry, style: PlainStyle, rng: np.random.Generator) -> list[Decor]:
    """Doors (identical, every DOOR_SPACING m of wall on average), skirting between them, a few
    framed photographs, and a lamp panel above every lamp near the ceiling."""
    decor: list[Decor] = []
    taken: dict[int, list[tuple[float, float]]] = {}
    handle_left = bool(rng.random() < 0.5)
    n_doors = 0
    for fi, f in enumerate(geo.faces):
        spans = taken.setdefault(fi, [])
        u = f.lo + 0.4 + float(rng.uniform(0.0, DOOR_SPACING))
        while f.height >= DOOR_H + 0.2 and u + DOOR_W + 0.7 <= f.hi:
            decor += _door(f, fi, u, handle_left, n_doors)
            n_doors += 1
            beside = 0.35  # the switch and the sign on the handle's side
            spans.append((u - JAMB - (beside if handle_left else 0.0),
                          u + DOOR_W + JAMB + (0.0 if handle_left else beside)))
            u += DOOR_W + DOOR_SPACING * float(rng.uniform(0.6, 1.4))
    W, H = spec.size
    for fi, f in enumerate(geo.faces):  # radiators under the (imagined) windows of the outer walls
        outer = (f.axis == "y" and f.v in (0.0, H)) or (f.axis == "x" and f.v in (0.0, W))
        if not outer:
            continue
        for _ in range(int((f.hi - f.lo) / 5.0)):
            u = float(rng.uniform(f.lo + 0.4 + RADIATOR_W / 2, f.hi - 0.4 - RADIATOR_W / 2))
            if any(u - RADIATOR_W / 2 - 0.2 < s1 and s0 < u + RADIATOR_W / 2 + 0.2 for s0, s1 in taken[fi]):
                continue
            decor.append(Decor("radiator", *f.box(u, 0.15 + RADIATOR_H / 2, RADIATOR_W, RADIATOR_H, PANEL_OFF, 0.07),
                               "radiator", fi, u))
            taken[fi].append((u - RADIATOR_W / 2, u + RADIATOR_W / 2))
        a = f.lo
        for s0, s1 in sorted(spans) + [(f.hi, f.hi)]:
            if s0 - a > 0.02:
                decor.append(Decor("skirting", *f.box((a + s0) / 2, SKIRT_H / 2, s0 - a, SKIRT_H, PANEL_OFF, 0.012),
                                   "skirting", fi, (a + s0) / 2))
            a = s1
    lengths = np.array([f.hi - f.lo if f.height >= 2.0 else 0.0 for f in geo.faces])
    for k in range(int(round(lengths.sum() / 10.0))):  # notice boards
        for _ in range(100):
            fi = int(rng.choice(len(lengths), p=lengths / lengths.sum()))
            f = geo.faces[fi]
            if f.hi - f.lo < BOARD_W + 0.8:
                continue
            u = float(rng.uniform(f.lo + 0.4 + BOARD_W / 2, f.hi - 0.4 - BOARD_W / 2))
            if any(u - BOARD_W / 2 - 0.25 < s1 and s0 < u + BOARD_W / 2 + 0.25 for s0, s1 in taken[fi]):
                continue
            taken[fi].append((u - BOARD_W / 2, u + BOARD_W / 2))
            decor.append(Decor(f"board_{k:02d}", *f.box(u, 1.45, BOARD_W, BOARD_H, PANEL_OFF, 0.015),
                               f"board_{k:02d}", fi, u))
            break
    n_posters = int(min(len(style.photos), max(2, round(lengths.sum() / 8.0))))
    for k in range(n_posters):
        img = tx.photo(style.photos[k], 64)
        aspect = img.shape[0] / img.shape[1]
        for _ in range(100):
            fi = int(rng.choice(len(lengths), p=lengths / lengths.sum()))
            f = geo.faces[fi]
            w = float(rng.uniform(0.5, 0.85))
            h = w * aspect
            if f.hi - f.lo < w + 0.8:
                continue
            u = float(rng.uniform(f.lo + 0.4 + w / 2, f.hi - 0.4 - w / 2))
            if any(u - w / 2 - 0.25 < s1 and s0 < u + w / 2 + 0.25 for s0, s1 in taken[fi]):
                continue
            taken[fi].append((u - w / 2, u + w / 2))
            z = float(rng.uniform(1.35, 1.6))
            decor.append(Decor("poster_frame", *f.box(u, z, w + 0.04, h + 0.04, PANEL_OFF, 0.008), "poster_frame",
                               fi, u))
            decor.append(Decor(f"poster_{k:02d}", *f.box(u, z, w, h, PANEL_OFF + 0.008, 0.004), f"poster_{k:02d}",
                               fi, u))
            break
    return decor


def _lamps(spec: WorldSpec, lighting: Lighting) -> list[Decor]:
    """A lamp panel on the ceiling above every spotlight within 0.3 m of it (lit if it is on)."""
    out = []
    for x in lighting.lights:
        if not x.directional and x.pos[2] >= spec.wall_height - 0.3:
            c = np.array([x.pos[0], x.pos[1], spec.wall_height - 0.01])
            out.append(Decor("lamp", c, np.array([LAMP / 2, LAMP / 2, 0.01]), "lamp_on" if x.intensity > 0
                             else "lamp_off"))
    return out


# -------------------------------------------------------------------- another day
def _day_lighting(lighting: Lighting, day: Day, rng: np.random.Generator) -> Lighting:
    """The lights of another day: each lamp brighter or dimmer, warmer or cooler, one in six off
    (never all of them), the headlight (the room's indirect light) +-30 %."""
    lights = []
    for x in lighting.lights:
        k = float(rng.uniform(1 - day.light_change, 1 + day.light_change))
        t = float(rng.uniform(-1, 1)) * day.colour_change
        colour = tuple(float(max(0.0, c * (1 + t * s))) for c, s in zip(x.colour, (1.0, 0.0, -1.0)))
        lights.append(replace(x, intensity=x.intensity * k, colour=colour))
    off = [i for i in range(len(lights)) if rng.random() < 1 / 6]
    if len(off) < len(lights):
        for i in off:
            lights[i] = replace(lights[i], intensity=0.0)
    a, d = (v * float(rng.uniform(0.7, 1.3)) for v in lighting.headlight)
    return Lighting(headlight=(a, d), lights=tuple(lights))


def _move_objects(spec: WorldSpec, geo: Geometry, day: Day, rng: np.random.Generator) -> list[str]:
    """Move ``day.moved`` objects: furniture placed at random (by up to ``day.shift`` m, still
    clear of the routes and everything else) and posters (along their wall, clear of doors and
    other posters). Returns what moved."""
    posters = sorted({d.kind for d in geo.decor if d.kind.startswith("poster_") and d.kind != "poster_frame"})
    candidates = [("furniture", i) for i in range(geo.n_clutter)] + [("poster", k) for k in posters]
    moved: list[str] = []
    route = _route_points(spec)
    W, H = spec.size
    for j in rng.permutation(len(candidates)):
        if len(moved) >= day.moved:
            break
        kind, what = candidates[int(j)]
        for _ in range(40):
            if kind == "furniture":
                b = geo.furniture[what]
                dx, dy = (float(v) for v in rng.uniform(-day.shift, day.shift, 2))
                nb = Block(b.x0 + dx, b.y0 + dy, b.x1 + dx, b.y1 + dy, b.height)
                others = [o for i, o in enumerate(geo.furniture) if i != what] + geo.blocks
                if 0.05 <= nb.x0 and nb.x1 <= W - 0.05 and 0.05 <= nb.y0 and nb.y1 <= H - 0.05 and _fits(
                        nb, route, spec.clutter.keepout, others, 0.1):
                    geo.furniture[what] = nb
                    moved.append(f"furniture_{what:03d}")
                    break
            else:
                parts = [d for d in geo.decor if d.kind in (what, "poster_frame") and d.face >= 0]
                photo = next(d for d in parts if d.kind == what)
                frame = next(d for d in parts if d.kind == "poster_frame" and d.face == photo.face
                             and abs(d.u - photo.u) < 1e-9)
                f = geo.faces[photo.face]
                w = float(2 * (photo.half[0] if f.axis == "y" else photo.half[1]))
                du = float(rng.uniform(0.4, 1.0)) * (1 if rng.random() < 0.5 else -1)
                u = photo.u + du
                if not (f.lo + 0.3 + w / 2 <= u <= f.hi - 0.3 - w / 2):
                    continue
                blockers = [d for d in geo.decor if d.face == photo.face and d not in (photo, frame)
                            and d.kind not in ("skirting",)]
                if any(abs(d.u - u) < w / 2 + 0.25 + (d.half[0] if f.axis == "y" else d.half[1]) for d in blockers):
                    continue
                shift = np.array([du, 0.0, 0.0]) if f.axis == "y" else np.array([0.0, du, 0.0])
                for d in (photo, frame):
                    d.centre, d.u = d.centre + shift, d.u + du
                moved.append(what)
                break
    return moved


def _spec_key(spec: WorldSpec, seed: int) -> str:
    blob = json.dumps({"spec": spec.to_dict(), "seed": seed, "v": GENERATOR_VERSION, "tex": TEX_SIZE},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cache_root() -> Path:
    return Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt")) / "worlds"


def _texture_makers(spec: WorldSpec, geo: Geometry, style: PlainStyle | None) -> dict[str, Callable]:
    """File name -> ``make(rng) -> RGB image`` of every texture of the world."""
    if style is None:  # textured
        makers: dict[str, Callable] = {"floor.png": tx.floor_texture, "ceiling.png": tx.ceiling}
        for i in range(len(geo.panels)):
            makers[f"panel_{i:03d}.png"] = lambda rng: tx.wall_texture(rng, TEX_SIZE, TEX_SIZE)[1]
        for i in range(len(geo.furniture)):
            makers[f"furniture_{i:03d}.png"] = lambda rng: tx.wall_texture(rng, TEX_SIZE, TEX_SIZE)[1]
        return makers
    makers = {"floor.png": lambda rng: tx.plain_floor(rng, style.floor), "radiator.png": lambda rng: tx.radiator()}
    for d in geo.decor:
        if d.kind.startswith("sign_"):
            n, flip = int(d.kind.split("_")[1]), geo.faces[d.face].mirrored
            makers[f"{d.kind}.png"] = lambda rng, n=n, flip=flip: (
                tx.door_sign(101 + n)[:, ::-1] if flip else tx.door_sign(101 + n))
        if d.kind.startswith("board_"):
            makers[f"{d.kind}.png"] = tx.notice_board
        if d.kind.startswith("poster_") and d.kind != "poster_frame":
            k = int(d.kind.split("_")[1])
            flip = geo.faces[d.face].mirrored
            makers[f"{d.kind}.png"] = lambda rng, k=k, flip=flip: (
                tx.photo(style.photos[k], TEX_SIZE)[:, ::-1] if flip else tx.photo(style.photos[k], TEX_SIZE))
    return makers


def _textures(spec: WorldSpec, seed: int, geo: Geometry, style: PlainStyle | None = None) -> dict[str, bytes]:
    """Texture PNGs by file name, from the cache or generated (then cached). Another day and
    other lights share the textures of the world they vary."""
    makers = _texture_makers(spec, geo, style)
    names = list(makers)
    folder = cache_root() / _spec_key(replace(spec, day=None, lighting=Lighting()), seed)
    if all((folder / n).is_file() for n in names):
        return {n: (folder / n).read_bytes() for n in names}
    out: dict[str, bytes] = {}
    for i, n in enumerate(names):
        out[n] = tx.png_bytes(np.ascontiguousarray(makers[n](np.random.default_rng([seed, 1, i]))))
    try:  # best effort: a read-only home only loses the cache
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".tmp-"))
        for n, b in out.items():
            (tmp / n).write_bytes(b)
        try:
            tmp.rename(folder)
        except OSError:  # another process won the race, or an incomplete folder exists
            for n in names:
                if not (folder / n).is_file():
                    folder.mkdir(exist_ok=True)
                    (tmp / n).replace(folder / n)
            for p in tmp.iterdir():
                p.unlink()
            tmp.rmdir()
    except OSError:
        pass
    return out


def _f(*v: float) -> str:
    return " ".join(f"{x:.5g}" for x in v)


def _rgba(c: tuple[int, int, int]) -> str:
    return _f(*(v / 255 for v in c), 1.0)


def _light_xml(i: int, x) -> str:
    diffuse = _f(*(c * x.intensity for c in x.colour))
    if x.directional:
        return (f'    <light name="light_{i}" directional="true" pos="{_f(*x.pos)}" dir="{_f(*x.dir)}" '
                f'diffuse="{diffuse}" castshadow="false"/>')
    return (f'    <light name="light_{i}" pos="{_f(*x.pos)}" dir="{_f(*x.dir)}" diffuse="{diffuse}" '
            f'cutoff="{x.cutoff:.5g}" exponent="{x.exponent:.5g}" attenuation="{_f(*x.attenuation)}" '
            'specular="0 0 0" castshadow="false"/>')


def _box_xml(name: str, centre, half, material: str, solid: bool) -> str:
    c = "1" if solid else "0"
    return (f'    <geom name="{name}" type="box" size="{_f(*half)}" pos="{_f(*centre)}" material="{material}" '
            f'contype="{c}" conaffinity="{c}"/>')


def _mjcf(spec: WorldSpec, geo: Geometry, tex_names: list[str], lighting: Lighting,
          style: PlainStyle | None) -> str:
    W, H = spec.size
    L: list[str] = []
    w = L.append
    a, d = lighting.headlight
    w(f'<mujoco model="{spec.name}">')
    w('  <include file="nao.xml"/>')
    w(f'  <statistic center="{W / 2} {H / 2} 1" extent="{max(W, H)}"/>')
    w("  <visual>")
    w(f'    <headlight ambient="{_f(a, a, a)}" diffuse="{_f(d, d, d)}" specular="0 0 0"/>')
    w('    <global offwidth="1280" offheight="960"/>')
    w('    <map znear="0.001" zfar="5"/>')
    w('    <quality shadowsize="0"/>')
    w("  </visual>")
    w("  <asset>")
    for n in tex_names:
        stem = n[:-4]
        w(f'    <texture name="{stem}" type="2d" file="{n}"/>')
    w('    <material name="floor" texture="floor" texuniform="true" texrepeat="0.5 0.5"/>')
    w('    <material name="block" rgba="0.6 0.6 0.6 1"/>')
    if style is None:
        w('    <material name="ceiling" texture="ceiling" texuniform="true" texrepeat="0.5 0.5"/>')
        for n in tex_names:
            stem = n[:-4]
            if stem.startswith(("panel", "furniture")):
                w(f'    <material name="{stem}" texture="{stem}" texuniform="false"/>')
    else:
        # the ceiling glows a little: the light the floor and walls send back up
        w(f'    <material name="ceiling" rgba="{_rgba((240, 240, 236))}" specular="0.1" emission="0.35"/>')
        for j, c in enumerate(style.paints):
            w(f'    <material name="paint_{j:03d}" rgba="{_rgba(c)}" specular="0.1" shininess="0.2"/>')
        for j, c in enumerate(style.furniture):
            w(f'    <material name="furniture_{j:03d}" rgba="{_rgba(c)}" specular="0.2"/>')
        for name, c in (("door", style.door), ("door_frame", style.frame), ("door_handle", (170, 170, 170)),
                        ("skirting", style.skirting), ("poster_frame", (40, 40, 40)), ("lamp_off", (225, 225, 225))):
            w(f'    <material name="{name}" rgba="{_rgba(c)}" specular="0.3"/>')
        w('    <material name="lamp_on" rgba="1 1 1 1" emission="1"/>')
        w('    <material name="switch" rgba="0.95 0.95 0.93 1" specular="0.3"/>')
        for n in tex_names:
            if n.startswith(("poster_", "sign_", "board_", "radiator")):  # photographs, signs, boards, fins
                w(f'    <material name="{n[:-4]}" texture="{n[:-4]}" texuniform="false" specular="0.3"/>')
    w("  </asset>")
    w("  <worldbody>")
    for i, x in enumerate(lighting.lights):
        w(_light_xml(i, x))
    w(f'    <geom name="floor" type="plane" size="{W / 2 + 1} {H / 2 + 1} 0.05" pos="{W / 2} {H / 2} 0" '
      'material="floor" contype="1" conaffinity="1"/>')
    w(f'    <geom name="ceiling" type="box" size="{W / 2 + 0.3} {H / 2 + 0.3} 0.02" '
      f'pos="{W / 2} {H / 2} {spec.wall_height + 0.02}" material="ceiling" contype="0" conaffinity="0"/>')
    for i, b in enumerate(geo.blocks):
        if b in geo.furniture:
            continue
        cx, cy, hx, hy = (b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2
        w(_box_xml(f"block_{i:02d}", (cx, cy, b.height / 2), (hx, hy, b.height / 2), "block", True))
    for i, (c, h) in enumerate(geo.panels):
        mat = f"panel_{i:03d}" if style is None else f"paint_{geo.panel_face[i]:03d}"
        w(_box_xml(f"panel_{i:03d}", c, h, mat, False))
    for i, b in enumerate(geo.furniture):
        cx, cy, hx, hy = (b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2
        w(_box_xml(f"furniture_{i:03d}", (cx, cy, b.height / 2), (hx, hy, b.height / 2), f"furniture_{i:03d}", True))
    for i, dc in enumerate(geo.decor):
        w(_box_xml(f"{dc.kind}_{i:03d}", dc.centre, dc.half, dc.material, False))
    w("  </worldbody>")
    w("</mujoco>")
    return "\n".join(L) + "\n"


def build_from_spec(spec: WorldSpec, seed: int = 0) -> World:
    """Generate the world described by ``spec`` (deterministic for the seed)."""
    rng = np.random.default_rng([seed, 0])
    geo = _geometry(spec, rng)
    style = None
    if spec.appearance == "plain":
        prng = np.random.default_rng([seed, 2])
        style = _plain_style(geo, prng)
        geo.decor = _plain_decor(spec, geo, style, prng)
    assets = _textures(spec, seed, geo, style)  # before another day moves things: the same textures
    lighting = spec.lighting
    moved: list[str] = []
    if spec.day is not None:
        drng = np.random.default_rng([seed, 3, spec.day.seed])
        lighting = _day_lighting(lighting, spec.day, drng)
        moved = _move_objects(spec, geo, spec.day, drng)
    if style is not None:
        geo.decor += _lamps(spec, lighting)
    geo.moved = moved
    occ, dist = _occupancy(spec, geo)
    xml = _mjcf(spec, geo, list(assets), lighting, style)
    assets = dict(assets)
    assets["nao.xml"] = NAO_MJCF.read_bytes()
    routes = dict(spec.routes)
    if spec.start is not None:
        start = spec.start
    elif routes:
        start = next(iter(routes.values())).start_pose
    else:
        start = (spec.size[0] / 2, spec.size[1] / 2, 0.0)
    return World(spec.name, seed, spec, xml, assets, routes, dict(spec.graphs), tuple(start), occ, dist, geo)
