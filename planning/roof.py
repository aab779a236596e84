"""The roof mission: a nadir lawnmower over the roof polygon (union of the level footprints).

Lines run along the polygon's principal axis (the long side of its minimum rotated rectangle),
alternate direction, and are spaced by the across-track image footprint times (1 - side
overlap), as many as reach half a spacing past the roof's edges (``line_count``); photos along a
line are spaced by the along-track footprint times (1 - front overlap), both at the chosen height
above the roof. The camera looks straight down (gimbal pitch -90) and the vehicle heads along its
motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry.base import BaseGeometry

from missions.model import Camera, PlanSettings
from planning.geometry import FloatArray

__all__ = ["RoofLines", "lawnmower"]


@dataclass(frozen=True)
class RoofLines:
    """Photo positions in flying order and the heading (math radians) of each."""

    positions: FloatArray
    headings: FloatArray
    line_index: np.ndarray
    line_spacing_m: float
    photo_spacing_m: float


def _principal_angle(poly: BaseGeometry) -> float:
    rect = np.asarray(poly.minimum_rotated_rectangle.exterior.coords, float)
    edges = np.diff(rect[:3], axis=0)
    longest = edges[int(np.argmax(np.hypot(edges[:, 0], edges[:, 1])))]
    return math.atan2(longest[1], longest[0])


def line_count(extent_m: float, across_m: float, line_spacing_m: float) -> int:
    """How many lines, centred on the roof, so that their frames (``across_m`` wide) reach half a
    line spacing past both of its edges: the roof's edge, where it meets the wall, stays that far
    (a fifth of the frame at 60 % side overlap) inside the outermost frames.

    The rule before, ``extent / spacing`` lines, reached 0.75-1.25 spacings past each edge at 60 %:
    a roof narrower than one frame got two lines where one frames all of it (the 20 x 12 m box
    from 15 m up: 22.5 m frames 9 m apart, 14 photos where one line's 7 see every point 3-4 times)."""
    return max(1, math.ceil((extent_m + line_spacing_m - across_m) / line_spacing_m - 1e-9) + 1)


def lawnmower(roof: BaseGeometry, camera: Camera, plan: PlanSettings, height_above_m: float) -> RoofLines:
    """Lawnmower photo positions covering ``roof`` from ``height_above_m`` above it."""
    across, along = camera.footprint_m(height_above_m)
    line_spacing = across * (1.0 - plan.roof_side_overlap)
    photo_spacing = along * (1.0 - plan.roof_front_overlap)
    theta = _principal_angle(roof)
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    centre = np.asarray(roof.centroid.coords[0])
    local = shapely.affinity.rotate(roof, -theta, origin=tuple(centre), use_radians=True)
    xmin, ymin, xmax, ymax = local.bounds
    n_lines = line_count(ymax - ymin, across, line_spacing)
    first = ymin + ((ymax - ymin) - (n_lines - 1) * line_spacing) / 2.0
    positions: list[FloatArray] = []
    headings: list[FloatArray] = []
    line_idx: list[np.ndarray] = []
    for i in range(n_lines):
        y = first + i * line_spacing
        # a line flies the roof within half a spacing of it; the outermost, all of it out to the edge
        y_lo = ymin - 1 if i == 0 else y - line_spacing / 2
        y_hi = ymax + 1 if i == n_lines - 1 else y + line_spacing / 2
        strip = local.intersection(shapely.box(xmin - 1, y_lo, xmax + 1, y_hi))
        if strip.is_empty:
            continue
        x0, _, x1, _ = strip.bounds
        n_ph = max(2, math.ceil((x1 - x0) / photo_spacing) + 1)
        xs = np.linspace(x0, x1, n_ph)
        forward = len(positions) % 2 == 0
        if not forward:
            xs = xs[::-1]
        pts = np.column_stack([xs, np.full(n_ph, y)])
        # back to the world: p_world = R (p_local - centre) + centre
        world = (pts - centre) @ rot.T + centre
        positions.append(world)
        headings.append(np.full(n_ph, theta if forward else theta + math.pi))
        line_idx.append(np.full(n_ph, len(line_idx)))
    return RoofLines(
        np.vstack(positions), np.concatenate(headings), np.concatenate(line_idx), line_spacing, photo_spacing
    )
