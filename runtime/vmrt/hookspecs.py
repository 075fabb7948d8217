"""All vmrt hook specifications (pluggy). Each docstring is the contract.

A package adds plugins by declaring an entry point in the ``vmrt.plugins`` group whose
value is a module; the module is registered with pluggy under the entry point's name.
Module attributes that are :class:`vmrt.plugin.PluginSpec` objects (what ``@plugin``
returns) are collected automatically; the hooks below let a module do more.
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("vmrt")
hookimpl = pluggy.HookimplMarker("vmrt")


@hookspec
def vmrt_plugin_specs() -> list:
    """Return plugin specs (:class:`vmrt.plugin.PluginSpec`) that are not module attributes,
    for example specs built in a loop. Called once per discovery."""


@hookspec
def vmrt_config_validate(config, plugins) -> list[str]:
    """Check a whole session config after the built-in validation; return problems as
    ``"key.path: message"`` lines (empty when fine). ``plugins`` maps names to specs."""


# --- swap points of the algorithm packages: each returns {name: factory}, registered by
# --- vmrt.registry.discover into the package's registry (see vmrt.registry.SWAP_POINTS)


@hookspec
def vmrt_qp_backends() -> dict:
    """QP backends of the walking MPC: ``{name: factory() -> QPBackend}``
    (:class:`vmrt.locomotion.qp.QPBackend`); selected by ``qp_backend: name``."""


@hookspec
def vmrt_planners() -> dict:
    """Visual path planners: ``{name: factory(memory, cost_params) -> Planner}``
    (:class:`vmrt.memory.planning.Planner`); selected by ``planner: name``."""


@hookspec
def vmrt_feature_methods() -> dict:
    """Feature extractors: ``{name: factory(**params) -> FeatureExtractor}``
    (:class:`vmrt.vision.features.FeatureExtractor`); selected by ``method: name``."""


@hookspec
def vmrt_servo_laws() -> dict:
    """Visual servoing laws: ``{name: factory(params) -> law}`` (:mod:`vmrt.servoing.laws`);
    selected by the servoing plugin's ``law: name``."""
