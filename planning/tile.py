"""A tile of many buildings: one site model for the whole tile, and each building's scene cut from it.

A district site (``missions.site.read_tile``) holds hundreds of buildings, each an obstacle of
its neighbours. Its site model (``planning.sitemodel``) is built **once**, with every building as
a declared prism and the mesh and terrain rasterised over the whole tile. A building's scene
then reads only its neighbourhood of that model (``tile_scene``): its own parts become the
target (standing on the lowest ground round its walls, as ``load_scene`` stands a single
building), every other solid whose footprint meets the box ``MODEL_MARGIN_M`` round it is kept,
and raster solids are clipped to that box. Nothing is built twice and there is no second copy of
the obstacle geometry.

Planning one building of a tile alone (``archcapture plan SITE --target ID``, or a site file
whose ``targets`` select one building) goes through the same two functions, so its output is
the same, byte for byte, as that building's output in a district run.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import shapely

from missions.errors import SiteError
from missions.site import SitePart, TileBuilding, TileGeometry, check_building_limits
from planning.scene import Scene, model_levels, model_obstacles
from planning.sitemodel import (
    MODEL_MARGIN_M,
    SiteModel,
    Solid,
    build_site_model,
    prism,
    ring_ground,
    smear_m,
)

__all__ = ["Tile", "build_tile", "neighbourhood_model", "tile_scene"]


@dataclass(frozen=True)
class Tile:
    """A district's geometry and its one site model; ``owners[i]``, a building id, owns ``solids[i]``."""

    geo: TileGeometry
    model: SiteModel
    owners: tuple[str | None, ...]

    def building(self, building_id: str) -> TileBuilding:
        """The building with this id."""
        return self.geo.building(building_id)


def build_tile(geo: TileGeometry) -> Tile:
    """The tile's site model: every building a declared prism (obstacle), mesh and terrain over the tile.

    It depends on the files only, never on which buildings are targets, so a district run and a
    one-building run of the same site build the same model.
    """
    parts: list[SitePart] = []
    owners: list[str | None] = []
    for b in geo.buildings:
        for part in b.parts:
            parts.append(SitePart(part.footprint, part.min_height_m, part.height_m, f"building {b.id}"))
            owners.append(b.id)
    footprint = shapely.union_all([b.footprint for b in geo.buildings])
    model = build_site_model((), (*parts, *geo.obstacles), footprint, geo.site_mesh, geo.dem)
    # build_site_model keeps the declared obstacles first, in order: the rest are not any building's
    owners += [None] * (len(model.solids) - len(owners))
    return Tile(geo, model, tuple(owners))


def neighbourhood_model(tile: Tile, building_id: str) -> SiteModel:
    """The site model one building's survey reads: it as the target, the tile's solids round it."""
    target = tile.building(building_id)
    footprint = target.footprint
    model = tile.model
    box = shapely.box(*footprint.buffer(MODEL_MARGIN_M).bounds)
    base = ring_ground(model.ground, footprint, "min", 0.0) if model.ground is not None else 0.0
    solids: list[Solid] = [prism(part, base, "building", True) for part in target.parts]
    footprints = np.array([s.footprint for s in model.solids], dtype=object)
    near = shapely.intersects(footprints, box) if len(footprints) else np.zeros(0, bool)
    for solid, owner, meets in zip(model.solids, tile.owners, near, strict=True):
        if owner == building_id or not meets:
            continue
        if solid.declared:
            solids.append(solid)
            continue
        clipped = shapely.intersection(solid.footprint, box)
        if not clipped.is_empty:
            solids.append(dataclasses.replace(solid, footprint=clipped))
    return SiteModel(
        tuple(solids),
        model.ground,
        model.surface,
        footprint.buffer(smear_m(tile.geo.site_mesh)),
        base,
        model.notes,
    )


def tile_scene(tile: Tile, building_id: str) -> Scene:
    """The scene of one building of the tile, as ``load_scene`` would make it for a one-building site.

    The take-off point is the planner's pick (the site's ``takeoff`` is the district's depot).
    Raises ``SiteError`` for a building whose heights no plan can meet (``drone.max_altitude_m``).
    """
    geo = tile.geo
    site = geo.site
    target = tile.building(building_id)
    try:
        check_building_limits(site, max(p.height_m for p in target.parts))
    except SiteError as exc:
        raise SiteError(f"building {building_id}: {exc.message}", source=exc.source, field=exc.field) from exc
    model = neighbourhood_model(tile, building_id)
    return Scene(
        name=building_id,
        site_file=site.source_path,
        frame=geo.frame,
        levels=model_levels(model),
        building_mesh=None,
        site_mesh=geo.site_mesh,
        obstacles=model_obstacles(model),
        takeoff_xy=None,
        camera=site.camera.to_camera(),
        drone=site.drone,
        plan=site.plan,
        site_model=model,
        notes=(*geo.notes, f"building {building_id}, one of {len(geo.buildings)} in {geo.building_source}"),
    )
