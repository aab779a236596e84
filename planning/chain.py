"""Joining a layer's photos into one chain that Structure from Motion can match.

The view windows (``planning.overlap``) keep consecutive photos of a ring close enough to share
surface, but where an obstacle or a neighbour blinds a stretch of the path no window asks for a
photo there, and the photos either side of it (or a photo alone in a gap between two trees) share
nothing with the rest: COLMAP then makes them a model of their own, or drops them. After the
solver has chosen, this joins the chosen photos' predicted view graph: each component but the
largest gets the shortest chain of candidates (one, or a few in a row) that matches it to the
rest, until one component is left or no chain of up to ``MAX_PATH`` candidates reaches. A photo
still apart is kept (it may be the only one to see a patch, say deep in a narrow gap, and SfM may
still register it) and the layer's notes say how many groups are left.

Two poses are taken to match by the rule of ``planning.viewgraph`` (which predicts the survey's
graph from the same quantities): they see at least ``MIN_SHARED_FRACTION`` of the patches the
smaller of the two sees in common (and at least ``MIN_SHARED_PATCHES``), and their headings differ
by at most ``MAX_TURN_DEG``. The layer's patches are only the rows it answers for (a dozen or so
per photo), so the survey graph's absolute count of shared samples does not apply here.
"""

from __future__ import annotations

import math

import numpy as np
import networkx as nx
import numpy.typing as npt
from scipy.sparse.csgraph import connected_components

from planning.viewgraph import MAX_EDGE_ANGLE_DEG, MIN_SHARED_FRACTION

__all__ = ["MAX_JOINS", "joined_selection", "matchable", "reinforced_selection"]

MIN_SHARED_PATCHES = 4  # a layer answers for a few rows: a photo sees a dozen of its patches, 4 in common is a third
# of them (the survey's view graph asks 12 one-metre samples of the whole frame, planning.viewgraph)
MAX_TURN_DEG = MAX_EDGE_ANGLE_DEG
MAX_JOINS = 64  # a safety bound on the photos added to one layer
MAX_PATH = 4  # the longest chain of added photos that joins one component to the rest
MAX_TAIL = 4  # a group this small hanging on one match is doubled (COLMAP split off such a group of 3)

BoolMatrix = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


def matchable(vis: BoolMatrix, headings: npt.NDArray[np.float64], a: IntArray, b: IntArray) -> BoolMatrix:
    """Which pairs of candidate poses (rows ``a`` x columns ``b``) are predicted to match."""
    va, vb = vis[a].astype(np.float32), vis[b].astype(np.float32)
    shared = va @ vb.T
    seen = np.minimum.outer(va.sum(axis=1), vb.sum(axis=1))
    turn = np.abs(np.angle(np.exp(1j * (headings[a][:, None] - headings[b][None, :]))))
    return np.asarray(
        (shared >= MIN_SHARED_PATCHES)
        & (shared >= MIN_SHARED_FRACTION * np.maximum(seen, 1.0))
        & (turn <= math.radians(MAX_TURN_DEG) + 1e-9),
        dtype=bool,
    )


def _components(links: BoolMatrix) -> IntArray:
    """The component label of every chosen pose."""
    _, labels = connected_components(links, directed=False)
    return np.asarray(labels, dtype=np.int64)


def _path_out(
    vis: BoolMatrix, headings: npt.NDArray[np.float64], pool: IntArray, inside: IntArray, outside: IntArray
) -> list[int]:
    """The fewest pool candidates (a breadth-first search through predicted matches, at most
    ``MAX_PATH`` long) that lead from the photos ``inside`` one component to a photo ``outside`` it;
    empty when none does."""
    parent: dict[int, int] = {}
    frontier = inside
    free = pool.copy()
    for _ in range(MAX_PATH):
        if not len(free) or not len(frontier):
            return []
        hit = matchable(vis, headings, free, frontier)
        reached = np.flatnonzero(hit.any(axis=1))
        if not len(reached):
            return []
        for r in reached:
            parent[int(free[r])] = int(frontier[int(np.argmax(hit[r]))])
        nodes = free[reached]
        done = matchable(vis, headings, nodes, outside).any(axis=1)
        if done.any():
            node = int(nodes[int(np.argmax(done))])
            path = [node]
            while parent.get(path[-1]) in parent:
                path.append(parent[path[-1]])
            return path
        free = np.delete(free, reached)
        frontier = nodes
    return []


def joined_selection(
    vis: BoolMatrix,
    headings: npt.NDArray[np.float64],
    chosen: IntArray,
    allowed: npt.NDArray[np.bool_] | None = None,
) -> tuple[IntArray, int, int]:
    """``chosen`` plus the candidates that join its predicted view graph; also how many were added
    and how many components are left (1: one model to expect from this layer). Only ``allowed``
    candidates (all when None) may join.

    Each component but the largest, smallest first, is joined to the rest by the shortest chain of
    candidates that match one another (``_path_out``)."""
    chosen = np.unique(np.asarray(chosen, dtype=np.int64))
    if len(chosen) < 2:
        return chosen, 0, len(chosen)
    added = 0
    for _ in range(len(chosen)):
        labels = _components(matchable(vis, headings, chosen, chosen))
        sizes = np.bincount(labels)
        if len(sizes) == 1 or added >= MAX_JOINS:
            break
        usable = vis.any(axis=1) if allowed is None else vis.any(axis=1) & allowed
        pool = np.setdiff1d(np.flatnonzero(usable), chosen)
        path: list[int] = []
        for comp in np.argsort(sizes, kind="stable")[:-1]:
            path = _path_out(vis, headings, pool, chosen[labels == comp], chosen[labels != comp])
            if path:
                break
        if not path:
            break
        chosen = np.unique(np.append(chosen, path))
        added += len(path)
    left = int(_components(matchable(vis, headings, chosen, chosen)).max()) + 1
    return chosen, added, left


def _bridges(links: BoolMatrix) -> list[tuple[int, int]]:
    """The predicted matches whose loss alone would split the photos (graph bridges)."""
    graph = nx.from_numpy_array(np.triu(links, 1).astype(np.int8))
    return [(int(a), int(b)) for a, b in nx.bridges(graph)]


def _sides(links: BoolMatrix, bridge: tuple[int, int]) -> tuple[IntArray, IntArray, int]:
    """The two sides of ``bridge`` (the smaller first) and the bridge's end on the larger side."""
    cut = links.copy()
    a, b = bridge
    cut[a, b] = cut[b, a] = False
    labels = _components(cut)
    side_a, side_b = np.flatnonzero(labels == labels[a]), np.flatnonzero(labels == labels[b])
    return (side_a, side_b, b) if len(side_a) <= len(side_b) else (side_b, side_a, a)


def reinforced_selection(
    vis: BoolMatrix,
    headings: npt.NDArray[np.float64],
    chosen: IntArray,
    allowed: npt.NDArray[np.bool_] | None = None,
) -> tuple[IntArray, int, int]:
    """``chosen`` plus the candidates that give every predicted match a second route; also how
    many were added and how many bridges still hold a group of up to ``MAX_TAIL`` photos alone.

    One match holding a group of photos to the rest is where COLMAP splits a model: on the set-back
    building three corner photos by its neighbour hung on the ring by one match each, and the
    benchmark's reconstruction made them a model of their own. The issue's rule (no single photo or
    match whose loss splits the graph) is met a bridge at a time: the group on the smaller side gets
    the shortest chain of candidates (``_path_out``) to the larger side, reaching it elsewhere than
    at the bridge's own end where it can, so that the bridge's end photo is no longer the only way
    in either."""
    chosen = np.unique(np.asarray(chosen, dtype=np.int64))
    usable = vis.any(axis=1) if allowed is None else vis.any(axis=1) & allowed
    added = 0
    while added < MAX_JOINS:
        links = matchable(vis, headings, chosen, chosen)
        np.fill_diagonal(links, False)
        path = _reinforcing_path(vis, headings, np.setdiff1d(np.flatnonzero(usable), chosen), chosen, links)
        if not path:
            break
        chosen = np.unique(np.append(chosen, path))
        added += len(path)
    links = matchable(vis, headings, chosen, chosen)
    np.fill_diagonal(links, False)
    return chosen, added, sum(len(_sides(links, b)[0]) <= MAX_TAIL for b in _bridges(links))


def _reinforcing_path(
    vis: BoolMatrix, headings: npt.NDArray[np.float64], pool: IntArray, chosen: IntArray, links: BoolMatrix
) -> list[int]:
    """The first chain of pool candidates that gives one of the bridges a second route."""
    for bridge in _bridges(links):
        small, large, end = _sides(links, bridge)
        if len(small) > MAX_TAIL:  # two long stretches of a ring: the layers above and below tie them
            continue
        beyond = large[large != end]
        for outside in (beyond, large) if len(beyond) else (large,):
            path = _path_out(vis, headings, pool, chosen[small], chosen[outside])
            if path:
                return path
    return []
