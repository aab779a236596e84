"""Building sites drawn from a seed, for acceptance runs on sites no one has looked at before.

``write_site(seed, folder)`` draws one site from ``numpy.random.default_rng(seed)`` and writes it
as a site file the planner reads (site.yaml + GeoJSON, and a DSM mesh for half of them):

* the target's footprint: box, L, U, T, a closed courtyard or a tower (a small footprint 25-45 m
  tall), each with random dimensions, turned by a random angle; 5-18 m tall otherwise;
* trees whose crown edge stands 1-6 m from the walls (2-7 of them, crowns r 1.5-3 m, 6-15 m
  tall), and 0-2 neighbours 3-8 m away, 6-22 m tall;
* either declared obstacles on flat ground (trees as points with a radius, neighbours as
  prisms), or, like nadir photogrammetry gives it, only a 0.5 m heightfield mesh holding the
  target, the crowns, the neighbours and a ground that slopes by up to 10 % plus 5 cm of noise.

Independent of the project: lon/lat through our own azimuthal-equidistant frame (pyproj), like
make_sites.py and dsm_sites.py. ``describe(seed)`` says in one line what a seed draws.

    .venv/bin/python tests/acceptance/random_sites.py OUT_DIR SEED [SEED ...]
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely
import shapely.affinity
import trimesh
from pyproj import Transformer

LAT0, LON0 = 48.137, 11.575
SHAPES = ("box", "L", "U", "T", "courtyard", "tower")
CELL_M = 0.5
TREE_GAP_M = (1.0, 6.0)
NEIGHBOUR_GAP_M = (3.0, 8.0)
MAX_GRADE = 0.10


@dataclass(frozen=True)
class Tree:
    x: float
    y: float
    radius_m: float
    height_m: float


@dataclass(frozen=True)
class Drawn:
    """Everything one seed draws, in local metres (x east, y north, z up from the lowest ground)."""

    seed: int
    shape: str
    footprint: shapely.Polygon
    height_m: float
    trees: tuple[Tree, ...]
    neighbours: tuple[tuple[shapely.Polygon, float], ...]
    dsm: bool
    grade: tuple[float, float]  # ground slope in x and y (rise over run); 0 without a DSM
    camera: str
    distance_m: float


def _shape(kind: str, rng: np.random.Generator) -> shapely.Polygon:
    """A footprint of the given kind centred near the origin, with random dimensions."""
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    if kind == "box":
        return shapely.box(-u(5, 15), -u(4, 10), u(5, 15), u(4, 10))
    if kind == "tower":
        return shapely.box(-u(5, 9), -u(5, 9), u(5, 9), u(5, 9))
    w, d, arm = u(20, 36), u(16, 28), u(7, 12)
    if kind == "L":
        return shapely.union_all([shapely.box(0, 0, w, arm), shapely.box(0, 0, arm, d)])
    if kind == "U":
        return shapely.union_all(
            [shapely.box(0, 0, w, arm), shapely.box(0, 0, arm, d), shapely.box(w - arm, 0, w, d)]
        )
    if kind == "T":
        return shapely.union_all(
            [shapely.box(0, d - arm, w, d), shapely.box(w / 2 - arm / 2, 0, w / 2 + arm / 2, d)]
        )
    court_w, court_d = u(8, 18), u(8, 16)  # courtyard
    outer = shapely.box(0, 0, court_w + 2 * arm, court_d + 2 * arm)
    return outer.difference(shapely.box(arm, arm, arm + court_w, arm + court_d))


def _trees(footprint: shapely.Polygon, rng: np.random.Generator) -> tuple[Tree, ...]:
    """2-7 crowns outside the footprint's hull, crown edge TREE_GAP_M from the walls."""
    hull = shapely.Polygon(footprint.exterior)
    x0, y0, x1, y1 = hull.bounds
    out: list[Tree] = []
    for _ in range(int(rng.integers(2, 8))):
        for _try in range(100):
            r = float(rng.uniform(1.5, 3.0))
            p = shapely.Point(rng.uniform(x0 - 12, x1 + 12), rng.uniform(y0 - 12, y1 + 12))
            gap = hull.distance(p) - r
            clear_of_others = all(math.hypot(p.x - t.x, p.y - t.y) > r + t.radius_m + 0.5 for t in out)
            if not hull.contains(p) and TREE_GAP_M[0] <= gap <= TREE_GAP_M[1] and clear_of_others:
                out.append(Tree(p.x, p.y, r, float(rng.uniform(6.0, 15.0))))
                break
    return tuple(out)


def _neighbours(
    footprint: shapely.Polygon, trees: tuple[Tree, ...], rng: np.random.Generator
) -> tuple[tuple[shapely.Polygon, float], ...]:
    """0-2 box neighbours NEIGHBOUR_GAP_M from the footprint, clear of the trees and each other."""
    out: list[tuple[shapely.Polygon, float]] = []
    crowns = shapely.union_all([shapely.Point(t.x, t.y).buffer(t.radius_m + 0.5) for t in trees])
    centre = np.asarray(footprint.centroid.coords[0])
    for _ in range(int(rng.integers(0, 3))):
        angle = float(rng.uniform(0, 2 * math.pi))
        direction = np.array([math.cos(angle), math.sin(angle)])
        w, d = float(rng.uniform(8, 16)), float(rng.uniform(6, 12))
        c = centre + 60 * direction
        nb = shapely.box(c[0] - w / 2, c[1] - d / 2, c[0] + w / 2, c[1] + d / 2)
        gap = float(rng.uniform(*NEIGHBOUR_GAP_M))
        nb = shapely.affinity.translate(nb, *(-(footprint.distance(nb) - gap) * direction))
        if (
            nb.distance(footprint) >= 2.5
            and not nb.intersects(crowns)
            and not any(nb.intersects(o) for o, _ in out)
        ):
            out.append((nb, float(rng.uniform(6.0, 22.0))))
    return tuple(out)


def draw(seed: int) -> Drawn:
    """The site a seed stands for (the same seed always draws the same site)."""
    rng = np.random.default_rng(seed)
    kind = SHAPES[int(rng.integers(len(SHAPES)))]
    shape = _shape(kind, rng)
    shape = shapely.affinity.translate(shape, *(-np.asarray(shape.centroid.coords[0])))
    footprint = shapely.affinity.rotate(shape, float(rng.uniform(0, 180)), origin=(0, 0))
    height = float(rng.uniform(25.0, 45.0) if kind == "tower" else rng.uniform(5.0, 18.0))
    trees = _trees(footprint, rng)
    neighbours = _neighbours(footprint, trees, rng)
    dsm = bool(rng.random() < 0.5)
    grade = (
        (float(rng.uniform(-MAX_GRADE, MAX_GRADE)), float(rng.uniform(-MAX_GRADE, MAX_GRADE)))
        if dsm
        else (0.0, 0.0)
    )
    camera = "dji-mavic-3" if rng.random() < 0.5 else "dji-phantom-4-pro"
    distance = float(rng.choice([7.0, 8.0, 10.0]))
    return Drawn(seed, kind, footprint, height, trees, neighbours, dsm, grade, camera, distance)


def describe(seed: int) -> str:
    """One line naming what ``seed`` draws (printed beside a failure)."""
    d = draw(seed)
    x0, y0, x1, y1 = d.footprint.bounds
    ground = (
        f"DSM, grade {100 * d.grade[0]:+.0f} / {100 * d.grade[1]:+.0f} %"
        if d.dsm
        else "declared obstacles, flat"
    )
    return (
        f"seed {seed}: {d.shape} {x1 - x0:.0f} x {y1 - y0:.0f} m, {d.height_m:.1f} m tall; "
        f"{len(d.trees)} trees, "
        f"{len(d.neighbours)} neighbours; {ground}; {d.camera}, distance {d.distance_m:g} m"
    )


# ----------------------------------------------------------------------------- writing the files
def _to_ll() -> Transformer:
    return Transformer.from_crs(
        f"+proj=aeqd +lat_0={LAT0} +lon_0={LON0} +datum=WGS84 +units=m", "EPSG:4326", always_xy=True
    )


def _rings(poly: shapely.Polygon, to_ll: Transformer) -> list[list[list[float]]]:
    rings = [poly.exterior, *poly.interiors]
    return [[[round(c, 9) for c in to_ll.transform(x, y)] for x, y in np.asarray(r.coords)] for r in rings]


def _feature(geometry: dict, **props: object) -> dict:
    return {"type": "Feature", "properties": props, "geometry": geometry}


def _collection(features: list[dict]) -> str:
    return json.dumps({"type": "FeatureCollection", "features": features})


def _ground(d: Drawn, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return d.grade[0] * x + d.grade[1] * y + 0.3 * np.sin(x / 11.0 + d.seed) * np.cos(y / 13.0)


def _heightfield(d: Drawn, base: float) -> trimesh.Trimesh:
    """The DSM: ground, target, neighbours and crowns as one 0.5 m heightfield, open at its border."""
    rng = np.random.default_rng(d.seed + 1)
    x0, y0, x1, y1 = d.footprint.buffer(45.0).bounds
    ax, ay = np.arange(x0, x1 + CELL_M, CELL_M), np.arange(y0, y1 + CELL_M, CELL_M)
    xx, yy = np.meshgrid(ax, ay)
    zz = _ground(d, xx, yy) - base
    zz = np.where(shapely.contains_xy(d.footprint, xx, yy), d.height_m, zz)
    for nb, h in d.neighbours:  # heights above the ground they stand on
        inside = shapely.contains_xy(nb, xx, yy)
        zz = np.where(inside, np.maximum(zz, h + zz[inside].min()), zz)
    for t in d.trees:
        r = np.hypot(xx - t.x, yy - t.y)
        foot = float(_ground(d, np.array([t.x]), np.array([t.y]))[0]) - base
        crown = foot + t.height_m * (0.35 + 0.65 * np.sqrt(np.clip(1 - (r / t.radius_m) ** 2, 0, 1)))
        zz = np.where(r <= t.radius_m, np.maximum(zz, crown), zz)
    zz = zz + rng.normal(0.0, 0.05, zz.shape)
    ny, nx = zz.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, e = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, e])])
    return trimesh.Trimesh(np.column_stack([xx.ravel(), yy.ravel(), zz.ravel()]), faces, process=False)


def write_site(seed: int, folder: Path) -> Path:
    """Write the site of ``seed`` into ``folder`` (created); returns its site.yaml."""
    d = draw(seed)
    to_ll = _to_ll()
    folder.mkdir(parents=True, exist_ok=True)
    polygon = lambda p: {"type": "Polygon", "coordinates": _rings(p, to_ll)}  # noqa: E731
    target = _feature(polygon(d.footprint), name=f"random-{seed}", height=round(d.height_m, 2))
    lines = [
        f"# drawn by tests/acceptance/random_sites.py: {describe(seed)}",
        f"name: random-{seed}",
        "building: building.geojson",
    ]
    if d.dsm:
        edge = shapely.get_coordinates(shapely.segmentize(d.footprint.exterior, 0.25))
        ground = _ground(d, edge[:, 0], edge[:, 1])
        base = float(ground.min())
        # the roof stands at least 4 m over the highest ground at the walls
        d = replace(d, height_m=max(d.height_m, float(ground.max() - base) + 4.0))
        target = _feature(polygon(d.footprint), name=f"random-{seed}", height=round(d.height_m, 2))
        _heightfield(d, base).export(folder / "dsm.obj")
        lines += [f"origin: {{lat: {LAT0}, lon: {LON0}, alt: 20.0}}", "mesh: dsm.obj"]
    else:
        obstacles = [
            _feature(
                {"type": "Point", "coordinates": list(to_ll.transform(t.x, t.y))},
                natural="tree",
                name=f"tree {i}",
                radius=round(t.radius_m, 2),
                height=round(t.height_m, 2),
            )
            for i, t in enumerate(d.trees)
        ] + [
            _feature(polygon(nb), building="yes", name=f"neighbour {i}", height=round(h, 2))
            for i, (nb, h) in enumerate(d.neighbours)
        ]
        (folder / "obstacles.geojson").write_text(_collection(obstacles), encoding="utf-8")
        lines += [f"origin: {{lat: {LAT0}, lon: {LON0}, alt: 20.0}}", "obstacles: obstacles.geojson"]
    (folder / "building.geojson").write_text(_collection([target]), encoding="utf-8")
    lines += [
        f"camera: {{preset: {d.camera}}}",
        "drone: {flight_time_s: 1500, battery_reserve: 0.25}",
        f"plan: {{k: 3, distance_m: {d.distance_m:g}, min_clearance_m: 2, gps_error_m: 1.0}}",
    ]
    (folder / "site.yaml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder / "site.yaml"


if __name__ == "__main__":
    if len(sys.argv) < 3:
        print(__doc__.splitlines()[-1].strip(), file=sys.stderr)
        raise SystemExit(2)
    for arg in sys.argv[2:]:
        print(write_site(int(arg), Path(sys.argv[1]) / f"random-{arg}"))
