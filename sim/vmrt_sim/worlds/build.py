"""Generate a world (MJCF + textures + free-space map) from a WorldSpec and a seed.

Deterministic: the same spec and seed give the same XML and the same texture bytes.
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
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from vmrt.errors import VmrtError

from .. import textures as tx
from ..model import NAO_MJCF
from ..routes import Route, RouteGraph
from .spec import Block, WorldSpec

GENERATOR_VERSION = 2
GRID_RES = 0.05  # m per cell of the occupancy map
PANEL_MAX = 2.5  # m, wall faces are split into panels at most this wide, each its own texture
TEX_SIZE = 512


@dataclass
class Geometry:
    """Everything placed in the world, before textures: blocks, wall panels, furniture."""

    blocks: list[Block]
    furniture: list[Block]
    panels: list[tuple[np.ndarray, np.ndarray]]  # (centre xyz, half size xyz) of thin visual boxes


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
        if len(route):
            qx = np.clip(route[:, 0], b.x0, b.x1)
            qy = np.clip(route[:, 1], b.y0, b.y1)
            if np.hypot(route[:, 0] - qx, route[:, 1] - qy).min() < spec.clutter.keepout:
                continue
        if any(b.x0 < o.x1 + 0.3 and o.x0 < b.x1 + 0.3 and b.y0 < o.y1 + 0.3 and o.y0 < b.y1 + 0.3
               for o in placed + list(spec.blocks)):
            continue
        placed.append(b)
    return placed


def _geometry(spec: WorldSpec, rng: np.random.Generator) -> Geometry:
    W, H = spec.size
    t = 0.2
    wh = spec.wall_height
    outer = [Block(-t, -t, W + t, 0.0, wh), Block(-t, H, W + t, H + t, wh),
             Block(-t, 0.0, 0.0, H, wh), Block(W, 0.0, W + t, H, wh)]
    blocks = outer + list(spec.blocks)
    furniture = _place_clutter(spec, rng)
    panels: list[tuple[np.ndarray, np.ndarray]] = []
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
    return Geometry(blocks=blocks, furniture=furniture, panels=panels)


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


def _spec_key(spec: WorldSpec, seed: int) -> str:
    blob = json.dumps({"spec": spec.to_dict(), "seed": seed, "v": GENERATOR_VERSION, "tex": TEX_SIZE},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cache_root() -> Path:
    return Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt")) / "worlds"


def _textures(spec: WorldSpec, seed: int, geo: Geometry) -> dict[str, bytes]:
    """Texture PNGs by file name, from the cache or generated (then cached)."""
    names = ["floor.png", "ceiling.png"] + [f"panel_{i:03d}.png" for i in range(len(geo.panels))]
    names += [f"furniture_{i:03d}.png" for i in range(len(geo.furniture))]
    folder = cache_root() / _spec_key(spec, seed)
    if all((folder / n).is_file() for n in names):
        return {n: (folder / n).read_bytes() for n in names}
    out: dict[str, bytes] = {}
    for i, n in enumerate(names):
        rng = np.random.default_rng([seed, 1, i])
        if n == "floor.png":
            img = tx.floor_texture(rng)
        elif n == "ceiling.png":
            img = tx.ceiling(rng)
        else:
            img = tx.wall_texture(rng, TEX_SIZE, TEX_SIZE)[1]
        out[n] = tx.png_bytes(img)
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


def _mjcf(spec: WorldSpec, geo: Geometry, tex_names: list[str]) -> str:
    W, H = spec.size
    L: list[str] = []
    w = L.append
    w(f'<mujoco model="{spec.name}">')
    w('  <include file="nao.xml"/>')
    w(f'  <statistic center="{W / 2} {H / 2} 1" extent="{max(W, H)}"/>')
    w("  <visual>")
    w('    <headlight ambient="0.4 0.4 0.4" diffuse="0.45 0.45 0.45" specular="0 0 0"/>')
    w('    <global offwidth="1280" offheight="960"/>')
    w('    <map znear="0.001" zfar="5"/>')
    w('    <quality shadowsize="0"/>')
    w("  </visual>")
    w("  <asset>")
    for n in tex_names:
        stem = n[:-4]
        w(f'    <texture name="{stem}" type="2d" file="{n}"/>')
    w('    <material name="floor" texture="floor" texuniform="true" texrepeat="0.5 0.5"/>')
    w('    <material name="ceiling" texture="ceiling" texuniform="true" texrepeat="0.5 0.5"/>')
    w('    <material name="block" rgba="0.6 0.6 0.6 1"/>')
    for n in tex_names:
        stem = n[:-4]
        if stem.startswith(("panel", "furniture")):
            w(f'    <material name="{stem}" texture="{stem}" texuniform="false"/>')
    w("  </asset>")
    w("  <worldbody>")
    w('    <light name="sun" directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.35 0.35 0.35"'
      ' castshadow="false"/>')
    w(f'    <geom name="floor" type="plane" size="{W / 2 + 1} {H / 2 + 1} 0.05" pos="{W / 2} {H / 2} 0" '
      'material="floor" contype="1" conaffinity="1"/>')
    w(f'    <geom name="ceiling" type="box" size="{W / 2 + 0.3} {H / 2 + 0.3} 0.02" '
      f'pos="{W / 2} {H / 2} {spec.wall_height + 0.02}" material="ceiling" contype="0" conaffinity="0"/>')
    for i, b in enumerate(geo.blocks):
        if b in geo.furniture:
            continue
        cx, cy, hx, hy = (b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2
        w(f'    <geom name="block_{i:02d}" type="box" size="{_f(hx, hy, b.height / 2)}" '
          f'pos="{_f(cx, cy, b.height / 2)}" material="block" contype="1" conaffinity="1"/>')
    for i, (c, h) in enumerate(geo.panels):
        w(f'    <geom name="panel_{i:03d}" type="box" size="{_f(*h)}" pos="{_f(*c)}" material="panel_{i:03d}" '
          'contype="0" conaffinity="0"/>')
    for i, b in enumerate(geo.furniture):
        cx, cy, hx, hy = (b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2
        w(f'    <geom name="furniture_{i:03d}" type="box" size="{_f(hx, hy, b.height / 2)}" '
          f'pos="{_f(cx, cy, b.height / 2)}" material="furniture_{i:03d}" contype="1" conaffinity="1"/>')
    w("  </worldbody>")
    w("</mujoco>")
    return "\n".join(L) + "\n"


def build_from_spec(spec: WorldSpec, seed: int = 0) -> World:
    """Generate the world described by ``spec`` (deterministic for the seed)."""
    rng = np.random.default_rng([seed, 0])
    geo = _geometry(spec, rng)
    occ, dist = _occupancy(spec, geo)
    assets = _textures(spec, seed, geo)
    xml = _mjcf(spec, geo, list(assets))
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
