"""Crowded DSM sites made on the fly for the acceptance tests: shapes the planner was not tuned on.

Each is what nadir photogrammetry gives of a city block: a 0.5 m heightfield mesh, open at its
border, holding the target, 6-8 tree crowns 1-4 m from its walls, two neighbours a few metres
away, a gently rolling ground and 5 cm of noise. The target is a declared footprint (holes are
courtyards), turned by a seeded angle. Independent of the project: lon/lat through our own
azimuthal-equidistant frame, like make_sites.py.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import shapely.affinity
import trimesh
from pyproj import Transformer

LAT0, LON0 = 52.37, 4.89


@dataclass(frozen=True)
class Spec:
    """A generated site: its target's shape and height, and the gaps round it (m)."""

    shape: str
    seed: int
    height_m: float
    tree_gap_m: tuple[float, float]
    neighbour_gap_m: tuple[float, float]


SHAPES = {
    # a 28 x 24 m block round a 12 x 8 m courtyard: too narrow for the 7 m offset path
    "courtyard": lambda: shapely.box(-14, -12, 14, 12).difference(shapely.box(-6, -4, 6, 4)),
    "T": lambda: shapely.union_all([shapely.box(-16, 2, 16, 9), shapely.box(-4, -14, 4, 2)]),
}

SPECS = {
    "gen-courtyard": Spec("courtyard", 31, 12.0, (1.0, 4.0), (3.0, 6.0)),
    "gen-t-block": Spec("T", 32, 7.0, (1.0, 2.5), (2.0, 4.0)),
}


def _ground(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    return 0.5 * np.sin(x / 13.0 + seed) * np.cos(y / 17.0) + 0.004 * x


def _trees(
    footprint: shapely.Geometry, spec: Spec, rng: np.random.Generator
) -> list[tuple[float, float, float, float]]:
    """(x, y, crown radius, height) of crowns whose edge stands tree_gap_m from the walls, outside."""
    hull = shapely.Polygon(footprint.exterior)  # never in a courtyard: that is its own problem
    out = []
    for _ in range(8):
        for _try in range(80):
            p = shapely.Point(rng.uniform(-35, 35), rng.uniform(-35, 35))
            r = rng.uniform(1.8, 3.2)
            if not hull.contains(p) and spec.tree_gap_m[0] + r <= hull.distance(p) <= spec.tree_gap_m[1] + r:
                out.append((p.x, p.y, r, rng.uniform(8.0, 15.0)))
                break
    return out


def _neighbours(
    footprint: shapely.Geometry, spec: Spec, rng: np.random.Generator
) -> list[tuple[shapely.Polygon, float]]:
    out: list[tuple[shapely.Polygon, float]] = []
    for _ in range(2):
        side = rng.uniform(0, 2 * math.pi)
        u = np.array([math.cos(side), math.sin(side)])
        c = np.asarray(footprint.centroid.coords[0]) + 40 * u
        w = rng.uniform(8, 14)
        nb = shapely.box(c[0] - w, c[1] - w / 2, c[0] + w, c[1] + w / 2)
        nb = shapely.affinity.translate(
            nb, *(-(footprint.distance(nb) - rng.uniform(*spec.neighbour_gap_m)) * u)
        )
        if nb.distance(footprint) >= 1.0 and not any(nb.intersects(o) for o, _ in out):
            out.append((nb, rng.uniform(10.0, 22.0)))
    return out


def _heightfield(zz: np.ndarray, axis: np.ndarray) -> trimesh.Trimesh:
    xx, yy = np.meshgrid(axis, axis)
    n = len(axis)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return trimesh.Trimesh(np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()]), faces, process=False)


def write_site(name: str, folder: Path) -> Path:
    """Write the site ``name`` of ``SPECS`` into ``folder``; returns its site.yaml."""
    spec = SPECS[name]
    rng = np.random.default_rng(spec.seed)
    footprint = shapely.affinity.rotate(SHAPES[spec.shape](), rng.uniform(0, 90), origin=(0, 0))
    edge = shapely.get_coordinates(shapely.segmentize(footprint.exterior, 0.25))
    base = float(_ground(edge[:, 0], edge[:, 1], spec.seed).min())
    trees, neighbours = _trees(footprint, spec, rng), _neighbours(footprint, spec, rng)
    axis = np.arange(-70.0, 70.25, 0.5)
    xx, yy = np.meshgrid(axis, axis)
    zz = _ground(xx, yy, spec.seed) - base
    zz = np.where(shapely.contains_xy(footprint, xx, yy), spec.height_m, zz)
    for nb, h in neighbours:
        zz = np.where(shapely.contains_xy(nb, xx, yy), np.maximum(zz, h), zz)
    for tx, ty, r, h in trees:
        d = np.hypot(xx - tx, yy - ty)
        crown = 0.35 * h + 0.65 * h * np.sqrt(np.clip(1 - (d / r) ** 2, 0, 1))
        zz = np.where(d <= r, np.maximum(zz, crown), zz)
    zz = zz + rng.normal(0.0, 0.05, zz.shape)
    folder.mkdir(parents=True, exist_ok=True)
    _heightfield(zz, axis).export(folder / "dsm.obj")
    to_ll = Transformer.from_crs(
        f"+proj=aeqd +lat_0={LAT0} +lon_0={LON0} +datum=WGS84 +units=m", "EPSG:4326", always_xy=True
    )
    rings = [footprint.exterior, *footprint.interiors]
    coords = [[list(to_ll.transform(x, y)) for x, y in np.asarray(r.coords)] for r in rings]
    feature = {
        "type": "Feature",
        "properties": {"height": spec.height_m, "name": name},
        "geometry": {"type": "Polygon", "coordinates": coords},
    }
    (folder / "building.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    site = folder / "site.yaml"
    site.write_text(
        f"name: {name}\norigin: {{lat: {LAT0}, lon: {LON0}, alt: 5.0}}\nbuilding: building.geojson\n"
        "mesh: dsm.obj\ncamera: {preset: dji-mavic-3}\ndrone: {flight_time_s: 1500, battery_reserve: 0.25}\n"
        "plan: {k: 3, distance_m: 7, min_clearance_m: 2, gps_error_m: 1.0}\n",
        encoding="utf-8",
    )
    return site


if __name__ == "__main__":
    import sys

    for site_name in sys.argv[2:] or SPECS:
        print(write_site(site_name, Path(sys.argv[1]) / site_name))
