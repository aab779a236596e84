"""The demo's report: planned vs flown, photo errors, coverage per level, battery use, in ``report.md``.

Everything here reads what the flight left (the run's geotags, the true-state track) and the
planned survey; nothing flies. The coverage comes from the planner's independent 3-D check of
the photos actually taken (``planning.evaluate``) at their geotag positions.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from archcapture.demo_flight import Conditions, TrackSample
from missions.errors import SplitError
from missions.geodesy import LocalFrame
from missions.model import Mission, MissionKind, Survey

__all__ = [
    "DemoResult",
    "LevelCoverage",
    "PhotoResult",
    "level_coverage",
    "photo_results",
    "read_geotags",
    "split_flights",
    "write_demo_report",
]

AIRBORNE_M = 1.0  # an armed stretch that never rose this high was no flight
LEVEL_BAND_M = 1.5  # a track sample belongs to a level within this height of its altitude


# --------------------------------------------------------------------------------------------
# Results and the report
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PhotoResult:
    """A geotag as the report needs it: where the photo was planned and where it was taken."""

    photo_id: str
    mission_id: str
    flight: int
    planned_xyz: tuple[float, float, float]
    actual_xyz: tuple[float, float, float]

    @property
    def error_m(self) -> float:
        """3D distance between the planned and the actual camera position."""
        return math.dist(self.planned_xyz, self.actual_xyz)


@dataclasses.dataclass(frozen=True)
class DemoResult:
    """What a demo run produced."""

    out_dir: Path
    plan_dir: Path
    run_dir: Path
    report: Path
    figures: tuple[Path, ...]
    planned_photos: int
    geotags: int
    flights: int
    missing: tuple[str, ...]
    executor_exit: int
    wall_s: float
    failure: str | None = None  # what stopped the flying early (kept with --keep-going)


def read_geotags(run_dir: Path) -> list[dict[str, str]]:
    """The rows of the executor's ``geotags.csv`` (empty when it wrote none)."""
    path = run_dir / "geotags.csv"
    if not path.is_file():
        return []
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def photo_results(survey: Survey, rows: Sequence[dict[str, str]]) -> list[PhotoResult]:
    """Planned vs actual position of every geotag, in the survey's local frame."""
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    planned = {item.id: (mission.id, item) for mission in survey.missions for item in mission.photos}
    results = []
    for row in rows:
        if row["photo_id"] not in planned:
            continue
        mission_id, item = planned[row["photo_id"]]
        x, y = frame.to_local(float(row["latitude_deg"]), float(row["longitude_deg"]))
        z = float(row["relative_altitude_m"]) + survey.takeoff.z_m
        results.append(
            PhotoResult(
                photo_id=item.id,
                mission_id=mission_id,
                flight=int(row["flight"]),
                planned_xyz=(item.x_m, item.y_m, item.z_m),
                actual_xyz=(float(x), float(y), z),
            )
        )
    return results


def _local_track(survey: Survey, samples: Sequence[TrackSample]) -> Any:
    """(N, 3) local positions of the track samples."""
    import numpy as np

    if not samples:
        return np.zeros((0, 3))
    frame = LocalFrame(survey.origin.latitude_deg, survey.origin.longitude_deg, survey.origin.altitude_amsl_m)
    x, y = frame.to_local([s.latitude_deg for s in samples], [s.longitude_deg for s in samples])
    z = np.array([s.relative_altitude_m for s in samples]) + survey.takeoff.z_m
    return np.column_stack([x, y, z])


def split_flights(samples: Sequence[TrackSample]) -> list[list[TrackSample]]:
    """The track cut into flights: each run of armed samples that left the ground is one battery.

    An arming that PX4 undid before take-off (a rejected start, the preflight auto-disarm) is
    not a flight.
    """
    runs: list[list[TrackSample]] = []
    current: list[TrackSample] = []
    for sample in samples:
        if sample.armed:
            current.append(sample)
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    return [run for run in runs if max(s.relative_altitude_m for s in run) >= AIRBORNE_M]


def _plot_polygons(ax: Any, mission: Mission) -> None:
    from matplotlib.patches import Polygon as Patch

    for poly in mission.building:
        ax.add_patch(Patch(poly.exterior, closed=True, facecolor="0.75", edgecolor="0.3", zorder=1))
        for hole in poly.holes:
            ax.add_patch(Patch(hole, closed=True, facecolor="white", edgecolor="0.3", zorder=1))
    for poly in mission.obstacles:
        ax.add_patch(Patch(poly.exterior, closed=True, facecolor="#8fbc8f", edgecolor="#2e8b57", zorder=1))


def _zoom(ax: Any, groups: Sequence[Any], margin_m: float = 8.0) -> None:
    """Frame the flight (path, poses, take-off, building), not every far obstacle of the site."""
    import numpy as np

    points = [np.asarray(g, float).reshape(-1, 2) for g in groups if len(g)]
    if not points:
        return
    xy = np.vstack(points)
    ax.set_xlim(xy[:, 0].min() - margin_m, xy[:, 0].max() + margin_m)
    ax.set_ylim(xy[:, 1].min() - margin_m, xy[:, 1].max() + margin_m)


def _level_figure(
    survey: Survey, mission: Mission, track: Any, photos: Sequence[PhotoResult], path: Path
) -> Path:
    """Planned path and poses against the flown track at this level."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(9, 6.5))
    _plot_polygons(ax, mission)
    if mission.safe_path:
        loop = np.array([*mission.safe_path, mission.safe_path[0]])
        ax.plot(loop[:, 0], loop[:, 1], "--", color="0.5", lw=1, label="safe path (planned)")
    items = np.array([[i.x_m, i.y_m] for i in mission.items]) if mission.items else np.zeros((0, 2))
    if len(items):
        ax.plot(items[:, 0], items[:, 1], "-", color="tab:blue", lw=1.2, label="planned legs")
        poses = np.array([[i.x_m, i.y_m] for i in mission.photos])
        if len(poses):
            ax.plot(poses[:, 0], poses[:, 1], "x", color="tab:blue", ms=6, label="planned photo poses")
    band = np.abs(track[:, 2] - mission.altitude_m) < LEVEL_BAND_M if len(track) else np.zeros(0, bool)
    if band.any():
        flown = np.where(band[:, None], track[:, :2], np.nan)  # NaN breaks the line between visits
        ax.plot(flown[:, 0], flown[:, 1], "-", color="tab:red", lw=0.8, alpha=0.8, label="flown (true track)")
    taken = np.array([p.actual_xyz[:2] for p in photos]) if photos else np.zeros((0, 2))
    if len(taken):
        ax.plot(taken[:, 0], taken[:, 1], "o", mfc="none", color="tab:red", ms=7, label="photos taken")
    ax.plot([survey.takeoff.x_m], [survey.takeoff.y_m], "k^", ms=9, label="take-off")
    _zoom(
        ax,
        [
            mission.safe_path,
            [[i.x_m, i.y_m] for i in mission.items],
            [[survey.takeoff.x_m, survey.takeoff.y_m]],
            [p.exterior for p in mission.building],
        ],
    )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{mission.id}: {mission.kind.value} at {mission.altitude_m:.1f} m, planned vs flown")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _error_figure(survey: Survey, photos: Sequence[PhotoResult], path: Path) -> Path:
    """Photo positions per level, coloured by the planned-vs-actual 3D error."""
    import matplotlib.pyplot as plt

    missions = [m for m in survey.missions if m.photos]
    cols = min(3, max(1, len(missions)))
    rows = math.ceil(max(1, len(missions)) / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.5 * cols + 1, 4.2 * rows), squeeze=False, layout="constrained"
    )
    errors = [p.error_m for p in photos] or [0.0]
    vmax = max(max(errors), 1e-3)
    scatter = None
    for ax, mission in zip(axes.flat, missions, strict=False):
        _plot_polygons(ax, mission)
        mine = [p for p in photos if p.mission_id == mission.id]
        if mine:
            scatter = ax.scatter(
                [p.actual_xyz[0] for p in mine],
                [p.actual_xyz[1] for p in mine],
                c=[p.error_m for p in mine],
                cmap="viridis",
                vmin=0.0,
                vmax=vmax,
                s=22,
                zorder=3,
            )
        ax.set_title(f"{mission.id} ({len(mine)}/{len(mission.photos)} photos)", fontsize=9)
        _zoom(ax, [[[i.x_m, i.y_m] for i in mission.photos], [p.exterior for p in mission.building]], 4.0)
        ax.set_aspect("equal", adjustable="box")
    for ax in list(axes.flat)[len(missions) :]:
        ax.axis("off")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes.ravel().tolist(), label="planned vs actual position error (m)")
    fig.suptitle("Photo positions coloured by planned-vs-actual error")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


@dataclasses.dataclass(frozen=True)
class LevelCoverage:
    """Fraction of a wall level's observable area seen by >= 1..K photos, three ways."""

    mission_id: str
    planner: tuple[float, ...]  # the planner's own figures (its visibility model)
    planned_3d: tuple[float, ...]  # the planned poses through the independent 3-D check
    flown_3d: tuple[float, ...]  # the photos actually taken (true positions and attitudes), same check


def level_coverage(scene: Any, survey: Survey, rows: Sequence[dict[str, str]]) -> list[LevelCoverage]:
    """Coverage per wall level of the planned poses and of the photos really taken.

    Uses the planner's independent 3-D check (``planning.evaluate``: frustum, range, incidence,
    ray-cast occlusion), with every wall patch assigned to the level whose altitude is nearest.
    """
    import numpy as np

    from planning.evaluate import Photo, evaluate_photos, observable, survey_photos, wall_patches_3d

    walls = [m for m in survey.missions if m.kind is MissionKind.WALL and m.photos]
    if not walls:
        return []
    wall_ids = {m.id for m in walls}
    planned_missions = {item.id: mission.id for mission in survey.missions for item in mission.photos}
    flown = [
        Photo(
            float(r["x_m"]),
            float(r["y_m"]),
            float(r["z_m"]),
            float(r["camera_yaw_deg"]),
            float(r["camera_pitch_deg"]),
        )
        for r in rows
        if planned_missions.get(r["photo_id"]) in wall_ids and r.get("x_m") not in (None, "")
    ]
    centres, normals, _ = wall_patches_3d(scene)
    centres = centres[observable(scene, centres, normals)]
    altitudes = np.array([m.altitude_m for m in walls])
    level = np.argmin(np.abs(centres[:, 2][:, None] - altitudes[None, :]), axis=1)
    k = survey.plan.k
    evaluations = [evaluate_photos(scene, survey_photos(survey)), evaluate_photos(scene, flown)]

    def fractions(ev: Any, mask: Any) -> tuple[float, ...]:
        total = max(float(ev.areas[mask].sum()), 1e-9)
        return tuple(float(ev.areas[mask & (ev.views >= j)].sum() / total) for j in range(1, k + 1))

    return [
        LevelCoverage(m.id, tuple(m.stats.coverage), *(fractions(ev, level == i) for ev in evaluations))
        for i, m in enumerate(walls)
    ]


def _coverage_figure(coverage: Sequence[LevelCoverage], k: int, path: Path) -> Path:
    """Wall area seen by >= K photos per level: planner, planned poses and flown photos (3-D check)."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(coverage) + 3), 4))
    x = np.arange(len(coverage))
    series = (
        ("planner's estimate", [c.planner[k - 1] if len(c.planner) >= k else 0.0 for c in coverage]),
        ("planned poses, 3-D check", [c.planned_3d[k - 1] for c in coverage]),
        ("photos taken, 3-D check", [c.flown_3d[k - 1] for c in coverage]),
    )
    for j, (label, values) in enumerate(series):
        ax.bar(x + (j - 1) * 0.27, [100 * v for v in values], 0.27, label=label)
    ax.set_xticks(x, [c.mission_id for c in coverage])
    ax.set_ylim(0, 105)
    ax.set_ylabel(f"wall area seen by >= {k} photos (%)")
    ax.set_title("Coverage per level (roof: nadir grid, not counted)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _battery_figure(
    flights: Sequence[Sequence[TrackSample]],
    planned: Sequence[float],
    reserve: float,
    speed: float,
    path: Path,
) -> Path:
    """Remaining battery against flight time per flight, and battery used vs the plan's estimate."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (curve, bars) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 2]})
    used = []
    for number, samples in enumerate(flights, start=1):
        points = [s for s in samples if s.battery is not None]
        if not points:
            used.append(0.0)
            continue
        t0 = _sim_time(points[0], speed)
        curve.plot(
            [_sim_time(s, speed) - t0 for s in points],
            [100 * (s.battery or 0) for s in points],
            label=f"flight {number}",
        )
        used.append(100 * ((points[0].battery or 0) - (points[-1].battery or 0)))
    curve.axhline(100 * reserve, color="tab:red", ls="--", lw=1, label="reserve")
    curve.set_xlabel("time since arming (simulated s)")
    curve.set_ylabel("battery remaining (%)")
    curve.set_ylim(0, 105)
    curve.set_title("Battery per flight")
    curve.legend(fontsize=7)
    n = max(len(used), len(planned))
    x = np.arange(1, n + 1)
    bars.bar(x - 0.2, [100 * p for p in planned] + [0] * (n - len(planned)), 0.4, label="planned (estimate)")
    bars.bar(x + 0.2, used + [0.0] * (n - len(used)), 0.4, label="flown")
    bars.axhline(100 * (1 - reserve), color="tab:red", ls="--", lw=1, label="usable (1 - reserve)")
    bars.set_xticks(x)
    bars.set_xlabel("flight")
    bars.set_ylabel("battery used (%)")
    bars.set_ylim(0, 105)
    bars.set_title("Battery used: plan vs flight")
    bars.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _planned_flights(survey: Survey) -> list[Any]:
    from missions.split import split_survey

    try:
        return split_survey(survey, survey.drone)
    except SplitError:
        return []


def _sim_time(sample: TrackSample, speed: float) -> float:
    return sample.sim_s if sample.sim_s is not None else sample.wall_s * speed


def write_demo_report(
    out_dir: Path,
    survey: Survey,
    scene: Any,
    run_dir: Path,
    samples: Sequence[TrackSample],
    *,
    speed: float,
    wall_s: float,
    site_file: Path,
    conditions: Conditions | None = None,
) -> tuple[Path, tuple[Path, ...], list[PhotoResult]]:
    """``report.md`` and its pictures from the survey, the geotags and the true track."""
    import matplotlib

    matplotlib.use("Agg")
    figures_dir = out_dir / "figures"
    figures_dir.mkdir(parents=True, exist_ok=True)
    rows = read_geotags(run_dir)
    photos = photo_results(survey, rows)
    coverage = level_coverage(scene, survey, rows)
    track = _local_track(survey, samples)
    flights = split_flights(samples)
    figures = [
        _level_figure(
            survey, m, track, [p for p in photos if p.mission_id == m.id], figures_dir / f"path-{m.id}.png"
        )
        for m in survey.missions
    ]
    figures.append(_error_figure(survey, photos, figures_dir / "photo-errors.png"))
    figures.append(_coverage_figure(coverage, survey.plan.k, figures_dir / "coverage.png"))
    planned = [f.estimated_time_s / survey.drone.flight_time_s for f in _planned_flights(survey)]
    figures.append(
        _battery_figure(flights, planned, survey.drone.battery_reserve, speed, figures_dir / "battery.png")
    )
    report = out_dir / "report.md"
    report.write_text(
        _report_markdown(
            out_dir,
            survey,
            photos,
            coverage,
            flights,
            figures,
            speed=speed,
            wall_s=wall_s,
            site_file=site_file,
            conditions=conditions or Conditions(),
        ),
        encoding="utf-8",
    )
    return report, tuple(figures), photos


def _report_markdown(
    out_dir: Path,
    survey: Survey,
    photos: Sequence[PhotoResult],
    coverage: Sequence[LevelCoverage],
    flights: Sequence[Sequence[TrackSample]],
    figures: Sequence[Path],
    *,
    speed: float,
    wall_s: float,
    site_file: Path,
    conditions: Conditions,
) -> str:
    planned = len(survey.photo_ids)
    errors = sorted(p.error_m for p in photos)
    lines = [
        f"# archcapture demo: {survey.name}",
        "",
        f"Site file `{site_file}`, planned, split into batteries and flown in the built-in simulator at "
        f"{speed:g}x speed-up in {wall_s:.0f} s wall time ({datetime.now(UTC):%Y-%m-%d %H:%M} UTC), "
        f"in {conditions.describe()}. The flown coverage below is that of the photos taken in "
        "these conditions, at the positions and views the camera reported.",
        "",
        "| | |",
        "|---|---|",
        f"| photo poses planned | {planned} |",
        f"| geotags recorded | {len(photos)} |",
        f"| flights (batteries) | {len(flights)} |",
        f"| battery endurance used for the demo | {survey.drone.flight_time_s:.0f} s, reserve "
        f"{100 * survey.drone.battery_reserve:.0f} % |",
        f"| mission items per upload (limit) | {survey.drone.max_mission_items} |",
    ]
    if errors:
        lines.append(
            f"| planned vs actual position error | median {errors[len(errors) // 2]:.2f} m, "
            f"max {errors[-1]:.2f} m |"
        )
    k = survey.plan.k
    by_id = {c.mission_id: c for c in coverage}
    lines += [
        "",
        "## Levels",
        "",
        f"Coverage: wall area seen by >= {k} photos, from the independent 3-D check of the planned "
        "poses and of the photos actually taken (true positions and camera attitudes).",
        "",
        "| mission | kind | altitude (m) | photos | geotags | planned coverage | flown coverage "
        "| max error (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for mission in survey.missions:
        mine = [p.error_m for p in photos if p.mission_id == mission.id]
        cov = by_id.get(mission.id)
        planned_cov = f"{100 * cov.planned_3d[k - 1]:.1f} %" if cov else "nadir grid"
        flown_cov = f"{100 * cov.flown_3d[k - 1]:.1f} %" if cov else "-"
        lines.append(
            f"| {mission.id} | {mission.kind.value} | {mission.altitude_m:.1f} | {len(mission.photos)} | "
            f"{len(mine)} | {planned_cov} | {flown_cov} | {max(mine) if mine else float('nan'):.2f} |"
        )
    lines += [
        "",
        "## Flights",
        "",
        "| flight | duration (sim s) | battery start | battery end | used |",
        "|---|---|---|---|---|",
    ]
    for number, samples in enumerate(flights, start=1):
        duration = _sim_time(samples[-1], speed) - _sim_time(samples[0], speed)
        b = [s.battery for s in samples if s.battery is not None]
        if b:
            lines.append(
                f"| {number} | {duration:.0f} | {100 * b[0]:.0f} % | {100 * b[-1]:.0f} % | "
                f"{100 * (b[0] - b[-1]):.0f} % |"
            )
        else:
            lines.append(f"| {number} | {duration:.0f} | - | - | - |")
    lines += ["", "## Pictures", ""]
    lines += [f"![{fig.stem}]({fig.relative_to(out_dir).as_posix()})" for fig in figures]
    lines += [
        "",
        "## Files",
        "",
        "- `plan/survey.json`, `plan/plans/flight-NN.plan` (QGroundControl), "
        "`plan/report.md` (the planner's report)",
        "- `run/journal.sqlite` (the executor's journal), `run/geo.txt` (OpenDroneMap), `run/geotags.csv`",
        "- `track.jsonl` (true vehicle state sampled from the simulator), "
        "`simulator-truth.jsonl`, `simulator.log`",
        "",
    ]
    return "\n".join(lines)

