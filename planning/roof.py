"""The roof mission: a nadir lawnmower over the roof polygon (union of the level footprints).

Lines run along the polygon's principal axis (the long side of its minimum rotated rectangle),
alternate direction, and are spaced by the across-track image footprint times (1 - side
overlap); photos along a line are spaced by the along-track footprint times (1 - front
overlap), both at the chosen height above the roof. The camera looks straight down (gimbal
pitch -90) and the vehicle heads along its motion.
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
    n_lines = max(1, math.ceil((ymax - ymin) / line_spacing))
    first = ymin + ((ymax - ymin) - (n_lines - 1) * line_spacing) / 2.0
    positions: list[FloatArray] = []
    headings: list[FloatArray] = []
    line_idx: list[np.ndarray] = []
    for i in range(n_lines):
        y = first + i * line_spacing
        strip = local.intersection(
            shapely.box(xmin - 1, y - line_spacing / 2, xmax + 1, y + line_spacing / 2)
        )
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
