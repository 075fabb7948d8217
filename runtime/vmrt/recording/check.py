"""``vmrt replay FILE --check CONFIG``: a regression test from a recording.

1. Load CONFIG and leave out its *sources*: simulator nodes (plugins that publish the
   clock), nodes without inputs whose outputs were all recorded (``ticker``), existing
   replay/recorder/view nodes, and any node named with ``--drop``.
2. The remaining nodes' outputs that the recording holds are the *compared* keys; every
   other recorded key (camera images, clock, ...) is replayed to them.
3. Launch those nodes through :class:`vmrt.launcher.Launcher` (the code path of
   ``vmrt up``), in the namespace ``<namespace>-check`` so that a live session is not
   disturbed, together with a ``replay`` node and a recorder of the compared keys; the
   replay waits until every node is alive, then publishes. With camera images replayed it
   runs in *lockstep* with the compared keys (:mod:`vmrt_plugins.replay`): each image
   opens a period at its stamp, and a message goes out only once the nodes have produced
   the outputs the recording holds stamped before its period, so every image is handled
   (no latest-only queue drops one) and the other inputs arrive between the same two
   images as when recorded, at any ``rate`` (then an upper bound) and load; the nodes'
   latched inputs (the path) are followed by a pause that lets them arrive first. When it
   has finished, the session is shut down.
4. Compare the fresh outputs with the recorded ones per key (:mod:`.compare`: paired in
   order, up to ``max_shift`` apart, since the original recorder may have joined after
   the first outputs), print the report; the exit status is 1 when anything differs.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table
from rich.text import Text

from vmrt.errors import VmrtError

SKIP_PLUGINS = {"replay", "recorder", "live_view"}
RECORDER_NODE = "check_recorder"


def plan_check(cfg, registry, recorded: set[str], drop: list[str]) -> tuple[list, list[str], list[str]]:
    """(nodes kept, compared keys, replayed keys) for re-running ``cfg`` on a recording."""
    kept, compared = [], set()
    for n in cfg.enabled_nodes():
        spec = registry.get(n.plugin, where=f"nodes.{n.name}.plugin")
        outs = [n.remap.get(p, o.key) for p, o in spec.outputs.items()]
        source = spec.clock or (not spec.inputs and outs and all(k in recorded for k in outs))
        if n.plugin in SKIP_PLUGINS or n.name in drop or source:
            continue
        kept.append(n)
        compared |= {k for k in outs if k in recorded}
    replayed = sorted(recorded - compared)
    return kept, sorted(compared), replayed


def latched_inputs(nodes, registry) -> set[str]:
    """The keys ``nodes`` take as latched inputs (after remapping)."""
    out = set()
    for n in nodes:
        spec = registry.get(n.plugin, where=f"nodes.{n.name}.plugin")
        out |= {n.remap.get(p, i.key) for p, i in spec.inputs.items() if i.latched}
    return out


def start_gaps(rec, images: list[str], compared: list[str]) -> list[str]:
    """What in a recording keeps nodes that carry state from image to image (tracking, a
    servo law) from being reproduced, for each compared key stamped with its images: outputs
    stamped before the first recorded image (the recorder joined after the nodes had
    started), and recorded images no output is stamped with (the recorded nodes dropped them
    in a latest-only queue; the re-run handles them)."""
    if not images:
        return []
    stamps: dict[str, list[int]] = {k: [] for k in [*images, *compared]}
    for r in rec.messages([*images, *compared]):
        stamps[r.suffix].append(r.publish_time)
    shot = sorted({t for k in images for t in stamps[k]})
    out = []
    for k in compared:
        own = set(stamps[k])
        if not own or len(own & set(shot)) < len(own) / 2:
            continue  # not stamped with the images
        early = sum(t < shot[0] for t in stamps[k])
        if early:
            out.append(f"{k}: {early} recorded message(s) stamped before the first recorded image "
                       f"(t={shot[0] / 1e9:.3f}): the recorder joined late; outputs may differ from the start")
        dropped = [t for t in shot if t < max(own) and t not in own]
        if dropped:
            out.append(f"{k}: no recorded output for {len(dropped)} recorded image(s) (first t="
                       f"{dropped[0] / 1e9:.3f}): the recorded nodes dropped them; the re-run handles them, so "
                       "outputs may differ from there")
    return out


def run_check(file: Path, config: Path, *, rate: float = 1.0, drop: list[str] | None = None, atol: float = 1e-6,
              rtol: float = 1e-6, ignore: list[str] | None = None, console: Console | None = None,
              settle_s: float = 1.5, keep_output: Path | None = None, max_shift: int = 5,
              lockstep_timeout_s: float = 2.0) -> int:
    """Run the check; returns the exit status (0 same outputs, 1 differences)."""
    from vmrt.config import Config, load_config, validate
    from vmrt.errors import ConfigError
    from vmrt.recording.compare import DEFAULT_IGNORE, compare_streams
    from vmrt.recording.reader import Recording
    from vmrt.registry import discover

    console = console or Console(highlight=False)
    file = Path(file).resolve()
    rec = Recording(file)
    recorded = set(rec.keys())
    cfg = load_config(config)
    reg = discover()
    kept, compared, replayed = plan_check(cfg, reg, recorded, list(drop or []))
    if not compared:
        raise VmrtError(f"{config}: no node of this config publishes a key recorded in {file} "
                        f"(recorded: {', '.join(sorted(recorded)) or 'none'}): nothing to compare")
    types = rec.keys()
    paced = [k for k in replayed if types.get(k) == "vmrt.Image"]  # the periods of the lockstep
    tmp = Path(tempfile.mkdtemp(prefix="vmrt-check-"))
    fresh = keep_output or tmp / "fresh.mcap"
    data = cfg.model_dump(mode="json", exclude={"source"})
    data["extends"] = None
    data["namespace"] = f"{cfg.namespace}-check"  # apart from a live session of the same namespace
    data["recording"] = {"enabled": False}
    data["view"] = {"enabled": False}
    replay_params = {"path": str(file), "rate": rate, "topics": replayed,
                     "wait_for": [n.name for n in kept] + [RECORDER_NODE], "delay_s": 1.0}
    if paced:
        replay_params.update(lockstep=compared, lockstep_on=paced, lockstep_timeout_s=lockstep_timeout_s)
    latched = latched_inputs(kept, reg) & set(replayed)  # the path: it must reach the nodes before the next image
    if latched:
        replay_params["latched"] = sorted(latched)
    data["nodes"] = [n.model_dump(mode="json") for n in kept] + [
        {"name": "replay", "plugin": "replay", "restart": "never", "params": replay_params},
        {"name": RECORDER_NODE, "plugin": "recorder", "restart": "never",
         "params": {"path": str(fresh), "topics": compared}},
    ]
    run_cfg = Config.model_validate(data)
    run_cfg.source = f"{config} (--check {file.name})"
    problems = validate(run_cfg, reg)
    if problems:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ConfigError("\n".join(problems))
    console.print(f"[vmrt] check: re-running {', '.join(n.name for n in kept)} on {file.name}; "
                  f"replaying {len(replayed)} keys, comparing {', '.join(compared)}; "
                  + (f"in lockstep, periods opened by {', '.join(paced)}" if paced
                     else "on the recorded timing (no image replayed: no lockstep)"), markup=False)
    for line in start_gaps(rec, paced, compared):
        console.print(f"[vmrt] check: warning: {line}", markup=False)
    t0, t1 = rec.time_range()
    # in lockstep the replay goes no faster than the nodes, whatever the rate: allow twice the
    # recorded duration (a loaded machine)
    timeout = 2.0 * (t1 - t0) / 1e9 / (min(rate, 1.0) if paced else rate) + 60.0
    try:
        _rerun(run_cfg, reg, console, timeout, settle_s)
        if not Path(fresh).is_file():
            raise VmrtError(f"check: the recorder wrote no {fresh}; see its log above")
        expected = _load(rec, compared)
        actual = _load(Recording(fresh), compared)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report = compare_streams(expected, actual, atol=atol, rtol=rtol, max_shift=max_shift,
                             ignore=tuple(ignore) if ignore is not None else DEFAULT_IGNORE)
    t = Table(title=f"check {file.name} against {config}")
    num = ("recorded", "re-run", "shift", "unpaired", "differing", "max |diff|")
    for c in ("key",) + num + ("fields", "result"):
        t.add_column(c, justify="right" if c in num else "left")
    for d in report:
        f, err = d.largest
        t.add_row(d.key, str(d.expected), str(d.actual), f"{d.shift:+d}", f"{d.unpaired_expected}/{d.unpaired_actual}",
                  str(d.differing), f"{err:.3g} ({f})" if err else ("0" if f else "-"),
                  ", ".join(f"{k} ({v})" for k, v in sorted(d.fields.items())[:4]),
                  Text("same", style="green") if d.ok else Text("DIFFERENT", style="red"))
    console.print(t)
    for d in report:
        for ex in d.examples:
            console.print(f"  {d.key} {ex}", markup=False)
    bad = [d for d in report if not d.ok]
    console.print(f"[vmrt] check: {len(report) - len(bad)} of {len(report)} keys reproduced"
                  + (f"; differences on {', '.join(d.key for d in bad)}" if bad else ""), markup=False)
    return 1 if bad else 0


def _rerun(run_cfg, reg, console: Console, timeout: float, settle_s: float) -> None:
    """Launch the check's session, wait for the replay to end, shut the session down."""
    from vmrt.launcher import Launcher

    launcher = Launcher(run_cfg, reg, live_table=False, console=console)
    try:
        launcher.start()
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            launcher.wait(0.2)
            if launcher.nodes["replay"].state in ("exited", "failed", "stopped"):
                break
            if launcher.nodes[RECORDER_NODE].state in ("exited", "failed"):
                break
        replay_state = launcher.nodes["replay"].state
        time.sleep(settle_s)  # let the last outputs reach the recorder
    finally:
        launcher.shutdown()
    if replay_state != "exited":
        raise VmrtError(f"check: the replay node ended as {replay_state!r} (timeout {timeout:.0f} s); "
                        "see its log above")


def _load(rec, keys: list[str]) -> dict:
    out: dict[str, list] = {k: [] for k in keys}
    for r in rec.messages(keys):
        out.setdefault(r.suffix, []).append(r.message())
    return out
