"""Navigation runs as a user runs them: ``vmrt up CONFIG --set ...`` in its own process group,
judged from the mission's report (``mission.json``) and the recording (as ``tests/test_navigation.py``).

Each run gets its own namespace (so that it never meets another session on this machine),
its own folder (``session.log``, ``report/mission.json`` and ``mission.png``, ``run.mcap``)
and a wall-clock timeout; a run that outlives it, or an interrupt, kills its process group.
The recording keeps only what the analysis reads (no images).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: what the analysis reads from a recording (images and features are left out: they are most of the bytes)
RECORDED = ("cmd/com_velocity", "cmd/base_velocity", "servo/state", "ground_truth/camera_pose",
            "ground_truth/torso_pose", "joint_states", "sim/events", "mission/events")


@dataclass
class SessionRun:
    """What one ``vmrt up`` did."""

    folder: Path
    exit_code: int | None  # None: killed at the timeout
    wall_s: float
    report: dict[str, Any] | None  # mission.json

    @property
    def recording(self) -> Path:
        return self.folder / "run.mcap"

    @property
    def log(self) -> Path:
        return self.folder / "session.log"

    @property
    def arrived(self) -> bool:
        return bool(self.report) and self.report.get("outcome") == "arrived"


def vmrt_up(config: Path, overrides: list[str], folder: Path, *, namespace: str, timeout_s: float,
            tick: Callable[[float], None] | None = None) -> SessionRun:
    """Run ``vmrt up config`` with ``overrides`` until the mission ends it (or ``timeout_s``
    wall seconds); ``tick(elapsed_s)`` is called about once a second while it runs."""
    folder.mkdir(parents=True, exist_ok=True)
    sets = [f"namespace={namespace}", f"mission.params.report_dir={folder / 'report'}",
            "mission.params.exit_on_outcome=true", "recording.enabled=true",
            f"recording.path={folder / 'run.mcap'}", f"recording.topics=[{','.join(RECORDED)}]", *overrides]
    args = [sys.executable, "-m", "vmrt", "up", str(config), "--no-table", *[a for s in sets for a in ("--set", s)]]
    (folder / "command.txt").write_text(" ".join(args[1:]) + "\n")
    t0 = time.monotonic()
    with open(folder / "session.log", "w") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=folder, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        code: int | None = None
        try:
            while code is None and time.monotonic() - t0 < timeout_s:
                try:
                    code = proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    if tick is not None:
                        tick(time.monotonic() - t0)
        finally:
            if proc.poll() is None:  # the timeout, or an interrupt: the whole session goes
                _stop(proc)
    report = folder / "report" / "mission.json"
    doc = json.loads(report.read_text()) if report.is_file() else None
    return SessionRun(folder, code, time.monotonic() - t0, doc)


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM to the session's process group (the launcher stops its nodes), SIGKILL after 15 s."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass
