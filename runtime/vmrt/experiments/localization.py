"""Experiment 1, the paper's Fig. 3: localization in one branch, and the working radius.

Three visual paths taught in the simulator's open room (``line``, ``s_curve``, ``ellipse``:
the paper's straight line, S-like and elliptic paths; each memory taught as ``vmrt up``
teaches one, ``keyframe_fraction`` 0.6). Start poses are drawn around the key images: a key
image at random, a camera position at a distance up to 1.5 m from it in any direction, a
heading within 30 degrees of the key image's; the start's distance is the one to the
nearest key image, and the starts are stratified by it (``BANDS``). Each start's view is
rendered (``Simulation.render_at``) and localized by Algorithm 2 twice: the paper's
procedure (exhaustive, every homography, none of our additions: ``LocalizerParams.paper()``)
and ours (``LocalizerParams()``: the retrieval shortlist, the acceptance test, the chain walk).

Classification against the simulator's ground truth, along the path (the issue's first
option; the paper says "the closest key image found ahead of the robot"): the start's
camera is projected on the polyline of the key images' camera positions (arc length s);
the right key image is the first one at or past s (the nearest one ahead along the path).

- **forward**: the chosen key image is ahead along the path, by at most ``REACH_M`` (1 m)
  or up to the key image after the right one, whichever is farther;
- **backward**: behind along the path, by at most ``REACH_M`` or the key image just behind;
- **failure**: not localized (the paper's only failure), or any other key image ("wrong").

Starts whose projection falls past the last key image of an open path (none is ahead of
them) are drawn again. Working radius: the upper edge of the last distance band up to
which every band has at least 90 % of its starts forward or backward.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .common import PAPER, Context, Result, figure, md_table, paper_localizer_params, pct, save_png, taught_memory

WORLD = "open_room"
PATHS = ("line", "s_curve", "ellipse")
BANDS = (0.0, 0.25, 0.5, 0.7, 1.0, 1.25, 1.5)  # m, distance of the start's camera to the nearest key image
QUICK_BANDS = (0.0, 0.25, 0.5)
PER_BAND, QUICK_PER_BAND = 40, 12
HEADING_DEG = 30.0
REACH_M = 1.0
SUCCESS_SHARE = 0.9  # the working radius: every band up to it at least this share forward or backward
CLASSES = ("forward", "backward", "failure")
PROCEDURES = ("paper", "ours")


@dataclass(frozen=True)
class PathGeometry:
    """The key images of one branch, in order: camera positions (x, y), arc length, headings."""

    ids: tuple[int, ...]
    xy: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    closed: bool

    @classmethod
    def from_memory(cls, memory, branch: str | None = None) -> PathGeometry:
        branches = memory.branches()
        ids = branches[branch] if branch is not None else next(iter(branches.values()))
        T = [memory.key(i).T_world_camera for i in ids]
        xy = np.array([t[:2, 3] for t in T])
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
        heading = np.array([math.atan2(t[1, 2], t[0, 2]) for t in T])
        closed = len(ids) > 2 and float(np.linalg.norm(xy[0] - xy[-1])) < 0.5
        return cls(tuple(ids), xy, s, heading, closed)

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def project(self, q) -> float:
        """Arc length of the point of the polyline nearest to ``q`` (x, y); an open path's first
        and last segments extend beyond its ends (negative, or past the length)."""
        q = np.asarray(q, float)
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        ll = np.einsum("ij,ij->i", ab, ab)
        u = np.einsum("ij,ij->i", q - a, ab) / np.where(ll > 0, ll, 1.0)
        lo, hi = np.zeros_like(u), np.ones_like(u)
        if not self.closed:
            lo[0], hi[-1] = -np.inf, np.inf
        u = np.clip(u, lo, hi)
        d = np.linalg.norm(a + u[:, None] * ab - q, axis=1)
        i = int(np.argmin(d))
        return float(self.s[i] + u[i] * math.sqrt(ll[i]))

    def nearest_distance(self, q) -> float:
        return float(np.min(np.linalg.norm(self.xy - np.asarray(q, float), axis=1)))

    def right_index(self, s_q: float) -> int | None:
        """The first key image at or past ``s_q`` (None past the end of an open path)."""
        i = int(np.searchsorted(self.s, s_q - 1e-9))
        if i >= len(self.ids):
            return 0 if self.closed else None
        return i

    def offset(self, s_q: float, i: int) -> float:
        """Signed arc length from the start to key image i (> 0 ahead); wrapped on a closed path."""
        d = float(self.s[i] - s_q)
        if self.closed:
            d = (d + self.length / 2) % self.length - self.length / 2
        return d


def classify(geo: PathGeometry, s_q: float, chosen: int | None) -> str:
    """forward / backward / failure of a localization result (see the module docstring)."""
    right = geo.right_index(s_q)
    if chosen is None or chosen not in geo.ids or right is None:
        return "failure"
    d = geo.offset(s_q, geo.ids.index(chosen))
    n = len(geo.ids)
    # on a closed path the last key image is taken where the first was: its neighbours are the
    # second one ahead and the second-to-last behind
    after = right + 1 if right + 1 < n else (1 if geo.closed else None)
    before = right - 1 if right > 0 else (n - 2 if geo.closed else None)
    ahead = max(REACH_M, geo.offset(s_q, after) if after is not None else 0.0)
    behind = max(REACH_M, -geo.offset(s_q, before) if before is not None else 0.0)
    if 0.0 <= d <= ahead + 1e-9:
        return "forward"
    if -behind - 1e-9 <= d < 0.0:
        return "backward"
    return "failure"


def working_radius(rows: list[dict], bands=BANDS, share: float = SUCCESS_SHARE) -> float:
    """Upper edge of the last band up to which every band has ``share`` of its starts localized
    forward or backward (0 if the first band does not)."""
    radius = 0.0
    for lo, hi in zip(bands, bands[1:]):
        band = [r for r in rows if lo <= r["distance"] < hi]
        if not band or sum(r["class"] != "failure" for r in band) < share * len(band):
            break
        radius = hi
    return radius


@dataclass(frozen=True)
class Start:
    x: float  # base pose
    y: float
    yaw: float
    key_index: int  # the key image it was drawn around
    distance: float  # camera to the nearest key image, m
    heading_deg: float  # camera heading minus the key image's


def camera_offset(sim) -> np.ndarray:
    """The camera's (x, y) in the base frame (render_at places the base)."""
    _, T = sim.render_at(0.0, 0.0, 0.0)
    return T[:2, 3].copy()


def sample_starts(rng: np.random.Generator, geo: PathGeometry, world, cam: np.ndarray, bands, per_band: int,
                  heading_deg: float = HEADING_DEG) -> list[Start]:
    """``per_band`` starts in each distance band, in the free space of ``world``."""
    counts = Counter()
    out: list[Start] = []
    need = per_band * (len(bands) - 1)
    tries = 0
    while len(out) < need:
        tries += 1
        if tries > 200 * need:
            raise RuntimeError(f"sample_starts: could not place {need} starts ({dict(counts)})")
        j = int(rng.integers(len(geo.ids)))
        d = float(rng.uniform(0.0, bands[-1]))
        phi = float(rng.uniform(-math.pi, math.pi))
        dh = float(rng.uniform(-heading_deg, heading_deg))
        c = geo.xy[j] + d * np.array([math.cos(phi), math.sin(phi)])
        yaw = float(geo.heading[j] + math.radians(dh))
        cy, sy = math.cos(yaw), math.sin(yaw)
        bx, by = c[0] - (cy * cam[0] - sy * cam[1]), c[1] - (sy * cam[0] + cy * cam[1])
        if not world.is_free(bx, by, 0.35) or geo.right_index(geo.project(c)) is None:
            continue
        near = geo.nearest_distance(c)
        band = int(np.searchsorted(bands, near, side="right")) - 1
        if not 0 <= band < len(bands) - 1 or counts[band] >= per_band:
            continue
        counts[band] += 1
        out.append(Start(float(bx), float(by), yaw, j, near, dh))
    return out


def run(ctx: Context) -> Result:
    from vmrt.memory import Localizer, LocalizerParams, load_memory
    from vmrt.memory.storage import load_retrieval_index
    from vmrt_sim.core import Simulation
    from vmrt_sim.worlds import build_world

    paths = PATHS[:1] if ctx.quick else PATHS
    bands = QUICK_BANDS if ctx.quick else BANDS
    per_band = QUICK_PER_BAND if ctx.quick else PER_BAND
    folders = {p: taught_memory(WORLD, p, console=ctx.console) for p in paths}
    world = build_world(WORLD)
    rng = np.random.default_rng(ctx.seed)
    rows: list[dict] = []
    memories, geos, starts = {}, {}, {}
    with Simulation(world, mode="kinematic") as sim:
        cam = camera_offset(sim)
        for p in paths:
            memories[p] = load_memory(folders[p], load_images=False)
            geos[p] = PathGeometry.from_memory(memories[p])
            starts[p] = sample_starts(rng, geos[p], world, cam, bands, per_band)
        with ctx.progress() as bar:
            task = bar.add_task("localization: starts", total=sum(len(v) for v in starts.values()))
            for p in paths:
                mem, geo = memories[p], geos[p]
                locs = {"paper": Localizer(mem, paper_localizer_params()),
                        "ours": Localizer(mem, LocalizerParams(), index=load_retrieval_index(folders[p], mem))}
                bar.update(task, description=f"localization: {p} ({len(mem)} key images)")
                for st in starts[p]:
                    img, T = sim.render_at(st.x, st.y, st.yaw)
                    s_q = geo.project(T[:2, 3])
                    for name, loc in locs.items():
                        r = loc.localize(img)
                        rows.append({"path": p, "procedure": name, "x": st.x, "y": st.y, "yaw": st.yaw,
                                     "distance": st.distance, "heading_deg": st.heading_deg,
                                     "chosen": r.key_id, "rule": r.rule, "ms": r.timings_ms["total"],
                                     "class": classify(geo, s_q, r.key_id),
                                     "not_localized": r.key_id is None})
                    bar.advance(task)
    return _result(ctx, rows, memories, geos, paths, bands)


def _radius(rows: list[dict], bands) -> float | str:
    """The working radius, or ">= the last band" when every band succeeds."""
    r = working_radius(rows, bands)
    return r if r < bands[-1] else f">= {bands[-1]:g}"


def _radius_cell(r: float | str) -> str:
    return f"{r:g}" if isinstance(r, float) else r  # 1.25, not the table's one decimal


def _summary(rows: list[dict]) -> dict:
    c = Counter(r["class"] for r in rows)
    n = len(rows)
    none = sum(r["not_localized"] for r in rows)
    return {"starts": n, "forward_pct": pct(c["forward"], n), "backward_pct": pct(c["backward"], n),
            "failure_pct": pct(c["failure"], n), "not_localized": none, "wrong": c["failure"] - none,
            "median_ms": float(np.median([r["ms"] for r in rows])) if rows else math.nan}


def _result(ctx: Context, rows: list[dict], memories, geos, paths, bands) -> Result:
    within = 0.5 if ctx.quick else 0.7
    head: dict = {"criterion": "along the path: the right key image is the first one ahead of the start's "
                               f"projection; forward/backward within {REACH_M:g} m or one key image",
                  "within_m": within, "paths": {p: len(memories[p]) for p in paths}}
    table_rows = []
    for proc in PROCEDURES:
        mine = [r for r in rows if r["procedure"] == proc]
        near = [r for r in mine if r["distance"] < within]
        s = _summary(near)
        head[proc] = {**s, "working_radius_m": _radius(mine, bands),
                      "per_path": {p: {**_summary([r for r in near if r["path"] == p]),
                                       "working_radius_m": _radius([r for r in mine if r["path"] == p], bands)}
                                   for p in paths}}
        for p in paths:
            ps = head[proc]["per_path"][p]
            table_rows.append([p, proc, ps["starts"], ps["forward_pct"], ps["backward_pct"], ps["failure_pct"],
                               f"{ps['not_localized']} / {ps['wrong']}", _radius_cell(ps["working_radius_m"]),
                               ps["median_ms"]])
        table_rows.append([f"**all {len(paths)}**", f"**{proc}**", s["starts"], s["forward_pct"], s["backward_pct"],
                           s["failure_pct"], f"{s['not_localized']} / {s['wrong']}",
                           _radius_cell(head[proc]["working_radius_m"]), s["median_ms"]])
    table_rows.append(["paper (Nao, 3 paths)", "exhaustive", "-", f"> {PAPER['localization_forward_pct']:g}",
                       PAPER["localization_backward_pct"], PAPER["localization_failure_pct"], "0 / -",
                       f"~{PAPER['working_radius_m']:g}", "~7000 (90 key images)"])
    t1 = md_table(["path", "procedure", f"starts < {within:g} m", "forward %", "backward %", "failure %",
                   "not localized / wrong", "working radius m", "median ms"], table_rows, "llrrrrrrr")
    band_rows = []
    for lo, hi in zip(bands, bands[1:]):
        for proc in PROCEDURES:
            s = _summary([r for r in rows if r["procedure"] == proc and lo <= r["distance"] < hi])
            band_rows.append([f"{lo:g}-{hi:g} m", proc, s["starts"], s["forward_pct"], s["backward_pct"],
                              s["failure_pct"]])
    t2 = md_table(["distance to the nearest key image", "procedure", "starts", "forward %", "backward %",
                   "failure %"], band_rows, "llrrrr")
    head["bands"] = [{"band": r[0], "procedure": r[1], "forward_pct": r[3], "backward_pct": r[4],
                      "failure_pct": r[5]} for r in band_rows]
    rules = Counter((r["procedure"], r["rule"]) for r in rows)
    head["rules"] = {f"{a}/{b}": n for (a, b), n in sorted(rules.items())}
    fig = _figure(ctx, rows, memories, geos, paths)
    checks = {}
    if ctx.quick:
        for proc in PROCEDURES:
            s = head[proc]
            checks[f"{proc}: no failure within {within:g} m"] = s["failure_pct"] == 0.0
            checks[f"{proc}: at least 80 % forward within {within:g} m"] = s["forward_pct"] >= 80.0
    table = (f"Starts around the key images of {', '.join(paths)} (open room), heading within "
             f"{HEADING_DEG:g} degrees; classified along the path against ground truth.\n\n{t1}\n\n"
             f"By distance band (all paths):\n\n{t2}\n")
    return Result("localization", head, table, [fig], checks)


def _figure(ctx: Context, rows, memories, geos, paths):
    from matplotlib.markers import MarkerStyle

    fig, axes = figure(len(PROCEDURES), len(paths), figsize=(4.2 * len(paths), 7.6), squeeze=False)
    style = {"forward": ("tab:blue", ">"), "backward": ("tab:red", ">"), "failure": ("k", "x")}
    for r_i, proc in enumerate(PROCEDURES):
        for c_i, p in enumerate(paths):
            ax = axes[r_i][c_i]
            geo = geos[p]
            mine = [r for r in rows if r["procedure"] == proc and r["path"] == p]
            for cls in CLASSES:
                col, mk = style[cls]
                for r in (x for x in mine if x["class"] == cls):
                    m = mk if mk == "x" else MarkerStyle(mk).rotated(rad=r["yaw"])
                    ax.scatter([r["x"]], [r["y"]], s=14 if mk != "x" else 18, c=col, marker=m, linewidths=0.8,
                               zorder=3 if cls != "failure" else 4)
            ax.plot(geo.xy[:, 0], geo.xy[:, 1], c="0.6", lw=0.8, zorder=1)
            for (x, y), h in zip(geo.xy, geo.heading):
                ax.scatter([x], [y], s=46, c="tab:green", marker=MarkerStyle(">").rotated(rad=h), edgecolors="k",
                           linewidths=0.4, zorder=5)
            s = _summary(mine)
            ax.set_title(f"{p}, {proc}: F {s['forward_pct']:.0f} %  B {s['backward_pct']:.0f} %  "
                         f"X {s['failure_pct']:.0f} %", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    for cls in CLASSES:
        col, mk = style[cls]
        axes[0][0].scatter([], [], c=col, marker=mk if mk == "x" else ">", label=cls)
    axes[0][0].scatter([], [], c="tab:green", marker=">", edgecolors="k", label="key images")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle("Fig. 3: localization around a visual path", fontsize=10)
    fig.tight_layout()
    return save_png(fig, ctx.folder / "fig3_localization.png")
