"""Planning benchmark: per site and per mission, the time of each stage, and the solvers against the bound.

Run: ``.venv/bin/python benchmarks/bench_planning.py [--quick]``. Prints, for every example site
and a synthetic 12-storey tower with trees, the per-mission stage times (obstacle map, safe path,
visibility, optimisation, legs) and the total, then, on every example wall level, the K-coverage
deficit U of greedy, GA and exact at the paper's N with HiGHS's proven bound, and the default
min-photos solver's photo count against greedy cover. Last, the wall time of the whole
``archcapture plan`` command (a fresh process: imports, planning, outputs, report with pictures
and the 3-D check, the 3-D view) next to the planning time, per site. Targets (issue 3): < 1 s per
mission with the default solver on 2 cores; greedy within 1 % of exact. Issue 12: the tower's
``archcapture plan`` <= 10 s on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missions.geodesy import LocalFrame  # noqa: E402
from missions.model import Camera, DroneLimits, PlanSettings  # noqa: E402
from planning.pipeline import plan_details  # noqa: E402
from planning.wall_missions import photo_count  # noqa: E402
from planning.scene import Level, Obstacle, Scene, load_scene  # noqa: E402
from planning.solvers import _greedy_cover, demand, solve_exact, solve_ga, solve_greedy  # noqa: E402

STAGES = ("obstacle_map", "safe_path", "visibility", "optimisation", "legs")


def tower_scene() -> Scene:
    """12 storeys (3 m each) on a 32 x 22 m footprint with an L wing, trees and a neighbour 7 m away."""
    body = shapely.union_all([shapely.box(0, 0, 32, 22), shapely.box(0, 0, 12, 34)])
    trees = [shapely.Point(x, y).buffer(2.0) for x, y in ((16, -8), (40, 11), (-8, 28))]
    obstacles = [Obstacle(t, 0.0, 14.0, "tree") for t in trees]
    obstacles.append(Obstacle(shapely.box(19, 29, 45, 50), 0.0, 20.0, "neighbour"))
    return Scene(
        name="tower-12",
        site_file="(synthetic)",
        frame=LocalFrame(60.17, 24.93, 10.0),
        levels=(Level(body, 0.0, 36.0, "tower"),),
        building_mesh=None,
        site_mesh=None,
        obstacles=tuple(obstacles),
        takeoff_xy=None,
        camera=Camera(name="p4p", hfov_deg=73.7, vfov_deg=53.1, image_width_px=5472, image_height_px=3648),
        drone=DroneLimits(),
        plan=PlanSettings(),
    )


def write_tower_site(folder: Path) -> Path:
    """The tower as a site file (GeoJSON in lon/lat, site.yaml), for timing the CLI on it."""
    scene = tower_scene()
    frame = scene.frame

    def feature(geom: shapely.Polygon, height_m: float, label: str) -> dict[str, object]:
        xy = shapely.get_coordinates(geom.exterior)
        lat, lon = frame.to_wgs84(xy[:, 0], xy[:, 1])
        ring = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
        geometry = {"type": "Polygon", "coordinates": [ring]}
        return {"type": "Feature", "properties": {"height": height_m, "name": label}, "geometry": geometry}

    def collection(solids: tuple[Level | Obstacle, ...]) -> str:
        feats = [feature(s.footprint, s.height_m, s.label) for s in solids]  # type: ignore[arg-type]
        return json.dumps({"type": "FeatureCollection", "features": feats})

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "building.geojson").write_text(collection(scene.levels), encoding="utf-8")
    (folder / "obstacles.geojson").write_text(collection(scene.obstacles), encoding="utf-8")
    cam = scene.camera
    (folder / "site.yaml").write_text(
        f"name: {scene.name}\n"
        f"origin: {{lat: {frame.latitude_deg}, lon: {frame.longitude_deg}, alt: {frame.altitude_amsl_m}}}\n"
        "building: building.geojson\nobstacles: obstacles.geojson\n"
        f"camera: {{hfov_deg: {cam.hfov_deg}, vfov_deg: {cam.vfov_deg}}}\n",
        encoding="utf-8",
    )
    return folder / "site.yaml"


# The sites timed: the example site files, then the tower written to a temporary folder.
# (the district tile of many buildings has its own benchmark, bench_district.py)
EXAMPLE_SITES = sorted(
    p for p in (ROOT / "examples" / "sites").glob("*/site.yaml") if p.parent.name != "helsinki-district"
)
TOWER = "tower-12"


def site_files(tmp: Path) -> list[Path]:
    return [*EXAMPLE_SITES, write_tower_site(tmp / TOWER)]


def scenes(tmp: Path) -> list[Scene]:
    return [load_scene(str(p)) for p in site_files(tmp)]


def cli_wall_s(site: Path, out: Path, *extra: str) -> tuple[float, float]:
    """Wall time and CPU time (user + sys, its drawing process included) of ``archcapture plan``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    command = [sys.executable, "-m", "archcapture", "plan", str(site), "-o", str(out), "--no-progress"]
    subprocess.run([*command, *extra], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def _median(runs: list[tuple[float, float]]) -> tuple[float, float]:
    return sorted(r[0] for r in runs)[len(runs) // 2], sorted(r[1] for r in runs)[len(runs) // 2]


def cli_table(sites: list[Path], planning_s: dict[str, float], tmp: Path, repeats: int) -> None:
    """The whole command's wall time (what a user waits) and CPU time (what the load cannot change)."""
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\n## archcapture plan (median of {repeats}, a fresh process each; load average {load})")
    head = ("site", "planning s", "plan wall s", "plan CPU s", "--report none wall s")
    print(f"{head[0]:20s} {head[1]:>10s} {head[2]:>11s} {head[3]:>10s} {head[4]:>20s}")
    for site in sites:
        name = load_scene(str(site)).name
        wall, cpu = _median([cli_wall_s(site, tmp / f"out-{name}") for _ in range(repeats)])
        runs = [cli_wall_s(site, tmp / f"none-{name}", "--report", "none") for _ in range(repeats)]
        bare, _ = _median(runs)
        print(f"{name:20s} {planning_s[name]:10.2f} {wall:11.2f} {cpu:10.2f} {bare:20.2f}")


def stage_table(scene: Scene, planning_s: dict[str, float]) -> object:
    t0 = time.perf_counter()
    details = plan_details(scene)
    total = time.perf_counter() - t0
    planning_s[scene.name] = total
    survey = details.survey
    print(
        f"\n## {scene.name}: {len(survey.missions)} missions, {len(survey.photo_ids)} photos, total {total:.2f} s"
    )
    print(
        f"{'mission':10s} {'alt m':>6s} {'photos':>6s} "
        + " ".join(f"{s:>12s}" for s in STAGES)
        + f" {'sum s':>7s}"
    )
    worst = 0.0
    for m in survey.missions:
        t = m.stats.stage_times_s
        s = sum(t.values())
        worst = max(worst, s)
        print(
            f"{m.id:10s} {m.altitude_m:6.1f} {m.stats.photo_count:6d} "
            + " ".join(f"{t.get(k, 0.0):12.3f}" for k in STAGES)
            + f" {s:7.3f}"
        )
    print(f"slowest mission {worst:.3f} s; survey {total:.2f} s (includes take-off choice and the roof)")
    return details


def solver_table(scene: Scene, details: object, quick: bool) -> None:
    print(
        f"\n### solvers on {scene.name} (N = half the paper's N, a budget where the solvers differ; U = K-coverage deficit; bound = HiGHS proven lower bound; gap in % of K x patches)"
    )
    print(
        f"{'mission':10s} {'N':>4s} {'greedy U':>9s} {'ga U':>7s} {'exact U':>8s} {'bound':>7s} {'greedy gap %':>12s} "
        f"{'min-photos':>10s} {'greedy cover':>12s} {'t greedy':>8s} {'t exact':>8s}"
    )
    k = scene.plan.k
    for mid, wp in list(details.walls.items())[: (3 if quick else None)]:
        a = wp.visibility
        n = (
            photo_count(scene, wp.safe.length_m) // 2
        )  # a tighter budget than the paper's N, where solvers differ
        g = solve_greedy(a, n, k)
        ga = solve_ga(
            a,
            n,
            k,
            s_m=wp.cands.s_m,
            pos_index=wp.cands.pos_index,
            n_headings=len(wp.cands.headings) // len(wp.cands.positions),
            seed=0,
            time_limit_s=5,
        )
        ex = solve_exact(a, n, k, time_limit_s=5 if quick else 20)
        bound = ex.lower_bound_u if ex.lower_bound_u is not None else float("nan")
        tau = a.shape[1] * k
        gap = 100.0 * (g.deficit_u - bound) / tau
        cover = len(_greedy_cover(a, demand(a, k)))
        print(
            f"{mid:10s} {n:4d} {g.deficit_u:9.0f} {ga.deficit_u:7.0f} {ex.deficit_u:8.0f} {bound:7.1f} {gap:12.2f} "
            f"{len(wp.selection.chosen):10d} {cover:12d} {g.time_s:8.3f} {ex.time_s:8.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer solver rows, shorter exact time limit")
    parser.add_argument("--cli-only", action="store_true", help="only the archcapture plan wall times")
    parser.add_argument("--repeats", type=int, default=3, help="CLI runs per site (the median is shown)")
    args = parser.parse_args()
    planning_s: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-planning-") as tmp:
        for scene in scenes(Path(tmp)):
            details = stage_table(scene, planning_s)
            if not args.cli_only:
                solver_table(scene, details, args.quick)
        cli_table(site_files(Path(tmp)), planning_s, Path(tmp), args.repeats)


if __name__ == "__main__":
    main()
