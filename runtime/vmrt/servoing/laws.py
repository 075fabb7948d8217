"""The registry of servoing laws: name -> factory (keyword parameters -> ServoLaw).

Built-in laws are registered the same way a third-party package registers its own
(``register_law("mylaw", MyLaw)``); the plugin layer wires that to entry points.
"""

from __future__ import annotations

from collections.abc import Callable

from vmrt.errors import VmrtError
from vmrt.servoing.ibvs import IBVS
from vmrt.servoing.law import ServoLaw
from vmrt.servoing.pbvs import PBVS

LawFactory = Callable[..., ServoLaw]

LAWS: dict[str, LawFactory] = {"pbvs": PBVS, "ibvs": IBVS}


def register_law(name: str, factory: LawFactory) -> None:
    """Add a law under ``name`` (a name registered again: the last one wins, as for the other
    swap points; plugin discovery may run more than once in a process)."""
    if not isinstance(name, str) or not name:
        raise VmrtError(f"register_law: the name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise VmrtError(f"register_law({name!r}): the factory must be callable, got {factory!r}")
    LAWS[name] = factory


def available_laws() -> list[str]:
    return list(LAWS)


def make_law(name: str, **params) -> ServoLaw:
    """The law called ``name`` built with ``params`` (its gains), checked against ServoLaw."""
    try:
        factory = LAWS[name]
    except KeyError:
        raise VmrtError(f"unknown servoing law {name!r} (registered: {', '.join(sorted(LAWS))})") from None
    try:
        law = factory(**params)
    except TypeError as exc:
        raise VmrtError(f"servoing law {name!r}: bad parameters {sorted(params)}: {exc}") from None
    if not isinstance(law, ServoLaw):
        raise VmrtError(f"servoing law {name!r}: its factory returned {type(law).__name__}, "
                        "which has no name or is not callable")
    return law
