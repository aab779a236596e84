"""Plan every target of a district on Ray: one shared tile, a bounded window of tasks, results as they come.

* **Ray, local or a cluster.** With no address Ray starts locally on this machine's cores;
  ``address`` (``--ray-address ray://host:10001``) or ``RAY_ADDRESS`` runs the same plan on a
  cluster (``district.ray_connect``: an address where nothing answers fails in one line within
  its deadline). ``serial`` plans in this process, one building after another (the benchmark's
  baseline; no Ray at all).
* **One tile, put once.** The tile (its site model and geometry) goes into the object store
  once; tasks get its reference and each worker process deserialises it once (``_tile_of``).
* **Bounded memory.** At most ``in_flight`` tasks are submitted at a time; each result's files
  are written to ``OUT/<building>/`` and ``district.json`` updated as soon as it arrives, then
  dropped.
* **Failures isolated.** A building that fails reports one line; a worker that dies (killed,
  out of memory) is reported as that building's failure (tasks are not retried: a building
  that kills its worker would kill the next one too); the others go on.
* **Resume.** A building already ``planned`` in ``district.json`` with the same input key (a
  hash of its settings and of every solid of its neighbourhood) and its ``survey.json`` on disk
  is skipped; a changed neighbour or setting re-plans it.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from district.ray_connect import connect_ray
from district.work import BuildingResult, WorkOrder, plan_building
from missions.io import save_survey, survey_from_data
from planning.tile import Tile, neighbourhood_model

__all__ = ["DistrictOptions", "DistrictRun", "building_dir", "input_key", "run_district"]

DISTRICT_JSON = "district.json"
KEY_VERSION = "1"  # bump when what a building's output depends on changes shape


@dataclass(frozen=True)
class DistrictOptions:
    """How to run a district: where (Ray address or serial), how many tasks at once, resume or not."""

    address: str | None = None
    serial: bool = False
    in_flight: int | None = None  # default 2 x the cluster's CPUs
    resume: bool = True


@dataclass
class DistrictRun:
    """The district's records (building id -> ``district.json`` entry), in the tile's target order."""

    out: Path
    records: dict[str, dict[str, Any]] = field(default_factory=dict)
    skipped: int = 0
    wall_s: float = 0.0
    engine: str = ""
    cpus: int = 0


def building_dir(building_id: str) -> str:
    """The folder name of a building's survey: its id with anything but letters, digits, ``.-_`` as ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", building_id)


def input_key(tile: Tile, building_id: str, order: WorkOrder) -> str:
    """A hash of everything a building's plan reads: settings, and every solid of its neighbourhood."""
    digest = hashlib.sha256(KEY_VERSION.encode())
    site = tile.geo.site
    digest.update(order.plan.model_dump_json().encode())
    digest.update(site.camera.model_dump_json().encode())
    digest.update(site.drone.model_dump_json().encode())
    frame = tile.geo.frame
    origin = f"{frame.latitude_deg!r},{frame.longitude_deg!r},{frame.altitude_amsl_m!r}"
    digest.update(f"{order.report_mode}|{order.evaluate}|{origin}".encode())
    for solid in neighbourhood_model(tile, building_id).solids:
        digest.update(solid.footprint.wkb)
        bottom = float("nan") if solid.bottom_m is None else solid.bottom_m
        digest.update(struct.pack("<ddd", solid.top_m, bottom, solid.ground_m))
        digest.update(f"{solid.kind}|{solid.label}|{solid.target}".encode())
    return digest.hexdigest()


def _previous(out: Path) -> dict[str, dict[str, Any]]:
    path = out / DISTRICT_JSON
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return dict(data.get("buildings", {}))
    except (OSError, ValueError, AttributeError):
        return {}  # an unreadable summary resumes nothing: every building is planned again


def _write_files(out: Path, result: BuildingResult, site_file: str) -> None:
    """The building's files into ``OUT/<building>/``, replacing an older run's (through a staging folder).

    survey.json names its site file relative to itself: the worker wrote it in a scratch folder,
    so it is saved again here, relative to its final place.
    """
    final = out / building_dir(result.building_id)
    staging = out / f".{building_dir(result.building_id)}.partial"
    shutil.rmtree(staging, ignore_errors=True)
    for relative, data in result.files.items():
        path = staging / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        if relative == "survey.json":
            survey = survey_from_data(json.loads(data), source=str(final / relative))
            save_survey(survey.model_copy(update={"site_file": site_file}), path, relative_to=final)
            continue
        path.write_bytes(data)
    shutil.rmtree(final, ignore_errors=True)
    staging.rename(final)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON through a temporary file and a rename, so an interrupted run never leaves half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)


def run_district(
    tile: Tile,
    out: Path,
    order: WorkOrder,
    options: DistrictOptions,
    *,
    on_result: Callable[[DistrictRun, str], None] | None = None,
) -> DistrictRun:
    """Plan every target of ``tile`` into ``out``; ``on_result(run, building_id)`` after each one is written.

    ``district.json`` is rewritten after every result (by ``on_result``'s caller, the summary), so
    an interrupted run keeps what it finished.
    """
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run = DistrictRun(out)
    previous = _previous(out) if options.resume else {}
    keys = {b: input_key(tile, b, order) for b in tile.geo.target_ids}
    todo: list[str] = []
    for building_id in tile.geo.target_ids:
        old = previous.get(building_id)
        if (
            old is not None
            and old.get("status") == "planned"
            and old.get("input_key") == keys[building_id]
            and (out / building_dir(building_id) / "survey.json").is_file()
        ):
            run.records[building_id] = {**old, "resumed": True}
            run.skipped += 1
        else:
            todo.append(building_id)

    def accept(result: BuildingResult) -> None:
        if result.status == "planned":
            _write_files(out, result, str(Path(tile.geo.site.source_path).absolute()))
        run.records[result.building_id] = {
            **result.record(),
            "input_key": keys[result.building_id],
            "resumed": False,
            "dir": building_dir(result.building_id),
            "finished_s": round(time.perf_counter() - t0, 2),  # since the run started: the growth timeline
        }
        if on_result is not None:
            on_result(run, result.building_id)

    results = _serial(tile, todo, order) if options.serial else _on_ray(tile, todo, order, options, run)
    if options.serial:
        run.engine, run.cpus = "serial (one process)", 1
    for result in results:
        accept(result)
    run.wall_s = time.perf_counter() - t0
    return run


def _serial(tile: Tile, todo: list[str], order: WorkOrder) -> Iterator[BuildingResult]:
    """One building after another in this process (no fault injection: it would kill the driver)."""
    quiet = WorkOrder(order.plan, order.report_mode, order.evaluate, order.on_planned)
    for building_id in todo:
        yield plan_building(tile, building_id, quiet)


_TILES: dict[str, Tile] = {}  # per worker process: the tile, deserialised once per reference


def _tile_of(ref_box: list[Any]) -> Tile:
    """The shared tile, fetched from the object store once per worker process (not once per task)."""
    import ray

    ref = ref_box[0]
    key = ref.hex()
    if key not in _TILES:
        _TILES.clear()
        _TILES[key] = ray.get(ref)
    return _TILES[key]


def _task(ref_box: list[Any], building_id: str, order: WorkOrder) -> BuildingResult:
    """The Ray task: the tile from the object store, then the building's work."""
    return plan_building(_tile_of(ref_box), building_id, order)


def _on_ray(
    tile: Tile, todo: list[str], order: WorkOrder, options: DistrictOptions, run: DistrictRun
) -> Iterator[BuildingResult]:
    """The buildings as Ray tasks, at most ``in_flight`` submitted at once, yielded as they finish."""
    if not todo:
        run.engine = "ray (nothing to plan)"
        return
    ray = connect_ray(options.address)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    run.engine, run.cpus = f"ray {ray.__version__}", cpus
    window = options.in_flight or 2 * cpus
    remote = ray.remote(num_cpus=1, max_retries=0)(_task)
    tile_ref = ray.put(tile)  # once: every task gets the reference, not a copy
    pending = list(reversed(todo))
    running: dict[Any, str] = {}
    while pending or running:
        while pending and len(running) < window:
            building_id = pending.pop()
            running[remote.remote([tile_ref], building_id, order)] = building_id
        ready, _ = ray.wait(list(running), num_returns=1)
        for ref in ready:
            building_id = running.pop(ref)
            try:
                result: BuildingResult = ray.get(ref)
            except ray.exceptions.RayError as exc:  # the worker died, or Ray itself failed the task
                cause = type(exc).__name__
                detail = str(exc).strip().splitlines()
                line = next((d for d in detail if "died" in d or "killed" in d or "exit" in d.lower()), "")
                result = BuildingResult(
                    building_id, "failed", error=f"worker lost ({cause}){': ' + line.strip() if line else ''}"
                )
            yield result
