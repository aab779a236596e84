"""What the plan leaves short of K views, and why: the report's account of the unseen wall.

For every piece of wall short of K views, the candidates of the layers that answer for it tell
the reason, tested in this order:

* *above the altitude limit*: the layer was clamped below the rows it answers for;
* *no free space in front*: no candidate position (each at least ``min_clearance_m`` from
  everything) faces the patch within range and incidence;
* *occluded*: positions face it, but a neighbour, a tree or the building itself hides it from
  every one of them;
* *too few views*: it is visible, but from fewer than K poses (or the solver's budget ran out);
* *no layer answers for it*: no wall layer was planned at its height (the report's notes say why).

The wall is sampled once on one lattice (``SAMPLE_M``), so wall that several layers answer for
(a terrain layer and its climb layers, rows that overlap) counts once. Given the independent
3-D check (``planning.evaluate``), its view counts over every photo of every layer decide what
is short, and its areas are the figures: the account then adds up to the check's table. Without
it, each layer's own chosen photos count, under its own visibility model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from scipy.spatial import cKDTree

from planning.geometry import FloatArray
from planning.visibility import geometric_visibility

if TYPE_CHECKING:
    from planning.evaluate import Evaluation
    from planning.layer_context import WallPlan

__all__ = ["REASONS", "Shortfall", "shortfall"]

REASONS = (
    "above the altitude limit",
    "no free space in front",
    "occluded",
    "too few views",
    "no layer answers for it",
)


@dataclass(frozen=True)
class Shortfall:
    """Wall area short of K views, by reason, and the wall area it is a share of."""

    area_m2: dict[str, float]
    total_m2: float
    of_what: str = "Wall area the layers answer for"

    def lines(self, k: int) -> list[str]:
        """Report lines: each reason with its area and share of the wall."""
        if self.total_m2 <= 0:
            return []
        short = sum(self.area_m2.values())
        out = [
            f"{self.of_what}: {self.total_m2:.0f} m2; short of {k} views: {short:.0f} m2 "
            f"({100.0 * short / self.total_m2:.1f} %)."
        ]
        out += [
            f"- {reason}: {area:.0f} m2 ({100.0 * area / self.total_m2:.1f} %)"
            for reason, area in self.area_m2.items()
            if area > 0
        ]
        return out


SAMPLE_M = 0.5  # wall samples at most this apart along a patch, and on a lattice of heights this apart
KEY_M = 0.1  # a sample's position is keyed to this: the same patch cut by two layers gives the same keys
MATCH_M = 1.5  # a 3-D check patch takes the reason of layer samples this near
_NEIGHBOURS = 12
_SECTORS = 8  # a sample also keys on its wall's facing, so the two faces of a thin wall stay apart
_PRIORITY = {
    "too few views": 0,
    "occluded": 1,
    "no free space in front": 2,
    "above the altitude limit": 3,
    "no layer answers for it": 4,
}


def _reasons(
    wp: WallPlan, counts: np.ndarray, k: int, max_range_m: float, max_incidence_deg: float
) -> list[str]:
    """Per patch of one layer: why its chosen photos see it fewer than K times ("" when they do not)."""
    short = counts < k
    out = [""] * len(counts)
    if not short.any():
        return out
    if "clamped" in wp.layer.note:
        return ["above the altitude limit" if s else "" for s in short]
    seeable = wp.visibility.sum(axis=0)
    geo = geometric_visibility(
        wp.cands.positions,
        wp.patches,
        shapely.Polygon(),
        max_range_m=max_range_m,
        max_incidence_deg=max_incidence_deg,
    )
    facing = np.asarray(geo.any(axis=0), bool)
    for i in np.flatnonzero(short):
        out[i] = (
            "no free space in front"
            if not facing[i]
            else ("occluded" if seeable[i] == 0 else "too few views")
        )
    return out


@dataclass(frozen=True)
class _Samples:
    """The wall the layers answer for, sampled once: where, facing which way, how much, and for
    the samples short of K views by the layers' own count, why."""

    xyz: FloatArray  # (N, 3)
    normals: FloatArray  # (N, 2)
    area_m2: FloatArray  # (N,)
    views: np.ndarray  # (N,) chosen views of every layer answering for the sample
    reason: list[str]  # "" where the layers' photos see it K times


def _layer_samples(wp: WallPlan) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """One layer's wall samples: positions (heights on the shared lattice), normals, areas, patch."""
    layer, patches = wp.layer, wp.patches
    lo, hi = layer.resp_lo_m, max(layer.resp_hi_m, layer.resp_lo_m)
    rows = np.arange(math.ceil(lo / SAMPLE_M - 0.5), math.ceil(hi / SAMPLE_M - 0.5))
    if not len(rows):  # rows thinner than the lattice: the nearest lattice height stands for them
        rows = np.array([math.floor(0.5 * (lo + hi) / SAMPLE_M)])
    zs = (rows + 0.5) * SAMPLE_M
    row_m = (hi - lo) / len(rows)
    xyz, nrm, area, owner = [], [], [], []
    for i, (c, n, w) in enumerate(zip(patches.centres, patches.normals, patches.widths, strict=True)):
        n_a = max(1, math.ceil(float(w) / SAMPLE_M - 1e-9))
        along = (np.arange(n_a) + 0.5) / n_a - 0.5
        xy = c[None, :] + along[:, None] * float(w) * np.array([-n[1], n[0]])[None, :]
        grid = np.column_stack([np.repeat(xy, len(zs), axis=0), np.tile(zs, n_a)])
        xyz.append(grid)
        nrm.append(np.tile(n, (len(grid), 1)))
        area.append(np.full(len(grid), float(w) / n_a * row_m))
        owner.append(np.full(len(grid), i))
    if not xyz:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64)
    return np.vstack(xyz), np.vstack(nrm), np.concatenate(area), np.concatenate(owner)


def _keys(xyz: FloatArray, normals: FloatArray) -> list[tuple[int, int, int, int]]:
    """A sample's identity: its position to ``KEY_M`` and the way its wall faces (two faces of a
    thin wall stay apart)."""
    sector = np.floor((np.arctan2(normals[:, 1], normals[:, 0]) + math.pi) / (2 * math.pi) * _SECTORS + 0.5)
    cells = np.column_stack([np.round(xyz / KEY_M), sector % _SECTORS]).astype(np.int64)
    return [tuple(int(v) for v in row) for row in cells]  # type: ignore[misc]


def _wall_samples(
    walls: Mapping[str, WallPlan], k: int, max_range_m: float, max_incidence_deg: float
) -> _Samples:
    """Every layer's samples, merged where two layers answer for the same wall."""
    index: dict[tuple[int, int, int, int], int] = {}
    xyz: list[FloatArray] = []
    nrm: list[FloatArray] = []
    area: list[float] = []
    views: list[int] = []
    reason: list[str] = []
    done: set[int] = set()
    for wp in walls.values():
        if id(wp.patches) in done:  # tours of one layer share its patches
            continue
        done.add(id(wp.patches))
        tours = [w for w in walls.values() if w.patches is wp.patches]
        chosen = [it.candidate for w in tours for it in w.legs.items if it.photo]
        counts = (
            wp.visibility[np.asarray(chosen, dtype=np.int64)].sum(axis=0)
            if chosen
            else np.zeros(len(wp.patches), int)
        )
        why = _reasons(wp, counts, k, max_range_m, max_incidence_deg)
        pos, normals, areas, owner = _layer_samples(wp)
        for key, p, n, a, i in zip(_keys(pos, normals), pos, normals, areas, owner, strict=True):
            j = index.setdefault(key, len(area))
            if j == len(area):
                xyz.append(p)
                nrm.append(n)
                area.append(float(a))
                views.append(0)
                reason.append("")
            views[j] += int(counts[i])
            if why[i] and (not reason[j] or _PRIORITY[why[i]] < _PRIORITY[reason[j]]):
                reason[j] = why[i]
    return _Samples(
        np.array(xyz).reshape(-1, 3),
        np.array(nrm).reshape(-1, 2),
        np.array(area),
        np.array(views, np.int64),
        reason,
    )


def _check_reasons(samples: _Samples, check: Evaluation, short: np.ndarray) -> list[str]:
    """For each wall patch of the 3-D check short of K views: the reason of the nearest layer
    sample on a wall facing the same way (within ``MATCH_M``), else no layer answers for it."""
    assert check.centres is not None and check.normals is not None
    out = ["no layer answers for it"] * int(short.sum())
    if not len(samples.area_m2):
        return out
    tree = cKDTree(samples.xyz)
    centres, normals = check.centres[short], check.normals[short]
    dist, idx = tree.query(centres, k=min(_NEIGHBOURS, len(samples.area_m2)), distance_upper_bound=MATCH_M)
    dist, idx = np.atleast_2d(dist.T).T, np.atleast_2d(idx.T).T
    for row in range(len(centres)):
        horizontal = normals[row, :2] / max(float(np.hypot(*normals[row, :2])), 1e-9)
        found = [
            int(j)
            for d, j in zip(dist[row], idx[row], strict=True)
            if np.isfinite(d) and float(samples.normals[int(j)] @ horizontal) > 0.5
        ]
        if found:
            whys = [samples.reason[j] for j in found if samples.reason[j]]
            out[row] = min(whys, key=_PRIORITY.__getitem__) if whys else "too few views"
    return out


def shortfall(
    walls: Mapping[str, WallPlan],
    k: int,
    max_range_m: float,
    max_incidence_deg: float,
    check: Evaluation | None = None,
) -> Shortfall:
    """Classify the wall short of K views: by the 3-D ``check`` when given, else by the layers'
    own chosen photos (module docstring)."""
    samples = _wall_samples(walls, k, max_range_m, max_incidence_deg)
    out = dict.fromkeys(REASONS, 0.0)
    if check is not None and check.centres is not None and len(check.areas):
        short = check.views < k
        for why, a in zip(_check_reasons(samples, check, short), check.areas[short], strict=True):
            out[why] += float(a)
        return Shortfall(out, float(check.areas.sum()), "Observable wall (the 3-D check's)")
    for n, a, why in zip(samples.views, samples.area_m2, samples.reason, strict=True):
        if n < k:
            out[why or "too few views"] += float(a)
    return Shortfall(out, float(samples.area_m2.sum()))
