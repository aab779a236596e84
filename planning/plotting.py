"""Plan pictures (matplotlib, Agg): one per mission and an overview. Kept apart from the algorithms.

Every figure has the same fixed layout (axes and colour bar at set places) instead of
``tight_layout``, which measured every tick label's text extent and took half of the drawing time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

from missions.model import ItemKind, Mission, MissionKind, Survey
from planning.geometry import as_polygons

__all__ = ["RoofPolygon", "plot_mission", "plot_overview", "plot_viewgraph"]

DPI = 110
ARROW_M = 3.0
FIGSIZE_IN = (7.5, 7.5)
AXES_RECT = (0.1, 0.07, 0.7, 0.86)  # left, bottom, width, height in figure fractions
COLORBAR_RECT = (0.84, 0.2, 0.03, 0.6)
PNG_OPTIONS = {"compress_level": 2}  # zlib level 6 (the default): 13 % longer to save, files 12 % smaller
TITLE_Y = 1.01  # a fixed title position: an automatic one measures every tick label first


def _figure() -> tuple[Figure, Axes]:
    fig = plt.figure(figsize=FIGSIZE_IN)
    return fig, fig.add_axes(AXES_RECT)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG_OPTIONS)
    plt.close(fig)
    return path


def _fill(ax: Axes, geom: BaseGeometry, **kw: Any) -> None:
    """Fill every polygon of ``geom`` as one patch, holes left open.

    One compound path per geometry, not one ``ax.fill`` per ring: a crowded site's obstacle map
    has hundreds of rings, and each ``fill`` re-measured the data limits (2 of the 5 s of drawing
    on the Lasipalatsi site). Rings are oriented so the non-zero rule leaves the holes empty.
    """
    rings = []
    for poly in as_polygons(geom):
        poly = orient(poly, 1.0)
        rings.append(MplPath(np.asarray(poly.exterior.coords)[:, :2], closed=True))
        rings += [MplPath(np.asarray(hole.coords)[:, :2], closed=True) for hole in poly.interiors]
    if rings:
        # add_artist, not add_patch: add_patch walks every vertex as a Bezier curve for the data
        # limits (1.3 s on a crowded site); the geometry's bounds give the same limits at once.
        ax.add_artist(PathPatch(MplPath.make_compound_path(*rings), linewidth=0, **kw))
        minx, miny, maxx, maxy = geom.bounds
        ax.update_datalim([(minx, miny), (maxx, maxy)])
        ax.autoscale_view()


def _fill_rings(ax: Axes, rings: Sequence[Sequence[Sequence[float]]], **kw: Any) -> None:
    """Fill outer rings given as point lists (a mission's own polygons) as one collection.

    One ``ax.fill`` per ring re-measured the data limits each time (0.4 s for a crowded site's
    284 obstacle rings); the limits are taken once from all the points.
    """
    polys = [np.asarray(ring, dtype=float)[:, :2] for ring in rings if len(ring) >= 3]
    if not polys:
        return
    ax.add_collection(PolyCollection(polys, linewidths=0, **kw), autolim=False)
    ax.update_datalim(np.vstack(polys))
    ax.autoscale_view()


def _loop(ax: Axes, pts: np.ndarray, closed: bool = True, **kw: Any) -> None:
    if len(pts) == 0:
        return
    p = np.vstack([pts, pts[:1]]) if closed else pts
    ax.plot(p[:, 0], p[:, 1], **kw)


def _poses(ax: Axes, mission: Mission) -> None:
    photos = [it for it in mission.items if it.kind is ItemKind.PHOTO]
    transit = [it for it in mission.items if it.kind is ItemKind.TRANSIT]
    if photos:
        x = np.array([it.x_m for it in photos])
        y = np.array([it.y_m for it in photos])
        h = np.radians([it.heading_deg for it in photos])
        ax.quiver(
            x,
            y,
            ARROW_M * np.sin(h),
            ARROW_M * np.cos(h),
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.004,
            color="tab:red",
            label=f"photos ({len(photos)})",
            zorder=5,
        )
    if transit:
        ax.scatter(
            [it.x_m for it in transit],
            [it.y_m for it in transit],
            marker="x",
            color="black",
            s=18,
            label=f"transit ({len(transit)})",
            zorder=5,
        )


FRAME_MARGIN_M = 12.0  # space kept around what is flown, so nearby obstacles stay in the picture


def _frame_on(ax: Axes, *point_sets: np.ndarray) -> None:
    """Zoom on what is flown: a site can hold obstacles hundreds of metres away."""
    pts = np.vstack([np.asarray(p, float).reshape(-1, 2) for p in point_sets if len(p)])
    lo, hi = pts.min(axis=0) - FRAME_MARGIN_M, pts.max(axis=0) + FRAME_MARGIN_M
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


@dataclass(frozen=True)
class RoofPolygon:
    """A roof surface for the roof figure: a level's top (local metres) and its height above ground."""

    polygon: BaseGeometry
    height_m: float


def _roofs(ax: Axes, outline: BaseGeometry, roofs: Sequence[RoofPolygon]) -> None:
    """The building outline, and every roof polygon filled by its height and outlined."""
    _fill(ax, outline, color="#dddddd")
    heights = [r.height_m for r in roofs] or [0.0]
    lo, hi = min(heights), max(heights)
    cmap = plt.get_cmap("Greys")
    for roof in sorted(roofs, key=lambda r: r.height_m):
        shade = 0.25 if math.isclose(hi, lo) else 0.2 + 0.45 * (roof.height_m - lo) / (hi - lo)
        _fill(ax, roof.polygon, color=cmap(shade), alpha=0.9)
        for poly in as_polygons(roof.polygon):
            for ring in (poly.exterior, *poly.interiors):
                x, y = ring.xy
                ax.plot(x, y, color="0.25", lw=0.7)
    for i, poly in enumerate(as_polygons(outline)):
        x, y = poly.exterior.xy
        ax.plot(x, y, color="black", lw=1.3, label=None if i else "building outline")


def plot_mission(
    path: Path,
    mission: Mission,
    wall_plan: object | None,
    takeoff_xy: tuple[float, float],
    *,
    outline: BaseGeometry | None = None,
    roofs: Sequence[RoofPolygon] = (),
) -> Path:
    """Building, obstacles, P_o, P, access route, poses with view arrows, patches by view count.

    A roof mission's figure shows ``outline`` (the whole footprint) and every one of ``roofs``.
    """
    fig, ax = _figure()
    if wall_plan is not None:
        omap = wall_plan.omap  # type: ignore[attr-defined]
        _fill(ax, omap.dilated_obstacles, color="#f3d9b1", alpha=0.6)
        _fill(ax, omap.obstacles, color="#8c564b", alpha=0.8)
        _fill(ax, omap.building, color="#bbbbbb")
        _loop(ax, wall_plan.safe.offset, color="0.4", ls="--", lw=0.8, label="offset path P_o")  # type: ignore[attr-defined]
        patches = wall_plan.patches  # type: ignore[attr-defined]
        counts = wall_plan.visibility[wall_plan.selection.chosen].sum(axis=0)  # type: ignore[attr-defined]
        sc = ax.scatter(
            patches.centres[:, 0],
            patches.centres[:, 1],
            c=np.minimum(counts, 6),
            cmap="viridis",
            vmin=0,
            vmax=6,
            s=10,
            zorder=4,
        )
        fig.colorbar(sc, cax=fig.add_axes(COLORBAR_RECT), label="photos seeing the patch")
    else:
        if outline is not None:
            _roofs(ax, outline, roofs)
        _fill_rings(ax, [poly.exterior for poly in mission.building], color="#bbbbbb")
        _fill_rings(ax, [poly.exterior for poly in mission.obstacles], color="#8c564b")
    _loop(
        ax,
        np.array(mission.safe_path),
        closed=mission.kind is MissionKind.WALL,
        color="tab:blue",
        lw=1.2,
        label="safe path P",
    )
    _loop(ax, np.array(mission.access_route), closed=False, color="tab:green", lw=1.0, label="access route")
    ax.scatter(
        [takeoff_xy[0]], [takeoff_xy[1]], marker="^", color="tab:green", s=60, label="take-off", zorder=6
    )
    _poses(ax, mission)
    st = mission.stats
    head = f"{mission.id} at {mission.altitude_m:.1f} m: {st.photo_count}"
    if mission.kind is MissionKind.WALL:
        cov = f"{100 * st.coverage[-1]:.1f}%" if st.coverage else "n/a"
        ax.set_title(f"{head} photos, >=K coverage {cov}", y=TITLE_Y)
    else:
        ax.set_title(f"{head} nadir photos; roof polygons: {len(roofs)}", y=TITLE_Y)
    _frame_on(
        ax,
        np.array(mission.safe_path),
        np.array(mission.access_route),
        np.array([[takeoff_xy[0], takeoff_xy[1]]]),
        np.array([[item.x_m, item.y_m] for item in mission.items]),
    )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper right", fontsize=7)
    return _save(fig, path)


def plot_overview(path: Path, survey: Survey, footprint: BaseGeometry) -> Path:
    """Every mission's safe path coloured by altitude, the footprint, take-off and geofence."""
    fig, ax = _figure()
    _fill(ax, footprint, color="#bbbbbb")
    fence = np.array(survey.geofence + survey.geofence[:1])
    ax.plot(fence[:, 0], fence[:, 1], color="tab:red", ls=":", lw=1.0, label="geofence")
    alts = [m.altitude_m for m in survey.missions] or [0.0]
    cmap = plt.get_cmap("plasma")
    lo, hi = min(alts), max(alts)
    for m in survey.missions:
        colour = cmap(0.0 if math.isclose(hi, lo) else (m.altitude_m - lo) / (hi - lo) * 0.9)
        _loop(ax, np.array(m.safe_path), closed=m.kind is MissionKind.WALL, color=colour, lw=0.9)
        _fill_rings(ax, [poly.exterior for poly in m.obstacles], color="#8c564b", alpha=0.3)
    ax.scatter(
        [survey.takeoff.x_m], [survey.takeoff.y_m], marker="^", color="tab:green", s=70, label="take-off"
    )
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=Normalize(lo, hi))
    fig.colorbar(sm, cax=fig.add_axes(COLORBAR_RECT), label="mission altitude (m)")
    ax.set_title(f"{survey.name}: {len(survey.missions)} missions, {len(survey.photo_ids)} photos", y=TITLE_Y)
    _frame_on(ax, fence)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    return _save(fig, path)


def plot_viewgraph(path: Path, graph: Any, outline: BaseGeometry) -> Path:
    """The predicted view graph (``planning.viewgraph.ViewGraph``) in plan and in elevation: photos
    coloured by component, matchable pairs in grey, bridges in red, articulation photos ringed."""
    fig = plt.figure(figsize=(11.0, 5.5))
    top = fig.add_axes((0.06, 0.1, 0.42, 0.8))
    side = fig.add_axes((0.56, 0.1, 0.42, 0.8))
    pos = graph.positions
    _fill(top, outline, color="#cccccc")
    comp = np.zeros(len(pos), int)
    for c, members in enumerate(graph.components):
        comp[list(members)] = c
    bridges = {tuple(b) for b in graph.bridges}
    pairs = np.array([(a, b) for a, b, _ in graph.edges], dtype=int).reshape(-1, 2)
    red = np.array([(int(a), int(b)) in bridges for a, b in pairs], dtype=bool)
    for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
        # one collection per kind: thousands of pairs drawn one plot call each took seconds
        segs = np.stack([pos[pairs[:, 0]][:, [i, j]], pos[pairs[:, 1]][:, [i, j]]], axis=1)
        ax.add_collection(LineCollection(segs[~red], colors="0.7", linewidths=0.3, zorder=1))
        ax.add_collection(LineCollection(segs[red], colors="red", linewidths=1.5, zorder=1))
        if len(pos):
            ax.scatter(pos[:, i], pos[:, j], c=comp, cmap="tab10", vmin=0, vmax=9, s=10, zorder=2)
        art = list(graph.articulation)
        if art:
            ax.scatter(pos[art, i], pos[art, j], s=60, facecolors="none", edgecolors="red", zorder=3)
    top.set_aspect("equal")
    top.set_xlabel("east (m)")
    top.set_ylabel("north (m)")
    side.set_xlabel("east (m)")
    side.set_ylabel("up (m)")
    fig.suptitle(
        f"predicted view graph: {len(pos)} photos, {len(graph.edges)} pairs, "
        f"{len(graph.components)} component(s), {len(graph.bridges)} bridge(s), "
        f"{len(graph.articulation)} articulation photo(s)"
    )
    return _save(fig, path)
