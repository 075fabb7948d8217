"""Config loading and validation: each bad config gives its one-line message, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from vmrt.cli import app
from vmrt.config import apply_overrides, check_config, load_config
from vmrt.errors import ConfigError

RT = Path(__file__).parent / "assets" / "runtime"
BAD = sorted((RT / "bad").glob("*.yaml"))


def _expected(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first[len("# expect: "):]


@pytest.fixture()
def in_runtime_assets(monkeypatch):
    monkeypatch.chdir(RT)


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_config_message(path, registry, in_runtime_assets):
    rel = f"bad/{path.name}"
    with pytest.raises(ConfigError) as e:
        check_config(rel, registry)
    lines = str(e.value).splitlines()
    assert any(_expected(path) in line for line in lines), lines
    assert all(line.startswith(rel + ": ") for line in lines), lines


@pytest.mark.parametrize("path", BAD[:4], ids=[p.stem for p in BAD[:4]])
def test_cli_check_exit_2_without_traceback(path, in_runtime_assets, capsys):
    from vmrt import cli

    with pytest.raises(SystemExit) as ex:
        cli.main(["check", f"bad/{path.name}"])
    assert ex.value.code == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    assert _expected(path)[:30] in " ".join(captured.err.split())


def test_all_problems_reported_at_once(registry, tmp_path):
    p = tmp_path / "many.yaml"
    p.write_text("nodes:\n  - {name: a, plugin: tickr}\n  - {name: a, plugin: relay, params: {x: 1}}\n"
                 "  - {name: c, plugin: ticker, colour: red}\n")
    with pytest.raises(ConfigError) as e:
        check_config(p, registry)
    text = str(e.value)
    assert "unknown plugin 'tickr'" in text and "duplicate node name 'a'" in text and "colour: unknown key" in text


def test_extends_swaps_one_plugin(registry):
    cfg = check_config(RT / "override.yaml", registry)
    src = cfg.node("source")
    assert src.plugin == "stubborn"
    assert src.params == {}  # a swapped plugin does not inherit the old plugin's params
    assert cfg.node("relay").restart.policy == "always"
    assert cfg.namespace == "rt_base"


@pytest.mark.parametrize("item, check", [
    ("relay.restart=never", lambda c: c.node("relay").restart.policy == "never"),
    ("nodes.relay.restart.max_restarts=7", lambda c: c.node("relay").restart.max_restarts == 7),
    ("source.params.rate_hz=42", lambda c: c.node("source").params["rate_hz"] == 42),
    ("source.plugin=stubborn", lambda c: c.node("source").plugin == "stubborn" and c.node("source").params == {}),
    ("zenoh.mode=client", lambda c: c.zenoh.mode == "client"),
    ("namespace=other", lambda c: c.namespace == "other"),
    ("relay.enabled=false", lambda c: [n.name for n in c.enabled_nodes()] == ["source"]),
])
def test_set_overrides(item, check, registry):
    cfg = load_config(RT / "base.yaml", [item])
    assert check(cfg)


@pytest.mark.parametrize("item, msg", [
    ("servoing.plugin=ibvs", "'servoing' is neither a node"),
    ("relay", "expected KEY.PATH=VALUE"),
    ("relay=3", "name a field of node 'relay'"),
])
def test_bad_overrides(item, msg):
    with pytest.raises(ConfigError, match=msg):
        load_config(RT / "base.yaml", [item])


def test_recording_section_adds_recorder_node():
    cfg = load_config(RT / "base.yaml", ["recording.enabled=true", "recording.path=/tmp/x.mcap"])
    rec = cfg.node("recorder")
    assert rec.plugin == "recorder" and rec.params["path"] == "/tmp/x.mcap"


def test_host_filter():
    cfg = load_config(RT / "base.yaml", ["relay.host=robot"])
    assert [n.name for n in cfg.enabled_nodes(host="robot")] == ["relay"]


def test_apply_overrides_does_not_mutate():
    data = {"nodes": [{"name": "a", "plugin": "ticker"}]}
    apply_overrides(data, ["a.plugin=relay"])
    assert data["nodes"][0]["plugin"] == "ticker"


def test_check_command_ok(in_runtime_assets):
    r = CliRunner().invoke(app, ["check", "pipeline.yaml"])
    assert r.exit_code == 0, r.output
    assert "ok: 3 nodes" in r.output


def test_schema_export():
    r = CliRunner().invoke(app, ["schema"])
    assert r.exit_code == 0 and '"nodes"' in r.output


# --- swap points and extra plugin modules -------------------------------------------------


def test_every_shipped_config_passes_check(registry):
    """What the README and docs point at must validate (nothing launched)."""
    configs = sorted((Path(__file__).parent.parent / "configs").glob("*.yaml"))
    assert configs
    for c in configs:
        if c.name == "replay_example.yaml":  # needs its recording first (see the file)
            continue
        check_config(c, registry)


@pytest.mark.parametrize("override, expected", [
    ("locomotion.params.qp_backend=qpsolvers:nosuch", "'qpsolvers:nosuch': not available (available: piqp"),
    ("sim.params.camera_hz=abc", "camera_hz"),
])
def test_check_refuses_swap_point_typos_with_the_valid_names(override, expected, capsys):
    from vmrt import cli

    cfg = Path(__file__).parent.parent / "configs" / "default.yaml"
    with pytest.raises(SystemExit) as ex:
        cli.main(["check", str(cfg), "--set", override])
    assert ex.value.code == 2
    text = " ".join(capsys.readouterr().err.split())
    assert expected in text and "Traceback" not in text


def test_a_plugin_module_extends_the_planners_through_its_hook(registry, tmp_path):
    """A third-party module adds a planner with the vmrt_planners hook; `planner: <it>`
    then validates and plans; before discovery registered it, it is a typo."""
    import types

    from vmrt.hookspecs import hookimpl
    from vmrt.memory import planning
    from vmrt.registry import discover

    class Reverse(planning.DijkstraPlanner):
        name = "reverse_test"

    mod = types.ModuleType("reverse_test_plugin")

    @hookimpl
    def vmrt_planners():
        return {"reverse_test": Reverse}

    mod.vmrt_planners = vmrt_planners
    try:
        with pytest.raises(Exception, match="unknown planner 'reverse_test'"):
            planning.check_planner_name("reverse_test")
        reg = discover(extra_modules={"reverse_test_plugin": mod})
        assert "reverse_test" in planning.available_planners()
        from vmrt.registry import swap_points

        assert "reverse_test" in swap_points()["planners"]
        assert reg.broken.get("reverse_test_plugin", "").startswith("module")  # it offers no node plugin
    finally:
        planning.PLANNERS.pop("reverse_test", None)


def test_extra_plugin_modules_from_the_environment(monkeypatch):
    from vmrt.registry import discover

    monkeypatch.setenv("VMRT_PLUGINS", "crasher=vmrt_test_doubles, bogus, nothere=no_such_module_xyz")
    reg = discover()
    assert "crasher" in reg.plugins
    assert "expected name=module" in reg.broken["bogus"]
    assert "ModuleNotFoundError" in reg.broken["nothere"]


def test_plugins_lists_the_swap_points(capsys):
    import json as _json

    from vmrt import cli

    with pytest.raises(SystemExit) as ex:
        cli.main(["plugins", "--json"])
    assert ex.value.code == 0
    data = _json.loads(capsys.readouterr().out)
    sp = data["swap_points"]
    assert "piqp" in sp["qp_backends"] and "dijkstra" in sp["planners"]
    names = {p["name"] for p in data["plugins"]}
    assert {"mujoco_sim", "walking_mpc", "localization"} <= names


def test_usage_errors_are_exit_2_without_traceback():
    """Run on the installed command, as a user would."""
    import subprocess
    import sys

    cfg = str(Path(__file__).parent.parent / "configs" / "default.yaml")
    for args in (["up", "--bogus"], ["check"], ["up", cfg, "--duration", "abc"], ["nosuchcommand"]):
        r = subprocess.run([sys.executable, "-m", "vmrt", *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.returncode, r.stderr)
        assert "Traceback" not in r.stderr + r.stdout, args


@pytest.mark.parametrize("override, expected", [
    ("sim.params.camera_hz=1e308", "nodes.sim.params.camera_hz: Input should be less than or equal to 120"),
    ("sim.params.realtime_factor=.inf", "nodes.sim.params.realtime_factor: Input should be a finite number"),
    ("sim.params.lockstep_timeout=.nan", "nodes.sim.params.lockstep_timeout: Input should be a finite number"),
    ("recording.chunk_size=1e30", "recording.chunk_size"),
    ("grace_s=1e9", "grace_s: Input should be less than or equal to 600"),
    ("sim.params.world=mars", "nodes.sim.params.world: unknown world 'mars': a built-in one"),
    ("sim.params.world=/no/such/world.json", "no such world description file: /no/such/world.json"),
    ("zenoh.listen=[tcp/1.2.3.4]", "zenoh.listen: 'tcp/1.2.3.4': expected tcp/<host>:<port>"),
    ("zenoh.connect=[bogus]", "zenoh.connect: 'bogus' is not a Zenoh endpoint"),
    ("zenoh.listen=[tcp/0.0.0.0:7447]",
     "zenoh: listen ['tcp/0.0.0.0:7447']: no other host can join there with auth: session"),
    ("zenoh.config_file=/no/such/zenoh.json5", "zenoh.config_file: no such Zenoh config file: /no/such/zenoh.json5"),
    ("recording.path=/dev/full/x.mcap", "nodes.recorder.params.path: /dev/full/x.mcap: cannot write into /dev/full"),
    ("recording.path=x-{robot}.mcap", "recording.path: bad placeholder"),
])
def test_check_refuses_what_would_fail_at_run_time(override, expected, capsys):
    """`vmrt check` (and so `vmrt up`, before launching) is exit 2 with one line naming the key."""
    from vmrt import cli

    cfg = Path(__file__).parent.parent / "configs" / "scripted_walk.yaml"
    with pytest.raises(SystemExit) as ex:
        cli.main(["check", str(cfg), "--set", "recording.enabled=true", "--set", override])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert expected in " ".join(err.split()) and "Traceback" not in err, err


def test_unreadable_and_empty_configs_are_one_line_errors(tmp_path, capsys):
    from vmrt import cli

    cases = {"binary.yaml": (b"\x00\xff\xfebinary", "not a text config"),
             "latin1.yaml": ("namespace: caf\xe9\n".encode("latin-1"), "is not UTF-8"),
             "empty.yaml": (b"", "nodes: the session has no node to run"),
             "[brackets]/c.yaml": (b"nodes: []\n", "[brackets]/c.yaml: nodes: the session has no node to run")}
    for name, (data, expected) in cases.items():
        p = tmp_path / name
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(data)
        with pytest.raises(SystemExit) as ex:
            cli.main(["check", str(p)])
        err = capsys.readouterr().err
        assert ex.value.code == 2 and expected in err and "Traceback" not in err, (name, err)
    with pytest.raises(SystemExit) as ex:
        cli.main(["check", str(tmp_path)])
    assert ex.value.code == 2 and "is a folder" in capsys.readouterr().err
