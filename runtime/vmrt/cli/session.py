"""``vmrt up``, ``vmrt check``, ``vmrt schema``, ``vmrt plugins``: sessions and their configs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
from rich.table import Table
from rich.text import Text

from vmrt.cli.common import err, load_checked, out
from vmrt.errors import VmrtError


def up(
    config: Path = typer.Argument(..., help="Session config (YAML)."),
    set_: list[str] | None = typer.Option(None, "--set", "-s",
                                          help="Override a config key: NODE.KEY=VALUE or KEY=VALUE."),
    host: str | None = typer.Option(None, "--host", help="Launch only the nodes assigned to this host."),
    duration: float | None = typer.Option(None, "--duration", "-t", help="Stop after this many seconds."),
    record: Path | None = typer.Option(None, "--record", "-r", help="Record the session to this MCAP file."),
    view: bool = typer.Option(False, "--view", help="Serve a live view (Foxglove WebSocket)."),
    table: bool | None = typer.Option(None, "--table/--no-table", help="Live status table (default: on a terminal)."),
    log_level: str = typer.Option("INFO", "--log-level", help="Log level of the nodes."),
) -> None:
    """Launch a session: one process per node, supervised, until Ctrl-C."""
    from vmrt.launcher import Launcher

    overrides = list(set_ or [])
    if record is not None:
        overrides += ["recording.enabled=true", f"recording.path={record}"]
    if view:
        overrides += ["view.enabled=true"]
    cfg, reg = load_checked(config, overrides)
    if any(n.params.get("memory") == cfg.memory.path for n in cfg.enabled_nodes(host)):
        from vmrt_sim.taught_memory import ensure_memory

        ensure_memory(cfg.memory, console=out)  # taught first if the config says how and it is missing
    if host is not None and not any(n.host == host for n in cfg.enabled_nodes()):
        hosts = sorted({n.host for n in cfg.enabled_nodes() if n.host})
        raise VmrtError(f"{config}: --host {host}: no node is assigned to that host "
                        f"(hosts: {', '.join(hosts) or 'none'})")
    launcher = Launcher(cfg, reg, host=host, live_table=table, log_level=log_level.upper())
    code = launcher.run(duration)
    raise typer.Exit(code)



def check(
    config: Path = typer.Argument(..., help="Session config (YAML)."),
    set_: list[str] | None = typer.Option(None, "--set", "-s", help="Override a config key."),
    show: bool = typer.Option(False, "--show", help="Print the merged config."),
) -> None:
    """Validate a config (schema, plugins, params, inputs) without launching anything."""
    import yaml

    cfg, reg = load_checked(config, list(set_ or []))
    if show:
        out.print(yaml.safe_dump(cfg.model_dump(mode="json", exclude={"source"}), sort_keys=False).rstrip())
    nodes = cfg.enabled_nodes()
    out.print(f"{config}: ok: {len(nodes)} nodes ({', '.join(f'{n.name}={n.plugin}' for n in nodes)})")



def schema() -> None:
    """Print the JSON Schema of session configs (for editor completion)."""
    from vmrt.config import Config

    out.print_json(json.dumps(Config.model_json_schema()))



def plugins(as_json: bool = typer.Option(False, "--json", help="Machine-readable output.")) -> None:
    """List the installed plugins (inputs, outputs, services, parameters) and what each swap
    point offers (QP backends, planners, feature methods, servoing laws)."""
    from vmrt.registry import discover, swap_points

    reg = discover()
    points = swap_points()
    rows = []
    for name, spec in sorted(reg.plugins.items()):
        params = {k: {"type": _type_name(f.annotation), "default": _jsonable(f.get_default(call_default_factory=True))}
                  for k, f in spec.params.model_fields.items()}
        rows.append({
            "name": name, "module": spec.module, "doc": spec.doc,
            "inputs": {k: f"{i.key} [{i.type.TYPE}]" for k, i in spec.inputs.items()},
            "outputs": {k: f"{o.key} [{o.type.TYPE}]" for k, o in spec.outputs.items()},
            "services": {k: f"{s.key} [{s.request.TYPE} -> {s.reply.TYPE}]" for k, s in spec.services.items()},
            "params": params,
        })
    if as_json:
        out.print_json(json.dumps({"plugins": rows, "swap_points": points, "broken": reg.broken}))
        return
    t = Table(title="vmrt plugins", show_lines=True)
    for col in ("plugin", "inputs", "outputs / services", "params"):
        t.add_column(col, overflow="fold")
    for r in rows:
        ports = "\n".join(f"{k}: {v}" for k, v in {**r["outputs"], **r["services"]}.items())
        t.add_row(Text.assemble((r["name"], "bold"), "\n", r["doc"]),
                  "\n".join(f"{k}: {v}" for k, v in r["inputs"].items()),
                  ports, "\n".join(f"{k}: {v['type']} = {v['default']}" for k, v in r["params"].items()))
    out.print(t)
    sp = Table(title="swap points (registries a plugin package can extend)")
    sp.add_column("swap point")
    sp.add_column("installed", overflow="fold")
    for point, names in points.items():
        sp.add_row(point, ", ".join(names))
    out.print(sp)
    for name, why in sorted(reg.broken.items()):
        err.print(f"plugin {name!r} failed to load: {why}", style="yellow")


def _type_name(t: Any) -> str:
    return getattr(t, "__name__", None) or str(t).replace("typing.", "")


def _jsonable(v: Any) -> Any:
    try:
        json.dumps(v)
        return v
    except TypeError:
        return repr(v)


