"""Mission altitudes from the camera's vertical footprint and overlap (Sharma et al. 2019, sec. 4.1).

Each *height band* of the building (a range of heights over which its horizontal slice does not
change: set-back floors, building parts of different heights) gets its own layers, spaced by
the vertical footprint 2 d tan(vfov/2) times (1 - overlap), from just above the ground (or the
roof it stands on) to the band's top. A layer that must fly above its band (a thin band on a
roof) or that the altitude limit clamps gets a gimbal pitch that brings the band into view.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import shapely

from planning.boundary import building_at, footprint_all
from planning.geometry import FloatArray
from planning.scene import Scene
from planning.sitemodel import TERRAIN_STEP_M

__all__ = [
    "MIN_ALTITUDE_M",
    "Layer",
    "band_layers",
    "dedupe",
    "goes_on_above",
    "height_bands",
    "layer_floor_m",
    "plan_layers",
    "reconstruction_overlap",
    "climb_layer",
    "over_roof_layer",
    "terrain_layers",
]

MIN_ALTITUDE_M = 2.0  # lowest flight altitude above flat ground
TERRAIN_QUANTILE = 0.25  # on a slope the lowest layer clears the ground over all but this share of its line
TERRAIN_LOW_QUANTILE, TERRAIN_HIGH_QUANTILE = 0.1, 0.9
GROUND_PROBE_OUT_M = 0.5  # a wall's ground is read this far outside it
TERRAIN_MILD_M = 1.5  # ground varying less than this along the line: the lowest layer clears nearly all of it
LAYER_FLOOR_MARGIN_M = 0.2
ALTITUDE_DEDUP_M = 0.3  # layers closer than this (after clamping) are merged
BAND_MERGE_ROWS = 0.5  # level heights closer than this share of a patch row are one height
MAX_UP_PITCH_DEG = 30.0
MAX_DOWN_PITCH_DEG = -60.0
PITCH_DEADBAND_M = 0.5  # no gimbal pitch when the rows to cover are centred within this
RECONSTRUCTION_VERTICAL_OVERLAP = 0.5  # band layers of a plan for reconstruction. Each layer is a full chain at
# 70 % frontal overlap, so layers need less overlap between them than a facade grid's 60 %: at 0.5 Kamppi's 12 m
# walls take two rings, not three (137 -> 104 photos, one model; docs/planning.md)
RECONSTRUCTION_FALLBACK_OVERLAP = 0.6  # where the predicted view graph at 0.5 splits (Pix4D's facade side overlap;
# the box at 0.7: three wall rings 1.3 m apart, more photos than the uniform survey)
EDGE_DEPTH_FACTOR = 0.8  # the top and bottom rows must fit the frame at this fraction of the wall distance


@dataclass(frozen=True)
class Layer:
    """One wall-mission altitude and the height at which its target wall is sliced."""

    altitude_m: float
    slice_z_m: float  # height at which the building is sliced for the walls to photograph
    band_lo_m: float
    band_hi_m: float
    gimbal_pitch_deg: float
    resp_lo_m: float  # lowest wall row this layer must cover
    resp_hi_m: float  # highest wall row this layer must cover
    note: str = ""

    @property
    def dz_down_m(self) -> float:
        """How far below the flight altitude the layer's lowest row lies (negative: above it).

        Signed, so that a layer flying over all its rows (a climb layer looking down at an uphill
        wall) is asked to fit them in a frame pitched down, not to reach up to its own altitude.
        """
        return self.altitude_m - self.resp_lo_m

    @property
    def dz_up_m(self) -> float:
        """How far above the flight altitude the layer's highest row lies (negative: below it)."""
        return self.resp_hi_m - self.altitude_m


def vertical_clearance_m(scene: Scene) -> float:
    """How far above a roof (or below a ceiling) a flight keeps: clearance plus GPS error."""
    return scene.plan.min_clearance_m + scene.plan.gps_error_m


def layer_floor_m(scene: Scene) -> float:
    """The lowest wall-layer altitude: 2 m (and min clearance) above flat ground; on modelled
    terrain, min clearance above the ground along the offset line (on gently varying ground
    above nearly all of it, its 90th percentile; on a slope above its lower quartile, so the walls
    on the low side get their lowest rows), at the terrain ladder's rung above it. Where the
    ground rises higher the terrain blocks the loop there and the layer is flown in open
    stretches on the low side (``planning.freespace``)."""
    plan = scene.plan
    flat = max(MIN_ALTITUDE_M, plan.min_clearance_m)
    model = scene.site_model
    if not model.has_terrain:
        return scene.base_m + flat
    ring = footprint_all(scene).buffer(plan.distance_m)
    pts = shapely.get_coordinates(shapely.segmentize(shapely.boundary(ring), 1.0))
    along = model.ground_at(pts)
    low, high = np.quantile(along, [TERRAIN_LOW_QUANTILE, TERRAIN_HIGH_QUANTILE])
    ground = float(high if high - low <= TERRAIN_MILD_M else np.quantile(along, TERRAIN_QUANTILE))
    rung = math.ceil(ground / TERRAIN_STEP_M - 1e-9) * TERRAIN_STEP_M
    return max(scene.base_m + flat, rung + plan.min_clearance_m + LAYER_FLOOR_MARGIN_M)


def _same_height_m(scene: Scene) -> float:
    """How close two level heights are to be one roof height: ``BAND_MERGE_ROWS`` of a patch row."""
    return BAND_MERGE_ROWS * scene.plan.patch_size_m


def height_breaks(scene: Scene) -> list[float]:
    """The heights where the building's slice changes, with heights closer than
    ``BAND_MERGE_ROWS`` of a patch row taken as one.

    Footprint data gives neighbouring blocks of one roof heights a centimetre apart (3DBAG's
    Delft building: 14.91 and 14.92 m); taken as two, the 1 cm band between them got a level ring
    and a bridge ring of its own, 74 photos of walls no row of patches even samples. Within a
    cluster the highest height stands for it (the band below it reaches every wall top), except
    at the bottom, where the lowest does (the first band starts at the lowest foot)."""
    raw = sorted({round(v, 3) for lv in scene.levels for v in (lv.min_height_m, lv.height_m)})
    tol = _same_height_m(scene)
    out: list[float] = []
    for v in raw:
        if len(out) >= 2 and v - out[-1] < tol:
            out[-1] = v
        elif len(out) == 1 and v - out[0] < tol:
            continue
        else:
            out.append(v)
    return out if len(out) >= 2 or len(raw) < 2 else [raw[0], raw[-1]]


def height_bands(scene: Scene) -> list[tuple[float, float]]:
    """Height ranges over which the building's slice is constant (merged when identical)."""
    if not scene.levels:
        assert scene.building_mesh is not None
        lo, hi = float(max(scene.building_mesh.bounds[0][2], 0.0)), float(scene.building_mesh.bounds[1][2])
        return [(lo, hi)] if hi - lo > 0.1 else []
    breaks = height_breaks(scene)
    bands: list[tuple[float, float, shapely.Geometry]] = []
    for lo, hi in zip(breaks[:-1], breaks[1:], strict=True):
        mid = 0.5 * (lo + hi)
        parts = [lv.footprint for lv in scene.levels if lv.min_height_m <= mid <= lv.height_m]
        if not parts:
            continue
        geom = shapely.union_all(parts)
        if bands and abs(bands[-1][1] - lo) < 1e-6 and bands[-1][2].symmetric_difference(geom).area < 1e-6:
            bands[-1] = (bands[-1][0], hi, geom)
        else:
            bands.append((lo, hi, geom))
    return [(lo, hi) for lo, hi, _ in bands]


def reconstruction_overlap(scene: Scene) -> float:
    """The overlap between the layers of a plan for reconstruction of ``scene``."""
    return RECONSTRUCTION_VERTICAL_OVERLAP if scene.layer_overlap is None else scene.layer_overlap


def band_layers(
    scene: Scene,
    lo: float,
    hi: float,
    wall_distance_m: float | None = None,
    vertical_overlap: float | None = None,
) -> list[Layer]:
    """Layers for the band [lo, hi] when walls are seen from ``wall_distance_m`` (default d).

    The first and last layers sit half an *effective* footprint inside the band, computed at
    ``EDGE_DEPTH_FACTOR`` x the closest wall distance (photos off the optical axis see a
    shorter frame); the spacing is the footprint at d times (1 - overlap), tightened where the
    path comes closer to the wall (a narrow gap). Each layer is responsible for the wall rows
    from half-way to the layer below to half-way to the layer above; a gimbal pitch centres
    the frame on that range when it is off the flight altitude (never above the limit).
    """
    plan = scene.plan
    d = plan.distance_m
    r = min(d, wall_distance_m) if wall_distance_m else d
    tan_v = math.tan(math.radians(scene.camera.vfov_deg) / 2.0)
    half_eff = EDGE_DEPTH_FACTOR * r * tan_v
    overlap = plan.vertical_overlap if vertical_overlap is None else vertical_overlap
    if plan.for_reconstruction:  # each layer a full chain at 70 % frontal overlap: less between layers
        overlap = min(overlap, reconstruction_overlap(scene))
    step = max(2.0 * r * tan_v * (1.0 - overlap), 0.25)
    a_min = layer_floor_m(scene) if lo < scene.base_m + 0.5 else lo + vertical_clearance_m(scene) + 0.5
    row = min(plan.patch_size_m, hi - lo) / 2.0
    top = _walls_top_m(scene, lo, hi, row)
    first = max(lo + half_eff, a_min)
    last = top - half_eff
    if last - first < 0.5 * step:  # one layer reaches both ends
        alts = [max(a_min, 0.5 * (lo + hi))]
    else:
        n = math.ceil((last - first) / step - 1e-9) + 1
        alts = list(np.linspace(first, last, n))
    limit = scene.drone.max_altitude_m
    out = []
    for i, alt in enumerate(alts):
        resp_lo = lo + row if i == 0 else 0.5 * (alts[i - 1] + alt)
        resp_hi = top - row if i == len(alts) - 1 else 0.5 * (alts[i + 1] + alt)
        note = ""
        if alt > limit:
            note = f"layer for {lo:.1f}-{hi:.1f} m clamped from {alt:.1f} m to the {limit:.0f} m limit"
            alt = limit
        # the top layer under a bridge ring still frames the wall up to the band's top: the ring
        # sees those rows only at 45 deg, and a frame tilted down to its own rows left 7-9 m of a
        # 9 m box 78-89 % complete (docs/planning.md)
        aim_hi = hi - row if i == len(alts) - 1 else resp_hi
        centre = 0.5 * (resp_lo + aim_hi)
        pitch = _pitch_towards(alt, centre, r)
        eps = min(0.05, (hi - lo) / 4.0)
        slice_z = float(np.clip(alt, lo + eps, hi - eps))
        out.append(Layer(float(alt), slice_z, lo, hi, pitch, float(resp_lo), float(resp_hi), note))
    return dedupe(out, r)


def goes_on_above(scene: Scene, centres: FloatArray, normals: FloatArray, hi: float) -> np.ndarray:
    """Which wall patches (outward ``normals``) belong to a wall that goes on above ``hi``: a
    taller part's wall, with no roof edge at ``hi`` for a bridge ring to tie.

    The Delft building's bridge rings circled every band's whole loop, the tower's walls included,
    where only the lower blocks' roof edges needed them (four rings, 198 photos)."""
    out = np.zeros(len(centres), bool)
    if not len(centres):
        return out
    inside = shapely.points(centres - 0.25 * normals)
    tol = _same_height_m(scene)
    for level in scene.levels:
        if level.height_m > hi + tol and level.min_height_m < hi:
            out |= shapely.contains(level.footprint, inside)
    return out


def _walls_top_m(scene: Scene, lo: float, hi: float, row: float) -> float:
    """The top of the wall the band's level layers answer for: the band's top, or, in a plan for
    reconstruction whose band has a bridge ring over its roof edge, ``BRIDGE_ROWS_M`` lower.

    The bridge ring answers for those top rows (``bridge_layer``'s responsibility) with K views of
    its own; level layers placed as if they had to frame them too came out two rings 2.6 m apart on
    a 9 m wall, each seeing nearly the other's wall (docs/planning.md)."""
    plan = scene.plan
    if not (plan.for_reconstruction and plan.roof) or bridge_layer(scene, lo, hi) is None:
        return hi
    return max(hi - BRIDGE_ROWS_M, lo + 2.0 * row)


def _pitch_towards(alt: float, target_z: float, distance_m: float) -> float:
    if abs(target_z - alt) <= PITCH_DEADBAND_M:
        return 0.0
    pitch = math.degrees(math.atan2(target_z - alt, distance_m))
    return float(np.clip(pitch, MAX_DOWN_PITCH_DEG, MAX_UP_PITCH_DEG))


def dedupe(layers: list[Layer], distance_m: float) -> list[Layer]:
    """Sort layers and merge one that (after clamping) duplicates the previous: the survivor
    answers for both row ranges, with its gimbal pitch re-aimed at their middle."""
    layers = sorted(layers, key=lambda lay: (lay.altitude_m, lay.slice_z_m))
    merged: list[Layer] = []
    for layer in layers:
        prev = merged[-1] if merged else None
        if (
            prev is not None
            and abs(prev.altitude_m - layer.altitude_m) < ALTITUDE_DEDUP_M
            and abs(prev.slice_z_m - layer.slice_z_m) < ALTITUDE_DEDUP_M
        ):
            lo, hi = min(prev.resp_lo_m, layer.resp_lo_m), max(prev.resp_hi_m, layer.resp_hi_m)
            pitch = _pitch_towards(prev.altitude_m, 0.5 * (lo + hi), distance_m)
            merged[-1] = dataclasses.replace(
                prev, resp_lo_m=lo, resp_hi_m=hi, gimbal_pitch_deg=pitch, note=prev.note or layer.note
            )
            continue
        merged.append(layer)
    return merged


def plan_layers(scene: Scene) -> list[Layer]:
    """Every wall layer of the survey at the nominal distance, lowest first."""
    return dedupe(
        [layer for lo, hi in height_bands(scene) for layer in band_layers(scene, lo, hi)],
        scene.plan.distance_m,
    )


TERRAIN_LAYER_MARGIN_M = 1.5  # a terrain layer flies min clearance plus this over the lowest ground it serves
FLY_OVER_MARGIN_M = 0.5  # a layer flies over ground up to min clearance plus this below it (the terrain
# ladder's rung, the obstacle map's margin); it serves walls standing on ground up to there


def terrain_layers(
    scene: Scene, lo: float, hi: float, layers: list[Layer]
) -> list[tuple[Layer, tuple[float, float]]]:
    """Extra layers that follow the building's own ground where it rises (wall layers follow it).

    A wall standing on ground ``g`` is served by the band's first layer flying at least min
    clearance + ``FLY_OVER_MARGIN_M`` over ``g``, which answers for its rows from the ground up.
    Where no layer flies there, or the first that does is more than one layer step higher, the
    walls get a layer of their own, ``TERRAIN_LAYER_MARGIN_M`` over min clearance above the lowest
    such ground, serving the walls on the ground it flies over. Returns each such layer with the
    window of ground it serves.
    """
    model, plan = scene.site_model, scene.plan
    if not model.has_terrain or not layers or lo >= scene.base_m + 0.5:
        return []  # flat ground, or a band standing on a lower roof, not on the ground
    walls = building_at(scene, 0.5 * (lo + hi))
    if walls.is_empty:
        return []
    outline = shapely.boundary(walls.buffer(GROUND_PROBE_OUT_M))
    pts = shapely.get_coordinates(shapely.segmentize(outline, 1.0))
    ground = np.sort(model.ground_at(pts))
    ground = ground[ground < hi - 1.0]  # walls with at least a metre above their ground
    d = plan.distance_m
    step = max(
        2.0 * d * math.tan(math.radians(scene.camera.vfov_deg) / 2.0) * (1.0 - plan.vertical_overlap), 0.25
    )
    need = plan.min_clearance_m + TERRAIN_LAYER_MARGIN_M
    over = plan.min_clearance_m + FLY_OVER_MARGIN_M  # the least height over the ground a layer can fly
    alts = np.array([lay.altitude_m for lay in layers])
    out: list[tuple[Layer, tuple[float, float]]] = []
    k = 0
    while k < len(ground):
        g = float(ground[k])
        flyable = alts[alts >= g + over]
        if len(flyable) and flyable.min() <= g + over + step:
            k += 1
            continue
        alt = math.ceil((g + need) / TERRAIN_STEP_M) * TERRAIN_STEP_M
        if alt > scene.drone.max_altitude_m:
            break
        window = (g - 1e-6, alt - over)
        resp_hi = min(hi - min(plan.patch_size_m, hi - lo) / 2.0, alt + 0.5 * step)
        pitch = _pitch_towards(alt, 0.5 * (g + resp_hi), d)
        slice_z = float(np.clip(alt, lo + 0.05, hi - 0.05))
        layer = Layer(float(alt), slice_z, lo, hi, pitch, g, float(resp_hi), "terrain layer")
        out.append((layer, window))
        k = int(np.searchsorted(ground, window[1]))
    return out


CLIMB_DEPTH_FACTOR = 0.5  # a climb layer aims its gimbal at its rows from this fraction of distance_m,
# unless told where its cameras will stand


def climb_layer(scene: Scene, layer: Layer, steps: int, depth_m: float | None = None) -> Layer | None:
    """The terrain layer ``layer`` flown ``steps`` half frame steps higher, its gimbal aimed down at
    the same rows; None above the altitude limit.

    An uphill wall stands where the ground keeps rising outwards: at the altitude that clears the
    ground at the wall's foot no camera can stand in front of it, since the ground a few metres out
    is higher still. A higher layer stands over that ground, closer than ``distance_m``, and looks
    down at the wall (as a pilot flying it by hand would).
    """
    plan = scene.plan
    step = max(
        2.0
        * plan.distance_m
        * math.tan(math.radians(scene.camera.vfov_deg) / 2.0)
        * (1.0 - plan.vertical_overlap),
        0.25,
    )
    alt = math.ceil((layer.altitude_m + 0.5 * steps * step) / TERRAIN_STEP_M) * TERRAIN_STEP_M
    if alt > scene.drone.max_altitude_m:
        return None
    if depth_m is None:
        depth_m = CLIMB_DEPTH_FACTOR * plan.distance_m
    depth = max(depth_m, plan.min_clearance_m + plan.gps_error_m)
    pitch = _pitch_towards(alt, 0.5 * (layer.resp_lo_m + layer.resp_hi_m), depth)
    return _looking_down(layer, float(alt), alt, pitch, "climb layer")


def _looking_down(layer: Layer, alt: float, slice_at: float, pitch: float, note: str) -> Layer:
    """``layer``'s rows flown at ``alt`` with the gimbal at ``pitch``, its walls sliced at
    ``slice_at`` (kept inside its band)."""
    slice_z = float(np.clip(slice_at, layer.band_lo_m + 0.05, layer.band_hi_m - 0.05))
    return dataclasses.replace(layer, altitude_m=alt, slice_z_m=slice_z, gimbal_pitch_deg=pitch, note=note)


OVER_ROOF_INCIDENCE_DEG = 50.0  # an over-roof layer aims at its rows from where it sees them this far
# off their normal: steep enough to stand over a narrow courtyard, within the incidence limit


def over_roof_layer(scene: Scene, layer: Layer, roof_m: float) -> Layer | None:
    """The rows of ``layer`` photographed from just over the roof ``roof_m`` round them, the gimbal
    pitched down at them; None above the altitude limit.

    A courtyard whose free space at the layer's height a tree fills, or that no camera can stand in
    at all, is still open to the sky: a pilot photographs its walls from above the roof, looking
    down into it. The layer flies at the roof plus the vertical clearance, over the courtyard.
    """
    alt = roof_m + vertical_clearance_m(scene)
    if alt > scene.drone.max_altitude_m:
        return None
    middle = 0.5 * (layer.resp_lo_m + layer.resp_hi_m)
    depth = max((alt - middle) / math.tan(math.radians(OVER_ROOF_INCIDENCE_DEG)), scene.plan.min_clearance_m)
    pitch = _pitch_towards(alt, middle, depth)
    return _looking_down(layer, alt, middle, pitch, "over-roof layer")


BRIDGE_PITCH_DEG = -45.0  # a bridge layer looks down this steeply: 45 deg from the wall layers' views
# and from the roof's nadir views, the most either pair turns (Smith et al. 2018's matchability midpoint)
BRIDGE_NOTE = "bridge layer"  # what marks a bridge layer (its missions plan no free-space tours)
BRIDGE_ROWS_M = 2.0  # a bridge layer answers for the top this much of its band's wall


def bridge_layer(scene: Scene, lo: float, hi: float) -> Layer | None:
    """An oblique ring over the roof edge of the band [lo, hi], tying the roof photos to the walls.

    Wall layers look level and the roof lawnmower straight down: no pair of them shares enough
    surface under a small enough turn to match, so Structure from Motion makes the roof a model of
    its own (docs/reconstruction.md). Flown at ``distance_m`` out, as high above the band's top as
    that, the gimbal at ``BRIDGE_PITCH_DEG`` centres the frame on the roof edge: the top of the wall
    and the roof's margin in every photo. None above the altitude limit or where no roof is
    exposed at ``hi`` (a band under a taller part of the same footprint).
    """
    if not any(abs(lv.height_m - hi) < 1e-3 for lv in scene.levels) and scene.levels:
        return None
    d = scene.plan.distance_m
    alt = hi + d * math.tan(math.radians(-BRIDGE_PITCH_DEG))
    if alt > scene.drone.max_altitude_m:
        return None
    resp_lo = max(lo, hi - BRIDGE_ROWS_M)
    slice_z = float(np.clip(hi - 0.05, lo + 0.05, hi - 0.05))
    return Layer(alt, slice_z, lo, hi, BRIDGE_PITCH_DEG, resp_lo, hi - 0.25, BRIDGE_NOTE)
