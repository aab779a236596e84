"""The offset path P_o at distance d around the walls of one altitude (Sharma et al. 2019, sec. 4.2).

A round-join buffer keeps every point of the path at exactly ``d`` from the nearest wall, also
at acute corners, where a mitre offset would run far out (and a bevel cuts in). Each part of
the building gives an exterior loop; a courtyard gives a loop flown from inside when the offset
fits, else (for the planner) one nearer its walls, down to the clearance it must keep, and
only a courtyard narrower than that is reported as skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from planning.geometry import FloatArray, as_polygons

__all__ = ["BUFFER_QUAD_SEGS", "OffsetLoop", "offset_loops"]

BUFFER_QUAD_SEGS = 8  # segments per quarter circle of the round joins (chord error < 0.5 % of d)


@dataclass(frozen=True)
class OffsetLoop:
    """One closed offset loop and the wall rings (oriented: material on the left) it photographs."""

    points: FloatArray  # (N, 2), last != first
    targets: tuple[FloatArray, ...]
    courtyard: bool
    label: str


def _ring(coords: object) -> FloatArray:
    return np.asarray(shapely.get_coordinates(coords), float)[:-1]


INNER_STEP_M = 0.5  # a narrow courtyard's loop is tried this much nearer its walls each time


def _inner_loop(court: BaseGeometry, distance_m: float, nearest_m: float) -> tuple[FloatArray, float] | None:
    """A loop inside a courtyard too narrow for ``distance_m``: the farthest offset from its walls,
    down to ``nearest_m``, that still leaves room (its largest piece), and that offset."""
    offset = distance_m - INNER_STEP_M
    while offset >= nearest_m - 1e-9:
        inside = shapely.Polygon(court).buffer(-offset, quad_segs=BUFFER_QUAD_SEGS)
        pieces = [q for q in as_polygons(inside) if q.area > 1e-6]
        if pieces:
            biggest = orient(max(pieces, key=lambda q: q.area), 1.0)
            return _ring(biggest.exterior)[::-1], offset
        offset -= INNER_STEP_M
    return None


def offset_loops(
    walls: BaseGeometry, distance_m: float, nearest_m: float | None = None
) -> tuple[list[OffsetLoop], list[str]]:
    """Offset loops around ``walls`` at ``distance_m``; notes name courtyards that cannot be flown.

    With ``nearest_m`` (the planner's minimum clearance plus GPS error), a courtyard too narrow
    for ``distance_m`` still gets a loop, nearer its walls (``_inner_loop``): the planner then
    photographs it from the free space inside, as a pilot would, instead of leaving it out.
    """
    polys = [orient(p, 1.0) for p in as_polygons(walls)]
    grown = [
        orient(p, 1.0)
        for p in as_polygons(shapely.union_all(polys).buffer(distance_m, quad_segs=BUFFER_QUAD_SEGS))
    ]
    loops: list[OffsetLoop] = []
    notes: list[str] = []
    courtyards = [(i, k, hole) for i, p in enumerate(polys) for k, hole in enumerate(p.interiors)]
    used: set[tuple[int, int]] = set()
    for gi, g in enumerate(grown):
        targets = tuple(_ring(p.exterior) for p in polys if p.intersects(g))
        loops.append(OffsetLoop(_ring(g.exterior), targets, False, f"part {gi + 1}"))
        for hole in g.interiors:
            rep = shapely.Polygon(hole).representative_point()
            for i, k, court in courtyards:
                if shapely.Polygon(court).contains(rep) and (i, k) not in used:
                    used.add((i, k))
                    loops.append(
                        OffsetLoop(_ring(hole)[::-1], (_ring(court),), True, f"courtyard {len(used)}")
                    )
                    break
    for i, k, court in courtyards:
        if (i, k) in used:
            continue
        area = shapely.Polygon(court).area
        inner = _inner_loop(court, distance_m, nearest_m) if nearest_m is not None else None
        if inner is None:
            notes.append(
                f"courtyard of {area:.0f} m2 skipped: an offset path at {distance_m:.1f} m "
                "does not fit inside it"
            )
            continue
        used.add((i, k))
        loops.append(OffsetLoop(inner[0], (_ring(court),), True, f"courtyard {len(used)}"))
        notes.append(
            f"courtyard of {area:.0f} m2: an offset path at {distance_m:.1f} m does not fit inside it; "
            f"flown from the free space inside it (loop {inner[1]:.1f} m from its walls)"
        )
    return loops, notes
