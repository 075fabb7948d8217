"""Random configs never give a traceback: loading and checking a config raises nothing but
the project's ConfigError (a one-line message per problem), whatever the file holds."""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vmrt.config import check_config
from vmrt.errors import ConfigError

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.floats(allow_nan=True),
                    st.text(max_size=12))
keys = st.sampled_from(["nodes", "name", "plugin", "params", "namespace", "zenoh", "listen", "connect", "mode",
                        "start", "target", "law", "follower", "qp_backend", "planner", "method", "memory",
                        "recording", "enabled", "path", "memory", "teach", "world", "route", "restart", "policy",
                        "remap", "extends", "sim_time", "view", "port", "grace_s", "camera_hz", "ends_session",
                        "auth", "config_file", "stall_s", "host"])
trees = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(keys, inner, max_size=5)), max_leaves=20)
plugins = st.sampled_from(["mujoco_sim", "walking_mpc", "perception", "pbvs", "mission", "recorder", "ticker",
                           "relay", "nosuch"])
nodes = st.fixed_dictionaries({"name": st.one_of(st.text(max_size=6), st.sampled_from(["sim", "a", "b"])),
                               "plugin": plugins}, optional={"params": st.dictionaries(keys, trees, max_size=4),
                                                             "restart": trees, "remap": trees, "enabled": scalars})
configs = st.fixed_dictionaries({}, optional={"nodes": st.lists(nodes, max_size=4), "namespace": scalars,
                                              "zenoh": trees, "recording": trees, "memory": trees, "view": trees,
                                              "grace_s": scalars, "sim_time": scalars})


def _check(text: bytes | str, registry) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "fuzz.yaml"
        p.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
        try:
            check_config(p, registry)
        except ConfigError as e:
            assert str(e).strip() and "Traceback" not in str(e)


@SETTINGS
@given(configs)
def test_random_configs_give_config_errors_only(registry, cfg):
    _check(yaml.safe_dump(cfg, allow_unicode=True), registry)


@SETTINGS
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200)))
def test_random_bytes_give_config_errors_only(registry, data):
    _check(data, registry)


@SETTINGS
@given(st.lists(st.text(min_size=1, max_size=30), max_size=3))
def test_random_overrides_give_config_errors_only(registry, overrides):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.yaml"
        p.write_text("nodes:\n  - {name: t, plugin: ticker}\n")
        try:
            check_config(p, registry, overrides)
        except ConfigError:
            pass


def test_found_by_hand_deep_nesting_and_a_scalar_where_a_list_is_expected(registry, tmp_path):
    """Two inputs the random search did not reach, kept as regressions."""
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 3000 + "]" * 3000 + "\n")
    scalar = tmp_path / "scalar.yaml"
    scalar.write_text("nodes:\n  - {name: s, plugin: mujoco_sim, params: {start: 5}}\n")
    for p, expected in ((deep, "nested too deeply"), (scalar, "nodes.s.params.start: start must be [x, y, yaw]")):
        try:
            check_config(p, registry)
        except ConfigError as e:
            assert expected in str(e), str(e)
        else:
            raise AssertionError(f"{p.name} passed")
