"""The short description a world is generated from (a Python object, a dict, a JSON/YAML file).

Format (dict / JSON / YAML), lengths in metres, angles in radians::

    name: my_room
    size: [10, 10]            # arena [0, W] x [0, H]; outer walls are added around it
    wall_height: 2.5
    blocks:                   # solid axis-aligned boxes: walls, pillars, furniture
      - {min: [0, 2], max: [8, 4]}               # height defaults to wall_height
      - {min: [4, 4], max: [5, 4.6], height: 0.75}
    clutter: {count: 15, keepout: 0.8}           # random furniture, away from the routes
    routes:                   # teach routes (see vmrt_sim.routes.Route.from_dict)
      loop: {shape: ellipse, center: [5, 5], a: 3, b: 2}
    graphs:                   # branching routes
      fork: {branches: {trunk: {points: [[1, 5], [5, 5]]}, left: {points: [[5, 5], [8, 7]]}}}
    start: [1, 1, 0]          # default robot pose (x, y, yaw); else the first route's start
    appearance: plain         # textured (default: posters, speckle, tiles) or plain (painted walls,
                              # doors, skirting, a few photographs, plain furniture)
    lighting:                 # default: a headlight (ambient 0.4, diffuse 0.45) and one sun
      headlight: [0.3, 0.1]   # ambient, diffuse
      lights:                 # at most 7; colour x intensity is the diffuse light
        - {pos: [3, 3, 2.45], colour: [1, 0.95, 0.85], intensity: 0.6}             # a down-light
        - {pos: [0, 0, 3], dir: [0.3, 0.2, -1], directional: true, intensity: 0.35}  # a sun
    day: {seed: 2, moved: 3}  # "another day": the lights changed and a few objects moved
                              # (WorldSpec.another_day); same geometry and textures otherwise
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from vmrt.errors import VmrtError

from ..routes import Route, RouteGraph


@dataclass(frozen=True)
class Block:
    """A solid box on the floor: [x0, x1] x [y0, y1] x [0, height]."""

    x0: float
    y0: float
    x1: float
    y1: float
    height: float

    def __post_init__(self) -> None:
        if not (self.x1 > self.x0 and self.y1 > self.y0 and self.height > 0):
            raise VmrtError(f"block {self}: needs min < max and height > 0")


@dataclass(frozen=True)
class Clutter:
    """Random furniture-like boxes: ``count`` of them, at least ``keepout`` m from every route."""

    count: int = 0
    keepout: float = 0.8


APPEARANCES = ("textured", "plain")
MAX_LIGHTS = 7  # MuJoCo renders 8 lights at most, one of them the headlight


def _vec(v: Any, n: int, what: str) -> tuple[float, ...]:
    t = tuple(float(x) for x in v)
    if len(t) != n or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{what} must be {n} finite numbers, got {v!r}")
    return t


@dataclass(frozen=True)
class Light:
    """A lamp: a spotlight at ``pos`` shining along ``dir`` (a down-light by default) within
    ``cutoff`` degrees, or ``directional`` (a sun). Its diffuse light is ``colour`` x ``intensity``;
    ``attenuation`` (constant, linear, quadratic in the distance) as MuJoCo's."""

    pos: tuple[float, float, float]
    dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 0.5
    directional: bool = False
    cutoff: float = 80.0
    exponent: float = 1.0
    attenuation: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (self.intensity >= 0 and 0 < self.cutoff <= 180 and self.exponent >= 0
                and min(self.colour) >= 0 and min(self.attenuation) >= 0):
            raise VmrtError(f"light {self}: needs intensity >= 0, 0 < cutoff <= 180, colour and attenuation >= 0")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Light:
        known = {"pos", "dir", "colour", "intensity", "directional", "cutoff", "exponent", "attenuation"}
        extra = set(d) - known
        if extra:
            raise ValueError(f"unknown light keys {sorted(extra)} (known: {', '.join(sorted(known))})")
        kw: dict[str, Any] = {"pos": _vec(d["pos"], 3, "light pos")}
        for k in ("dir", "colour", "attenuation"):
            if k in d:
                kw[k] = _vec(d[k], 3, f"light {k}")
        for k in ("intensity", "cutoff", "exponent"):
            if k in d:
                kw[k] = float(d[k])
        if "directional" in d:
            kw["directional"] = bool(d["directional"])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        return {"pos": list(self.pos), "dir": list(self.dir), "colour": list(self.colour),
                "intensity": self.intensity, "directional": self.directional, "cutoff": self.cutoff,
                "exponent": self.exponent, "attenuation": list(self.attenuation)}


@dataclass(frozen=True)
class Lighting:
    """The headlight (ambient, diffuse: light that follows the camera, standing in for the
    room's indirect light) and the lamps. The default is what every world had before lights
    were part of the spec."""

    headlight: tuple[float, float] = (0.4, 0.45)
    lights: tuple[Light, ...] = (Light(pos=(0.0, 0.0, 3.0), dir=(0.3, 0.2, -1.0), intensity=0.35,
                                       directional=True),)

    def __post_init__(self) -> None:
        if len(self.lights) > MAX_LIGHTS:
            raise VmrtError(f"lighting: {len(self.lights)} lights, at most {MAX_LIGHTS} (MuJoCo renders 8 with "
                            "the headlight)")
        if min(self.headlight) < 0:
            raise VmrtError(f"lighting: headlight {self.headlight} must be >= 0")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Lighting:
        kw: dict[str, Any] = {}
        if "headlight" in d:
            kw["headlight"] = _vec(d["headlight"], 2, "headlight [ambient, diffuse]")
        if "lights" in d:
            kw["lights"] = tuple(Light.from_dict(x) for x in d["lights"] or [])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        return {"headlight": list(self.headlight), "lights": [x.to_dict() for x in self.lights]}


@dataclass(frozen=True)
class Day:
    """"Another day" of a world: the same geometry, the lights changed (each lamp's intensity
    by up to +-``light_change``, its colour by up to ``colour_change``, one lamp in six off,
    the headlight by up to +-30 %) and ``moved`` objects moved (furniture by up to ``shift`` m,
    posters along their wall), all drawn from ``seed``."""

    seed: int = 1
    moved: int = 3
    shift: float = 0.4
    light_change: float = 0.5
    colour_change: float = 0.15

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Day:
        dflt = cls()
        return cls(int(d.get("seed", dflt.seed)), int(d.get("moved", dflt.moved)), float(d.get("shift", dflt.shift)),
                   float(d.get("light_change", dflt.light_change)), float(d.get("colour_change", dflt.colour_change)))

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "moved": self.moved, "shift": self.shift, "light_change": self.light_change,
                "colour_change": self.colour_change}


@dataclass(frozen=True)
class WorldSpec:
    name: str
    size: tuple[float, float] = (10.0, 10.0)
    wall_height: float = 2.5
    blocks: tuple[Block, ...] = ()
    clutter: Clutter = field(default_factory=Clutter)
    routes: dict[str, Route] = field(default_factory=dict)
    graphs: dict[str, RouteGraph] = field(default_factory=dict)
    start: tuple[float, float, float] | None = None
    appearance: str = "textured"
    lighting: Lighting = field(default_factory=Lighting)
    day: Day | None = None

    def __post_init__(self) -> None:
        if self.appearance not in APPEARANCES:
            raise VmrtError(f"world {self.name!r}: unknown appearance {self.appearance!r} "
                            f"(known: {', '.join(APPEARANCES)})")

    def another_day(self, seed: int = 1, moved: int = 3) -> WorldSpec:
        """The same world on another day (:class:`Day`): build it with the same seed."""
        return replace(self, day=Day(seed=seed, moved=moved))

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "world") -> WorldSpec:
        try:
            name = str(d["name"])
            size = tuple(float(v) for v in d.get("size", (10.0, 10.0)))
            wh = float(d.get("wall_height", 2.5))
            blocks = tuple(
                Block(float(b["min"][0]), float(b["min"][1]), float(b["max"][0]), float(b["max"][1]),
                      float(b.get("height", wh)))
                for b in d.get("blocks", [])
            )
            cl = d.get("clutter", {}) or {}
            clutter = Clutter(int(cl.get("count", 0)), float(cl.get("keepout", 0.8)))
            routes = {k: Route.from_dict(v, k) for k, v in (d.get("routes") or {}).items()}
            graphs = {k: RouteGraph.from_dict(v, k) for k, v in (d.get("graphs") or {}).items()}
            start = tuple(float(v) for v in d["start"]) if d.get("start") is not None else None
            appearance = str(d.get("appearance", "textured"))
            lighting = Lighting.from_dict(d["lighting"]) if d.get("lighting") is not None else Lighting()
            day = Day.from_dict(d["day"]) if d.get("day") is not None else None
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise VmrtError(f"{where}: invalid world description ({type(e).__name__}: {e})") from None
        if len(size) != 2 or min(size) <= 0:
            raise VmrtError(f"{where}: size must be [W, H] > 0")
        try:
            return cls(name, size, wh, blocks, clutter, routes, graphs, start,  # type: ignore[arg-type]
                       appearance, lighting, day)
        except VmrtError as e:
            raise VmrtError(f"{where}: {e}") from None

    @classmethod
    def from_file(cls, path: str | Path) -> WorldSpec:
        p = Path(path)
        if not p.is_file():
            raise VmrtError(f"{p}: world description not found")
        text = p.read_text()
        try:
            if p.suffix in (".yaml", ".yml"):
                import yaml

                data = yaml.safe_load(text)
            else:
                data = json.loads(text)
        except Exception as e:  # noqa: BLE001 - any parse error is a user error here
            raise VmrtError(f"{p}: cannot parse world description ({e})") from None
        if not isinstance(data, dict):
            raise VmrtError(f"{p}: world description must be a mapping")
        return cls.from_dict(data, str(p))

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "size": list(self.size),
            "wall_height": self.wall_height,
            "blocks": [{"min": [b.x0, b.y0], "max": [b.x1, b.y1], "height": b.height} for b in self.blocks],
            "clutter": {"count": self.clutter.count, "keepout": self.clutter.keepout},
            "routes": {k: r.to_dict() for k, r in self.routes.items()},
            "graphs": {k: g.to_dict() for k, g in self.graphs.items()},
            "start": list(self.start) if self.start is not None else None,
            # written only when not the default: the worlds described before keep their keys (and caches)
            **({"appearance": self.appearance} if self.appearance != "textured" else {}),
            **({"lighting": self.lighting.to_dict()} if self.lighting != Lighting() else {}),
            **({"day": self.day.to_dict()} if self.day is not None else {}),
        }
