"""Sub-command ``demo``: plan a shipped site, fly it in the simulator, write geotags and a report.

The demo is the product end to end on one machine, with nothing to configure:

1. plan a shipped example site (``examples/sites/``, real open data) with the planner;
2. make sure the survey needs several flights (if one battery and one upload would do, lower the
   item limit per upload), and write the survey, the ``.plan`` files and the planner's report
   (``OUT/plan/``);
3. start the built-in simulator as its own process (``python -m simulator``; production code never
   imports it) on free ports at a high speed-up, with that battery;
4. fly the whole survey with the executor (``archcapture fly ... --auto-continue``: automatic
   battery swaps), which leaves the run directory ``OUT/run/`` (journal, ``geo.txt``, geotag CSV);
5. while it flies, sample the vehicle's true state from the simulator's control port, then write
   ``OUT/report.md`` and its pictures: planned vs flown path per level, photo positions coloured by
   planned-vs-actual error, coverage per level, battery use per flight.

Every process it starts is stopped in a ``finally`` (terminate, wait, kill), so an interrupted demo
leaves nothing running.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from missions.errors import ArchcaptureError, FlightError, InputError, PlanningError, SplitError
from missions.geodesy import LocalFrame
from missions.model import DroneLimits, Mission, MissionKind, Survey

__all__ = [
    "DEFAULT_SITE",
    "DemoResult",
    "LevelCoverage",
    "TrackSample",
    "available_sites",
    "choose_drone_limits",
    "find_sites_dir",
    "level_coverage",
    "register",
    "resolve_site",
    "run_demo",
    "write_demo_report",
]

DEFAULT_SITE = "helsinki-kamppi"  # a shipped real-data site (examples/sites/<name>/)
SITE_FILE_NAMES = ("site.yaml", "site.yml", "site.json")
SITES_ENV = "ARCHCAPTURE_SITES"  # overrides where the example sites are (the Docker image sets it)
DEFAULT_SPEED = 20.0  # simulated seconds per wall second
TARGET_FLIGHTS = 3  # batteries the demo aims for; at least MIN_FLIGHTS
MIN_FLIGHTS = 2
MIN_MISSION_ITEMS = 8  # DroneLimits' lowest max_mission_items
ITEMS_SLACK = 6  # items above an even share per flight (each flight repeats take-off, land, transits)
ENDURANCE_MARGIN = 1.12  # battery endurance above the exact split point, so estimates are not tight
SIM_READY_TIMEOUT_S = 30.0  # wall seconds for "simulator ready"
STOP_TIMEOUT_S = 5.0  # wall seconds a child gets after SIGTERM before SIGKILL
TRACK_PERIOD_S = 0.05  # wall seconds between two true-state samples
FLY_TIMEOUT_FACTOR = 4.0  # the fly process may take this many times its estimated wall time
FLY_TIMEOUT_EXTRA_S = 180.0  # plus this (connection, uploads, swaps)
PREFLIGHT_DISARM_S = 10.0  # PX4's COM_DISARM_PRFLT default, seconds
AIRBORNE_M = 1.0  # an armed stretch that never rose this high was no flight
LEVEL_BAND_M = 1.5  # a track sample belongs to a level within this height of its altitude


# --------------------------------------------------------------------------------------------
# Finding the example sites
# --------------------------------------------------------------------------------------------
def find_sites_dir() -> Path:
    """The folder of shipped example sites: ``$ARCHCAPTURE_SITES``, else the repository's.

    The package is installed editable from the repository (``make demo``), so the sites are
    found next to the package; a plain install (the Docker image) sets ``ARCHCAPTURE_SITES``.
    """
    env = os.environ.get(SITES_ENV)
    if env:
        path = Path(env)
        if not path.is_dir():
            raise InputError("is not a folder", source=env, field=SITES_ENV)
        return path
    repo_sites = Path(__file__).resolve().parents[1] / "examples" / "sites"
    if repo_sites.is_dir():
        return repo_sites
    raise InputError(
        f"no example sites found (looked in {repo_sites}); run from a clone of the repository "
        f"or set {SITES_ENV} to the examples/sites folder",
        field="--site",
    )


def _site_file_in(folder: Path) -> Path | None:
    """The site file of a site folder (``site.yaml`` or the folder's only YAML/JSON site)."""
    for name in SITE_FILE_NAMES:
        if (folder / name).is_file():
            return folder / name
    candidates = sorted(p for p in folder.glob("*.y*ml") if p.is_file())
    return candidates[0] if len(candidates) == 1 else None


def available_sites(sites_dir: Path | None = None) -> list[str]:
    """Names of the shipped sites (folders holding a site file), sorted."""
    root = sites_dir or find_sites_dir()
    return sorted(p.name for p in root.iterdir() if p.is_dir() and _site_file_in(p) is not None)


def resolve_site(name_or_path: str | None) -> Path:
    """The site file for ``--site``: a path to a file or folder, or the name of a shipped site."""
    given = name_or_path or DEFAULT_SITE
    path = Path(given)
    if path.is_file():
        return path
    if path.is_dir():
        found = _site_file_in(path)
        if found is None:
            raise InputError(f"no site file ({', '.join(SITE_FILE_NAMES)}) in this folder", source=given)
        return found
    sites_dir = find_sites_dir()
    folder = sites_dir / given
    if folder.is_dir() and (found := _site_file_in(folder)) is not None:
        return found
    names = available_sites(sites_dir)
    raise InputError(
        f"no such site file, folder or shipped site; shipped sites: {', '.join(names) or 'none'}",
        source=given,
        field="--site",
    )


# --------------------------------------------------------------------------------------------
# Planning with a demo battery
# --------------------------------------------------------------------------------------------
def _split_count(survey: Survey, drone: DroneLimits) -> int | None:
    """How many flights ``drone`` needs for ``survey`` (None if a pose does not fit a battery)."""
    from missions.split import split_survey

    try:
        return len(split_survey(survey, drone))
    except SplitError:
        return None


def choose_drone_limits(survey: Survey) -> DroneLimits:
    """Drone limits with which the survey needs ``TARGET_FLIGHTS`` (at least 2) flights.

    The demo exists to show battery swaps, and a shipped site may fit one real battery. The
    survey's own limits are kept when they already need several flights. Otherwise the
    per-upload item limit (``max_mission_items``) is lowered, as a smaller autopilot's would be,
    until the splitter cuts the survey into enough flights: each flight then still has a full
    battery's margin, as a real survey flight should. Only when that cannot cut the survey is the
    battery endurance shortened instead.
    """
    from missions.split import split_survey

    drone = survey.drone
    flights = split_survey(survey, drone)
    if len(flights) >= MIN_FLIGHTS:
        return drone
    items = sum(f.mavlink_item_count for f in flights)
    for target in range(TARGET_FLIGHTS, MIN_FLIGHTS - 1, -1):
        limit = max(MIN_MISSION_ITEMS, math.ceil(items / target) + ITEMS_SLACK)
        candidate = drone.model_copy(update={"max_mission_items": limit})
        count = _split_count(survey, candidate)
        if limit < drone.max_mission_items and count is not None and count >= MIN_FLIGHTS:
            return candidate
    total_s = sum(f.estimated_time_s for f in flights)
    usable = 1.0 - drone.battery_reserve
    for target in range(TARGET_FLIGHTS, MIN_FLIGHTS - 1, -1):
        endurance = max(31.0, ENDURANCE_MARGIN * total_s / target / usable)
        candidate = drone.model_copy(update={"flight_time_s": round(endurance, 1)})
        count = _split_count(survey, candidate)
        if count is not None and count >= MIN_FLIGHTS:
            return candidate
    raise PlanningError(
        f"survey {survey.name!r} is too small to need {MIN_FLIGHTS} flights with any drone limits",
        field="drone",
    )


def plan_demo_survey(site_file: Path, plan_dir: Path) -> tuple[Survey, Any]:
    """Plan the site, set the demo battery, write survey, ``.plan`` files and the planner's report."""
    import planning
    from missions.export import write_outputs
    from planning.scene import load_scene

    scene = load_scene(str(site_file))
    survey = planning.plan_survey(scene)
    drone = choose_drone_limits(survey)
    survey = survey.model_copy(update={"drone": drone})
    scene = dataclasses.replace(scene, drone=drone)
    write_outputs(survey, plan_dir)
    try:
        from planning.report import write_report
    except ImportError:  # the planner's report is optional to the demo's own report
        print("demo: planning.report is not available; skipping the planner's report", file=sys.stderr)
    else:
        write_report(survey, scene, plan_dir)
    return survey, scene


# --------------------------------------------------------------------------------------------
# The simulator process and its true state
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Conditions:
    """The weather of a demo flight: GNSS error drifting about ``gps_noise_m`` and a wind with gusts.

    The demo flies in realistic conditions by default (issue 10): a survey that only works with a
    perfect position and still air is not shown working.
    """

    gps_noise_m: float = 0.0
    wind_ne_m_s: tuple[float, float] = (0.0, 0.0)

    def simulator_args(self) -> list[str]:
        """The simulator's options for these conditions."""
        return [
            "--gps-noise-m",
            f"{self.gps_noise_m:g}",
            "--wind",
            f"{self.wind_ne_m_s[0]:g},{self.wind_ne_m_s[1]:g}",
        ]

    def describe(self) -> str:
        """One line for the console and the report."""
        if self.gps_noise_m == 0 and self.wind_ne_m_s == (0.0, 0.0):
            return "ideal conditions (no GNSS error, no wind)"
        north, east = self.wind_ne_m_s
        return (
            f"GNSS error drifting about {self.gps_noise_m:g} m (Gauss-Markov, EKF-like), wind "
            f"{math.hypot(north, east):.1f} m/s (N {north:g}, E {east:g}) with gusts"
        )


DEFAULT_CONDITIONS = Conditions(gps_noise_m=2.0, wind_ne_m_s=(4.0, 3.0))


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port the OS says is free right now (UDP by default)."""
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclasses.dataclass(frozen=True)
class SimulatorHandle:
    """A running simulator: where it sends its API link and where it takes control queries."""

    process: subprocess.Popen[bytes]
    api_port: int
    control_port: int
    log_path: Path
    truth_log: Path

    @property
    def connection_url(self) -> str:
        """What the executor listens on (PX4 SITL style: the vehicle sends to this port)."""
        return f"udpin://0.0.0.0:{self.api_port}"


def stop_process(process: subprocess.Popen[bytes], name: str) -> None:
    """Terminate, wait, kill: a child never outlives the demo."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        print(f"demo: {name} did not stop after SIGTERM, killing it", file=sys.stderr)
        process.kill()
        process.wait(timeout=STOP_TIMEOUT_S)


def _tail(path: Path, lines: int = 8) -> str:
    try:
        return " | ".join(path.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-lines:])
    except OSError:
        return ""


@contextmanager
def running_simulator(
    out_dir: Path,
    *,
    speed: float,
    battery_s: float,
    home: tuple[float, float, float],
    seed: int = 0,
    conditions: Conditions | None = None,
) -> Iterator[SimulatorHandle]:
    """Start ``python -m simulator`` on free ports, wait until it is ready, stop it afterwards."""
    api_port, control_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    log_path, truth_log = out_dir / "simulator.log", out_dir / "simulator-truth.jsonl"
    command = [
        sys.executable,
        "-m",
        "simulator",
        "--host",
        "127.0.0.1",
        "--api-port",
        str(api_port),
        "--no-gcs",
        "--speed",
        f"{speed:g}",
        "--battery-s",
        f"{battery_s:.1f}",
        "--home",
        f"{home[0]:.8f},{home[1]:.8f},{home[2]:.2f}",
        "--truth-log",
        str(truth_log),
        "--control-port",
        str(control_port),
        "--seed",
        str(seed),
        # PX4 disarms a vehicle that has not taken off PREFLIGHT_DISARM_S after arming, in simulated
        # time; at a speed-up that window would shrink below the link's heartbeat period, so keep
        # it PREFLIGHT_DISARM_S long in wall time, as an operator at 1x would have it.
        "--param",
        f"COM_DISARM_PRFLT={PREFLIGHT_DISARM_S * speed:g}",
        *(conditions or Conditions()).simulator_args(),
    ]
    with log_path.open("wb") as log:
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + SIM_READY_TIMEOUT_S
        while "simulator ready" not in log_path.read_text(encoding="utf-8", errors="replace"):
            if process.poll() is not None:
                raise FlightError(f"the simulator exited ({process.returncode}): {_tail(log_path)}")
            if time.monotonic() > deadline:
                raise FlightError(f"the simulator was not ready after {SIM_READY_TIMEOUT_S:.0f} s")
            time.sleep(0.05)
        yield SimulatorHandle(process, api_port, control_port, log_path, truth_log)
    finally:
        stop_process(process, "simulator")


class StateClient:
    """``{"query": "state"}`` requests on the simulator's control port (JSON lines over TCP).

    One connection is kept open for many queries (the recorder asks 20 times a second) and
    re-opened after an error.
    """

    def __init__(self, control_port: int, timeout_s: float = 1.0) -> None:
        self._port, self._timeout = control_port, timeout_s
        self._sock: socket.socket | None = None
        self._buffer = b""

    def query(self) -> dict[str, Any]:
        """The simulator's answer to one state query."""
        try:
            if self._sock is None:
                self._sock = socket.create_connection(("127.0.0.1", self._port), timeout=self._timeout)
                self._buffer = b""
            self._sock.sendall(b'{"query": "state"}\n')
            while b"\n" not in self._buffer:
                chunk = self._sock.recv(65536)
                if not chunk:
                    raise ConnectionError("control port closed")
                self._buffer += chunk
        except OSError:
            self.close()
            raise
        line, _, self._buffer = self._buffer.partition(b"\n")
        answer = json.loads(line.decode("utf-8"))
        if not isinstance(answer, dict):
            raise ValueError("state answer is not an object")
        return answer

    def close(self) -> None:
        """Drop the connection (the next query opens a new one)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None


@dataclasses.dataclass(frozen=True)
class TrackSample:
    """The vehicle's true state at one moment (from the simulator), in plain units."""

    wall_s: float
    sim_s: float | None
    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float
    battery: float | None  # remaining fraction 0..1
    armed: bool
    mode: str


def _first(d: dict[str, Any], *keys: str) -> Any:
    for key in keys:
        if key in d and d[key] is not None:
            return d[key]
    return None


def parse_state(state: dict[str, Any], wall_s: float) -> TrackSample | None:
    """A track sample from a state answer (None when it has no position yet)."""
    if isinstance(state.get("state"), dict):  # the control port wraps it: {"ok": true, "state": {...}}
        state = state["state"]
    position: dict[str, Any] = state["position"] if isinstance(state.get("position"), dict) else state
    lat = _first(position, "latitude_deg", "lat_deg", "lat")
    lon = _first(position, "longitude_deg", "lon_deg", "lon")
    rel = _first(position, "relative_altitude_m", "rel_alt", "rel_alt_m", "relative_alt")
    if lat is None or lon is None or rel is None:
        return None
    battery_raw = _first(state, "battery", "battery_remaining", "battery_fraction")
    if isinstance(battery_raw, dict):
        battery_raw = _first(battery_raw, "remaining", "fraction", "remaining_percent", "percent")
    battery = None if battery_raw is None else float(battery_raw)
    if battery is not None and battery > 1.0:
        battery /= 100.0
    sim_s = _first(state, "sim_time_s", "time_s", "sim_s")
    return TrackSample(
        wall_s=wall_s,
        sim_s=None if sim_s is None else float(sim_s),
        latitude_deg=float(lat),
        longitude_deg=float(lon),
        relative_altitude_m=float(rel),
        battery=battery,
        armed=bool(_first(state, "armed") or False),
        mode=str(_first(state, "mode", "flight_mode") or ""),
    )


class TrackRecorder:
    """Samples the simulator's true state in a background thread while the executor flies.

    The executor's journal holds geotags, not a position track; the flown path and the battery
    curve of the report come from these samples, written to ``track.jsonl`` as they arrive.
    """

    def __init__(self, control_port: int, path: Path, period_s: float = TRACK_PERIOD_S) -> None:
        self._port, self._path, self._period = control_port, path, period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo.track", daemon=True)
        self.samples: list[TrackSample] = []
        self.failures = 0

    def __enter__(self) -> TrackRecorder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        start = time.monotonic()
        client = StateClient(self._port)
        with self._path.open("w", encoding="utf-8") as out:
            while not self._stop.is_set():
                try:
                    sample = parse_state(client.query(), time.monotonic() - start)
                except (OSError, ValueError):
                    self.failures += 1
                    sample = None
                if sample is not None:
                    self.samples.append(sample)
                    out.write(json.dumps(dataclasses.asdict(sample)) + "\n")
                    out.flush()
                self._stop.wait(self._period)
        client.close()


# --------------------------------------------------------------------------------------------
# Flying with the executor
# --------------------------------------------------------------------------------------------
def fly_survey(survey_file: Path, connect: str, run_dir: Path, *, timeout_s: float) -> int:
    """Run ``archcapture fly`` with automatic battery swaps; returns its exit code.

    A separate process, like an operator's: its console progress shows live, and stopping the
    demo stops it (terminate, wait, kill).
    """
    command = [
        sys.executable,
        "-m",
        "archcapture",
        "fly",
        str(survey_file),
        "--connect",
        connect,
        "--run-dir",
        str(run_dir),
        "--auto-continue",
    ]
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL)
    try:
        return process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise FlightError(f"the executor did not finish within {timeout_s:.0f} s") from exc
    finally:
        stop_process(process, "executor")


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


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------
def _default_out() -> Path:
    return Path("runs") / f"demo-{datetime.now(UTC):%Y%m%d-%H%M%S}"


def _estimated_wall_s(survey: Survey, speed: float) -> float:
    from missions.split import split_survey

    return sum(f.estimated_time_s for f in split_survey(survey, survey.drone)) / speed


def run_demo(
    site: str | None = None,
    out_dir: Path | None = None,
    *,
    speed: float = DEFAULT_SPEED,
    keep_going: bool = False,
    seed: int = 0,
    conditions: Conditions = DEFAULT_CONDITIONS,
) -> DemoResult:
    """Plan, fly and report one example site; every started process is stopped before returning."""
    if not (math.isfinite(speed) and 1.0 <= speed <= 200.0):
        raise InputError("must be between 1 and 200", field="--speed")
    started = time.monotonic()
    site_file = resolve_site(site)
    out = out_dir or _default_out()
    if out.exists() and any(out.iterdir()):
        raise InputError("output folder exists and is not empty; choose another --out", source=str(out))
    plan_dir, run_dir = out / "plan", out / "run"
    out.mkdir(parents=True, exist_ok=True)
    print(f"demo: planning {site_file} ...", flush=True)
    survey, scene = plan_demo_survey(site_file, plan_dir)
    flights = _split_count(survey, survey.drone) or 0
    print(
        f"demo: {len(survey.photo_ids)} photo poses in {len(survey.missions)} missions, "
        f"{flights} flights with a {survey.drone.flight_time_s:.0f} s battery",
        flush=True,
    )
    home = (survey.takeoff.latitude_deg, survey.takeoff.longitude_deg, survey.takeoff.altitude_amsl_m)
    timeout_s = FLY_TIMEOUT_FACTOR * _estimated_wall_s(survey, speed) + FLY_TIMEOUT_EXTRA_S
    code = 1
    failure: str | None = None
    samples: list[TrackSample] = []
    try:
        with running_simulator(
            out,
            speed=speed,
            battery_s=survey.drone.flight_time_s,
            home=home,
            seed=seed,
            conditions=conditions,
        ) as sim:
            print(
                f"demo: simulator up (api port {sim.api_port}, {speed:g}x), flying in "
                f"{conditions.describe()} ...",
                flush=True,
            )
            with TrackRecorder(sim.control_port, out / "track.jsonl") as recorder:
                try:
                    code = fly_survey(
                        plan_dir / "survey.json", sim.connection_url, run_dir, timeout_s=timeout_s
                    )
                finally:
                    samples = list(recorder.samples)
    except ArchcaptureError as exc:
        if not keep_going:
            raise
        failure = exc.one_line()
        print(f"demo: {failure}; writing the report of what was flown (--keep-going)", file=sys.stderr)
    report, figures, photos = write_demo_report(
        out,
        survey,
        scene,
        run_dir,
        samples,
        speed=speed,
        wall_s=time.monotonic() - started,
        site_file=site_file,
        conditions=conditions,
    )
    taken = {p.photo_id for p in photos}
    missing = tuple(pid for pid in survey.photo_ids if pid not in taken)
    return DemoResult(
        out_dir=out,
        plan_dir=plan_dir,
        run_dir=run_dir,
        report=report,
        figures=figures,
        planned_photos=len(survey.photo_ids),
        geotags=len(photos),
        flights=len(split_flights(samples)),
        missing=missing,
        executor_exit=code,
        wall_s=time.monotonic() - started,
        failure=failure,
    )


def _print_result(result: DemoResult) -> None:
    print(
        f"demo: {result.geotags}/{result.planned_photos} photos geotagged in {result.flights} flights, "
        f"{result.wall_s:.0f} s"
    )
    print(f"  report      {result.report}")
    print(f"  pictures    {result.report.parent / 'figures'}")
    print(f"  survey      {result.plan_dir / 'survey.json'}")
    print(f"  .plan files {result.plan_dir / 'plans'}")
    print(f"  journal     {result.run_dir / 'journal.sqlite'}")
    print(f"  geo.txt     {result.run_dir / 'geo.txt'}")
    print(f"  geotags     {result.run_dir / 'geotags.csv'}")


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Let SIGTERM unwind like Ctrl-C, so the ``finally`` blocks stop the children.

    Python's default SIGTERM ends the process at once and would orphan the simulator and the
    executor; ``timeout``, ``kill`` and service managers send SIGTERM.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _conditions(args: argparse.Namespace) -> Conditions:
    wind = args.wind
    if wind is None:
        return Conditions(gps_noise_m=args.gps_noise_m, wind_ne_m_s=DEFAULT_CONDITIONS.wind_ne_m_s)
    try:
        north, east = (float(v) for v in wind.split(","))
    except ValueError:
        raise InputError(f"must be NORTH,EAST in m/s, got {wind!r}", field="--wind") from None
    if not (math.isfinite(north) and math.isfinite(east)) or math.hypot(north, east) > 15.0:
        raise InputError("must be finite and at most 15 m/s", field="--wind")
    return Conditions(gps_noise_m=args.gps_noise_m, wind_ne_m_s=(north, east))


def _demo(args: argparse.Namespace) -> int:
    with _sigterm_as_interrupt():
        if not (math.isfinite(args.gps_noise_m) and 0.0 <= args.gps_noise_m <= 10.0):
            raise InputError("must be between 0 and 10 m", field="--gps-noise-m")
        result = run_demo(
            args.site,
            args.out,
            speed=args.speed,
            keep_going=args.keep_going,
            seed=args.seed,
            conditions=_conditions(args),
        )
    _print_result(result)
    if result.failure is not None:
        raise FlightError(result.failure)
    if result.executor_exit != 0:
        raise FlightError(f"the executor stopped with exit code {result.executor_exit}; see {result.run_dir}")
    if result.missing:
        raise FlightError(f"{len(result.missing)} planned photos have no geotag (first: {result.missing[0]})")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="plan an example site, fly it in the simulator with battery swaps, write geotags and a report",
        description=(
            "Plan a shipped example site (real open data), start the built-in simulator at a high "
            "speed-up, fly the whole survey with the executor over several batteries with automatic "
            "swaps, and write a run folder with the survey, the .plan files, the journal, geo.txt "
            "and a report with pictures. Everything it starts is stopped when it ends."
        ),
    )
    parser.add_argument(
        "--site",
        metavar="NAME|PATH",
        default=None,
        help=f"a shipped site name or a site file/folder (default {DEFAULT_SITE})",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=Path,
        default=None,
        help="run folder to create (default runs/demo-<UTC time>)",
    )
    parser.add_argument(
        "--speed",
        metavar="N",
        type=float,
        default=DEFAULT_SPEED,
        help=f"simulator speed-up, simulated seconds per second (default {DEFAULT_SPEED:g})",
    )
    parser.add_argument(
        "--keep-going",
        action="store_true",
        help="write the report of what was flown even when the simulator or a flight fails",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (default 0)")
    parser.add_argument(
        "--gps-noise-m",
        type=float,
        default=DEFAULT_CONDITIONS.gps_noise_m,
        help="GNSS error of the simulated vehicle in metres, drifting "
        f"(default {DEFAULT_CONDITIONS.gps_noise_m:g}; 0 = ideal)",
    )
    parser.add_argument(
        "--wind",
        metavar="N,E",
        default=None,
        help="mean wind in m/s blowing towards north,east, with gusts (default "
        f"{DEFAULT_CONDITIONS.wind_ne_m_s[0]:g},{DEFAULT_CONDITIONS.wind_ne_m_s[1]:g}; 0,0 = still air)",
    )
    parser.set_defaults(func=_demo)
