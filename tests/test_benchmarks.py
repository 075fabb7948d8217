"""Every benchmark (tools/bench_*.py) runs on this install in its quick mode.

Each script is run as a user runs it, ``python tools/bench_NAME.py --quick``, in its own
process group (killed if it outlives the timeout): it must exit 0, and the last line of
its stdout must be one JSON object holding at least one number (the headline figures).
A script without a ``--quick`` mode fails here. Quick modes take about a minute at most;
the whole file about 4 minutes (deselect with ``-m "not bench"``). No timing is checked:
the figures are the benchmarks' business.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parent.parent / "tools"
BENCHES = sorted(TOOLS.glob("bench_*.py"))
TIMEOUT_S = 300  # a quick mode is meant to take about a minute; this is for a loaded machine

pytestmark = pytest.mark.bench


def _numbers(obj) -> list[float]:
    """Every finite int/float in a JSON value (booleans are not figures)."""
    if isinstance(obj, bool):
        return []
    if isinstance(obj, int | float):
        return [float(obj)] if math.isfinite(obj) else []
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _numbers(v)]
    return []


def test_there_are_benchmarks():
    assert len(BENCHES) >= 5, BENCHES


@pytest.mark.parametrize("script", BENCHES, ids=lambda p: p.stem)
def test_quick_mode_ends_with_a_json_line(script: Path, tmp_path: Path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, str(script), "--quick"], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{script.name} --quick did not finish in {TIMEOUT_S} s; stderr:\n{err[-3000:]}")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    took = time.monotonic() - t0
    if proc.returncode != 0 and "unrecognized arguments: --quick" in err:
        pytest.fail(f"{script.name} has no --quick mode (tools/ benchmarks need one, see docs/benchmarks.md)")
    assert proc.returncode == 0, f"{script.name} --quick exited {proc.returncode}; stderr:\n{err[-3000:]}"
    lines = out.rstrip("\n").splitlines()
    assert lines, f"{script.name} --quick printed nothing on stdout"
    try:
        head = json.loads(lines[-1])
    except json.JSONDecodeError as e:
        pytest.fail(f"{script.name} --quick: the last stdout line is not JSON ({e}): {lines[-1][:300]!r}")
    assert isinstance(head, dict), f"{script.name} --quick: the last line is JSON but not an object: {lines[-1][:300]}"
    assert _numbers(head), f"{script.name} --quick: no number in the last line: {lines[-1][:300]}"
    print(f"{script.name} --quick: {took:.1f} s: {lines[-1]}")
