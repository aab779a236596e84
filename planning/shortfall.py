"""What the plan leaves short of K views, and why: the report's account of the unseen wall.

For every wall patch that the chosen photos see fewer than K times, the layer's own candidates
tell the reason, tested in this order:

* *above the altitude limit*: the layer was clamped below the rows it answers for;
* *no free space in front*: no candidate position (each at least ``min_clearance_m`` from
  everything) faces the patch within range and incidence;
* *occluded*: positions face it, but a neighbour, a tree or the building itself hides it from
  every one of them;
* *too few views*: it is visible, but from fewer than K poses (or the solver's budget ran out).

Areas are in square metres of wall (patch width x the rows the layer answers for).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from planning.visibility import geometric_visibility

if TYPE_CHECKING:
    from planning.pipeline import WallPlan

__all__ = ["REASONS", "Shortfall", "shortfall"]

REASONS = ("above the altitude limit", "no free space in front", "occluded", "too few views")


@dataclass(frozen=True)
class Shortfall:
    """Wall area short of K views, by reason, and the wall area the layers answer for."""

    area_m2: dict[str, float]
    total_m2: float

    def lines(self, k: int) -> list[str]:
        """Report lines: each reason with its area and share of the wall."""
        if self.total_m2 <= 0:
            return []
        short = sum(self.area_m2.values())
        out = [
            f"Wall area the layers answer for: {self.total_m2:.0f} m2; short of {k} views: {short:.0f} m2 "
            f"({100.0 * short / self.total_m2:.1f} %)."
        ]
        out += [
            f"- {reason}: {area:.0f} m2 ({100.0 * area / self.total_m2:.1f} %)"
            for reason, area in self.area_m2.items()
            if area > 0
        ]
        return out


def shortfall(
    walls: Mapping[str, WallPlan], k: int, max_range_m: float, max_incidence_deg: float
) -> Shortfall:
    """Classify the patches of every wall plan (``PlanDetails.walls``) short of K chosen views."""
    area = dict.fromkeys(REASONS, 0.0)
    total = 0.0
    done: set[int] = set()
    for wp in walls.values():
        if id(wp.patches) in done:  # tours of one layer share its patches
            continue
        done.add(id(wp.patches))
        layer, patches, vis = wp.layer, wp.patches, wp.visibility
        rows = max(layer.resp_hi_m - layer.resp_lo_m, 0.0)
        patch_area = patches.widths * rows
        total += float(patch_area.sum())
        tours = [w for w in walls.values() if w.patches is wp.patches]
        chosen = [it.candidate for w in tours for it in w.legs.items if it.photo]
        counts = vis[np.asarray(chosen, dtype=np.int64)].sum(axis=0) if chosen else np.zeros(len(patches))
        short = counts < k
        if not short.any():
            continue
        if "clamped" in layer.note:
            area["above the altitude limit"] += float(patch_area[short].sum())
            continue
        seeable = vis.sum(axis=0)
        geo = geometric_visibility(
            wp.cands.positions,
            patches,
            shapely.Polygon(),
            max_range_m=max_range_m,
            max_incidence_deg=max_incidence_deg,
        )
        facing = geo.any(axis=0)
        for mask, reason in (
            (short & ~facing, "no free space in front"),
            (short & facing & (seeable == 0), "occluded"),
            (short & facing & (seeable > 0), "too few views"),
        ):
            area[reason] += float(patch_area[mask].sum())
    return Shortfall(area, total)
