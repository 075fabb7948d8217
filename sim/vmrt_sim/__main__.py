"""``python -m vmrt_sim``: the simulator's own command line (no config file needed).

    python -m vmrt_sim worlds                              # built-in worlds and their routes
    python -m vmrt_sim render corridor 1 1 0 -o view.png   # one camera image at a base pose
    python -m vmrt_sim teach corridor serpentine -o runs/corridor --speed 0.15 --frame-hz 5
    python -m vmrt_sim run --world corridor --mode dynamic --viewer          # the node alone, watch it
    python -m vmrt_sim run --world corridor --listen tcp/127.0.0.1:7447      # ... listening there

In a session, start the node from a config instead (``vmrt up``; plugin ``mujoco_sim``).
"""

from __future__ import annotations

import inspect
import json
import typing
from pathlib import Path
from typing import Literal

import typer

from vmrt.errors import VmrtError

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.split("\n")[0])


def _fail(e: VmrtError):
    typer.secho(f"error: {e}", fg="red", err=True)
    raise typer.Exit(2) from None


@app.command()
def worlds(seed: int = 0) -> None:
    """List the built-in worlds with their routes and route graphs."""
    from vmrt_sim.worlds import WORLDS, build_world

    for name in sorted(WORLDS):
        w = build_world(name, seed)
        routes = ", ".join(f"{k} ({r.shape}, {r.length:.1f} m)" for k, r in w.routes.items())
        graphs = ", ".join(f"{k} [{' | '.join(g.branches)}]" for k, g in w.route_graphs.items())
        typer.echo(f"{name}: start {tuple(round(v, 2) for v in w.start)}; routes: {routes}"
                   + (f"; graphs: {graphs}" if graphs else ""))


@app.command()
def render(world: str, x: float, y: float, yaw: float, output: Path = typer.Option(..., "-o", "--output"),
           seed: int = 0, width: int = 640, height: int = 480) -> None:
    """Render the top camera at base pose (x, y, yaw) into a PNG; print T_world_camera."""
    import cv2

    from vmrt_sim.core import Simulation

    try:
        with Simulation(world, seed=seed, width=width, height=height) as sim:
            img, T = sim.render_at(x, y, yaw)
    except VmrtError as e:
        _fail(e)
    cv2.imwrite(str(output), img[:, :, ::-1])
    typer.echo(json.dumps({"image": str(output), "T_world_camera": T.round(6).tolist()}))


@app.command()
def teach(world: str, route: str, output: Path = typer.Option(..., "-o", "--output"), seed: int = 0,
          speed: float = 0.15, frame_hz: float = 5.0, sway: bool = True) -> None:
    """Drive a world's route (or route graph) in kinematic mode and save the teach run."""
    from vmrt_sim.teach import teach_route
    from vmrt_sim.worlds import build_world

    try:
        w = build_world(world, seed)
        r = w.routes.get(route) or w.route_graphs.get(route)
        if r is None:
            raise VmrtError(f"world {w.name!r} has no route {route!r} "
                            f"(routes: {', '.join([*w.routes, *w.route_graphs])})")
        run = teach_route(w, r, speed=speed, frame_hz=frame_hz, sway=sway, seed=seed)
        run.save(output)
    except VmrtError as e:
        _fail(e)
    typer.echo(f"{len(run.frames)} frames -> {output}")


def _run(namespace: str, listen: list[str], connect: list[str], wall_s: float | None, **options) -> None:
    """Launch the sim node alone, through the launcher of `vmrt up` (same process, health,
    shutdown); ``options`` are SimParams fields given on the command line."""
    from vmrt.config import Config
    from vmrt.launcher import Launcher
    from vmrt.registry import discover

    params = {k: v for k, v in options.items() if v is not None}
    if isinstance(params.get("start"), str):
        try:
            params["start"] = [float(v) for v in params["start"].split(",")]
        except ValueError:
            _fail(VmrtError(f"--start {params['start']!r}: expected 'x,y,yaw'"))
    try:
        cfg = Config.model_validate({"namespace": namespace, "zenoh": {"listen": listen, "connect": connect},
                                     "nodes": [{"name": "sim", "plugin": "mujoco_sim", "params": params,
                                                "restart": "never"}]})
    except ValueError as e:  # pydantic
        _fail(VmrtError(str(e).replace("\n", "; ")))
    cfg.source = "python -m vmrt_sim run"
    reg = discover()
    from vmrt.config import validate

    problems = validate(cfg, reg)
    if problems:
        for line in problems:
            typer.secho(f"error: {line}", fg="red", err=True)
        raise typer.Exit(2)
    raise typer.Exit(Launcher(cfg, reg).run(wall_s))


def _sim_options() -> list[inspect.Parameter]:
    """One ``--name`` option per SimParams field: its default and description are the model's
    (the config's ``params`` of a ``mujoco_sim`` node take the same names)."""
    from vmrt_sim.params import SimParams

    out = []
    for name, f in SimParams.model_fields.items():
        flag = "--" + name.replace("_", "-")
        ann = f.annotation
        if name == "start":
            ann, default = str | None, None
            help_ = "start pose 'x,y,yaw' (default: the world's)"
        else:
            if typing.get_origin(ann) is Literal:
                ann = str
            default, help_ = f.default, f.description or ""
            if ann is bool:
                flag = f"{flag}/--no-{name.replace('_', '-')}"
        out.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, annotation=ann,
                                     default=typer.Option(default, flag, help=help_)))
    return out


def run(namespace: str = "nao", listen: list[str] = typer.Option([], help="endpoint(s) to listen on"),
        connect: list[str] = typer.Option([], help="endpoint(s) to connect to"),
        session_duration: float | None = typer.Option(None, "--for", help="wall seconds before stopping"),
        **options) -> None:
    """Run the simulator node alone, through the launcher of `vmrt up` (on local Zenoh peers
    unless --listen/--connect); every SimParams field is an option."""
    _run(namespace, listen, connect, session_duration, **options)


run.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    [p for p in inspect.signature(run).parameters.values() if p.kind != inspect.Parameter.VAR_KEYWORD]
    + _sim_options())
app.command()(run)


if __name__ == "__main__":
    app()
