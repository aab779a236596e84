"""The scene: a validated site turned into geometry in the local ENU frame (what the planner reads).

``load_scene(site)`` reads the files a site names (building GeoJSON or mesh, reconnaissance
mesh, obstacles GeoJSON), converts every coordinate to local metres about the site origin with
pyproj, and validates geometry (rings closed and simple, heights sane, meshes readable and not
empty). Every problem is a ``SiteError`` naming the file and field. The planner never opens a
file itself.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
import trimesh

from missions.errors import SiteError
from missions.geodesy import LocalFrame
from missions.model import Camera, DroneLimits, PlanSettings
from missions.site import SiteGeometry, SitePart, read_site, read_tile
from planning.sitemodel import SiteModel, build_site_model

__all__ = ["Level", "Obstacle", "Scene", "load_scene", "model_levels", "model_obstacles"]


# The site's parts are missions' one type (``missions.site.SitePart``: a local footprint extruded
# between two heights); these names say which role a part plays in a scene.
Level = SitePart  # a level or building part of the target; holes in its footprint are courtyards
Obstacle = SitePart  # something the vehicle keeps clear of: a tree, a pole, a neighbouring building


@dataclass(frozen=True)
class Scene:
    """Everything the planner needs, in local metres (z = 0 at the origin's ground)."""

    name: str
    site_file: str
    frame: LocalFrame
    levels: tuple[Level, ...]  # empty when only building_mesh is given
    building_mesh: trimesh.Trimesh | None
    site_mesh: trimesh.Trimesh | None  # reconnaissance mesh, local frame, may be non-watertight
    obstacles: tuple[Obstacle, ...]
    takeoff_xy: tuple[float, float] | None  # None: the planner picks a safe point
    camera: Camera
    drone: DroneLimits
    plan: PlanSettings
    site_model: SiteModel = None  # type: ignore[assignment]  # None: built from the levels and obstacles (flat)
    notes: tuple[str, ...] = field(default=())
    # between the layers of a plan for reconstruction; None: ``altitudes.RECONSTRUCTION_VERTICAL_OVERLAP``,
    # which the pipeline raises to the fall-back where the predicted view graph splits at it
    layer_overlap: float | None = None

    def __post_init__(self) -> None:
        """A scene made in code (tests, the benchmark) gets its site model from its parts, on flat ground.

        ``dataclasses.replace`` keeps the model it is given: pass ``site_model=None`` with new parts.
        """
        if self.site_model is None:
            if self.levels:
                footprint = shapely.union_all([lv.footprint for lv in self.levels])
            elif self.building_mesh is not None:
                footprint = shapely.MultiPoint(np.asarray(self.building_mesh.vertices)[:, :2]).convex_hull
            else:
                footprint = shapely.Point(0.0, 0.0).buffer(1.0)
            model = build_site_model(
                tuple(SitePart(lv.footprint, lv.min_height_m, lv.height_m, lv.label) for lv in self.levels),
                tuple(SitePart(o.footprint, o.min_height_m, o.height_m, o.label) for o in self.obstacles),
                footprint,
                self.site_mesh,
                None,
            )
            object.__setattr__(self, "site_model", model)

    def with_plan(self, **settings: object) -> Scene:
        """The same scene planned with other settings (e.g. ``for_reconstruction=False``): how the
        benchmark and the tests compare plans of one site without rewriting its file."""
        return dataclasses.replace(self, plan=self.plan.model_copy(update=settings))

    @property
    def base_m(self) -> float:
        """The building's ground (local z): the lowest ground round its footprint."""
        return self.site_model.building_base_m

    @property
    def building_top_m(self) -> float:
        """Height of the building's highest point above ground."""
        if self.levels:
            return max(level.height_m for level in self.levels)
        assert self.building_mesh is not None
        return float(self.building_mesh.bounds[1][2])


def load_scene(site_path: str | Path) -> Scene:
    """Read and validate the site file at ``site_path`` and everything it references.

    The reading and validation live in ``missions.site.read_site`` (so ``archcapture check``
    validates a site without the planner); this builds the site model (``planning.sitemodel``)
    and turns the declared parts into the planner's types, their heights made local z above
    the ground they stand on (the building on its lowest ground, an obstacle on its highest).
    Raises ``SiteError`` (one line: file, field, what is wrong) for any malformed input.

    A site of many buildings (``missions.site.read_tile``) whose ``targets`` select one building
    is that building's scene cut from the tile's one site model (``planning.tile``); selecting
    more is a district, refused here (``archcapture plan`` plans it).
    """
    tile = read_tile(site_path)
    if tile is not None:
        from planning.tile import build_tile, tile_scene  # planning.tile imports this module

        if len(tile.target_ids) != 1:
            raise SiteError(
                f"selects {len(tile.target_ids)} buildings: plan them as a district (archcapture plan) "
                "or select one",
                source=tile.site.source_path,
                field="targets",
            )
        return tile_scene(build_tile(tile), tile.target_ids[0])
    geo = read_site(site_path)
    site = geo.site
    model = build_site_model(
        geo.building,
        geo.obstacles,
        _target_footprint(geo),
        geo.site_mesh,
        geo.dem,
    )
    return Scene(
        name=geo.name,
        site_file=site.source_path,
        frame=geo.frame,
        levels=model_levels(model),
        building_mesh=geo.building_mesh,
        site_mesh=geo.site_mesh,
        obstacles=model_obstacles(model),
        takeoff_xy=geo.takeoff_xy,
        camera=site.camera.to_camera(),
        drone=site.drone,
        plan=site.plan,
        site_model=model,
        notes=geo.notes,
    )


def model_levels(model: SiteModel) -> tuple[Level, ...]:
    """The target's parts as the site model stands them: from their own bottom, else from the
    lowest ground round the building."""
    return tuple(
        Level(s.footprint, s.bottom_m if s.bottom_m is not None else model.building_base_m, s.top_m, s.label)
        for s in model.solids
        if s.target
    )


def model_obstacles(model: SiteModel) -> tuple[Obstacle, ...]:
    """The declared obstacles (not the mesh's cells) as the site model stands them: from their
    own bottom, else from the ground they stand on."""
    return tuple(
        Obstacle(s.footprint, s.bottom_m if s.bottom_m is not None else s.ground_m, s.top_m, s.label)
        for s in model.solids
        if s.declared and not s.target
    )


def _target_footprint(geo: SiteGeometry) -> shapely.Geometry:
    """The target's footprint: its levels, or the plan view of its mesh (convex hull)."""
    if geo.building:
        return shapely.union_all([p.footprint for p in geo.building])
    assert geo.building_mesh is not None
    return shapely.MultiPoint(np.asarray(geo.building_mesh.vertices)[:, :2]).convex_hull
