"""One building's work: plan it from the shared tile and hand back its files and figures.

``plan_building`` runs in a Ray worker (or in the driver, with ``--serial``). It writes into a
private temporary folder and returns the files' bytes, so the driver alone writes ``OUT`` (on a
cluster the workers' disks are not the user's) and a worker that dies leaves nothing half
written. Every failure of the building's own (bad geometry, no safe path, a flight the safety
check refuses) becomes a ``failed`` result with one line of error; the others go on.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from missions.errors import ArchcaptureError
from missions.model import PlanSettings
from planning.cli import Planned, plan_scene
from planning.tile import Tile, tile_scene

__all__ = ["BuildingResult", "WorkOrder", "plan_building"]

Status = Literal["planned", "failed", "skipped"]


@dataclass(frozen=True)
class WorkOrder:
    """What a building's task needs besides the tile: the settings every building shares."""

    plan: PlanSettings
    report_mode: str = "none"
    evaluate: bool = True
    on_planned: Callable[[Planned], None] | None = None
    # Fault injection (documented in docs/district.md): these buildings' tasks SIGKILL their own
    # worker process before planning, to test that a lost worker is reported and resumed.
    kill: frozenset[str] = frozenset()


@dataclass(frozen=True)
class BuildingResult:
    """A building's outcome: status, figures for the summary, and its output files (relative path: bytes)."""

    building_id: str
    status: Status
    photos: int = 0
    flights: int = 0
    missions: int = 0
    plan_s: float = 0.0
    flight_time_s: float = 0.0
    coverage: float | None = None  # share of wall seen by >= K photos (the 3-D check), when it ran
    takeoff_xy: tuple[float, float] | None = None
    takeoff_lat_lon: tuple[float, float] | None = None
    notes: tuple[str, ...] = ()
    error: str | None = None
    files: dict[str, bytes] = field(default_factory=dict, repr=False)
    pid: int = 0

    def record(self) -> dict[str, Any]:
        """The building's entry in ``district.json`` (no file contents)."""
        out = dataclasses.asdict(self)
        out.pop("files")
        out.pop("building_id")
        return out


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def plan_building(tile: Tile, building_id: str, order: WorkOrder) -> BuildingResult:
    """Plan one building of ``tile`` exactly as ``archcapture plan SITE --target ID`` would, into memory."""
    if building_id in order.kill:
        os.kill(os.getpid(), signal.SIGKILL)  # fault injection: the worker dies here, for real
    t0 = time.perf_counter()
    scratch = Path(tempfile.mkdtemp(prefix="archcapture-district-"))
    try:
        scene = dataclasses.replace(tile_scene(tile, building_id), plan=order.plan)
        done = plan_scene(
            scene,
            scratch / "out",
            report_mode=order.report_mode,
            evaluate=order.evaluate,
            on_planned=order.on_planned,
            workers=1,  # a district task holds one CPU; its buildings are the parallel work
        )
        survey = done.survey
        seconds = time.perf_counter() - t0
        k = survey.plan.k
        return BuildingResult(
            building_id,
            "planned",
            photos=len(survey.photo_ids),
            flights=done.flights,
            missions=len(survey.missions),
            plan_s=round(seconds, 3),
            flight_time_s=round(done.flight_time_s, 1),
            coverage=None if done.check is None else round(done.check.fraction(k), 4),
            takeoff_xy=(survey.takeoff.x_m, survey.takeoff.y_m),
            takeoff_lat_lon=(survey.takeoff.latitude_deg, survey.takeoff.longitude_deg),
            notes=tuple(survey.notes),
            files=_files(scratch / "out"),
            pid=os.getpid(),
        )
    except ArchcaptureError as exc:
        return _failed(building_id, exc.one_line(), t0)
    except Exception as exc:  # a building's own bad geometry must not stop the district: one line, go on
        return _failed(building_id, f"{type(exc).__name__}: {exc}".splitlines()[0], t0)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _failed(building_id: str, error: str, t0: float) -> BuildingResult:
    return BuildingResult(
        building_id, "failed", plan_s=round(time.perf_counter() - t0, 3), error=error, pid=os.getpid()
    )
