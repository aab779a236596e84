"""Which wall patch each candidate pose sees (Sharma et al. 2019, sec. 4.4, made strict).

Candidates sit every ``path_sampling_m`` along the safe path, with headings within +-delta of the
direction to the nearest wall (the path normal facing the building). A patch is seen when it
faces the camera, lies inside the horizontal field of view, within the maximum range and the
maximum incidence from its normal, and the sight line is not blocked by the building or an
obstacle. The paper's lenient model (facing and field of view only) is kept as ``paper``.
Occlusion, range and incidence do not depend on heading, so they are computed once per
position and the heading only adds a cheap field-of-view test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

from planning.geometry import (
    FloatArray,
    closed_arclength,
    edges_of,
    interpolate_closed,
    segments_intersect_any,
)
from planning.patches import Patches

__all__ = ["HEADING_STEP_DEG", "Candidates", "HeightOccluder", "candidates", "pose_fans", "visibility_matrix"]

HEADING_STEP_DEG = 10.0  # heading samples within +-max_view_angle
PATCH_LIFT_M = 0.1  # sight lines end this far in front of the wall (more than the occluders are simplified)
OCCLUDER_SIMPLIFY_M = 0.05  # occluder outlines are simplified this much before the sight-line tests
HEIGHT_END_SKIP_M = 0.3  # a 2.5-D sight line is not tested over its last stretch before the wall
VERTICAL_MARGIN_RAD = math.radians(0.5)  # rows must sit this far inside the vertical field of view


@dataclass(frozen=True)
class Candidates:
    """Candidate poses: position index, arc position, position and heading (math radians)."""

    positions: FloatArray  # (M, 2) distinct positions
    s_m: FloatArray  # (M,) arc positions on the safe path
    pos_index: npt.NDArray[np.int64]  # (C,) position of each candidate pose
    headings: FloatArray  # (C,) math angle, 0 = east, counter-clockwise

    def __len__(self) -> int:
        return len(self.headings)


def candidates(
    path: FloatArray,
    targets: Sequence[FloatArray],
    step_m: float,
    max_view_angle_deg: float,
    patches: Patches | None = None,
    max_range_m: float | None = None,
) -> Candidates:
    """Candidate poses every ``step_m`` on the closed ``path`` facing the nearest target wall.

    Where another wall faces the position from a clearly different direction (inside a recess,
    at an inner corner), a second fan of headings looks at its nearest patch, so the bottom of a
    recess is not left to views from its sides.
    """
    total = float(closed_arclength(path)[-1])
    n = max(int(math.floor(total / step_m)), 1)
    s: FloatArray = np.arange(n, dtype=np.float64) * (total / n)
    pos = interpolate_closed(path, s)
    return pose_fans(pos, s, targets, max_view_angle_deg, patches, max_range_m)


def pose_fans(
    pos: FloatArray,
    s: FloatArray,
    targets: Sequence[FloatArray],
    max_view_angle_deg: float,
    patches: Patches | None = None,
    max_range_m: float | None = None,
    aims: FloatArray | None = None,
) -> Candidates:
    """Candidate poses at positions ``pos`` (arc positions ``s``): a fan of headings about the
    direction to the nearest target wall, and a second fan where another wall faces the position
    from a clearly different direction, or towards the position's ``aims`` point where given (an
    oblique view past an obstacle, aimed at the patch it was found for; NaN rows: none)."""
    n = len(pos)
    walls = shapely.union_all([shapely.LinearRing(r) for r in targets])
    near = shapely.get_coordinates(shapely.shortest_line(shapely.points(pos), walls))[1::2]
    base = np.arctan2(near[:, 1] - pos[:, 1], near[:, 0] - pos[:, 0])
    k = int(math.floor(max_view_angle_deg / HEADING_STEP_DEG + 1e-9))
    offsets = np.radians(np.arange(-k, k + 1) * HEADING_STEP_DEG)
    second = np.full(n, np.nan)
    if patches is not None and len(patches):
        vec = patches.centres[None, :, :] - pos[:, None, :]
        dist = np.hypot(vec[..., 0], vec[..., 1])
        facing = (
            -(vec[..., 0] * patches.normals[None, :, 0] + vec[..., 1] * patches.normals[None, :, 1])
            > 0.5 * dist
        )
        bearing = np.arctan2(vec[..., 1], vec[..., 0])
        apart = np.abs(np.angle(np.exp(1j * (bearing - base[:, None])))) > 2.0 * math.radians(
            max(max_view_angle_deg, HEADING_STEP_DEG)
        )
        ok = facing & apart & (dist <= (max_range_m if max_range_m is not None else np.inf))
        masked = np.where(ok, dist, np.inf)
        j = np.argmin(masked, axis=1)
        has = np.isfinite(masked[np.arange(n), j])
        second[has] = bearing[np.arange(n), j][has]
    if aims is not None:
        aimed = np.isfinite(aims).all(axis=1)
        second[aimed] = np.arctan2(aims[aimed, 1] - pos[aimed, 1], aims[aimed, 0] - pos[aimed, 0])
    fans = [base[:, None] + offsets[None, :], second[:, None] + offsets[None, :]]
    headings = np.concatenate(fans, axis=1)  # (n, 2H), NaN where there is no second wall
    keep = np.isfinite(headings)
    pos_index = np.repeat(np.arange(n), keep.sum(axis=1))
    return Candidates(pos, s, pos_index, headings[keep])


@dataclass(frozen=True)
class HeightOccluder:
    """A 2.5-D occluder: surface heights on cell centres (NaN / -inf: nothing), the camera's
    altitude and, per patch, the lowest and highest row a sight line must reach unblocked."""

    x0: float
    y0: float
    res: float
    z: FloatArray  # (ny, nx)
    camera_z_m: float
    rows_m: FloatArray  # (P, 2): lowest and highest row of each patch

    def blocked(self, start: FloatArray, ends: FloatArray, rows: FloatArray) -> npt.NDArray[np.bool_]:
        """Per end point: the surface rises above the sight line to its lowest or its highest row.

        The line is sampled every half cell, the last ``HEIGHT_END_SKIP_M`` before the wall left
        out (the wall's own smeared cells are not in the surface, but their neighbours may be).
        """
        vec = ends - start
        length = np.hypot(vec[:, 0], vec[:, 1])
        n = max(int(np.ceil(float(length.max(initial=0.0)) / (0.5 * self.res))), 2)
        t = np.linspace(0.0, 1.0, n)[None, :]
        usable = t * length[:, None] < length[:, None] - HEIGHT_END_SKIP_M
        xs = start[0] + vec[:, 0:1] * t
        ys = start[1] + vec[:, 1:2] * t
        cols = np.clip(np.round((xs - self.x0) / self.res).astype(int), 0, self.z.shape[1] - 1)
        rws = np.clip(np.round((ys - self.y0) / self.res).astype(int), 0, self.z.shape[0] - 1)
        surface = self.z[rws, cols]
        out = np.zeros(len(ends), bool)
        for r in (0, 1):
            line = self.camera_z_m + (rows[:, r : r + 1] - self.camera_z_m) * t
            out |= (usable & (surface > line)).any(axis=1)
        return out


def geometric_visibility(
    positions: FloatArray,
    patches: Patches,
    occluders: BaseGeometry,
    *,
    max_range_m: float | None,
    max_incidence_deg: float | None,
    dz_m: float | FloatArray = 0.0,
    heights: HeightOccluder | None = None,
) -> npt.NDArray[np.bool_]:
    """(M, P) heading-independent visibility: facing, range, incidence and line of sight.

    Range and incidence are checked in 3-D for the wall row ``dz_m`` above or below the flight
    altitude (the layer's farthest row), so every row the layer answers for passes them. Line
    of sight is tested in plan view against ``occluders`` (the walls, declared obstacles: full
    height), and in 3-D against ``heights`` (a reconnaissance mesh's surface: a hedge, a car or
    a low crown edge below the sight line does not hide the wall).
    """
    vec = patches.centres[None, :, :] - positions[:, None, :]  # camera -> patch
    dist = np.hypot(vec[..., 0], vec[..., 1])
    cos_inc = -(
        vec[..., 0] * patches.normals[None, :, 0] + vec[..., 1] * patches.normals[None, :, 1]
    ) / np.maximum(dist, 1e-9)
    ok = cos_inc > 1e-6
    dist3 = np.hypot(dist, dz_m)
    if max_range_m is not None:
        ok &= dist3 <= max_range_m
    if max_incidence_deg is not None:
        ok &= cos_inc * dist / np.maximum(dist3, 1e-9) >= math.cos(math.radians(max_incidence_deg))
    if heights is not None:
        for m in range(len(positions)):
            pj = np.flatnonzero(ok[m])
            if len(pj):
                ok[m, pj[heights.blocked(positions[m], patches.centres[pj], heights.rows_m[pj])]] = False
    ea, eb = edges_of(occluders.simplify(OCCLUDER_SIMPLIFY_M) if not occluders.is_empty else occluders)
    if len(ea) == 0:
        return ok
    mid = 0.5 * (ea + eb)
    half = 0.5 * np.hypot(*(eb - ea).T)
    reach = float(dist[ok].max()) if ok.any() else 0.0
    for m in range(len(positions)):
        pj = np.flatnonzero(ok[m])
        if len(pj) == 0:
            continue
        # only edges that can lie between this position and a patch it might see
        near = np.hypot(*(mid - positions[m]).T) <= reach + half + 1e-6
        end = patches.centres[pj] + PATCH_LIFT_M * patches.normals[pj]
        start = np.broadcast_to(positions[m], end.shape)
        blocked = segments_intersect_any(start, end, ea[near], eb[near])
        ok[m, pj[blocked]] = False
    return ok


def visibility_matrix(
    cands: Candidates,
    patches: Patches,
    occluders: BaseGeometry,
    *,
    hfov_deg: float,
    model: str,
    max_range_m: float,
    max_incidence_deg: float,
    vfov_deg: float | None = None,
    pitch_deg: float = 0.0,
    dz_down_m: float | FloatArray = 0.0,
    dz_up_m: float | FloatArray = 0.0,
    heights: HeightOccluder | None = None,
) -> npt.NDArray[np.bool_]:
    """(C, P) boolean: candidate pose c sees patch p under the chosen visibility model.

    The strict model also asks that the layer's whole row range (``dz_down_m`` below to
    ``dz_up_m`` above the flight altitude, per patch where the ground varies) fits the vertical field of view, tilted by the
    gimbal pitch, at the patch's depth along the optical axis (which shrinks off-axis).
    """
    strict = model == "strict"
    geo = geometric_visibility(
        cands.positions,
        patches,
        occluders,
        max_range_m=max_range_m if strict else None,
        max_incidence_deg=max_incidence_deg if strict else None,
        dz_m=np.maximum(dz_down_m, dz_up_m) if strict else 0.0,
        heights=heights,
    )
    pos = cands.positions[cands.pos_index]
    vec = patches.centres[None, :, :] - pos[:, None, :]
    bearing = np.arctan2(vec[..., 1], vec[..., 0])
    off = np.abs(np.angle(np.exp(1j * (bearing - cands.headings[:, None]))))
    seen = geo[cands.pos_index] & (off <= math.radians(hfov_deg) / 2.0)
    if strict and vfov_deg is not None:
        depth = np.hypot(vec[..., 0], vec[..., 1]) * np.cos(off)
        half = math.radians(vfov_deg) / 2.0 - VERTICAL_MARGIN_RAD
        pitch = math.radians(pitch_deg)
        up = np.arctan2(dz_up_m, np.maximum(depth, 1e-9))
        down = np.arctan2(dz_down_m, np.maximum(depth, 1e-9))
        seen &= (up <= pitch + half) & (down <= half - pitch)
    out: npt.NDArray[np.bool_] = seen
    return out
