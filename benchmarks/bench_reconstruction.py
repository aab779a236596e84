"""Reconstruction benchmark: archcapture's plan against independent baseline surveys, by real SfM.

Run: ``make bench-reconstruction`` or ``.venv/bin/python benchmarks/bench_reconstruction.py
[--sites synthetic-box,...] [--plans archcapture,coverage,uniform,nadir] [--priors mapper,none] [--ideal]
[--width 1600] [--features 10000] [--json] [--out FILE.json] [--markdown FILE.md] [--img DIR] [--keep DIR]``.

For every site it renders the photos of each plan of the ground truth, reconstructs them with
pycolmap and measures them with ``reconstruction.reconstruct_poses``, the code behind
``archcapture reconstruct``, realistic by default (photos at the planned poses plus an execution
error, GNSS-like priors, sun and sensor noise; ``--ideal``: the old exact check):

* ``archcapture``: the planner's survey (``planning.pipeline.plan_survey``), planned for
  reconstruction as by default (view windows, bridge rings, joined chains);
* ``coverage``: the same site with ``plan.for_reconstruction: false``, the fewest photos that give
  every patch K views (the planner's default until 2026-12);
* ``uniform``: what practitioners fly, built from the site file alone (``baselines.uniform_survey``:
  level orbit layers at the site's distance and vertical overlap, a photo every 10 deg / 75 %
  frontal overlap, a 45 deg orbit over the roof edge, a nadir roof grid at 75/60, unflyable
  photos dropped); it borrows nothing from the planner;
* ``nadir``: the mapping flight alone (``baselines.nadir_survey``).

Figures per site, plan and priors mode (``mapper``: the position priors in the mapper; ``none``:
priors only to pair and align): photos, flight time (one estimator for every plan:
``baselines.flight_time_s``), models, registered share, accuracy median / p90 / p95,
completeness at 0.05 / 0.1 / 0.2 / 0.5 m for walls and roofs. The seeds are fixed and printed.
With ``--json`` one JSON object is printed; ``--out`` writes it to a file (after every site);
``--from-json`` re-prints the table (and the pictures) of a saved run.

Per site also the coverage of every plan (walls and roofs seen by >= 1 and >= 3 photos) against an
independent bound (the share some >= 3 cameras kept ``min_clearance_m`` clear could see), both from
the ground truth alone (``benchmarks/coverage_bound.py``): JSON ``coverage_bound`` per site and
``coverage`` per plan, one line per site under the table. ``--coverage-only`` skips rendering and
SfM and prints just these.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from baselines import Baseline, flight_time_s, nadir_survey, uniform_survey  # noqa: E402
from coverage_bound import site_coverage  # noqa: E402
from bench_planning import write_tower_site  # noqa: E402

from missions.site import SiteGeometry, read_site  # noqa: E402
from planning.pipeline import plan_survey  # noqa: E402
from planning.scene import load_scene  # noqa: E402
from reconstruction import pipeline as recon  # noqa: E402
from reconstruction.realism import CheckOptions  # noqa: E402
from reconstruction.render import PhotoPose, TextureCache  # noqa: E402
from reconstruction.report import MappingFigures  # noqa: E402
from reconstruction.sfm import SfmSettings  # noqa: E402
from reconstruction.truth import load_truth  # noqa: E402

EXAMPLES = ROOT / "examples" / "sites"
SITES: dict[str, Callable[[Path], Path]] = {
    "synthetic-box": lambda _tmp: EXAMPLES / "synthetic-box/site.yaml",  # a tree on the offset path
    "synthetic-setback": lambda _tmp: EXAMPLES / "synthetic-setback/site.yaml",  # a neighbour 7 m away
    "tower-12": lambda tmp: write_tower_site(tmp / "tower-12"),  # bench_planning's 36 m tower
    "helsinki-kamppi": lambda _tmp: EXAMPLES / "helsinki-kamppi/site.yaml",
    "delft-3dbag": lambda _tmp: EXAMPLES / "delft-3dbag/site.yaml",
    "denhaag-3dbag-row": lambda _tmp: EXAMPLES / "denhaag-3dbag-row/site.yaml",  # crowded DSM
    "helsinki-lasipalatsi-dsm": lambda _tmp: EXAMPLES / "helsinki-lasipalatsi-dsm/site.yaml",  # crowded DSM
}
PLANS = ("archcapture", "coverage", "uniform", "nadir")
PRIORS = ("mapper", "none")
BOUND_KEY = "coverage_bound"  # per site in the JSON, beside the plans
THRESHOLDS_M = (0.05, 0.1, 0.2, 0.5)  # UrbanScene3D-style completeness thresholds (issue 18)
# A surveyor's pipeline, not the quick check's: ODM's defaults keep 10000 SIFT features per photo
# (--min-num-features) from photos halved to 2000-2700 px (--feature-quality high). At 800 px the
# texture gave ~2600 features and ~200 triangulated points a photo (a real OpenSfM report: ~11000),
# so that sparse completeness followed the photo count of a plan rather than where its photos
# look (docs/reconstruction-benchmark.md, 2026-12-24 session 11).
BENCH_WIDTH_PX = 1600
BENCH_FEATURES = 10000
SFM_SEED = 0  # pycolmap's random seed
CHECK_SEED = 0  # the check's seed: textures, execution error, GNSS error of the priors, sensor noise


# ----------------------------------------------------------------------------- the plans
def archcapture_poses(site: Path, *, for_reconstruction: bool = True) -> tuple[list[PhotoPose], float]:
    """The planner's photos in flying order, and the seconds it took to plan them
    (``for_reconstruction`` False: the coverage plan, docs/planning.md)."""
    t0 = time.perf_counter()
    scene = load_scene(site).with_plan(for_reconstruction=for_reconstruction)
    survey = plan_survey(scene)
    return recon.survey_poses(survey), time.perf_counter() - t0


def plan_poses(site: Path, geo: SiteGeometry, plans: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Every plan's photos, with its flight time estimate and (baselines) the photos dropped."""
    out: dict[str, dict[str, Any]] = {}
    for plan in plans:
        if plan in ("archcapture", "coverage"):
            poses, seconds = archcapture_poses(site, for_reconstruction=plan == "archcapture")
            extra: dict[str, Any] = {"plan_s": round(seconds, 1)}
        else:
            baseline: Baseline = uniform_survey(geo) if plan == "uniform" else nadir_survey(geo)
            poses, extra = baseline.poses, {"dropped_unflyable": baseline.dropped}
        out[plan] = {"poses": poses, "flight_s": round(flight_time_s(poses, geo.site.drone)), **extra}
    return out


# ----------------------------------------------------------------------------- measuring
def check_options(ideal: bool, priors: list[str], seed: int = CHECK_SEED) -> CheckOptions:
    """The reconstruction check's options: realistic (its defaults) or ideal, every priors mode asked."""
    mode = "both" if len(priors) > 1 else priors[0]
    return CheckOptions.ideal_mode(priors=mode, seed=seed) if ideal else CheckOptions(priors=mode, seed=seed)


def _row(m: MappingFigures) -> dict[str, Any]:
    """The benchmark's figures of one mapping."""
    row: dict[str, Any] = {
        k: getattr(m, k)
        for k in (
            "registered",
            "models",
            "model_sizes",
            "accuracy_median_m",
            "accuracy_p90_m",
            "accuracy_p95_m",
            "camera_error_median_m",
            "georeference_error_median_m",
            "points",
        )
    }
    for t in THRESHOLDS_M:
        c = m.at(t)
        row[f"wall_{t:g}"], row[f"roof_{t:g}"] = c.walls, c.roofs
    row["by_triangulation"] = [b.model_dump() for b in m.accuracy_by_triangulation]
    return row


def measure_plan(
    truth: Any,
    camera: Any,
    poses: list[PhotoPose],
    out: Path,
    args: argparse.Namespace,
    textures: TextureCache | None = None,
) -> dict:
    """One reconstruction check of ``poses`` (every priors mode asked): figures per mode, and the
    times. ``textures`` carries the site's baked textures from one plan's check to the next."""
    t0 = time.perf_counter()
    report = recon.reconstruct_poses(
        truth,
        camera,
        poses,
        out,
        width_px=args.width,
        settings=SfmSettings(seed=args.sfm_seed, max_num_features=args.features),
        poses_from="bench",
        options=check_options(args.ideal, args.priors, args.check_seed),
        textures=textures,
    )
    return {
        "runs": {m.priors: _row(m) for m in report.results},
        "settings": report.settings.model_dump(),
        "times_s": report.times_s | {"total_s": round(time.perf_counter() - t0, 1)},
    }


def run_site(name: str, args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    site = SITES[name](tmp)
    geo = read_site(site)
    truth = load_truth(site)
    camera = geo.site.camera.to_camera()
    result: dict[str, Any] = {}
    plans = plan_poses(site, geo, tuple(args.plans))
    cover = site_coverage(site, {plan: p["poses"] for plan, p in plans.items()}, camera, truth)
    bound = cover["coverage_bound"]
    print(
        f"  {name} coverage: bound {bound['seconds']:.0f} s, plans {bound['plans_seconds']:.0f} s",
        file=sys.stderr,
        flush=True,
    )
    textures: TextureCache = {}  # baked once per site, rendered for every plan
    for plan, p in plans.items():
        entry = {k: v for k, v in p.items() if k != "poses"} | {"photos": len(p["poses"])}
        entry["coverage"] = cover["coverage"][plan]
        t0 = time.perf_counter()
        if not args.coverage_only:
            entry |= measure_plan(truth, camera, p["poses"], args.keep / name / plan, args, textures)
        print(
            f"  {name} {plan}: {len(p['poses'])} photos, {time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        entry["positions"] = [[round(float(c), 2) for c in q.position] for q in p["poses"]]
        result[plan] = entry
    result[BOUND_KEY] = cover["coverage_bound"]
    return result


def _plans(site_result: dict[str, Any]) -> dict[str, Any]:
    """A site's plan entries (the site's coverage bound sits beside them)."""
    return {k: v for k, v in site_result.items() if k != BOUND_KEY}


def coverage_lines(results: dict[str, Any]) -> str:
    """Per site and plan: walls seen by >= 3 photos against the site's bound, and the gap (issue 18)."""
    lines = []
    for site, plans in results.items():
        bound = plans.get(BOUND_KEY)
        if bound is None:
            continue
        tag = " (crowded: DSM / mesh)" if bound.get("crowded") else ""
        lines.append(
            f"{site}{tag}: bound walls >= 1 / >= 3 {_pct(bound['wall_ge1'])} / {_pct(bound['wall_ge3'])} %, "
            f"roofs >= 3 {_pct(bound['roof_ge3'])} % ({bound['samples_wall']} wall samples, "
            f"{_pct(bound['wall_buried'])} % of them against a neighbour)"
        )
        for plan, e in _plans(plans).items():
            c = e.get("coverage")
            if c is None or c["wall_ge3"] is None or bound["wall_ge3"] is None:
                continue
            gap = 100 * (bound["wall_ge3"] - c["wall_ge3"])
            lines.append(
                f"  {site} plan {plan}: wall by >=3 = {_pct(c['wall_ge3'])} % "
                f"(by any {_pct(c['wall_ge1'])} %), "
                f"bound {_pct(bound['wall_ge3'])} %, gap {gap:.1f} pts (goal <= 3); "
                f"roof by >=3 {_pct(c['roof_ge3'])} %"
            )
    return "\n".join(lines)


def triangulation_lines(results: dict[str, Any]) -> str:
    """Per site, plan and priors mode: the share and the accuracy p90 of the points in each
    triangulation band (``reconstruction.measure.TRIANGULATION_BANDS_DEG``): where the error is."""
    lines = []
    for site, plans in results.items():
        for plan, e in _plans(plans).items():
            for priors, r in e.get("runs", {}).items():
                bands = r.get("by_triangulation") or []
                if not bands:
                    continue
                parts = [
                    f"{b['lo_deg']:g}-{b['hi_deg']:g} deg {_pct(b['share'])} % "
                    f"(p90 {_cm(b['accuracy_p90_m'])} cm)"
                    for b in bands
                ]
                head = f"{site} {plan} (priors {priors}) points by triangulation angle: "
                lines.append(head + ", ".join(parts))
    return "\n".join(lines)


# ----------------------------------------------------------------------------- output
def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _cm(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def table(results: dict[str, Any]) -> str:
    """One markdown row per site, plan and priors mode."""
    thresholds = " / ".join(f"{t:g}" for t in THRESHOLDS_M)
    rows = [
        f"| site | plan | priors | photos | flight (est.) | models (sizes) | registered | "
        f"accuracy median / p90 / p95 (cm) | wall completeness at {thresholds} m (%) | "
        f"roof completeness at {thresholds} m (%) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for site, plans in results.items():
        for plan, e in _plans(plans).items():
            for priors, r in e.get("runs", {}).items():
                sizes = ", ".join(map(str, r["model_sizes"][:6])) + (
                    ", ..." if len(r["model_sizes"]) > 6 else ""
                )
                walls = " / ".join(_pct(r.get(f"wall_{t:g}")) for t in THRESHOLDS_M)
                roofs = " / ".join(_pct(r.get(f"roof_{t:g}")) for t in THRESHOLDS_M)
                rows.append(
                    f"| {site} | {plan} | {priors} | {e['photos']} | {e['flight_s'] / 60:.1f} min | "
                    f"{r['models']} ({sizes}) | {_pct(r['registered'])} % | "
                    f"{_cm(r['accuracy_median_m'])} / {_cm(r.get('accuracy_p90_m'))} / "
                    f"{_cm(r['accuracy_p95_m'])} | {walls} | {roofs} |"
                )
    return "\n".join(rows)


def summary(results: dict[str, Any]) -> str:
    """Issue 18's Done-when, site by site: archcapture against the uniform survey."""
    lines = []
    for site, plans in results.items():
        for ours in ("archcapture", "coverage"):
            if ours in plans and "uniform" in plans and "runs" in plans[ours] and "runs" in plans["uniform"]:
                lines += _goals(site, ours, plans[ours], plans["uniform"])
    return "\n".join(lines)


def _goals(site: str, ours: str, a: dict[str, Any], u: dict[str, Any]) -> list[str]:
    """One plan's Done-when lines against the uniform survey, per priors mode."""
    lines = []
    for priors in a["runs"]:
        if priors not in u["runs"]:
            continue
        ra, ru = a["runs"][priors], u["runs"][priors]
        wall = (ra.get("wall_0.2") or 0) - (ru.get("wall_0.2") or 0)
        roof = (ra.get("roof_0.2") or 0) - (ru.get("roof_0.2") or 0)
        lines.append(
            f"{site} {ours} (priors {priors}): photos {100 * a['photos'] / max(1, u['photos']):.0f} % of "
            f"uniform (goal <= 60), flight {100 * a['flight_s'] / max(1, u['flight_s']):.0f} % (goal <= 70), "
            f"models {ra['models']} vs {ru['models']} (goal 1), wall at 0.2 m {100 * wall:+.1f} pts, "
            f"roof {100 * roof:+.1f} pts (goal >= -1)"
        )
    return lines


def pictures(results: dict[str, Any], img: Path, sites_tmp: Path) -> list[Path]:
    """Per site: the plans' photo positions over the footprint (plan view and side view)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import shapely

    img.mkdir(parents=True, exist_ok=True)
    written = []
    colours = {"archcapture": "tab:purple", "coverage": "tab:red", "uniform": "tab:blue", "nadir": "tab:green"}
    for site, plans in results.items():
        geo = read_site(SITES[site](sites_tmp))
        fig, (top, side) = plt.subplots(1, 2, figsize=(11, 4.5))
        parts = [(p.footprint, "0.35") for p in geo.building] + [(p.footprint, "0.75") for p in geo.obstacles]
        for geom, grey in parts:
            for poly in getattr(geom, "geoms", [geom]):
                top.fill(*np.asarray(poly.exterior.coords).T, color=grey, lw=0)
        for plan, e in _plans(plans).items():
            xyz = np.asarray(e["positions"], dtype=float).reshape(-1, 3)
            top.scatter(xyz[:, 0], xyz[:, 1], s=4, color=colours.get(plan, "k"), label=f"{plan} ({len(xyz)})")
            side.scatter(xyz[:, 0], xyz[:, 2], s=4, color=colours.get(plan, "k"))
        foot = shapely.union_all([p.footprint for p in geo.building]) if geo.building else None
        if foot is not None:
            x0, _, x1, _ = foot.bounds
            for p in geo.building:
                side.fill_between(
                    [p.footprint.bounds[0], p.footprint.bounds[2]],
                    p.min_height_m,
                    p.height_m,
                    color="0.35",
                    lw=0,
                )
            side.set_xlim(x0 - 40, x1 + 40)
        top.set_aspect("equal")
        top.set_title(f"{site}: photo positions (plan view)")
        side.set_title("side view (x, z)")
        top.legend(fontsize=7, loc="upper right")
        for ax in (top, side):
            ax.set_xlabel("x (m east)")
        top.set_ylabel("y (m north)")
        side.set_ylabel("z (m)")
        fig.tight_layout()
        path = img / f"recon-bench-{site}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--sites", default=",".join(SITES), help="comma-separated: " + ", ".join(SITES))
    parser.add_argument("--plans", default=",".join(PLANS), help="comma-separated: " + ", ".join(PLANS))
    parser.add_argument("--priors", default=None, help="comma-separated: mapper, none (default: all offered)")
    parser.add_argument(
        "--ideal", action="store_true", help="the ideal check (exact poses and priors, flat light)"
    )
    parser.add_argument(
        "--width", type=int, default=BENCH_WIDTH_PX, help=f"rendered image width in px (default {BENCH_WIDTH_PX})"
    )
    parser.add_argument(
        "--features",
        type=int,
        default=BENCH_FEATURES,
        help=f"SIFT features kept per photo (default {BENCH_FEATURES}, ODM's --min-num-features)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON object to this file")
    parser.add_argument("--markdown", type=Path, default=None, help="also write the table to this file")
    parser.add_argument("--img", type=Path, default=None, help="write one picture per site into this folder")
    parser.add_argument("--keep", type=Path, default=None, help="keep photos and models in this new folder")
    parser.add_argument("--from-json", type=Path, default=None, help="print the table of a saved run")
    parser.add_argument(
        "--coverage-only",
        action="store_true",
        help="no rendering or SfM: each plan's coverage against the site's bound (seconds to minutes a site)",
    )
    parser.add_argument(
        "--check-seed",
        type=int,
        default=CHECK_SEED,
        help=f"the check's seed: textures, execution error, GNSS error, sensor noise (default {CHECK_SEED})",
    )
    parser.add_argument(
        "--sfm-seed", type=int, default=SFM_SEED, help=f"pycolmap's random seed (default {SFM_SEED})"
    )
    return parser.parse_args(argv)


def _check(args: argparse.Namespace) -> str | None:
    """The first bad argument, as one line, or None."""
    args.sites = [s for s in args.sites.split(",") if s]
    args.plans = [p for p in args.plans.split(",") if p]
    args.priors = [p for p in (args.priors or ",".join(PRIORS)).split(",") if p]
    for given, valid, what in (
        (args.sites, SITES, "site"),
        (args.plans, PLANS, "plan"),
        (args.priors, PRIORS, "priors"),
    ):
        bad = [g for g in given if g not in valid]
        if bad:
            return f"unknown {what} {bad[0]}; valid: {', '.join(valid)}"
    return None


def _emit(results: dict[str, Any], meta: dict[str, Any], args: argparse.Namespace, tmp: Path) -> None:
    blob = {"meta": meta, "sites": results}
    if args.out is not None:
        args.out.write_text(json.dumps(blob, indent=1) + "\n", encoding="utf-8")
    text = (
        table(results)
        + "\n\n```\n"
        + "\n".join(x for x in (summary(results), coverage_lines(results), triangulation_lines(results)) if x)
        + "\n```"
    )
    if args.coverage_only or meta.get("coverage_only"):
        text = coverage_lines(results)
    if args.markdown is not None:
        args.markdown.write_text(text + "\n", encoding="utf-8")
    if args.img is not None:
        for path in pictures(results, args.img, tmp):
            print(f"  wrote {path}", file=sys.stderr)
    print(json.dumps(blob, indent=1) if args.json else text)


def main(argv: list[str] | None = None) -> int:
    args = _args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-recon-") as tmp_name:
        tmp = Path(tmp_name)
        if args.from_json is not None:
            saved = json.loads(args.from_json.read_text(encoding="utf-8"))
            _emit(saved["sites"], saved.get("meta", {}), args, tmp)
            return 0
        problem = _check(args)
        if problem:
            print(f"bench_reconstruction: error: {problem}", file=sys.stderr)
            return 2
        args.keep = args.keep or tmp / "runs"
        meta = {
            "sfm_seed": args.sfm_seed,
            "check_seed": args.check_seed,
            "width_px": args.width,
            "max_features": args.features,
            "ideal": args.ideal,
            "priors": args.priors,
            "thresholds_m": list(THRESHOLDS_M),
            "coverage_only": args.coverage_only,
        }
        print(
            f"bench_reconstruction: seeds sfm={args.sfm_seed} check={args.check_seed}; "
            f"width {args.width} px; "
            f"{args.features} features; "
            f"{'ideal' if args.ideal else 'realistic'} check; priors {', '.join(args.priors)}",
            file=sys.stderr,
            flush=True,
        )
        results = {}
        for name in args.sites:
            results[name] = run_site(name, args, tmp)
            if args.out is not None:  # a long run keeps what it has measured so far
                args.out.write_text(
                    json.dumps({"meta": meta, "sites": results}, indent=1) + "\n", encoding="utf-8"
                )
        _emit(results, meta, args, tmp)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
