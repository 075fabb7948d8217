"""Plugin discovery: the ``vmrt.plugins`` entry-point group, through pluggy.

Our own plugins register exactly like a third-party package's: an entry point
``name = "package.module"``; the module holds a ``PluginSpec`` named ``name``.
A plugin module that fails to import is reported by name, never takes the others down.

Modules that are not installed as entry points (a plugin being written, the test suite's
test doubles) are added with the environment variable ``VMRT_PLUGINS``: a comma-separated
list of ``name=module`` (the module must be importable, e.g. through ``PYTHONPATH``).
Node processes inherit it from the launcher, so they find the same plugins.

The swap points of the algorithm packages (QP backends of the walking MPC, path planners,
feature extractors, servoing laws) are registries that a plugin module extends through the
``vmrt_<point>`` hooks (:mod:`vmrt.hookspecs`); :func:`discover` registers what the hooks
return, and :func:`swap_points` lists what each offers (``vmrt plugins``).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field
from importlib.metadata import entry_points

import pluggy

from vmrt import hookspecs
from vmrt.errors import VmrtError
from vmrt.plugin import PluginSpec

GROUP = "vmrt.plugins"
ENV_EXTRA = "VMRT_PLUGINS"

#: swap point -> (module, its register function, its function listing the names): the hook
#: ``vmrt_<point>`` returns ``{name: factory}`` for ``register(name, factory)``
SWAP_POINTS: dict[str, tuple[str, str, str]] = {
    "qp_backends": ("vmrt.locomotion.qp", "register_qp_backend", "available_backends"),
    "planners": ("vmrt.memory.planning", "register_planner", "available_planners"),
    "feature_methods": ("vmrt.vision.features", "register_feature_method", "available_methods"),
    "servo_laws": ("vmrt.servoing.laws", "register_law", "available_laws"),
}


@dataclass
class Registry:
    plugins: dict[str, PluginSpec] = field(default_factory=dict)
    broken: dict[str, str] = field(default_factory=dict)  # name -> why it could not load
    manager: pluggy.PluginManager | None = None

    def get(self, name: str, where: str = "plugin") -> PluginSpec:
        if name in self.plugins:
            return self.plugins[name]
        if name in self.broken:
            raise VmrtError(f"{where}: plugin {name!r} is installed but failed to load: {self.broken[name]}")
        raise VmrtError(f"{where}: unknown plugin {name!r} (installed: {', '.join(sorted(self.plugins)) or 'none'})")


def _specs_in(module) -> list[PluginSpec]:
    return [v for v in vars(module).values() if isinstance(v, PluginSpec)]


def _extra_modules(reg: Registry) -> dict[str, object]:
    """``VMRT_PLUGINS=name=module,...``: plugin modules outside the entry points."""
    out: dict[str, object] = {}
    for item in filter(None, (s.strip() for s in os.environ.get(ENV_EXTRA, "").split(","))):
        name, sep, module = item.partition("=")
        if not sep or not name.strip() or not module.strip():
            reg.broken[item] = f"{ENV_EXTRA}: expected name=module, got {item!r}"
            continue
        try:
            out[name.strip()] = importlib.import_module(module.strip())
        except Exception as e:
            reg.broken[name.strip()] = f"{ENV_EXTRA}: {type(e).__name__}: {e}".splitlines()[0]
    return out


def discover(extra_modules: dict[str, object] | None = None) -> Registry:
    """Load every ``vmrt.plugins`` entry point, the ``VMRT_PLUGINS`` modules and
    ``extra_modules`` (name -> module); register what their swap-point hooks offer."""
    pm = pluggy.PluginManager("vmrt")
    pm.add_hookspecs(hookspecs)
    reg = Registry(manager=pm)
    modules: dict[str, object] = {}
    for ep in entry_points(group=GROUP):
        try:
            modules[ep.name] = ep.load()
        except Exception as e:  # a broken third-party plugin must not break discovery
            reg.broken[ep.name] = f"{type(e).__name__}: {e}".splitlines()[0]
    modules.update(_extra_modules(reg))
    modules.update(extra_modules or {})
    for name, module in modules.items():
        if pm.get_plugin(name) is None and not pm.is_registered(module):
            pm.register(module, name=name)
        found = {s.name: s for s in _specs_in(module)}
        for more in pm.hook.vmrt_plugin_specs.get_hookimpls():
            if more.plugin is module:
                found.update({s.name: s for s in (more.function() or [])})
        if name in found:
            reg.plugins[name] = found[name]
        else:
            reg.broken[name] = f"module {getattr(module, '__name__', module)} defines no plugin named {name!r}"
    _register_swap_points(pm, reg)
    return reg


def _register_swap_points(pm: pluggy.PluginManager, reg: Registry) -> None:
    """Hand what each ``vmrt_<point>`` hook returns to its algorithm registry (importing
    that package only when some plugin implements the hook)."""
    for point, (module, register, _names) in SWAP_POINTS.items():
        hook = getattr(pm.hook, f"vmrt_{point}")
        impls = hook.get_hookimpls()
        if not impls:
            continue
        add = getattr(importlib.import_module(module), register)
        for impl in impls:
            try:
                offered = impl.function() or {}
                for name, factory in dict(offered).items():
                    add(name, factory)
            except Exception as e:  # a broken extension is reported, the rest still load
                reg.broken[f"{impl.plugin_name}:{point}"] = f"vmrt_{point}: {type(e).__name__}: {e}".splitlines()[0]


def swap_points() -> dict[str, list[str]]:
    """Swap point -> the names installed (after :func:`discover` registered the hooks')."""
    out: dict[str, list[str]] = {}
    for point, (module, _register, names) in SWAP_POINTS.items():
        try:
            out[point] = list(getattr(importlib.import_module(module), names)())
        except Exception as e:  # e.g. a missing optional dependency of that package
            out[point] = [f"<unavailable: {type(e).__name__}: {e}>"]
    return out
