"""A visual memory taught in the simulator, and the cache that makes a second start skip it.

``vmrt up`` (a config's ``memory.teach``), ``vmrt memory build --world W --route R``, the
experiments and the benchmarks all teach through here: drive the route in the simulator
(:func:`vmrt_sim.teach.teach_route`), build the memory (:func:`vmrt.memory.build.build_memory`,
which imports no simulator), save it with its retrieval index. :func:`ensure_memory` reuses a
folder whose manifest records the same teach spec, and never overwrites a memory it did not teach.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from vmrt.config import MemoryConfig, TeachSpec
from vmrt.errors import VmrtError


def sim_frames(spec: TeachSpec, progress=None) -> list:
    """Teach frames from the simulator; ``spec.route`` is one route name or several, comma
    separated (one branch each, taught as a RouteGraph)."""
    from vmrt_sim.teach import teach_route

    w, target = teach_world(spec)
    drive = {k: v for k, v in (("speed", spec.speed), ("frame_hz", spec.frame_hz)) if v is not None}
    return teach_route(w, target, seed=spec.seed, progress=progress, camera=teach_camera(spec), **drive).frames


def teach_world(spec: TeachSpec):
    """The world of ``spec`` and the route (or RouteGraph of several) to drive in it; a
    VmrtError starting with ``world:`` or ``route:`` when either is not there."""
    from vmrt_sim.routes import RouteGraph
    from vmrt_sim.worlds import build_world

    try:
        w = build_world(spec.world, seed=spec.seed)
    except VmrtError as e:
        raise VmrtError(f"world: {e}") from None
    routes = w.routes
    names = [r.strip() for r in spec.route.split(",") if r.strip()]
    for r in names:
        if r not in routes:
            raise VmrtError(f"route: world {spec.world!r} has no route {r!r} (routes: {', '.join(routes)})")
    return w, routes[names[0]] if len(names) == 1 else RouteGraph({r: routes[r] for r in names}, name=spec.route)


def check_teach(spec: TeachSpec) -> None:
    """What ``vmrt check`` can tell of a teach spec before anything runs: the world builds,
    its routes hold the named ones, the camera model is valid (VmrtError naming the key)."""
    try:
        teach_world(spec)
    except VmrtError as e:
        raise VmrtError(f"memory.teach.{e}") from None
    teach_camera(spec)


def teach_camera(spec: TeachSpec):
    """``spec.camera`` as the simulator's camera model (None: the ideal camera)."""
    from pydantic import ValidationError

    from vmrt_sim.params import CameraParams

    if spec.camera is None:
        return None
    try:
        return CameraParams.model_validate(spec.camera)
    except ValidationError as e:
        err = e.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise VmrtError(f"memory.teach.camera.{where}: {err['msg']}") from None


def build_params(**given):
    """BuildParams with the given values; the ones left None keep BuildParams' defaults."""
    from vmrt.memory.build import BuildParams

    return BuildParams(**{k: v for k, v in given.items() if v is not None})


def teach_memory(folder: Path, spec: TeachSpec, *, keep_images: bool = True, retrieval: bool = True,
                 junction_min_matches: int | None = None, console=None):
    """Teach ``spec``'s route in the simulator and save the memory built from it in ``folder``,
    with a progress bar (the drive, then the features). The manifest keeps ``spec`` (its
    ``meta.teach``), which is how :func:`ensure_memory` recognizes it later."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from vmrt.memory.build import build_memory
    from vmrt.memory.retrieval import BowIndex
    from vmrt.memory.storage import save_memory

    with Progress(TextColumn("[vmrt] {task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console, transient=False) as bar:
        drive = bar.add_task(f"teaching {spec.world}/{spec.route} in the simulator", total=1.0)
        frames = sim_frames(spec, progress=lambda f: bar.update(drive, completed=f))
        bar.update(drive, completed=1.0)
        feats = bar.add_task(f"building the memory from {len(frames)} frames", total=len(frames))
        params = build_params(feature_method=spec.method, keyframe_fraction=spec.keyframe_fraction,
                               junction_min_matches=junction_min_matches, keep_images=keep_images)
        mem = build_memory(frames, params, progress=lambda d, _n: bar.update(feats, completed=d),
                           meta={"source": f"simulator world {spec.world} seed {spec.seed} route {spec.route}",
                                 "teach": spec.model_dump()})
        idx = BowIndex.build(mem) if retrieval else None
    save_memory(mem, folder, retrieval=idx)
    return mem


def ensure_memory(cfg: MemoryConfig, console=None) -> Path | None:
    """The session's memory folder, taught first when the config says how and it is not
    there yet (a cache: a second start reuses it). A folder holding another memory than
    the one described is an error, never overwritten, unless vmrt taught it (a stale cache).
    Two processes that want the same folder at once (two sessions started together on an
    empty cache) take turns on a lock file beside it: the second reuses what the first taught."""
    folder = cfg.folder()
    if folder is None or cfg.teach is None:
        return folder
    with _folder_lock(folder, console):
        return _ensure_memory(cfg, folder, console)


@contextlib.contextmanager
def _folder_lock(folder: Path, console=None):
    """An exclusive flock on ``.<name>.lock`` beside ``folder`` (released when the holder ends,
    whatever way it ends); said once when another process holds it."""
    import fcntl

    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f".{folder.name}.lock", "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if console is not None:
                console.print(f"[vmrt] visual memory {folder}: another process is teaching it; waiting",
                              markup=False, soft_wrap=True)
            fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _ensure_memory(cfg: MemoryConfig, folder: Path, console=None) -> Path:
    from vmrt.memory.storage import MANIFEST, load_manifest

    want = cfg.teach.model_dump()
    if (folder / MANIFEST).is_file():
        have = (load_manifest(folder).get("meta") or {}).get("teach")
        if have == want:
            if console is not None:
                console.print(f"[vmrt] visual memory {folder}: taught before, reused", markup=False,
                              soft_wrap=True)
            return folder
        if not isinstance(have, dict):
            raise VmrtError(f"memory.path: {folder} holds a memory that was not taught from memory.teach "
                            f"({want}); remove it, or point memory.path elsewhere")
    elif folder.exists() and any(folder.iterdir()):
        raise VmrtError(f"memory.path: {folder} exists and is not a visual memory; remove it or point "
                        "memory.path elsewhere")
    mem = teach_memory(folder, cfg.teach, console=console)
    if console is not None:
        console.print(f"[vmrt] visual memory {folder}: {len(mem)} key images (taught now; reused next time)",
                      markup=False, soft_wrap=True)
    return folder
