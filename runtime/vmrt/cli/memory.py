"""``vmrt memory build|info|plot``, ``vmrt localize``, ``vmrt plan``: the visual memory's commands.

This is where the memory meets the simulator and the recordings: a memory taught in the
simulator or read from a recording is wired here, and its frames passed to
:func:`vmrt.memory.build.build_memory`, which imports neither.

- ``vmrt memory build OUT (--teach RUN | --images FOLDER --K fx,fy,cx,cy | --recording X.mcap
  | --world W --route R[,R2...])``
- ``vmrt memory info MEMORY [--json]``
- ``vmrt memory plot MEMORY OUT.png [--path A,B] [--target N]``
- ``vmrt localize MEMORY IMAGE [--target N] [--mode retrieval|exhaustive] [--no-lazy] [--no-acceptance]
  [--K fx,fy,cx,cy] [--json]`` (exit 1 when not localized)
- ``vmrt plan MEMORY FROM TO [--planner dijkstra|astar|hops|matches] [--alpha] [--beta]``

Library errors are :class:`vmrt.errors.VmrtError`; :func:`vmrt.cli.main` turns them into
exit status 2 with a one-line message.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import typer

from vmrt.config import TeachSpec
from vmrt.errors import VmrtError

memory_app = typer.Typer(help="Build, inspect and draw visual memories.", no_args_is_help=True)


def _parse_K(text: str) -> np.ndarray:
    try:
        fx, fy, cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise VmrtError(f"--K: expected 'fx,fy,cx,cy' (4 numbers), got {text!r}") from None
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


@memory_app.command("build")
def build_command(
    out: Path = typer.Argument(..., help="memory folder to write"),
    teach: Path | None = typer.Option(None, help="a saved teach run folder (vmrt_sim TeachRun)"),
    images: Path | None = typer.Option(None, help="a folder of images (sub-folders = branches)"),
    recording: Path | None = typer.Option(None, help="a vmrt MCAP recording with camera images"),
    topic: str = typer.Option("camera/top/image", help="--recording: image key suffix"),
    every: int = typer.Option(1, help="--recording: keep every n-th image"),
    K: str | None = typer.Option(None, "--K", help="intrinsics fx,fy,cx,cy for --images"),
    fps: float | None = typer.Option(None, help="--images: stamps = index / fps"),
    world: str | None = typer.Option(None, help="teach in the simulator: world name"),
    route: str | None = typer.Option(None, help="teach in the simulator: route name(s) of the world, "
                                                   "comma separated for several branches"),
    seed: int = typer.Option(0, help="simulator seed"),
    speed: float | None = typer.Option(None, help="simulator teach speed (m/s; default: the teach driver's)"),
    frame_hz: float | None = typer.Option(None, help="simulator teach frame rate (Hz; default: the driver's)"),
    method: str | None = typer.Option(None, help="feature method (default: BuildParams')"),
    keyframe_fraction: float | None = typer.Option(None, help="new key image under this matched fraction"),
    junction_min_matches: int | None = typer.Option(None, help="matches for a junction edge"),
    keep_images: bool = typer.Option(True, help="store the key images"),
    retrieval: bool = typer.Option(True, help="build and store the retrieval index"),
) -> None:
    """Build a visual memory from a teach run and save it."""
    from vmrt.memory.build import build_memory, frames_from_folder
    from vmrt.memory.retrieval import BowIndex
    from vmrt.memory.storage import save_memory
    from vmrt.recording.frames import frames_from_recording
    from vmrt_sim.taught_memory import build_params, teach_memory

    sources = [s for s in (teach, images, recording, world) if s is not None]
    if len(sources) != 1:
        raise VmrtError("memory build: give exactly one of --teach, --images, --recording or --world/--route")
    if teach is not None:
        from vmrt_sim.teach import TeachRun

        frames, meta = TeachRun.load(teach).frames, {"source": f"teach run {teach}"}
    elif recording is not None:
        frames = frames_from_recording(recording, topic=topic, every=every)
        meta = {"source": f"recording {recording} topic {topic}"}
    elif images is not None:
        if K is None:
            raise VmrtError("memory build --images: --K fx,fy,cx,cy is required")
        frames, meta = frames_from_folder(images, _parse_K(K), fps=fps), {"source": f"images {images}"}
    else:
        if route is None:
            raise VmrtError("memory build --world: --route is required")
        spec = TeachSpec(world=world, route=route, seed=seed, speed=speed, frame_hz=frame_hz, method=method,
                         keyframe_fraction=keyframe_fraction)
        mem = teach_memory(out, spec, keep_images=keep_images, retrieval=retrieval,
                           junction_min_matches=junction_min_matches)
        _report(out, mem)
        return
    params = build_params(feature_method=method, keyframe_fraction=keyframe_fraction,
                          junction_min_matches=junction_min_matches, keep_images=keep_images)
    mem = build_memory(frames, params, meta=meta, log=typer.echo)
    idx = BowIndex.build(mem) if retrieval else None
    save_memory(mem, out, retrieval=idx)
    _report(out, mem)


def _report(out: Path, mem) -> None:
    s = mem.summary()
    typer.echo(f"{out}: {s['key_images']} key images, {s['edges']} edges "
               f"({s['junction_edges']} junction), branches {s['branches']}")


@memory_app.command("info")
def info_command(
    memory: Path = typer.Argument(..., help="memory folder"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Summarize a visual memory: key images, edges, branches, junctions, format."""
    from vmrt.memory.costs import edge_costs
    from vmrt.memory.storage import load_manifest, load_memory, memory_bytes

    man = load_manifest(memory)
    mem = load_memory(memory, load_images=False)
    s = mem.summary()
    costs = list(edge_costs(mem).values())
    s.update({
        "path": str(memory), "format": f"{man['format']} v{man['version']}",
        "bytes_on_disk": memory_bytes(memory), "meta": mem.meta,
        "edge_cost_eq1": ({"min": min(costs), "median": float(np.median(costs)), "max": max(costs)}
                          if costs else {}),
        "retrieval_index": "retrieval.npz" in man.get("files", {}),
        # images are not loaded for `info`: count the stored ones from the manifest
        "images_kept": sum(1 for n in man.get("nodes", []) if n.get("image")),
    })
    if as_json:
        typer.echo(json.dumps(s, indent=1, default=str))
        return
    for k, v in s.items():
        typer.echo(f"{k:>20}: {v}")


@memory_app.command("plot")
def plot_command(
    memory: Path = typer.Argument(..., help="memory folder"),
    out: Path = typer.Argument(..., help="PNG to write"),
    path: str | None = typer.Option(None, help="draw the planned path FROM,TO"),
    target: int | None = typer.Option(None, help="highlight this key image"),
) -> None:
    """Draw the memory (poses, branches, junctions) as a PNG, like the paper's Fig. 4."""
    from vmrt.memory.planning import get_shortest_path
    from vmrt.memory.plot import plot_memory
    from vmrt.memory.storage import load_memory

    mem = load_memory(memory, load_images=False)
    nodes = None
    if path:
        try:
            a, b = (int(v) for v in path.split(","))
        except ValueError:
            raise VmrtError(f"--path: expected FROM,TO key-image ids, got {path!r}") from None
        nodes = list(get_shortest_path(mem, a, b).path)
        target = b if target is None else target
    plot_memory(mem, out, path=nodes, target=target)
    typer.echo(f"wrote {out}")


def _read_image(path: Path) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise VmrtError(f"{path}: no such image")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise VmrtError(f"{path}: unreadable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def localize(
    memory: Path = typer.Argument(..., help="memory folder"),
    image: Path = typer.Argument(..., help="current image (PNG/JPG)"),
    target: int | None = typer.Option(None, "--target", help="target key image (branch rule)"),
    mode: str = typer.Option("retrieval", help="retrieval | exhaustive (the paper: every key image)"),
    shortlist: int = typer.Option(8, help="key images verified in retrieval mode"),
    lazy: bool = typer.Option(True, "--lazy/--no-lazy",
                              help="homographies only as far as the decision needs (same result); the paper: off"),
    acceptance: bool = typer.Option(True, "--acceptance/--no-acceptance",
                                    help="our acceptance test and decision safeguards; off: Algorithm 2 as written"),
    min_confidence: float | None = typer.Option(None, help="the acceptance test's threshold (0-1; default: "
                                                "LocalizerParams.min_confidence)"),
    K: str | None = typer.Option(None, "--K", help="the image's intrinsics fx,fy,cx,cy (default: the memory's "
                                 "camera at the image's resolution)"),
    as_json: bool = typer.Option(False, "--json", help="print the full result as JSON"),
) -> None:
    """Localize an image against a visual memory (Algorithm 2); exit 1 when not localized.

    The paper's procedure exactly: --mode exhaustive --no-lazy --no-acceptance.
    """
    from vmrt.memory.localization import Localizer, LocalizerParams
    from vmrt.memory.storage import load_memory, load_retrieval_index

    mem = load_memory(memory, load_images=False)
    img = _read_image(image)
    params = LocalizerParams(mode=mode, shortlist=shortlist, lazy=lazy, acceptance=acceptance)  # type: ignore[arg-type]
    if min_confidence is not None:
        params.min_confidence = min_confidence
    loc = Localizer(mem, params, index=load_retrieval_index(memory, mem) if mode == "retrieval" else None)
    r = loc.localize(img, target=target, K=None if K is None else _parse_K(K))
    if as_json:
        typer.echo(json.dumps(r.to_dict(), indent=1, default=str))
        if not r.localized:
            raise typer.Exit(1)
        return
    if r.rescaled_from is not None:
        w, h = r.rescaled_from
        typer.echo(f"rescaled {w} x {h} -> {loc.camera.size[0]} x {loc.camera.size[1]} (the memory's camera)")
    if not r.localized:
        best = next((p for p in r.pairs if p.n_matches > loc.params.mu), None)
        why = (f"no key image with more than {loc.params.mu} matches" if best is None else
               f"best key image {best.key_id}: {best.n_matches} matches, confidence {r.confidence:.2f} "
               f"< {loc.params.min_confidence:g}")
        typer.echo(f"not localized: {why} ({r.timings_ms['total']:.0f} ms)")
        raise typer.Exit(1)
    typer.echo(f"key image {r.key_id}  (rule {r.rule}, {r.direction_set} set, confidence {r.confidence:.2f}, "
               f"candidates {list(r.candidates)}, {r.timings_ms['total']:.0f} ms)")
    for p in r.pairs[:5]:
        d = "fwd" if p.direction > 0 else "bwd" if p.direction < 0 else "-"
        conf = f"{p.confidence:.2f}" if math.isfinite(p.confidence) else "-"
        typer.echo(f"  {p.key_id:>5}  matches {p.n_matches:>4}  {d:>3}  ||t|| {p.distance:.3f}  confidence {conf}")


def plan(
    memory: Path = typer.Argument(..., help="memory folder"),
    from_: int = typer.Argument(..., metavar="FROM", help="start key image"),
    to: int = typer.Argument(..., help="goal key image"),
    planner: str = typer.Option("dijkstra", help="dijkstra | astar | hops | matches"),
    alpha: float = typer.Option(1.0, help="eq. (1) weight of the matches term"),
    beta: float = typer.Option(1.0, help="eq. (1) weight of the rotation term"),
    as_json: bool = typer.Option(False, "--json", help="print JSON"),
) -> None:
    """Plan the visual path FROM -> TO (getShortestPath over eq. (1) costs)."""
    from vmrt.memory.costs import CostParams
    from vmrt.memory.planning import make_planner
    from vmrt.memory.storage import load_memory

    mem = load_memory(memory, load_images=False)
    p = make_planner(planner, mem, CostParams(alpha=alpha, beta=beta)).plan(from_, to)
    if as_json:
        typer.echo(json.dumps({"start": p.start, "goal": p.goal, "path": list(p.path),
                               "cost": p.cost if math.isfinite(p.cost) else None,
                               "cost_eq1": p.cost_eq1 if math.isfinite(p.cost_eq1) else None,
                               "planner": p.planner, "found": p.found}))
        return
    if not p.found:
        typer.echo(f"no path from {from_} to {to}")
        raise typer.Exit(1)
    typer.echo(f"{' -> '.join(map(str, p.path))}")
    typer.echo(f"{len(p.path)} key images, cost {p.cost:.4f} ({p.planner}), eq. (1) cost {p.cost_eq1:.4f}")
