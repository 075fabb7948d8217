"""What the ``vmrt`` commands share: the consoles, common options, config loading."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.console import Console

#: stdout; a pipe gets a fixed width (a table is not squeezed to 80 columns). No markup:
#: what is printed holds paths, keys and messages of the user's, in which "[x]" is text
#: (styles are given as rich Text or style=)
out = Console(highlight=False, markup=False, width=None if sys.stdout.isatty() else 140)
err = Console(stderr=True, highlight=False, markup=False)

NamespaceOpt = typer.Option("nao", "--namespace", "-N", help="Session namespace (key expressions vmrt/<ns>/...).")
ConnectOpt = typer.Option(None, "--connect", "-e",
                          help="Zenoh endpoint of the session (default: the running `vmrt up` of the namespace).")


def load_checked(config: Path, overrides: list[str] | None):
    """The config, fully validated (exit 2 on any problem), and the plugin registry."""
    from vmrt.config import check_config
    from vmrt.errors import VmrtError
    from vmrt.registry import discover

    reg = discover()
    cfg = check_config(config, reg, overrides)
    if cfg.memory.teach is not None:  # the simulator's part of the config: checked where it is known
        from vmrt_sim.taught_memory import check_teach

        try:
            check_teach(cfg.memory.teach)
        except VmrtError as e:
            raise VmrtError(f"{config}: {e}") from None
    return cfg, reg


def tool_session(namespace: str, connect: list[str] | None):
    """A Zenoh session joined to a running session (``--connect`` or its session file)."""
    from vmrt import bus

    return bus.open_session(bus.tool_settings(namespace, connect))
