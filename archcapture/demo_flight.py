"""The demo's flight: the simulator as its own process, its true state sampled, the executor flying.

``running_simulator`` starts ``python -m simulator`` on free ports (production code never
imports the simulator) and stops it in a ``finally``; ``TrackRecorder`` samples the vehicle's
true state from the simulator's control port while ``fly_survey`` runs ``archcapture fly`` as a
child process with automatic battery swaps. The conditions (GNSS drift, wind and gusts) are
the simulator's settings.
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from missions.errors import FlightError

__all__ = [
    "DEFAULT_CONDITIONS",
    "Conditions",
    "SimulatorHandle",
    "StateClient",
    "TrackRecorder",
    "TrackSample",
    "fly_survey",
    "free_port",
    "parse_state",
    "running_simulator",
    "stop_process",
]

SIM_READY_TIMEOUT_S = 30.0  # wall seconds for "simulator ready"
STOP_TIMEOUT_S = 5.0  # wall seconds a child gets after SIGTERM before SIGKILL
TRACK_PERIOD_S = 0.05  # wall seconds between two true-state samples
PREFLIGHT_DISARM_S = 10.0  # PX4's COM_DISARM_PRFLT default, seconds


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

