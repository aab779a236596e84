"""Independent acceptance checks of a planned survey (no project code imported).

Reads the site's GeoJSON and the flown QGroundControl ``plans/flight-NN.plan`` files, converts
everything with pyproj to a local azimuthal-equidistant frame at the site origin, and measures

* ``leg_clearances``: the horizontal distance from every straight leg between consecutive position
  items (home -> take-off climb, ..., last item -> land point -> ground) to every building level
  and obstacle whose height range overlaps the altitudes the leg spans (legs are cut at every
  prism's bottom/top and at most every 0.25 m of altitude change);
* ``coverage``: a trimesh scene (extruded levels + obstacle cylinders/prisms), wall samples on a
  1 m grid, each photo a frustum (heading from NAV_WAYPOINT param4, pitch from the last
  DO_GIMBAL_MANAGER_PITCHYAW, camera hfov/vfov from survey.json), seen = in frustum, range <= 3 d,
  incidence <= 70 deg, unoccluded (Embree ray casting).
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
from shapely.geometry import LineString, Point, Polygon, shape
from shapely.ops import unary_union

NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF = 16, 21, 22
GIMBAL_PITCHYAW, IMAGE_START_CAPTURE = 1000, 2000


@dataclass
class Prism:
    name: str
    geom: object  # shapely Polygon (or Point for round obstacles)
    radius: float  # > 0 for round obstacles
    zmin: float
    zmax: float
    kind: str  # "building" or "obstacle"

    @property
    def footprint(self):
        return self.geom.buffer(self.radius, quad_segs=32) if self.radius > 0 else self.geom


@dataclass
class Site:
    folder: Path
    origin: tuple[float, float, float]
    fwd: Transformer
    levels: list[Prism] = field(default_factory=list)
    obstacles: list[Prism] = field(default_factory=list)
    distance_m: float = 8.0
    min_clearance_m: float = 2.0
    K: int = 3


def _height(props: dict, level_height: float = 3.0) -> tuple[float, float]:
    top = props.get("height")
    if top is None:
        top = float(props["building:levels"]) * level_height
    return float(props.get("min_height", 0.0) or 0.0), float(top)


def load_site(site_yaml: Path) -> Site:
    cfg = yaml.safe_load(site_yaml.read_text())
    o = cfg["origin"]
    fwd = Transformer.from_crs(
        "EPSG:4326", f"+proj=aeqd +lat_0={o['lat']} +lon_0={o['lon']} +datum=WGS84 +units=m", always_xy=True
    )
    site = Site(site_yaml.parent, (o["lat"], o["lon"], o.get("alt", 0.0)), fwd)
    plan = {k.lower(): v for k, v in (cfg.get("plan") or {}).items()}
    site.distance_m = float(plan.get("distance_m", 8.0))
    site.min_clearance_m = float(plan.get("min_clearance_m", 2.0))
    site.K = int(plan.get("k", 3))
    lh = float(cfg.get("level_height_m", 3.0))

    def to_local(geom):
        return shapely.transform(geom, lambda c: np.column_stack(fwd.transform(c[:, 0], c[:, 1])))

    for kind, key in (("building", "building"), ("obstacle", "obstacles")):
        if not cfg.get(key):
            continue
        data = json.loads((site_yaml.parent / cfg[key]).read_text())
        for i, f in enumerate(data["features"]):
            props = f.get("properties") or {}
            zmin, zmax = _height(props, lh)
            g = to_local(shape(f["geometry"]))
            r = float(props.get("radius", 0.0)) if g.geom_type == "Point" else 0.0
            p = Prism(str(props.get("name", f"{key}[{i}]")), g, r, zmin, zmax, kind)
            (site.levels if kind == "building" else site.obstacles).append(p)
    return site


# ----------------------------------------------------------------------------- plans
@dataclass
class Photo:
    xyz: np.ndarray
    heading_deg: float
    pitch_deg: float


@dataclass
class Flight:
    name: str
    points: list[tuple[np.ndarray, str]]  # position, description (item index)
    photos: list[Photo]


def load_flights(out: Path, site: Site) -> list[Flight]:
    flights = []
    for plan in sorted((out / "plans").glob("flight-*.plan")):
        m = json.loads(plan.read_text())["mission"]
        hlat, hlon, _ = m["plannedHomePosition"]

        def xy(lat, lon):
            x, y = site.fwd.transform(lon, lat)
            return float(x), float(y)

        pts = [(np.array([*xy(hlat, hlon), 0.0]), "home (ground)")]
        photos: list[Photo] = []
        pitch = 0.0
        items = m["items"]
        for i, it in enumerate(items):
            c, p = it["command"], it["params"]
            assert it.get("frame", 3) in (2, 3) or c not in (NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF)
            if c == GIMBAL_PITCHYAW:
                pitch = float(p[0])
            elif c in (NAV_WAYPOINT, NAV_TAKEOFF):
                pos = np.array([*xy(p[4], p[5]), float(p[6])])
                pts.append((pos, f"item {i} ({'TAKEOFF' if c == NAV_TAKEOFF else 'WAYPOINT'})"))
                if (
                    c == NAV_WAYPOINT
                    and i + 1 < len(items)
                    and items[i + 1]["command"] == IMAGE_START_CAPTURE
                ):
                    photos.append(Photo(pos, float(p[3]), pitch))
            elif c == NAV_LAND:
                lx, ly = xy(p[4], p[5])
                last = pts[-1][0]
                pts.append((np.array([lx, ly, last[2]]), f"item {i} (LAND, approach at {last[2]:.1f} m)"))
                pts.append((np.array([lx, ly, 0.0]), f"item {i} (LAND, touchdown)"))
        flights.append(Flight(plan.name, pts, photos))
    return flights


# ----------------------------------------------------------------------------- clearance
@dataclass
class LegMin:
    distance: float
    flight: str
    leg: str
    prism: str
    where: tuple[float, float, float]


def leg_clearances(site: Site, flights: list[Flight]) -> tuple[LegMin, list[LegMin]]:
    """Minimum horizontal clearance over every leg; also every leg below site.min_clearance_m."""
    prisms = site.levels + site.obstacles
    best = LegMin(math.inf, "", "", "", (0, 0, 0))
    bad: list[LegMin] = []
    for f in flights:
        for (a, da), (b, db) in zip(f.points[:-1], f.points[1:], strict=False):
            lo, hi = sorted((a[2], b[2]))
            cuts = {0.0, 1.0}
            if hi > lo:
                for p in prisms:
                    for z in (p.zmin, p.zmax):
                        if lo < z < hi:
                            cuts.add((z - a[2]) / (b[2] - a[2]))
                n = math.ceil((hi - lo) / 0.25)
                cuts.update(np.linspace(0, 1, n + 1).tolist())
            ts = sorted(cuts)
            leg_min = LegMin(math.inf, f.name, f"{da} -> {db}", "", (0, 0, 0))
            for t0, t1 in itertools.pairwise(ts):
                p0, p1 = a + (b - a) * t0, a + (b - a) * t1
                z0, z1 = sorted((p0[2], p1[2]))
                seg = (
                    LineString([p0[:2], p1[:2]]) if np.linalg.norm(p1[:2] - p0[:2]) > 1e-6 else Point(p0[:2])
                )
                for p in prisms:
                    if z1 < p.zmin or z0 > p.zmax:
                        continue
                    d = seg.distance(p.geom) - p.radius
                    if d < leg_min.distance:
                        near = shapely.ops.nearest_points(seg, p.geom)[0]
                        leg_min = LegMin(
                            float(d), f.name, f"{da} -> {db}", p.name, (near.x, near.y, (z0 + z1) / 2)
                        )
            if leg_min.distance < best.distance:
                best = leg_min
            if leg_min.distance < site.min_clearance_m:
                bad.append(leg_min)
    return best, bad


# ----------------------------------------------------------------------------- scene + coverage
def _extrude(poly: Polygon, zmin: float, zmax: float) -> trimesh.Trimesh:
    m = trimesh.creation.extrude_polygon(poly, zmax - zmin)
    m.apply_translation([0, 0, zmin])
    return m


def scene_mesh(site: Site) -> trimesh.Trimesh:
    parts = []
    for p in site.levels + site.obstacles:
        if p.radius > 0:
            c = trimesh.creation.cylinder(radius=p.radius, height=p.zmax - p.zmin, sections=32)
            c.apply_translation([p.geom.x, p.geom.y, (p.zmin + p.zmax) / 2])
            parts.append(c)
        else:
            polys = getattr(p.geom, "geoms", [p.geom])
            parts.extend(_extrude(g, p.zmin, p.zmax) for g in polys)
    return trimesh.util.concatenate(parts)


def wall_samples(site: Site, step: float = 1.0):
    """Centres (N,3), outward normals (N,3) and areas (N,) of wall cells on a ~1 m grid.

    Cells of a level's wall that lie inside another level's volume are dropped (not wall)."""
    pts, nrm, area = [], [], []
    for lv in site.levels:
        polys = getattr(lv.geom, "geoms", [lv.geom])
        for poly in polys:
            poly = shapely.geometry.polygon.orient(poly, 1.0)  # exterior CCW, holes CW
            for r in [poly.exterior, *poly.interiors]:
                c = np.asarray(r.coords)
                for (x0, y0), (x1, y1) in itertools.pairwise(c):
                    seg_len = math.hypot(x1 - x0, y1 - y0)
                    if seg_len < 1e-6:
                        continue
                    nu = max(1, round(seg_len / step))
                    nv = max(1, round((lv.zmax - lv.zmin) / step))
                    t = (np.arange(nu) + 0.5) / nu
                    z = lv.zmin + (np.arange(nv) + 0.5) / nv * (lv.zmax - lv.zmin)
                    n = np.array([y1 - y0, -(x1 - x0), 0.0]) / seg_len  # outward for CCW exterior / CW hole
                    for tt in t:
                        for zz in z:
                            pts.append([x0 + tt * (x1 - x0), y0 + tt * (y1 - y0), zz])
                            nrm.append(n)
                            area.append(seg_len / nu * (lv.zmax - lv.zmin) / nv)
    pts, nrm, area = np.array(pts), np.array(nrm), np.array(area)
    keep = np.ones(len(pts), bool)
    for lv in site.levels:
        inside = (pts[:, 2] > lv.zmin) & (pts[:, 2] < lv.zmax)
        if inside.any():
            probe = pts[inside] + nrm[inside] * 0.05
            inner = shapely.contains_xy(lv.geom.buffer(-1e-3), probe[:, 0], probe[:, 1])
            idx = np.flatnonzero(inside)[inner]
            keep[idx] = False
    return pts[keep], nrm[keep], area[keep]


@dataclass
class Coverage:
    samples: int
    area: float
    frac_k: float  # area fraction seen by >= K photos
    frac_1: float
    views: np.ndarray
    worst: list  # a few (xyz, views) of under-covered samples


def coverage(
    site: Site,
    photos: list[Photo],
    hfov: float,
    vfov: float,
    k: int = 3,
    max_range: float | None = None,
    max_incidence: float = 70.0,
) -> Coverage:
    mesh = scene_mesh(site)
    ray = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh) if trimesh.ray.has_embree else mesh.ray
    pts, nrm, area = wall_samples(site)
    rng = max_range if max_range is not None else 3 * site.distance_m
    th, tv = math.tan(math.radians(hfov / 2)), math.tan(math.radians(vfov / 2))
    cos_inc = math.cos(math.radians(max_incidence))
    views = np.zeros(len(pts), int)
    cand_o, cand_d, cand_i, cand_len = [], [], [], []
    for ph in photos:
        h, p = math.radians(ph.heading_deg), math.radians(ph.pitch_deg)
        fwd = np.array([math.sin(h) * math.cos(p), math.cos(h) * math.cos(p), math.sin(p)])
        right = np.array([math.cos(h), -math.sin(h), 0.0])
        up = np.cross(right, fwd)
        v = ph.xyz - pts  # sample -> camera
        dist = np.linalg.norm(v, axis=1)
        ok = (dist <= rng) & (dist > 1e-6)
        ok &= np.einsum("ij,ij->i", v, nrm) >= cos_inc * dist  # incidence
        w = -v  # camera -> sample
        zc = w @ fwd
        ok &= zc > 1e-6
        ok &= np.abs(w @ right) <= th * zc
        ok &= np.abs(w @ up) <= tv * zc
        idx = np.flatnonzero(ok)
        if len(idx):
            o = pts[idx] + nrm[idx] * 0.02
            d = ph.xyz - o
            ln = np.linalg.norm(d, axis=1)
            cand_o.append(o)
            cand_d.append(d / ln[:, None])
            cand_i.append(idx)
            cand_len.append(ln)
    if cand_o:
        o, d, idx, ln = map(np.concatenate, (cand_o, cand_d, cand_i, cand_len))
        loc, ri, _ = ray.intersects_location(o, d, multiple_hits=False)
        blocked = np.zeros(len(o), bool)
        if len(ri):
            hd = np.linalg.norm(loc - o[ri], axis=1)
            blocked[ri[hd < ln[ri] - 1e-3]] = True
        np.add.at(views, idx[~blocked], 1)
    tot = area.sum()
    under = np.flatnonzero(views < k)
    worst = [(tuple(np.round(pts[i], 1)), int(views[i])) for i in under[:10]]
    return Coverage(
        len(pts),
        float(tot),
        float(area[views >= k].sum() / tot),
        float(area[views >= 1].sum() / tot),
        views,
        worst,
    )


# ----------------------------------------------------------------------------- baseline
def baseline_photos(site: Site, altitudes: list[float], hfov: float, side_overlap: float = 0.75) -> int:
    """Evenly spaced Structure-Scan-like rings: one ring per altitude on the d offset (courtyard
    rings included), poses every image width x (1 - overlap)."""
    spacing = 2 * site.distance_m * math.tan(math.radians(hfov / 2)) * (1 - side_overlap)
    n = 0
    for z in altitudes:
        fp = unary_union([lv.footprint for lv in site.levels if lv.zmin <= z <= lv.zmax + site.distance_m])
        if fp.is_empty:
            continue
        ring = fp.buffer(site.distance_m, quad_segs=16)
        geoms = getattr(ring, "geoms", [ring])
        n += sum(math.ceil(r.length / spacing) for g in geoms for r in [g.exterior, *g.interiors])
    return n


def in_recesses(site: Site, photos: list[Photo]) -> list[Photo]:
    """The photos that stand in a recess the baseline's rings never enter: a notch narrower than
    2 d, which the ring on the d offset bridges (the morphological closing of the footprint by d,
    less the footprint). The baseline takes no photo there, so it sets no price for them."""
    d = site.distance_m
    fp = unary_union([lv.footprint for lv in site.levels])
    recesses = fp.buffer(d, quad_segs=16).buffer(-d, quad_segs=16).difference(fp)
    return [p for p in photos if recesses.contains(Point(float(p.xyz[0]), float(p.xyz[1])))]


def wall_photos(photos: list[Photo]) -> list[Photo]:
    return [p for p in photos if p.pitch_deg > -80.0]


def clearance_3d(site: Site, flights: list[Flight], step: float = 0.1) -> LegMin:
    """Informational: the true 3-D distance (over tops included) from legs sampled every
    ``step`` metres to every prism."""
    best = LegMin(math.inf, "", "", "", (0, 0, 0))
    for f in flights:
        for (a, da), (b, db) in zip(f.points[:-1], f.points[1:], strict=False):
            n = max(2, math.ceil(np.linalg.norm(b - a) / step) + 1)
            samples = a + (b - a) * np.linspace(0, 1, n)[:, None]
            for p in site.levels + site.obstacles:
                dh = shapely.distance(p.geom, shapely.points(samples[:, :2])) - p.radius
                if p.radius == 0:
                    dh = np.where(shapely.contains_xy(p.geom, samples[:, 0], samples[:, 1]), 0.0, dh)
                dh = np.maximum(dh, 0.0)
                dz = np.maximum.reduce([np.zeros(n), samples[:, 2] - p.zmax, p.zmin - samples[:, 2]])
                d = np.hypot(dh, dz)
                i = int(np.argmin(d))
                if d[i] < best.distance:
                    best = LegMin(
                        float(d[i]), f.name, f"{da} -> {db}", p.name, tuple(np.round(samples[i], 2))
                    )
    return best
