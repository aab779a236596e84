"""An independent judge of a planned survey on a real, crowded site (issue 9).

Nothing from the project is imported: the site file, its GeoJSON, its reconnaissance mesh and its
DEM are read here with yaml, shapely, pyproj, trimesh and rasterio, and the flown QGroundControl
``plans/flight-NN.plan`` files are read as JSON. The judge holds the plan to what the site shows:

* **clearance** in full 3-D, vertically too: every leg (the take-off climb at home, transits,
  photo legs, the flight to the land point and the descent) is sampled every metre and every
  0.1 m where it comes within ``min_clearance_m + 0.6`` of anything; the distance is Euclidean to
  the mesh's triangles (``trimesh.proximity.closest_point``; a sample under the surface counts 0)
  and to every declared building level and obstacle (and the DEM's ground, by the height above
  it times the cosine of its slope). Only the take-off and landing columns may touch the ground
  at their foot: there, the ground within ``min_clearance_m`` + 0.5 m of the foot that is no
  steeper than 50 deg and nowhere ``min_clearance_m`` above the foot is not counted (walls,
  crowns and embankments next to the column are). Altitudes are relative to the ground at the
  take-off point (frame 3), which is taken from the DEM or the mesh, not from the plan;
* the **geofence** of each .plan (inclusion polygons) and the site's ``drone.max_altitude_m``;
* **wall coverage**: wall samples on a ~1 m grid on every level's outline from the local ground
  (DEM, else the lowest mesh surface 0.5-2 m out) up to the level's top, less what lies inside
  another level or a declared obstacle; a sample is seen by a photo when it is in the frustum
  (heading from NAV_WAYPOINT param 4, pitch and yaw from DO_GIMBAL_MANAGER_PITCHYAW), within
  3 x distance_m, at <= 70 deg incidence, and the ray to the camera is free of the mesh and of
  the declared solids. The target's own DSM smear is not an occluder: mesh faces within one
  cell (+0.25 m) of the footprint are left out of the ray casting (the declared levels stand in
  for the target). Fields of view come from the site file's camera (preset sensor and focal
  length from the makers' data sheets, or the fields given there);
* the **bound**: samples that >= K possible camera positions could see, each position at least
  ``min_clearance_m`` from the mesh and every declared solid, under the altitude limit, within
  range and incidence, with a free line of sight (built here along fans of directions about
  each sample's normal, not from the plan). Samples the plan is seen to cover count too: the
  plan is itself a witness;
* **roof coverage per level**: every level's exposed top (set-back terraces and lower wings
  included) on a 1 m grid, seen by >= K photos under the same rules;
* a **baseline** whose altitudes come from the site only: Structure-Scan-style rings at
  ``distance_m`` from the footprint, a pose every image width x (1 - 0.75), rings every
  vertical footprint x (1 - 0.7) from the lowest ground to the top, camera level.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
import trimesh
import yaml
from pyproj import Transformer
from shapely.geometry import shape

NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF = 16, 21, 22
GIMBAL_PITCHYAW, IMAGE_START_CAPTURE = 1000, 2000
GIMBAL_YAW_LOCK = 16  # GIMBAL_MANAGER_FLAGS_YAW_LOCK: yaw in the earth frame, not the vehicle's
MAX_INCIDENCE_DEG = 70.0
RANGE_FACTOR = 3.0
SIDE_OVERLAP, VERTICAL_OVERLAP = 0.75, 0.7
DEFAULT_MAX_ALTITUDE_M = 120.0  # the site format's documented default for drone.max_altitude_m
# Sensor width/height and focal length (mm) from the makers' data sheets.
CAMERA_SHEETS = {
    "dji-phantom-4-pro": (13.2, 8.8, 8.8),
    "dji-mavic-3": (17.3, 13.0, 12.29),
}


# ----------------------------------------------------------------------------- the site
@dataclass
class Solid:
    """A declared level or obstacle: a local footprint from zmin to zmax (zmin -inf: from the ground)."""

    name: str
    geom: shapely.Geometry
    zmin: float
    zmax: float


@dataclass
class Site:
    folder: Path
    origin: tuple[float, float, float]
    fwd: Transformer
    inv: Transformer
    levels: list[Solid]
    obstacles: list[Solid]
    mesh: trimesh.Trimesh | None
    dem: object | None  # callable (x, y) -> local z, or None
    k: int
    distance_m: float
    min_clearance_m: float
    hfov_deg: float
    vfov_deg: float
    max_altitude_m: float
    _ground_cache: dict = field(default_factory=dict)

    @property
    def footprint(self) -> shapely.Geometry:
        return shapely.union_all([lv.geom for lv in self.levels])

    @property
    def solids(self) -> list[Solid]:
        return self.levels + self.obstacles

    @property
    def range_m(self) -> float:
        return RANGE_FACTOR * self.distance_m


def _num(value: object) -> float:
    if isinstance(value, str):
        value = value.split()[0]
    return float(value)  # type: ignore[arg-type]


def _heights(props: dict, level_height_m: float) -> tuple[float, float]:
    if props.get("height") is not None:
        top = _num(props["height"])
    else:
        top = _num(props["building:levels"]) * level_height_m
    if props.get("min_height") is not None:
        low = _num(props["min_height"])
    elif props.get("building:min_level") is not None:
        low = _num(props["building:min_level"]) * level_height_m
    else:
        low = 0.0
    return low, top


def camera_fov(cfg: dict) -> tuple[float, float]:
    """(hfov, vfov) in degrees from the site file's camera block."""
    cam = cfg.get("camera") or {"preset": "dji-phantom-4-pro"}
    if isinstance(cam, str):
        cam = {"preset": cam}
    w = cam.get("sensor_width_mm")
    h = cam.get("sensor_height_mm")
    f = cam.get("focal_length_mm")
    if cam.get("preset"):
        sw, sh, sf = CAMERA_SHEETS[cam["preset"].lower()]
        w, h, f = w or sw, h or sh, f or sf
    hfov = cam.get("hfov_deg") or math.degrees(2 * math.atan(w / (2 * f)))
    vfov = cam.get("vfov_deg") or math.degrees(2 * math.atan(h / (2 * f)))
    return float(hfov), float(vfov)


def _dem_sampler(path: Path, site_fwd: Transformer, origin_alt: float):
    import rasterio
    from scipy.ndimage import map_coordinates

    with rasterio.open(path) as src:
        data = src.read(1).astype(float)
        nodata = src.nodata
        transform = src.transform
        crs = src.crs
    if nodata is not None:
        data[data == nodata] = np.nan
    local_to_wgs = Transformer.from_crs(site_fwd.target_crs, "EPSG:4326", always_xy=True)
    wgs_to_dem = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = ~transform

    def sample(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x, y = np.asarray(x, float), np.asarray(y, float)
        lon, lat = local_to_wgs.transform(x.ravel(), y.ravel())
        ex, ey = wgs_to_dem.transform(lon, lat)
        ex, ey = np.asarray(ex), np.asarray(ey)
        col, row = inv.a * ex + inv.b * ey + inv.c, inv.d * ex + inv.e * ey + inv.f
        z = map_coordinates(data, [np.asarray(row) - 0.5, np.asarray(col) - 0.5], order=1, mode="nearest")
        return z.reshape(x.shape) - origin_alt

    return sample


def load_site(site_yaml: Path) -> Site:
    cfg = yaml.safe_load(Path(site_yaml).read_text(encoding="utf-8"))
    folder = Path(site_yaml).parent
    lh = float(cfg.get("level_height_m", 3.0))
    raw_levels = []
    data = json.loads((folder / cfg["building"]).read_text(encoding="utf-8"))
    for i, f in enumerate(data["features"]):
        props = f.get("properties") or {}
        raw_levels.append((props, shape(f["geometry"]), str(props.get("name", f"level[{i}]"))))
    o = cfg.get("origin")
    if o is None:
        c = shapely.union_all([g for _, g, _ in raw_levels]).centroid
        o = {"lat": c.y, "lon": c.x, "alt": 0.0}
    origin = (float(o["lat"]), float(o["lon"]), float(o.get("alt", 0.0)))
    local = f"+proj=aeqd +lat_0={origin[0]} +lon_0={origin[1]} +x_0=0 +y_0=0 +datum=WGS84 +units=m"
    fwd = Transformer.from_crs("EPSG:4326", local, always_xy=True)
    inv = Transformer.from_crs(local, "EPSG:4326", always_xy=True)

    def to_local(g: shapely.Geometry) -> shapely.Geometry:
        return shapely.transform(g, lambda c: np.column_stack(fwd.transform(c[:, 0], c[:, 1])))

    is_part = ["building:part" in p for p, _, _ in raw_levels]
    parts = shapely.union_all([g for (p, g, _), flag in zip(raw_levels, is_part, strict=True) if flag])
    levels = []
    for (props, g, name), part in zip(raw_levels, is_part, strict=True):
        if not part and any(is_part) and g.difference(parts).area <= 0.05 * g.area:
            continue  # an outline its parts describe (Simple 3D Buildings)
        low, top = _heights(props, lh)
        levels.append(Solid(name, to_local(g), -math.inf if low <= 0 else low, top))
    obstacles = []
    if cfg.get("obstacles"):
        data = json.loads((folder / cfg["obstacles"]).read_text(encoding="utf-8"))
        for i, f in enumerate(data["features"]):
            props = f.get("properties") or {}
            low, top = _heights(props, lh)
            g = to_local(shape(f["geometry"]))
            if g.geom_type == "Point":
                g = g.buffer(float(props["radius"]), quad_segs=16)
            obstacles.append(
                Solid(str(props.get("name", f"obstacle[{i}]")), g, -math.inf if low <= 0 else low, top)
            )
    mesh = None
    if cfg.get("mesh"):
        m = trimesh.load(str(folder / cfg["mesh"]), force="mesh", process=False)
        v = np.asarray(m.vertices, float) + np.asarray(cfg.get("mesh_offset", [0.0, 0.0, 0.0]), float)
        if cfg.get("mesh_crs"):
            to_wgs = Transformer.from_crs(cfg["mesh_crs"], "EPSG:4326", always_xy=True)
            lon, lat = to_wgs.transform(v[:, 0], v[:, 1])
            x, y = fwd.transform(lon, lat)
            v = np.column_stack([x, y, v[:, 2] - origin[2]])
        mesh = trimesh.Trimesh(vertices=v, faces=np.asarray(m.faces), process=False)
    dem = _dem_sampler(folder / cfg["dem"], fwd, origin[2]) if cfg.get("dem") else None
    plan = {str(k).lower(): v for k, v in (cfg.get("plan") or {}).items()}
    drone = cfg.get("drone") or {}
    hfov, vfov = camera_fov(cfg)
    return Site(
        folder,
        origin,
        fwd,
        inv,
        levels,
        obstacles,
        mesh,
        dem,
        int(plan.get("k", 3)),
        float(plan.get("distance_m", 8.0)),
        float(plan.get("min_clearance_m", 2.0)),
        hfov,
        vfov,
        float(drone.get("max_altitude_m", DEFAULT_MAX_ALTITUDE_M)),
    )


# ----------------------------------------------------------------------------- geometry helpers
def _ray(mesh: trimesh.Trimesh):
    return trimesh.ray.ray_pyembree.RayMeshIntersector(mesh) if trimesh.ray.has_embree else mesh.ray


def mesh_cell_m(mesh: trimesh.Trimesh) -> float:
    """The mesh's typical horizontal edge (a DSM's cell size)."""
    e = mesh.vertices[mesh.edges_unique]
    h = np.hypot(*(e[:, 1, :2] - e[:, 0, :2]).T)
    h = h[h > 1e-3]
    return float(np.median(h)) if len(h) else 1.0


def mesh_surface_z(site: Site, x: np.ndarray, y: np.ndarray, lowest: bool = True) -> np.ndarray:
    """The lowest (or highest) mesh surface over each (x, y); NaN where the mesh has none."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    out = np.full(len(x), np.nan)
    if site.mesh is None or not len(x):
        return out
    key = "ray_full"
    if key not in site._ground_cache:
        site._ground_cache[key] = _ray(site.mesh)
    ray = site._ground_cache[key]
    top = site.mesh.bounds[1][2] + 10.0
    origins = np.column_stack([x, y, np.full(len(x), top)])
    loc, ri, _ = ray.intersects_location(origins, np.tile([0.0, 0.0, -1.0], (len(x), 1)), multiple_hits=True)
    if len(ri):
        z = loc[:, 2]
        if lowest:
            out_tmp = np.full(len(x), np.inf)
            np.minimum.at(out_tmp, ri, z)
        else:
            out_tmp = np.full(len(x), -np.inf)
            np.maximum.at(out_tmp, ri, z)
        hit = np.isfinite(out_tmp)
        out[hit] = out_tmp[hit]
    return out


def ground_z(site: Site, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The ground: the DEM where there is one, else the lowest mesh surface, else the origin's plane."""
    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if site.dem is not None:
        return site.dem(x, y)
    z = mesh_surface_z(site, x, y)
    return np.where(np.isnan(z), 0.0, z)


def solid_distance(s: Solid, p: np.ndarray, cap: np.ndarray | float = np.inf) -> np.ndarray:
    """Euclidean distance from points (N, 3) to a vertical prism (0 inside); exact below ``cap``
    (points whose bounding-box distance is already >= cap get that lower bound instead)."""
    x0, y0, x1, y1 = s.geom.bounds
    bx = np.maximum.reduce([x0 - p[:, 0], p[:, 0] - x1, np.zeros(len(p))])
    by = np.maximum.reduce([y0 - p[:, 1], p[:, 1] - y1, np.zeros(len(p))])
    dz = np.maximum.reduce([np.zeros(len(p)), p[:, 2] - s.zmax, s.zmin - p[:, 2]])
    d = np.sqrt(bx**2 + by**2 + dz**2)
    todo = np.flatnonzero(d < cap)
    if len(todo):
        q = p[todo]
        dh = shapely.distance(s.geom, shapely.points(q[:, :2]))
        dh = np.where(shapely.contains_xy(s.geom, q[:, 0], q[:, 1]), 0.0, dh)
        d[todo] = np.hypot(dh, dz[todo])
    return d


def _extrude(s: Solid, floor: float) -> list[trimesh.Trimesh]:
    out = []
    zmin = floor if not math.isfinite(s.zmin) else s.zmin
    for g in getattr(s.geom, "geoms", [s.geom]):
        if g.geom_type != "Polygon" or g.area < 1e-3 or s.zmax <= zmin:
            continue
        m = trimesh.creation.extrude_polygon(g, s.zmax - zmin)
        m.apply_translation([0, 0, zmin])
        out.append(m)
    return out


def dense_points(mesh: trimesh.Trimesh, spacing: float) -> np.ndarray:
    """Points on every triangle's barycentric grid fine enough that its cells have edges <= spacing,
    so that every point of the surface lies within spacing / sqrt(3) of one of them."""
    tri = mesh.triangles
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    steps = np.maximum(1, np.ceil(longest / spacing)).astype(int)
    out = []
    for n in np.unique(steps):
        t = tri[steps == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        ok = (i + j) <= n
        u, v = i[ok] / n, j[ok] / n
        w = 1.0 - u - v
        out.append(
            (
                t[:, None, 0] * w[None, :, None]
                + t[:, None, 1] * u[None, :, None]
                + t[:, None, 2] * v[None, :, None]
            ).reshape(-1, 3)
        )
    return np.vstack(out)


# ----------------------------------------------------------------------------- occluders and clearance
@dataclass
class Judge:
    """The site's geometry prepared once: ray casting scene, clearance queries."""

    site: Site
    floor: float
    los_mesh: trimesh.Trimesh
    los_ray: object
    smear_m: float
    full_ray: object | None
    kd: object | None = None  # KD-tree of points densely on the mesh (no triangle farther than rho)
    rho: float = 0.0

    @classmethod
    def of(cls, site: Site) -> Judge:
        foot = site.footprint
        floor = -5.0
        parts = []
        smear = 0.0
        if site.mesh is not None:
            floor = float(site.mesh.bounds[0][2]) - 2.0
            smear = mesh_cell_m(site.mesh) + 0.25
            c = site.mesh.triangles_center
            keep = ~shapely.contains_xy(foot.buffer(smear), c[:, 0], c[:, 1])
            sub = trimesh.Trimesh(site.mesh.vertices, site.mesh.faces[keep], process=False)
            parts.append(sub)
        if site.dem is not None:
            floor = min(floor, float(np.min(site.dem(*np.asarray(foot.buffer(30).exterior.coords).T))) - 2.0)
        for s in site.solids:
            parts += _extrude(s, floor)
        los = trimesh.util.concatenate(parts)
        full = _ray(site.mesh) if site.mesh is not None else None
        kd, rho = None, 0.0
        if site.mesh is not None:
            from scipy.spatial import cKDTree

            spacing = 0.5
            kd, rho = cKDTree(dense_points(site.mesh, spacing)), spacing / math.sqrt(3.0) + 1e-3
        return cls(site, floor, los, _ray(los), smear, full, kd, rho)

    def mesh_distance(self, p: np.ndarray, exact_below: float) -> np.ndarray:
        """Distance to the mesh, exact wherever it may be below ``exact_below`` (an upper bound within
        rho elsewhere: the dense points lie on the surface and every surface point is within rho of one)."""
        assert self.kd is not None and self.site.mesh is not None
        d, _ = self.kd.query(p, distance_upper_bound=exact_below + self.rho + 1.0)
        d = np.where(np.isinf(d), exact_below + self.rho + 1.0, d)
        amb = np.flatnonzero(d - self.rho < exact_below)
        if len(amb):
            _, de, _ = trimesh.proximity.closest_point(self.site.mesh, p[amb])
            d[amb] = de
        return d

    # -- clearance ---------------------------------------------------------------------------
    def distance(
        self, p: np.ndarray, carve: tuple[float, float, float] | None = None
    ) -> tuple[np.ndarray, list]:
        """Distance of each point to everything (mesh and declared solids) and what is nearest.

        ``carve`` (x, y, ground z): the ground within reach of a take-off or landing
        foot does not count (the column starts on it)."""
        site = self.site
        best = np.full(len(p), np.inf)
        what = np.array(["" for _ in range(len(p))], dtype=object)
        if site.mesh is not None and len(p):
            if carve is not None:
                _, d, _ = trimesh.proximity.closest_point(self._carved(carve), p)
            else:
                d = self.mesh_distance(p, site.min_clearance_m + 0.6)
            inside = self._below_surface(p, carve)
            d = np.where(inside, 0.0, d)
            best, what = np.minimum(best, d), np.where(d < best, "mesh", what)
        for s in site.solids:
            d = solid_distance(s, p, best)
            what = np.where(d < best, s.name, what)
            best = np.minimum(best, d)
        if site.dem is not None and carve is None and len(p):
            d = self.dem_distance(p)
            what = np.where(d < best, "dem", what)
            best = np.minimum(best, d)
        return best, list(what)

    def dem_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance to the DEM's ground: the height above it times the cosine of the local slope
        (exact for a plane; 0 below the ground)."""
        dem = self.site.dem
        assert dem is not None
        g = dem(p[:, 0], p[:, 1])
        gx = (dem(p[:, 0] + 0.5, p[:, 1]) - dem(p[:, 0] - 0.5, p[:, 1])) / 1.0
        gy = (dem(p[:, 0], p[:, 1] + 0.5) - dem(p[:, 0], p[:, 1] - 0.5)) / 1.0
        return np.maximum(p[:, 2] - g, 0.0) / np.sqrt(1.0 + gx**2 + gy**2)

    def _carved(self, carve: tuple[float, float, float]) -> trimesh.Trimesh:
        key = ("carved", round(carve[0], 2), round(carve[1], 2))
        cache = self.site._ground_cache
        if key not in cache:
            m = self.site.mesh
            assert m is not None
            tri = m.triangles
            r = self.site.min_clearance_m + 0.5
            near = np.hypot(tri[:, :, 0] - carve[0], tri[:, :, 1] - carve[1]).min(axis=1) <= r
            # ground the column stands on: no steeper than 50 deg, nowhere c above the foot
            low = tri[:, :, 2].max(axis=1) <= carve[2] + self.site.min_clearance_m
            ground = np.abs(m.face_normals[:, 2]) >= math.cos(math.radians(50.0))
            cache[key] = trimesh.Trimesh(m.vertices, m.faces[~(near & low & ground)], process=False)
        return cache[key]

    def _below_surface(self, p: np.ndarray, carve: tuple[float, float, float] | None) -> np.ndarray:
        """Under the mesh: an upward ray meets the back of a surface first (for a DSM, anything)."""
        out = np.zeros(len(p), bool)
        if self.full_ray is None or not len(p):
            return out
        up = np.tile([0.0, 0.0, 1.0], (len(p), 1))
        tri = self.full_ray.intersects_first(p, up)
        hit = tri >= 0
        if hit.any():
            nz = self.site.mesh.face_normals[tri[hit], 2]
            out[np.flatnonzero(hit)[nz > 0]] = True
        if carve is not None:
            at_foot = np.hypot(p[:, 0] - carve[0], p[:, 1] - carve[1]) < 0.5
            out &= ~(at_foot & (p[:, 2] < carve[2] + 0.6))
        return out

    def is_free(self, p: np.ndarray, need_m: float) -> np.ndarray:
        """Points at least need_m from the mesh and every declared solid, and not under the mesh."""
        ok = np.ones(len(p), bool)
        for s in self.site.solids:
            ok &= solid_distance(s, p, need_m) >= need_m
        if self.site.mesh is not None and ok.any():
            idx = np.flatnonzero(ok)
            d = self.mesh_distance(p[idx], need_m)
            below = self._below_surface(p[idx], None)
            ok[idx] = (d >= need_m) & ~below
        if self.site.dem is not None and ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.dem_distance(p[idx]) >= need_m
        return ok

    # -- line of sight -------------------------------------------------------------------------
    def visible(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """Free line from each src (a surface sample, nudged off it) to each dst (a camera)."""
        if not len(src):
            return np.zeros(0, bool)
        d = dst - src
        ln = np.linalg.norm(d, axis=1)
        u = d / ln[:, None]
        loc, ri, _ = self.los_ray.intersects_location(src, u, multiple_hits=False)
        free = np.ones(len(src), bool)
        if len(ri):
            hd = np.linalg.norm(loc - src[ri], axis=1)
            free[ri[hd < ln[ri] - 0.05]] = False
        return free


# ----------------------------------------------------------------------------- flights
@dataclass
class Photo:
    xyz: np.ndarray
    heading_deg: float
    pitch_deg: float
    item: int


@dataclass
class Leg:
    a: np.ndarray
    b: np.ndarray
    what: str
    foot: tuple[float, float, float] | None = None  # the column's foot (take-off / landing)


@dataclass
class Flight:
    name: str
    legs: list[Leg]
    photos: list[Photo]
    fences: list[shapely.Polygon]
    max_rel_alt_m: float
    home_ground_z: float
    planned_home_z: float
    undefined_headings: int


def load_flights(out: Path, site: Site) -> list[Flight]:
    flights = []
    for path in sorted((Path(out) / "plans").glob("flight-*.plan")):
        doc = json.loads(path.read_text(encoding="utf-8"))
        m = doc["mission"]
        hlat, hlon, halt = m["plannedHomePosition"]

        def xy(lat: float, lon: float) -> tuple[float, float]:
            x, y = site.fwd.transform(lon, lat)
            return float(x), float(y)

        hx, hy = xy(hlat, hlon)
        g0 = float(ground_z(site, np.array([hx]), np.array([hy]))[0])
        pos = np.array([hx, hy, g0])
        legs: list[Leg] = []
        photos: list[Photo] = []
        heading, pitch, gyaw, yaw_lock = math.nan, 0.0, 0.0, False
        undefined = 0
        max_rel = 0.0
        for i, it in enumerate(m["items"]):
            c, p = it["command"], it["params"]
            if c in (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND) and it.get("frame", 3) != 3:
                raise ValueError(
                    f"{path.name}: item {i}: frame {it.get('frame')} is not relative to home (3)"
                )
            if c == NAV_TAKEOFF:
                alt = float(p[6])
                top = np.array([pos[0], pos[1], g0 + alt])
                legs.append(Leg(pos, top, f"item {i} take-off climb", (hx, hy, g0)))
                pos = top
                if p[4] is not None and p[5] is not None:
                    nxt = np.array([*xy(p[4], p[5]), g0 + alt])
                    if np.linalg.norm(nxt - pos) > 1e-3:
                        legs.append(Leg(pos, nxt, f"item {i} take-off to its waypoint"))
                        pos = nxt
                max_rel = max(max_rel, alt)
            elif c == NAV_WAYPOINT:
                nxt = np.array([*xy(p[4], p[5]), g0 + float(p[6])])
                legs.append(Leg(pos, nxt, f"item {i} waypoint"))
                pos = nxt
                if p[3] is not None and not (isinstance(p[3], float) and math.isnan(p[3])):
                    heading = float(p[3])
                max_rel = max(max_rel, float(p[6]))
            elif c == GIMBAL_PITCHYAW:
                pitch = float(p[0]) if p[0] is not None else pitch
                gyaw = float(p[1]) if p[1] is not None else 0.0
                yaw_lock = bool(int(p[4] or 0) & GIMBAL_YAW_LOCK)
            elif c == IMAGE_START_CAPTURE:
                if math.isnan(heading):
                    undefined += 1
                cam_heading = gyaw if yaw_lock else (0.0 if math.isnan(heading) else heading) + gyaw
                photos.append(Photo(pos.copy(), cam_heading % 360.0, pitch, i))
            elif c == NAV_LAND:
                lx, ly = xy(p[4], p[5]) if p[4] is not None else (pos[0], pos[1])
                above = np.array([lx, ly, pos[2]])
                if np.linalg.norm(above - pos) > 1e-3:
                    legs.append(Leg(pos, above, f"item {i} to the land point"))
                gl = float(ground_z(site, np.array([lx]), np.array([ly]))[0])
                legs.append(Leg(above, np.array([lx, ly, gl]), f"item {i} landing descent", (lx, ly, gl)))
                pos = np.array([lx, ly, gl])
        fences = []
        for poly in (doc.get("geoFence") or {}).get("polygons", []):
            if poly.get("inclusion", True):
                pts = [xy(lat, lon) for lat, lon in poly["polygon"]]
                fences.append(shapely.Polygon(pts))
        flights.append(
            Flight(path.name, legs, photos, fences, max_rel, g0, float(halt) - site.origin[2], undefined)
        )
    return flights


@dataclass
class Clearance:
    flight: str
    min_m: float
    where: str
    nearest: str
    xyz: tuple[float, float, float]
    legs_under: list[str]
    outside_fence: int
    max_rel_alt_m: float


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return (round(float(p[0]), 1), round(float(p[1]), 1), round(float(p[2]), 1))


def _samples(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    n = max(2, math.ceil(np.linalg.norm(b - a) / step) + 1)
    return a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]


def flight_clearance(judge: Judge, f: Flight) -> Clearance:
    """Clearance of every leg: 1 m samples, refined to 0.1 m wherever a sample is within c + 0.6 m."""
    c = judge.site.min_clearance_m
    best = (math.inf, "", "", (0.0, 0.0, 0.0))
    under: list[str] = []
    outside = 0
    fence = shapely.union_all(f.fences) if f.fences else None
    for leg in f.legs:
        pts = _samples(leg.a, leg.b, 1.0)
        d, what = judge.distance(pts, leg.foot)
        near = np.flatnonzero(d < c + 0.6)
        if len(near):
            seg = sorted({max(0, i - 1) for i in near} | {min(len(pts) - 2, i) for i in near})
            fine = np.vstack([_samples(pts[i], pts[i + 1], 0.1) for i in seg if i + 1 < len(pts)])
            df, wf = judge.distance(fine, leg.foot)
            pts, d, what = np.vstack([pts, fine]), np.concatenate([d, df]), what + wf
        i = int(np.argmin(d))
        if d[i] < best[0]:
            best = (float(d[i]), leg.what, what[i], _xyz(pts[i]))
        if d[i] < c - 1e-6:
            under.append(f"{leg.what}: {d[i]:.2f} m from {what[i]} at {_xyz(pts[i])}")
        if fence is not None:
            outside += int((~shapely.contains_xy(fence.buffer(0.01), pts[:, 0], pts[:, 1])).sum())
    return Clearance(f.name, best[0], best[1], best[2], best[3], under, outside, f.max_rel_alt_m)


# ----------------------------------------------------------------------------- surface samples
@dataclass
class Samples:
    xyz: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    level: np.ndarray  # index of the level


def wall_samples(judge: Judge, step: float = 1.0) -> Samples:
    """Wall cells on every level's outline, from the local ground (or the level's bottom) to its top."""
    site = judge.site
    cols = []  # (x, y, nx, ny, width, level)
    for li, lv in enumerate(site.levels):
        for poly in getattr(lv.geom, "geoms", [lv.geom]):
            poly = shapely.geometry.polygon.orient(poly, 1.0)
            for ring in [poly.exterior, *poly.interiors]:
                for (x0, y0), (x1, y1) in itertools.pairwise(np.asarray(ring.coords)):
                    length = math.hypot(x1 - x0, y1 - y0)
                    if length < 1e-6:
                        continue
                    nu = max(1, round(length / step))
                    t = (np.arange(nu) + 0.5) / nu
                    n = np.array([y1 - y0, -(x1 - x0)]) / length
                    for tt in t:
                        cols.append((x0 + tt * (x1 - x0), y0 + tt * (y1 - y0), n[0], n[1], length / nu, li))
    cols_a = np.array(cols)
    base = _local_ground_at_walls(judge, cols_a)
    pts, nrm, area, lev = [], [], [], []
    for (x, y, nx, ny, w, li), g in zip(cols_a, base, strict=True):
        lv = site.levels[int(li)]
        lo = g if not math.isfinite(lv.zmin) else max(lv.zmin, g)
        if lv.zmax - lo < 0.05:
            continue
        nv = max(1, round((lv.zmax - lo) / step))
        z = lo + (np.arange(nv) + 0.5) / nv * (lv.zmax - lo)
        for zz in z:
            pts.append((x, y, zz))
            nrm.append((nx, ny, 0.0))
            area.append(w * (lv.zmax - lo) / nv)
            lev.append(int(li))
    p, n, a, li_arr = np.array(pts), np.array(nrm), np.array(area), np.array(lev)
    keep = np.ones(len(p), bool)
    probe = p + n * 0.1
    for j, s in enumerate(site.levels):  # inside another level: not wall
        inside = shapely.contains_xy(s.geom, probe[:, 0], probe[:, 1]) & (probe[:, 2] < s.zmax)
        if math.isfinite(s.zmin):
            inside &= probe[:, 2] > s.zmin
        keep &= ~(inside & (li_arr != j))
    pts_xy = shapely.points(p[:, :2])
    for j, s in enumerate(site.levels):  # a wall two levels share counts once (for the first)
        on = (shapely.distance(s.geom.boundary, pts_xy) < 0.05) & (p[:, 2] < s.zmax)
        if math.isfinite(s.zmin):
            on &= p[:, 2] > s.zmin
        keep &= ~(on & (li_arr > j))
    for s in site.obstacles:  # a declared neighbour against the wall covers it
        inside = shapely.contains_xy(s.geom.buffer(0.3), probe[:, 0], probe[:, 1]) & (probe[:, 2] < s.zmax)
        if math.isfinite(s.zmin):
            inside &= probe[:, 2] > s.zmin
        keep &= ~inside
    return Samples(p[keep], n[keep], a[keep], li_arr[keep])


def _local_ground_at_walls(judge: Judge, cols: np.ndarray) -> np.ndarray:
    """Ground under each wall column: the DEM at the wall, else the lowest mesh surface 0.5-2 m out
    (past the DSM's smear; what stands against the wall, an attached neighbour, lifts it)."""
    site = judge.site
    x, y, nx, ny = cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3]
    if site.dem is not None:
        g = site.dem(x, y)
        if site.mesh is not None:  # an attached neighbour still covers the wall's foot
            probe = _probe_min(site, x, y, nx, ny, (0.5, 1.0, 1.5, 2.0))
            g = np.where(probe > g + 1.0, probe, g)
        return g
    if site.mesh is None:
        return np.zeros(len(cols))
    g = _probe_min(site, x, y, nx, ny, (0.5, 1.0, 1.5, 2.0))
    return np.where(np.isfinite(g), g, 0.0)


def _probe_min(site: Site, x, y, nx, ny, dists) -> np.ndarray:
    px, py = [], []
    for d in dists:
        for lat in (-0.5, 0.0, 0.5):
            px.append(x + nx * d - ny * lat)
            py.append(y + ny * d + nx * lat)
    px_a, py_a = np.array(px), np.array(py)
    z = mesh_surface_z(site, px_a.ravel(), py_a.ravel()).reshape(px_a.shape)
    z = np.where(np.isnan(z), np.inf, z)
    return z.min(axis=0)


def roof_samples(judge: Judge, step: float = 1.0) -> Samples:
    """Every level's exposed top on a ``step`` grid: what no taller level stands on."""
    site = judge.site
    pts, area, lev = [], [], []
    for li, lv in enumerate(site.levels):
        over = [
            s.geom
            for j, s in enumerate(site.levels)
            if j != li and s.zmax > lv.zmax + 0.1 and (not math.isfinite(s.zmin) or s.zmin < lv.zmax + 0.1)
        ]
        top = lv.geom.difference(shapely.union_all(over)) if over else lv.geom
        if top.is_empty:
            continue
        x0, y0, x1, y1 = top.bounds
        gx, gy = np.meshgrid(np.arange(x0 + step / 2, x1, step), np.arange(y0 + step / 2, y1, step))
        inside = shapely.contains_xy(top, gx, gy)
        if not inside.any():
            c = top.representative_point()
            gx, gy, inside = np.array([c.x]), np.array([c.y]), np.array([True])
        for x, y in zip(gx[inside], gy[inside], strict=True):
            pts.append((x, y, lv.zmax))
            area.append(top.area / inside.sum())
            lev.append(li)
    p = np.array(pts)
    return Samples(p, np.tile([0.0, 0.0, 1.0], (len(p), 1)), np.array(area), np.array(lev))


# ----------------------------------------------------------------------------- coverage
def views(judge: Judge, samples: Samples, photos: list[Photo]) -> np.ndarray:
    """How many photos see each sample (frustum, range, incidence, line of sight)."""
    site = judge.site
    th = math.tan(math.radians(site.hfov_deg / 2))
    tv = math.tan(math.radians(site.vfov_deg / 2))
    cos_inc = math.cos(math.radians(MAX_INCIDENCE_DEG))
    count = np.zeros(len(samples.xyz), int)
    src, dst, idx = [], [], []
    for ph in photos:
        h, p = math.radians(ph.heading_deg), math.radians(ph.pitch_deg)
        fwd = np.array([math.sin(h) * math.cos(p), math.cos(h) * math.cos(p), math.sin(p)])
        right = np.array([math.cos(h), -math.sin(h), 0.0])
        up = np.cross(right, fwd)
        v = ph.xyz - samples.xyz
        dist = np.linalg.norm(v, axis=1)
        ok = (dist <= site.range_m) & (dist > 1e-6)
        ok &= np.einsum("ij,ij->i", v, samples.normal) >= cos_inc * dist
        w = -v
        zc = w @ fwd
        ok &= zc > 1e-6
        ok &= np.abs(w @ right) <= th * zc
        ok &= np.abs(w @ up) <= tv * zc
        sel = np.flatnonzero(ok)
        if len(sel):
            src.append(samples.xyz[sel] + samples.normal[sel] * 0.05)
            dst.append(np.tile(ph.xyz, (len(sel), 1)))
            idx.append(sel)
    if src:
        s, d, i = np.vstack(src), np.vstack(dst), np.concatenate(idx)
        free = judge.visible(s, d)
        np.add.at(count, i[free], 1)
    return count


def possible_views(judge: Judge, samples: Samples, step_deg: float = 30.0) -> np.ndarray:
    """How many distinct free camera positions could see each sample (the bound's witnesses).

    Fans about each sample's normal (azimuth and elevation every ``step_deg``, incidence <= 70 deg);
    along each direction the first free position among distance_m x (1, 0.75, 1.25, 0.5, 1.5, 2,
    2.5, 3) (>= min_clearance_m from everything, under the altitude limit) with a free line of
    sight counts once."""
    site = judge.site
    c = site.min_clearance_m
    cos_inc = math.cos(math.radians(MAX_INCIDENCE_DEG))
    base_ground = float(np.nanmin(ground_z(site, *np.asarray(site.footprint.buffer(2).exterior.coords).T)))
    ceiling = base_ground + site.max_altitude_m
    angles = np.radians(np.arange(-60.0, 60.1, step_deg))
    factors = (1.0, 0.75, 1.25, 0.5, 1.5, 2.0, 2.5, 3.0)
    n = len(samples.xyz)
    count = np.zeros(n, int)
    dirs_all = []
    for i in range(n):
        nrm = samples.normal[i]
        if abs(nrm[2]) > 0.9:  # a roof: cones about the vertical
            for el in np.radians([90.0, 70.0, 50.0, 30.0]):
                for az in np.radians(np.arange(0, 360, 45 if el < math.radians(89) else 360)):
                    dirs_all.append(
                        (i, math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el))
                    )
            continue
        az0 = math.atan2(nrm[0], nrm[1])
        for da in angles:
            for el in angles:
                d = np.array(
                    [math.sin(az0 + da) * math.cos(el), math.cos(az0 + da) * math.cos(el), math.sin(el)]
                )
                if d @ nrm >= cos_inc + 1e-9:
                    dirs_all.append((i, *d))
    dirs = np.array(dirs_all)
    owner = dirs[:, 0].astype(int)
    u = dirs[:, 1:]
    found = np.zeros(len(dirs), bool)
    for fct in factors:
        todo = np.flatnonzero(~found)
        if not len(todo):
            break
        cam = samples.xyz[owner[todo]] + u[todo] * site.distance_m * fct
        ok = cam[:, 2] <= ceiling
        idx = np.flatnonzero(ok)
        if len(idx):
            free = judge.is_free(cam[idx], c)
            idx = idx[free]
        if len(idx):
            src = samples.xyz[owner[todo[idx]]] + samples.normal[owner[todo[idx]]] * 0.05
            vis = judge.visible(src, cam[idx])
            found[todo[idx[vis]]] = True
    np.add.at(count, owner[found], 1)
    return count


# ----------------------------------------------------------------------------- baseline
def baseline_photos(judge: Judge) -> list[Photo]:
    """Structure-Scan-like rings: a pose every image width x (1 - 0.75) on the distance_m offset,
    rings every vertical footprint x (1 - 0.7) from the lowest ground by the walls to the top."""
    site = judge.site
    d = site.distance_m
    hstep = 2 * d * math.tan(math.radians(site.hfov_deg / 2)) * (1 - SIDE_OVERLAP)
    vfoot = 2 * d * math.tan(math.radians(site.vfov_deg / 2))
    vstep = vfoot * (1 - VERTICAL_OVERLAP)
    foot = site.footprint
    ring_pts = np.asarray(foot.buffer(1.0).exterior.coords)
    g = ground_z(site, ring_pts[:, 0], ring_pts[:, 1])
    bottom = float(np.nanmin(g))
    top = max(lv.zmax for lv in site.levels)
    photos = []
    n_rings = max(1, math.ceil((top - bottom) / vstep))
    for k in range(n_rings):
        z = bottom + (k + 0.5) * vstep
        walls = [
            lv.geom
            for lv in site.levels
            if lv.zmax >= z - vfoot / 2 and (not math.isfinite(lv.zmin) or lv.zmin <= z + vfoot / 2)
        ]
        if not walls:
            continue
        shape_at = shapely.union_all(walls)
        offset = shape_at.buffer(d, quad_segs=8)
        for poly in getattr(offset, "geoms", [offset]):
            for ring in [poly.exterior, *poly.interiors]:
                count = max(3, math.ceil(ring.length / hstep))
                for s in np.arange(count) * ring.length / count:
                    p = ring.interpolate(s)
                    q = shapely.ops.nearest_points(shape_at.boundary, p)[0]
                    heading = math.degrees(math.atan2(q.x - p.x, q.y - p.y)) % 360.0
                    photos.append(Photo(np.array([p.x, p.y, z]), heading, 0.0, -1))
    return photos


# ----------------------------------------------------------------------------- the verdict
@dataclass
class Verdict:
    site: str
    flights: int
    photos: int
    clearance: list[Clearance]
    legs_under: int
    outside_fence: int
    max_rel_alt_m: float
    max_altitude_m: float
    wall_area_m2: float
    wall_k: float
    wall_1: float
    bound: float
    bound_constructed: float
    share_of_bound: float
    roof: dict[str, float]
    roof_area_m2: dict[str, float]
    baseline_photos: int
    baseline_wall_k: float
    baseline_under_clearance: int
    home_ground_vs_plan_m: float
    undefined_headings: int
    unseen_examples: list[tuple[float, float, float]]


def judge_plan(site_yaml: Path, out: Path) -> Verdict:
    site = load_site(Path(site_yaml))
    judge = Judge.of(site)
    flights = load_flights(Path(out), site)
    photos = [p for f in flights for p in f.photos]
    clear = [flight_clearance(judge, f) for f in flights]
    walls = wall_samples(judge)
    seen = views(judge, walls, photos)
    possible = possible_views(judge, walls)
    k = site.k
    area = walls.area
    tot = float(area.sum())
    in_bound_c = possible >= k
    in_bound = in_bound_c | (seen >= k)
    roofs = roof_samples(judge)
    roof_seen = views(judge, roofs, photos)
    roof_share, roof_area = {}, {}
    for li, lv in enumerate(site.levels):
        sel = roofs.level == li
        if sel.any():
            a = roofs.area[sel]
            roof_share[f"{li}:{lv.name}@{lv.zmax:.1f}m"] = float(a[roof_seen[sel] >= k].sum() / a.sum())
            roof_area[f"{li}:{lv.name}@{lv.zmax:.1f}m"] = float(a.sum())
    base = baseline_photos(judge)
    base_seen = views(judge, walls, base)
    base_bad = (
        int((~judge.is_free(np.array([p.xyz for p in base]), site.min_clearance_m)).sum()) if base else 0
    )
    unseen = [_xyz(walls.xyz[i]) for i in np.flatnonzero(in_bound & (seen < k))[:8]]
    return Verdict(
        site=site.folder.name,
        flights=len(flights),
        photos=len(photos),
        clearance=clear,
        legs_under=sum(len(c.legs_under) for c in clear),
        outside_fence=sum(c.outside_fence for c in clear),
        max_rel_alt_m=max((f.max_rel_alt_m for f in flights), default=0.0),
        max_altitude_m=site.max_altitude_m,
        wall_area_m2=tot,
        wall_k=float(area[seen >= k].sum() / tot),
        wall_1=float(area[seen >= 1].sum() / tot),
        bound=float(area[in_bound].sum() / tot),
        bound_constructed=float(area[in_bound_c].sum() / tot),
        share_of_bound=float(area[in_bound & (seen >= k)].sum() / max(area[in_bound].sum(), 1e-9)),
        roof=roof_share,
        roof_area_m2=roof_area,
        baseline_photos=len(base),
        baseline_wall_k=float(area[base_seen >= k].sum() / tot),
        baseline_under_clearance=base_bad,
        home_ground_vs_plan_m=max((abs(f.home_ground_z - f.planned_home_z) for f in flights), default=0.0),
        undefined_headings=sum(f.undefined_headings for f in flights),
        unseen_examples=unseen,
    )


def format_verdict(v: Verdict) -> str:
    lines = [f"site {v.site}: {v.photos} photos in {v.flights} flights"]
    for c in v.clearance:
        lines.append(
            f"  clearance {c.flight}: min {c.min_m:.2f} m ({c.where}, nearest {c.nearest} at {c.xyz}); "
            f"legs under: {len(c.legs_under)}; samples outside the geofence: {c.outside_fence}; "
            f"max altitude {c.max_rel_alt_m:.1f} m"
        )
        lines += [f"    UNDER: {u}" for u in c.legs_under[:10]]
    lines += [
        f"  legs under min_clearance: {v.legs_under}",
        f"  geofence: {v.outside_fence} leg samples outside; altitude max {v.max_rel_alt_m:.1f} m "
        f"(limit {v.max_altitude_m:.0f} m)",
        f"  wall area {v.wall_area_m2:.0f} m2: seen by >= K {v.wall_k:.1%}, by >= 1 {v.wall_1:.1%}",
        f"  bound (any plan could see): {v.bound:.1%} "
        f"(constructed positions alone {v.bound_constructed:.1%})",
        f"  share of bound seen by >= K: {v.share_of_bound:.1%}",
    ]
    for name, share in v.roof.items():
        lines.append(f"  roof {name}: {share:.1%} of {v.roof_area_m2[name]:.0f} m2 seen by >= K")
    lines += [
        f"  baseline: {v.baseline_photos} photos, wall seen by >= K {v.baseline_wall_k:.1%} "
        f"({v.baseline_under_clearance} of its poses under min_clearance)",
        f"  take-off ground from the site vs plannedHomePosition: {v.home_ground_vs_plan_m:.2f} m apart; "
        f"photos with no heading: {v.undefined_headings}",
        f"  unseen wall inside the bound, e.g. {v.unseen_examples}",
    ]
    return "\n".join(lines)
