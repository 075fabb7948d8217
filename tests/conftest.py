"""Shared fixtures: the plugin registry, asset paths; each xdist worker's own folders."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

ASSETS = Path(__file__).parent / "assets"

# the test doubles (tests/vmrt_test_doubles.py) are plugins for this suite only: found by
# discovery here and, through the inherited environment, in every node process it starts
os.environ["VMRT_PLUGINS"] = "stubborn=vmrt_test_doubles,crasher=vmrt_test_doubles,camera_cover=vmrt_test_doubles"
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).parent), os.environ.get("PYTHONPATH")]))


def _own_folders_per_worker() -> None:
    """Under pytest-xdist (``-n``, see pyproject.toml) each worker runs whole test files of
    its own, at the same time as the others: it gets its own session folder (sessions of the
    same namespace would otherwise find each other's session file, and `vmrt echo` the wrong
    session) and its own cache (memories, worlds and renders built while another worker
    builds the same folder). Set here, before any test starts a process: they inherit it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker:
        return
    cache = Path(os.environ.get("VMRT_CACHE") or Path.home() / ".cache" / "vmrt")
    os.environ["VMRT_CACHE"] = str(cache / f"xdist-{worker}")
    run = Path(tempfile.gettempdir()) / f"vmrt-{os.getuid()}-{worker}-{os.getpid()}"
    run.mkdir(mode=0o700, exist_ok=True)
    os.environ["XDG_RUNTIME_DIR"] = str(run)
    atexit.register(shutil.rmtree, run, ignore_errors=True)


_own_folders_per_worker()


@pytest.fixture(scope="session")
def registry():
    from vmrt.registry import discover

    return discover()
