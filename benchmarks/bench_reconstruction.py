"""Reconstruction benchmark: archcapture's plan against an evenly spaced scan and a nadir grid, by real SfM.

Run: ``.venv/bin/python benchmarks/bench_reconstruction.py [--sites synthetic-box,synthetic-setback]
[--width 1200] [--json] [--keep DIR]``. For every site it renders the photos of three plans of the
ground truth (``reconstruction.render``), reconstructs them with pycolmap (``reconstruction.sfm``)
and measures them (``reconstruction.measure``):

* ``archcapture``: the planner's survey (wall layers and the roof grid);
* ``uniform``: QGroundControl-Structure-Scan style, the paper's N photos per layer evenly spaced on
  the plain offset loop at the same distance and altitudes (``planning.evaluate.baseline_photos``),
  plus the same roof grid as archcapture's, so the two differ only on the walls;
* ``nadir``: the paper's baseline, a nadir lawnmower at the roof mission's height with the roof
  mission's overlaps, over the building grown by the flight distance.

Flight time is estimated the same way for all three (legs at cruise speed, a stop and hold per
photo) so that the figures compare plans, not estimators. Goals (issue 11): archcapture's
completeness >= uniform's with <= 60 % of its photos; accuracy >= 2x better than nadir.
With ``--json`` one JSON object is printed:
``{"sites": {SITE: {PLAN: {"photos", "registered", "accuracy_mean_m", "accuracy_rms_m", "completeness",
...}}}}``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from missions.model import MissionKind, Survey  # noqa: E402
from planning.evaluate import baseline_photos  # noqa: E402
from planning.pipeline import plan_survey  # noqa: E402
from planning.scene import Scene, load_scene  # noqa: E402
from reconstruction.pipeline import DEFAULT_WIDTH_PX, reconstruct_poses, survey_poses  # noqa: E402
from reconstruction.render import PhotoPose  # noqa: E402
from reconstruction.report import ReconstructionReport  # noqa: E402
from reconstruction.truth import load_truth  # noqa: E402

SITES = {
    "synthetic-box": ROOT / "examples/sites/synthetic-box/site.yaml",  # a tree on the offset path
    "synthetic-setback": ROOT / "examples/sites/synthetic-setback/site.yaml",  # a neighbour 7 m away
}
PLANS = ("archcapture", "uniform", "nadir")


def roof_poses(survey: Survey) -> list[PhotoPose]:
    """The roof mission's photos of a survey (shared by archcapture's and the uniform plan)."""
    return survey_poses(survey, kinds={MissionKind.ROOF})


def uniform_poses(scene: Scene, survey: Survey) -> list[PhotoPose]:
    """Evenly spaced layers (Structure Scan style) plus archcapture's roof grid."""
    walls = [
        PhotoPose(f"u{i:04d}.jpg", np.array([p.x, p.y, p.z]), p.heading_deg, p.pitch_deg)
        for i, p in enumerate(baseline_photos(scene))
    ]
    return walls + roof_poses(survey)


def nadir_poses(scene: Scene, survey: Survey) -> list[PhotoPose]:
    """A nadir lawnmower at the roof mission's height over the building grown by the flight distance."""
    roof = [m for m in survey.missions if m.kind is MissionKind.ROOF]
    height = roof[0].altitude_m if roof else scene.building_top_m + scene.plan.roof_height_above_m
    above = height - scene.building_top_m  # overlaps are kept on the roof, as the roof mission does
    cam, plan = scene.camera, scene.plan
    across = 2 * above * math.tan(math.radians(cam.hfov_deg) / 2) * (1 - plan.roof_side_overlap)
    along = 2 * above * math.tan(math.radians(cam.vfov_deg) / 2) * (1 - plan.roof_front_overlap)
    from shapely import union_all

    area = union_all([lv.footprint for lv in scene.levels]).buffer(plan.distance_m)
    x0, y0, x1, y1 = area.bounds
    poses: list[PhotoPose] = []
    xs = np.arange(x0, x1 + across / 2, across)
    for line, x in enumerate(xs):
        ys = np.arange(y0, y1 + along / 2, along)
        for y in ys if line % 2 == 0 else ys[::-1]:
            poses.append(PhotoPose(f"n{len(poses):04d}.jpg", np.array([x, y, height]), 0.0, -90.0))
    return poses


def flight_time_s(poses: list[PhotoPose], survey: Survey) -> float:
    """Legs between photos at cruise speed plus a stop and hold per photo (one estimator for all plans)."""
    drone = survey.drone
    path = np.array([p.position for p in poses])
    legs = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0
    return legs / drone.cruise_speed_m_s + len(poses) * (drone.photo_hold_s + drone.waypoint_overhead_s)


def run_site(name: str, site: Path, width_px: int, keep: Path) -> dict[str, ReconstructionReport]:
    scene = load_scene(site)
    survey = plan_survey(scene)
    truth = load_truth(site)
    plans = {
        "archcapture": survey_poses(survey),
        "uniform": uniform_poses(scene, survey),
        "nadir": nadir_poses(scene, survey),
    }
    reports = {}
    for plan, poses in plans.items():
        t0 = time.perf_counter()
        report = reconstruct_poses(
            truth, survey.camera, poses, keep / name / plan, width_px=width_px, poses_from=plan
        )
        reports[plan] = report.model_copy(
            update={
                "times_s": {
                    **report.times_s,
                    "total_s": round(time.perf_counter() - t0, 1),
                    "flight_s": round(flight_time_s(poses, survey), 0),
                }
            }
        )
        print(f"  {name} {plan}: {len(poses)} photos, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return reports


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _cm(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def table(results: dict[str, dict[str, ReconstructionReport]]) -> str:
    head = (
        "| site | plan | photos | flight (est.) | registered | models (sizes) | camera error median | "
        "accuracy mean / RMS / p95 / median (cm) | surface to points mean (cm) | "
        "completeness wall / roof / all |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for site, plans in results.items():
        for plan, r in plans.items():
            rows.append(
                f"| {site} | {plan} | {r.photos} | {r.times_s['flight_s'] / 60:.1f} min | "
                f"{_pct(r.registered)} | "
                f"{r.models} ({', '.join(map(str, r.model_sizes))}) | {_cm(r.camera_error_median_m)} cm | "
                f"{_cm(r.accuracy_mean_m)} / {_cm(r.accuracy_rms_m)} / {_cm(r.accuracy_p95_m)} / "
                f"{_cm(r.accuracy_median_m)} | {_cm(r.surface_distance_mean_m)} | "
                f"{_pct(r.completeness_wall)} / {_pct(r.completeness_roof)} / "
                f"{_pct(r.completeness)} |"
            )
    return "\n".join(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sites", default=",".join(SITES), help="comma-separated: " + ", ".join(SITES))
    parser.add_argument("--width", type=int, default=DEFAULT_WIDTH_PX, help="rendered image width in px")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--keep", type=Path, default=None, help="keep photos and models in this new folder")
    parser.add_argument("--from-json", type=Path, default=None, help="print the table of a saved --json run")
    args = parser.parse_args()
    if args.from_json is not None:
        saved = json.loads(args.from_json.read_text(encoding="utf-8"))["sites"]
        results = {
            s: {p: ReconstructionReport.model_validate(r) for p, r in ps.items()} for s, ps in saved.items()
        }
        print(table(results))
        summary(results)
        return 0
    names = [s for s in args.sites.split(",") if s]
    unknown = [s for s in names if s not in SITES]
    if unknown:
        print(
            f"bench_reconstruction: error: unknown site {unknown[0]}; valid: {', '.join(SITES)}",
            file=sys.stderr,
        )
        return 2
    with tempfile.TemporaryDirectory(prefix="bench-recon-") as tmp:
        keep = args.keep or Path(tmp)
        results = {name: run_site(name, SITES[name], args.width, keep) for name in names}
    if args.json:
        out = {
            "sites": {site: {p: r.model_dump() for p, r in plans.items()} for site, plans in results.items()}
        }
        print(json.dumps(out, indent=1))
        return 0
    print(table(results))
    summary(results)
    return 0


def summary(results: dict[str, dict[str, ReconstructionReport]]) -> None:
    """The two goals of the issue, site by site."""
    for site, plans in results.items():
        a, u, n = (plans[p] for p in PLANS)
        ratio = a.photos / u.photos
        print(
            f"\n{site}: archcapture uses {100 * ratio:.0f} % of the uniform plan's photos (goal <= 60 %); "
            f"completeness {_pct(a.completeness)} vs {_pct(u.completeness)} (goal >=)"
        )
        if a.surface_distance_mean_m and n.surface_distance_mean_m:
            print(
                f"{site}: surface-to-points mean nadir / archcapture = "
                f"{n.surface_distance_mean_m / a.surface_distance_mean_m:.1f}x"
            )
        if a.accuracy_mean_m and n.accuracy_mean_m:
            print(
                f"{site}: accuracy mean nadir / archcapture = "
                f"{n.accuracy_mean_m / a.accuracy_mean_m:.1f}x (goal >= 2x)"
            )


if __name__ == "__main__":
    raise SystemExit(main())
