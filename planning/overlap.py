"""View windows: the overlap constraint between neighbouring photos of one wall layer.

K-coverage alone picks photos ~33 deg of turn apart on a box (11 per ring): each wall patch is
seen K times, but neighbours share too little surface for SIFT matches to chain them, and the
Structure-from-Motion model falls apart (docs/reconstruction.md). A *view window* is a stretch
of the layer's path, walked forward from one candidate position, no longer than the spacing
that keeps ``FRONT_OVERLAP`` of the frame on the wall shared with the next photo, and turning
no more than ``MAX_TURN_DEG`` (round a corner the view direction turns while the arc is short).
The solver must put a photo in every window (``planning.solvers.solve_min_photos``), so any
two consecutive photos of a layer are at most one window apart: they overlap by at least
``FRONT_OVERLAP`` on a straight wall and differ by at most ~``MAX_TURN_DEG`` in view direction
plus the fan's ``WINDOW_HEADING_DEG`` either side.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import shapely

from missions.model import Camera
from planning.geometry import FloatArray, closed_line
from planning.visibility import Candidates

__all__ = ["FRONT_OVERLAP", "MAX_TURN_DEG", "WINDOW_HEADING_DEG", "view_windows", "window_spacing_m"]

FRONT_OVERLAP = 0.7  # share of the frame's width on the wall two consecutive photos must share (box: 0.4 gave 2 models, 0.7 one; docs/planning.md)
MAX_TURN_DEG = 20.0  # most the direction to the wall may turn between two consecutive photos
WINDOW_HEADING_DEG = 10.0  # only candidates this close to facing the wall square on fill a window


def window_spacing_m(camera: Camera, distance_m: float) -> float:
    """The arc length between consecutive photos at which they share ``FRONT_OVERLAP`` of the frame
    on a straight wall ``distance_m`` away."""
    return (1.0 - FRONT_OVERLAP) * camera.footprint_m(distance_m)[0]


def _base_directions(positions: FloatArray, targets: Sequence[FloatArray]) -> FloatArray:
    """The direction (math radians) from every position to the nearest point of the target walls."""
    # a plain collection, no union: noding a crowded site's rings costs seconds, and the nearest
    # point needs none. The targets are footprint rings without their closing point (as
    # ``planning.offset`` keeps them): each is closed here, or the wall from the last corner back to
    # the first is missing and the photos along it face a corner instead (the set-back building's
    # north wall had no window on 12 m of it, and 5 of its photos made a model of their own).
    walls = shapely.MultiLineString([closed_line(r) for r in targets])
    near = shapely.get_coordinates(shapely.shortest_line(shapely.points(positions), walls))[1::2]
    return np.arctan2(near[:, 1] - positions[:, 1], near[:, 0] - positions[:, 0])


def view_windows(
    cands: Candidates,
    targets: Sequence[FloatArray],
    useful: npt.NDArray[np.bool_],
    spacing_m: float,
    closed_length_m: float | None,
) -> list[npt.NDArray[np.int64]]:
    """The candidate sets of every view window (each must hold a chosen photo).

    ``useful`` marks the candidates that see a patch (a window of blind poses asks nothing);
    ``closed_length_m`` is the closed path's length for a loop (windows wrap round), None for
    free-space positions ordered by wall arc (no wrap). Windows that hold no useful candidate near
    square on are left out, and so is any window that contains another one (it is implied).
    """
    n_pos = len(cands.positions)
    if n_pos == 0 or len(cands) == 0:
        return []
    base = _base_directions(cands.positions, targets)
    off = np.abs(np.angle(np.exp(1j * (cands.headings - base[cands.pos_index]))))
    member = useful & (off <= math.radians(WINDOW_HEADING_DEG) + 1e-9)
    by_pos: list[list[int]] = [[] for _ in range(n_pos)]
    for c in np.flatnonzero(member):
        by_pos[int(cands.pos_index[c])].append(int(c))
    order = np.argsort(cands.s_m, kind="stable")
    s = cands.s_m[order]
    max_turn = math.radians(MAX_TURN_DEG)
    spans: list[tuple[int, int]] = []  # (first, last) in ``order``, last may pass n_pos (wrapped)
    for i in range(n_pos):
        j = i
        while True:
            nxt = j + 1
            if nxt >= n_pos and closed_length_m is None:
                break
            if nxt - i >= n_pos:
                break
            ds = s[nxt % n_pos] - s[i] + (closed_length_m if nxt >= n_pos else 0.0)
            turn = abs(math.remainder(base[order[nxt % n_pos]] - base[order[i]], 2.0 * math.pi))
            if ds >= spacing_m or turn > max_turn:
                break
            j = nxt
        spans.append((i, j))
    out: list[npt.NDArray[np.int64]] = []
    for i, j in spans:
        members = [c for q in range(i, j + 1) for c in by_pos[int(order[q % n_pos])]]
        if members:
            out.append(np.array(members, dtype=np.int64))
    return _minimal(out)


def _minimal(windows: list[npt.NDArray[np.int64]]) -> list[npt.NDArray[np.int64]]:
    """The windows that contain no other window (a photo in the smaller one serves the larger),
    in walking order, each with its candidates in walking order (the solver stabs them in turn)."""
    sets = [frozenset(w.tolist()) for w in windows]
    by_size = sorted(range(len(windows)), key=lambda i: len(sets[i]))
    kept: list[int] = []
    seen: set[frozenset[int]] = set()
    for i in by_size:
        if sets[i] in seen or any(sets[k] <= sets[i] for k in kept):
            continue
        kept.append(i)
        seen.add(sets[i])
    return [windows[i] for i in sorted(kept)]
