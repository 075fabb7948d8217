"""The ``vmrt`` command line: one typer app; each group of commands in its own module.

| module | commands |
|---|---|
| ``vmrt.cli.session`` | ``up``, ``check``, ``schema``, ``plugins`` |
| ``vmrt.cli.bus_tools`` | ``echo``, ``hz``, ``topics``, ``router`` |
| ``vmrt.cli.memory`` | ``memory build|info|plot``, ``localize``, ``plan`` |
| ``vmrt.cli.bag`` | ``record``, ``replay``, ``bag info|recover`` |
| ``vmrt.cli.mission`` | ``goto`` |
| ``vmrt.cli.experiment`` | ``experiment`` |

Exit status: 0 success; 1 the session or a command failed at run time (a node gave up, a
service did not answer); 2 a user mistake (bad config, bad argument, unreadable file,
a usage error), reported as one line per problem, without a traceback.
"""

from __future__ import annotations

import sys

import typer
from rich.text import Text

from vmrt.cli import bag, bus_tools, experiment, memory, mission, session
from vmrt.cli.common import err
from vmrt.errors import VmrtError

app = typer.Typer(
    name="vmrt",
    help="Visual-memory navigation runtime: plugins as processes over Zenoh, a MuJoCo Nao, MCAP recording.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for _module, _names in ((session, ("up", "check", "schema", "plugins")),
                        (bus_tools, ("echo", "hz", "topics", "router")),
                        (memory, ("localize", "plan")),
                        (mission, ("goto",)),
                        (experiment, ("experiment",)),
                        (bag, ("record", "replay"))):
    for _name in _names:
        app.command(_name)(getattr(_module, _name))
app.add_typer(memory.memory_app, name="memory")
app.add_typer(bag.bag_app, name="bag")


def main(argv: list[str] | None = None) -> None:
    """Entry point. Usage errors are typer's own one-line message and exit 2; a
    :class:`VmrtError` is its message, exit 2, no traceback; Ctrl-C is exit 130."""
    try:
        app(args=argv, prog_name="vmrt")  # standalone: usage errors and typer.Exit end in SystemExit
    except VmrtError as e:
        for line in str(e).splitlines() or ["error"]:
            err.print(Text.assemble(("error:", "red"), " ", line), soft_wrap=True)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
