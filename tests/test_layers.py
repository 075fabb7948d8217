"""The algorithm packages stand on their own: each imports with Zenoh, MCAP, typer, rich,
the runtime above it and the simulator made unimportable (design.md, "Layers")."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

ALGORITHMS = ["vmrt.vision", "vmrt.memory", "vmrt.locomotion", "vmrt.servoing"]
ABOVE = ["zenoh", "mcap", "typer", "rich", "vmrt_sim", "vmrt_plugins", "vmrt.node", "vmrt.bus", "vmrt.launcher",
         "vmrt.process", "vmrt.cli", "vmrt.recording", "vmrt.registry", "vmrt.config", "vmrt.messages", "vmrt.codec"]

PROBE = textwrap.dedent("""
    import importlib, importlib.abc, pkgutil, sys
    BLOCKED = {blocked!r}

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if any(name == b or name.startswith(b + ".") for b in BLOCKED):
                raise ImportError(f"layer violation: {{name}} imported")
            return None

    sys.meta_path.insert(0, Block())
    pkg = importlib.import_module({package!r})
    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(m.name)
    print("ok", len(list(pkgutil.walk_packages(pkg.__path__))))
""")


@pytest.mark.parametrize("package", ALGORITHMS)
def test_algorithm_package_imports_nothing_above_it(package):
    r = subprocess.run([sys.executable, "-c", PROBE.format(blocked=ABOVE, package=package)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.stdout
    assert r.stdout.startswith("ok")


def test_the_probe_catches_an_upward_import(tmp_path):
    """The check itself can fail: a package that imports zenoh is refused."""
    pkg = tmp_path / "upward_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "bad.py").write_text("import zenoh\n")
    r = subprocess.run([sys.executable, "-c", PROBE.format(blocked=ABOVE, package="upward_pkg")],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path,
                       env={**__import__("os").environ, "PYTHONPATH": str(tmp_path)})
    assert r.returncode != 0 and "layer violation: zenoh" in r.stderr


def test_plugins_reach_the_bus_only_through_the_node_api():
    """A plugin is wiring over the node API (design.md): it imports no Zenoh and never
    reaches for the node's Zenoh session, so MockNode runs it and the transport can change."""
    import ast
    from pathlib import Path

    found = []
    for path in sorted((Path(__file__).parent.parent / "plugins" / "vmrt_plugins").glob("*.py")):
        for n in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in n.names] if isinstance(n, ast.Import)
                     else [n.module or ""] if isinstance(n, ast.ImportFrom) else [])
            if any(x == "zenoh" or x.startswith("zenoh.") for x in names):
                found.append(f"{path.name}:{n.lineno}: imports zenoh")
            if isinstance(n, ast.Attribute) and n.attr == "session":
                found.append(f"{path.name}:{n.lineno}: .session")
            if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "getattr" and len(n.args) > 1 \
                    and getattr(n.args[1], "value", None) == "session":
                found.append(f"{path.name}:{n.lineno}: getattr(..., 'session')")
    assert not found, found


def test_nothing_below_the_command_line_imports_it():
    """The experiments, the simulator and the plugins sit under ``vmrt.cli`` (they are what the
    commands call): none of them imports it, so what a command and an experiment share (a
    memory taught in the simulator, ``vmrt_sim.taught_memory``) lives below both."""
    import ast
    from pathlib import Path

    root = Path(__file__).parent.parent
    found = []
    for folder in ("runtime/vmrt/experiments", "sim/vmrt_sim", "plugins/vmrt_plugins"):
        for path in sorted((root / folder).rglob("*.py")):
            for n in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in n.names] if isinstance(n, ast.Import)
                         else [n.module or ""] if isinstance(n, ast.ImportFrom) else [])
                if any(x == "vmrt.cli" or x.startswith("vmrt.cli.") for x in names):
                    found.append(f"{path.relative_to(root)}:{n.lineno}")
    assert not found, found
