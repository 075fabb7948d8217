"""Shared fixtures: the plugin registry, asset paths."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ASSETS = Path(__file__).parent / "assets"

# the test doubles (tests/vmrt_test_doubles.py) are plugins for this suite only: found by
# discovery here and, through the inherited environment, in every node process it starts
os.environ["VMRT_PLUGINS"] = "stubborn=vmrt_test_doubles,crasher=vmrt_test_doubles,camera_cover=vmrt_test_doubles"
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).parent), os.environ.get("PYTHONPATH")]))


@pytest.fixture(scope="session")
def registry():
    from vmrt.registry import discover

    return discover()
