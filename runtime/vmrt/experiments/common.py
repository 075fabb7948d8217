"""What the experiments share: the run context, results on disk, small PNGs, progress bars,
cached memories, the paper's numbers and the tools' measuring functions.

An experiment is a function ``run(ctx: Context) -> Result``. It writes its figures into
``ctx.folder`` and returns its headline numbers, its Markdown table and the figures; the
command (``vmrt experiment``) writes ``results.json`` and ``table.md`` beside them.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import json
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vmrt.errors import VmrtError

REPO = Path(__file__).resolve().parents[3]  # runtime/vmrt/experiments -> the repository
TOOLS = REPO / "tools"
MAX_PNG_BYTES = 150_000  # committed figures stay small (docs/figures/)

#: the paper's numbers (Delfin et al., Sec. VI), one place for every table
PAPER = {
    "localization_failure_pct": 0.0,      # "in all the cases the localization algorithm found a solution"
    "localization_forward_pct": 80.0,     # "in more than 80 %"
    "localization_backward_pct": 16.0,    # "only 16 % of the cases"
    "working_radius_m": 0.7,              # "approximately 0.7 m"
    "graph_key_images": 90,
    "graph_edges": 94,
    "navigation_key_images": 23,          # "23 key images over a total distance close to 6 m"
    "navigation_length_m": 6.0,
    "navigation_final_error_m": 0.10,     # "an error of less than 10 cm"
    "localization_s_at_90": 7.0,          # "approximately 7 seconds to compare all key images"
}


@dataclass
class Context:
    """One experiment's run: where it writes, how big it is, its seed, where it reports."""

    folder: Path
    quick: bool = False
    seed: int = 0
    console: Any = None  # a rich Console for progress and messages (None: stderr)
    work: Path | None = None  # sessions' logs and recordings (None: under $VMRT_CACHE/experiments)

    def __post_init__(self) -> None:
        self.folder = Path(self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        if self.work is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            self.work = cache_dir() / "experiments" / f"{self.folder.name}-{stamp}-{os.getpid()}"
        self.work = Path(self.work)
        if self.console is None:
            from rich.console import Console

            self.console = Console(stderr=True, highlight=False, markup=False)

    def say(self, text: str) -> None:
        self.console.print(f"[vmrt] {text}", markup=False, highlight=False, soft_wrap=True)

    @contextlib.contextmanager
    def progress(self) -> Iterator[Any]:
        """A rich progress bar (description, bar, done/total, elapsed, remaining)."""
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        with Progress(TextColumn("[vmrt] {task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=self.console, transient=False) as bar:
            yield bar


@dataclass
class Result:
    """What an experiment produced: headline numbers (JSON), its table (Markdown), its figures."""

    name: str
    headline: dict[str, Any]
    table: str
    figures: list[Path] = field(default_factory=list)
    checks: dict[str, bool] = field(default_factory=dict)  # the quick variant's own headline checks
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return finite({"experiment": self.name, "seconds": round(self.seconds, 1), "headline": self.headline,
                       "checks": self.checks, "figures": [p.name for p in self.figures]})


def write_result(res: Result, folder: Path, *, quick: bool, seed: int) -> list[Path]:
    """``results.json`` and ``table.md`` of ``res`` in ``folder``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    doc = {**res.to_json(), "quick": quick, "seed": seed, "date": time.strftime("%Y-%m-%d"),
           "load_average": [round(v, 2) for v in os.getloadavg()], "cores": os.cpu_count(), "code": code_version()}
    js = folder / "results.json"
    js.write_text(json.dumps(doc, indent=1) + "\n")
    md = folder / "table.md"
    md.write_text(res.table.rstrip() + "\n")
    return [js, md]


def code_version() -> dict[str, Any]:
    """The commit the experiment ran on and the source files that differed from it (git), if known."""
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "runtime", "plugins", "sim",
                                "configs", "tools"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None}
    if head.returncode != 0:
        return {"commit": None}
    return {"commit": head.stdout.strip(), "modified": [ln[3:] for ln in dirty.stdout.splitlines() if ln.strip()]}


def finite(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None (strict JSON), numpy scalars as Python numbers."""
    if hasattr(obj, "item") and not isinstance(obj, str | bytes) and getattr(obj, "ndim", 1) == 0:
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]], align: str | None = None) -> str:
    """A Markdown table; ``align`` one letter per column (l, r), default: first left, others right."""
    align = align or "l" + "r" * (len(header) - 1)
    sep = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "|".join(sep) + "|"]
    lines += ["| " + " | ".join(_cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.3g}" if abs(v) < 1e-2 and v != 0 else f"{v:.1f}"
    return str(v)


def pct(n: int, total: int) -> float:
    return 100.0 * n / total if total else math.nan


# ------------------------------------------------------------------------------ figures

def figure(*args, **kwargs):
    """``matplotlib.pyplot.subplots`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def save_png(fig, path: Path, *, width: int = 1100, max_bytes: int = MAX_PNG_BYTES) -> Path:
    """``fig`` as a small PNG: rendered at ``width`` pixels, then a 256-colour palette (then
    smaller, until under ``max_bytes``); the figure is closed."""
    import matplotlib.pyplot as plt
    from PIL import Image

    buf = io.BytesIO()
    w_in = fig.get_size_inches()[0]
    fig.savefig(buf, format="png", dpi=width / w_in)
    plt.close(fig)
    img = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for colours, scale in ((256, 1.0), (128, 1.0), (64, 0.85), (32, 0.7), (16, 0.6)):
        im = img if scale == 1.0 else img.resize((int(img.width * scale), int(img.height * scale)),
                                                 Image.Resampling.LANCZOS)
        im.quantize(colors=colours, method=Image.Quantize.FASTOCTREE).save(path, optimize=True)
        if path.stat().st_size <= max_bytes:
            break
    return path


# ------------------------------------------------------------------------------ memories

def cache_dir() -> Path:
    """``$VMRT_CACHE`` (default ``~/.cache/vmrt``): taught memories, rendered padding."""
    return Path(os.environ.get("VMRT_CACHE", Path.home() / ".cache" / "vmrt"))


def taught_memory(world: str, route: str, *, keyframe_fraction: float | None = 0.6, console=None,
                  name: str | None = None) -> Path:
    """The memory of ``world``'s route(s) taught in the simulator, cached in
    ``$VMRT_CACHE/memories/<name>`` (default ``<world>-<route>``) and reused while it was
    taught from the same spec (:func:`vmrt_sim.taught_memory.ensure_memory`, as ``vmrt up`` does)."""
    from vmrt.config import MemoryConfig, TeachSpec
    from vmrt_sim.taught_memory import ensure_memory

    spec = TeachSpec(world=world, route=route, keyframe_fraction=keyframe_fraction)
    folder = cache_dir() / "memories" / (name or f"{Path(world).stem}-{route.replace(',', '+')}")
    out = ensure_memory(MemoryConfig(path=str(folder), teach=spec), console=console)
    assert out is not None
    return out


def file_digest(path: Path, n: int = 8) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:n]


# ------------------------------------------------------------------------------ the tools

def tool(name: str):
    """A benchmark script of ``tools/`` as a module (its measuring functions, one
    implementation for the benchmark and the experiment); it needs the source checkout."""
    path = TOOLS / f"{name}.py"
    if not path.is_file():
        raise VmrtError(f"experiment: {path} not found: the experiments use the repository's tools/ "
                        "(run from a source checkout: pip install -e .)")
    key = f"vmrt_tools_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[key] = mod
    if str(TOOLS) not in sys.path:  # the tools import each other (bench_bus)
        sys.path.append(str(TOOLS))
    spec.loader.exec_module(mod)
    return mod


def paper_localizer_params():
    """Algorithm 2 as published (exhaustive, every homography, none of our additions):
    ``LocalizerParams.paper()``, the memory package's own definition of it."""
    from vmrt.memory import LocalizerParams

    return LocalizerParams.paper()
