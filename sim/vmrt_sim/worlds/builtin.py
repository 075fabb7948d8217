"""The built-in indoor worlds (about 10 m x 10 m), after the paper's "corridors, uncluttered or
cluttered environments": three textured ones (corridor, open_room, cluttered_room), and an office
floor in both appearances (``office`` textured, ``plain_office`` plain) with the corridor in the
plain appearance (``plain_corridor``): painted walls, identical doors, a few photographs, lamps
on the ceiling."""

from __future__ import annotations

import math
from dataclasses import replace

from ..routes import Route, RouteGraph
from .spec import Block, Clutter, Light, Lighting, WorldSpec


def corridor() -> WorldSpec:
    """A 2 m wide serpentine corridor with four 90-degree turns."""
    return WorldSpec(
        name="corridor",
        blocks=(Block(0.0, 2.0, 8.0, 4.0, 2.5), Block(2.0, 6.0, 10.0, 8.0, 2.5)),
        routes={
            "serpentine": Route.waypoints([(1, 1), (9, 1), (9, 5), (1, 5), (1, 9), (9, 9)], "serpentine"),
            "first_leg": Route.line((1.0, 1.0), 0.0, 7.5, "first_leg"),
            "middle_s": Route.s_curve((8.5, 5.0), math.pi, 7.0, 0.35, 1.0, "middle_s"),
            "one_turn": Route.waypoints([(1, 1), (9, 1), (9, 5)], "one_turn"),
        },
        graphs={
            "turns": RouteGraph({
                "first": Route.waypoints([(1, 1), (9, 1), (9, 5)], "first"),
                "second": Route.waypoints([(9, 5), (1, 5), (1, 9)], "second"),
                "back": Route.waypoints([(9, 5), (9, 1), (5, 1)], "back"),
            }, "turns"),
        },
        start=(1.0, 1.0, 0.0),
    )


def open_room() -> WorldSpec:
    """An uncluttered room with two pillars."""
    return WorldSpec(
        name="open_room",
        blocks=(Block(1.7, 7.7, 2.3, 8.3, 2.5), Block(7.7, 1.7, 8.3, 2.3, 2.5)),
        routes={
            "line": Route.line((1.5, 5.0), 0.0, 7.0, "line"),
            "s_curve": Route.s_curve((1.5, 5.0), 0.0, 7.0, 0.8, 1.0, "s_curve"),
            "ellipse": Route.ellipse((5.0, 5.0), 3.5, 2.5, name="ellipse"),
        },
        graphs={
            "fork": RouteGraph({
                "trunk": Route.line((1.5, 5.0), 0.0, 3.5, "trunk"),
                "left": Route.waypoints([(5.0, 5.0), (6.5, 6.5), (8.5, 6.5)], "left"),
                "right": Route.waypoints([(5.0, 5.0), (6.5, 3.5), (8.5, 3.5)], "right"),
            }, "fork"),
        },
        start=(1.5, 5.0, 0.0),
    )


def cluttered_room() -> WorldSpec:
    """A room with furniture-like boxes placed from the seed, away from the routes."""
    return WorldSpec(
        name="cluttered_room",
        clutter=Clutter(count=18, keepout=0.8),
        routes={
            "loop": Route.ellipse((5.0, 5.0), 3.2, 3.0, name="loop"),
            "cross": Route.waypoints([(1.2, 5.0), (8.8, 5.0)], "cross"),
            "s_curve": Route.s_curve((5.0, 1.2), math.pi / 2, 7.6, 0.6, 1.0, "s_curve"),
        },
        start=(1.2, 5.0, 0.0),
    )


def ceiling_lights(points, height: float = 2.5, intensity: float = 0.55) -> Lighting:
    """Down-lights just under the ceiling at ``points`` (x, y), warm white, a dim headlight for
    the room's indirect light: how the plain worlds are lit."""
    lamps = tuple(Light(pos=(float(x), float(y), height - 0.05), colour=(1.0, 0.95, 0.86), intensity=intensity,
                        cutoff=85.0, exponent=1.0, attenuation=(0.6, 0.0, 0.12)) for x, y in points)
    return Lighting(headlight=(0.3, 0.12), lights=lamps)


def plain_corridor() -> WorldSpec:
    """The corridor, painted, with doors, a few photographs and six lamps."""
    return replace(corridor(), name="plain_corridor", appearance="plain",
                   lighting=ceiling_lights([(2.5, 1), (6.5, 1), (9, 3.5), (5, 5), (1, 7.5), (6, 9)]))


def office(appearance: str = "textured") -> WorldSpec:
    """An office floor: a 3 m wide corridor around a block of offices (doors on both sides
    in the plain appearance), cabinets and benches along the walls."""
    lamps = [(1.5, 1.5), (6.0, 1.5), (10.5, 1.5), (10.5, 6.0), (6.0, 8.5), (1.5, 8.5), (1.5, 5.0)]
    return WorldSpec(
        name="office" if appearance == "textured" else f"{appearance}_office",
        size=(12.0, 10.0),
        blocks=(Block(3.0, 3.0, 9.0, 7.0, 2.5),),
        clutter=Clutter(count=6, keepout=1.1),
        routes={
            "one_turn": Route.waypoints([(1.5, 1.5), (10.5, 1.5), (10.5, 6.0)], "one_turn"),
            "loop": Route.waypoints([(1.5, 1.5), (10.5, 1.5), (10.5, 8.5), (1.5, 8.5), (1.5, 3.0)], "loop"),
            "south": Route.line((1.5, 1.5), 0.0, 9.0, "south"),
        },
        start=(1.5, 1.5, 0.0),
        appearance=appearance,
        lighting=ceiling_lights(lamps) if appearance == "plain" else Lighting(),
    )


def plain_office() -> WorldSpec:
    return office("plain")


BUILTIN = {"corridor": corridor, "open_room": open_room, "cluttered_room": cluttered_room, "office": office,
           "plain_office": plain_office, "plain_corridor": plain_corridor}
