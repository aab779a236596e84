"""Test helper: ``running_simulator(**options)`` starts ``python -m simulator`` on free ports.

    with running_simulator(speed=20) as sim:
        await mavsdk.add_any_connection(sim.connection_url)
        ...

The context manager waits for the "simulator ready" line, yields a :class:`RunningSimulator`, and
always terminates (then kills) the process, so no simulator outlives a test. Keyword options map to
command-line flags (``battery_s=60`` -> ``--battery-s 60``; ``faults=[...]`` -> repeated ``--fault``;
``params={"RTL_RETURN_ALT": 20}`` -> ``--param``; True flags such as ``sih_battery=True``).
Set ``ARCHCAPTURE_SIM_KEEP=DIR`` to keep each run's truth log and stderr under DIR.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simulator import control

__all__ = ["RunningSimulator", "free_tcp_port", "free_udp_port", "running_simulator"]

READY_TIMEOUT_S = 15.0


def free_udp_port() -> int:
    """A UDP port nobody is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def free_tcp_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass
class RunningSimulator:
    """Handles to a simulator process started by ``running_simulator``."""

    process: subprocess.Popen[str]
    api_port: int
    gcs_port: int
    control_port: int
    truth_log: Path
    speed: float

    @property
    def connection_url(self) -> str:
        """What to pass to ``Mavsdk.add_any_connection``."""
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def gcs_connection_url(self) -> str:
        """A second client (a ground station) listens here."""
        return f"udpin://0.0.0.0:{self.gcs_port}"

    def control(self, obj: dict[str, Any]) -> dict[str, Any]:
        """Send one control request."""
        return control.send(self.control_port, obj)

    def state(self) -> dict[str, Any]:
        """The vehicle state from the control port."""
        answer = self.control({"query": "state"})
        return dict(answer["state"])

    def truth(self) -> list[dict[str, Any]]:
        """Every truth-log record written so far.

        The simulator appends to the log while a test reads it: a last line without its newline
        is still being written, and is left for the next read.
        """
        import json

        if not self.truth_log.exists():
            return []
        text = self.truth_log.read_text(encoding="utf-8")
        complete = text[: text.rfind("\n") + 1]
        return [json.loads(line) for line in complete.splitlines() if line.strip()]


def _flags(options: dict[str, Any]) -> list[str]:
    args: list[str] = []
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        if key == "faults":
            for spec in value:
                args += ["--fault", str(spec)]
        elif key == "params":
            for name, val in dict(value).items():
                args += ["--param", f"{name}={val}"]
        elif key == "home":
            args += [flag, ",".join(str(x) for x in value)]
        elif value is True:
            args.append(flag)
        elif value is False or value is None:
            continue
        else:
            args += [flag, str(value)]
    return args


@contextlib.contextmanager
def running_simulator(**options: Any) -> Iterator[RunningSimulator]:
    """Start a simulator subprocess on free ports; stop it on exit, whatever happens."""
    api_port = int(options.pop("api_port", 0)) or free_udp_port()
    gcs_port = int(options.pop("gcs_port", 0)) or free_udp_port()
    control_port = int(options.pop("control_port", 0)) or free_tcp_port()
    tmpdir = tempfile.TemporaryDirectory(prefix="archcapture-sim-")
    truth = options.pop("truth_log", None) or Path(tmpdir.name) / "truth.jsonl"
    # stderr goes to a file: a pipe nobody reads could fill up and stall the simulator.
    stderr_path = Path(tmpdir.name) / "stderr.txt"
    speed = float(options.get("speed", 1.0))
    command = [
        sys.executable,
        "-m",
        "simulator",
        "--api-port",
        str(api_port),
        "--gcs-port",
        str(gcs_port),
        "--control-port",
        str(control_port),
        "--truth-log",
        str(truth),
        *_flags(options),
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    stderr_file = stderr_path.open("w", encoding="utf-8")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr_file, text=True, env=env)
    try:
        _wait_ready(process, stderr_path)
        yield RunningSimulator(process, api_port, gcs_port, control_port, Path(truth), speed)
    finally:
        _terminate(process)
        stderr_file.close()
        keep = os.environ.get("ARCHCAPTURE_SIM_KEEP")  # debugging: keep each run's truth log and stderr
        if keep:
            import shutil

            target = Path(keep) / f"sim-{api_port}"
            target.mkdir(parents=True, exist_ok=True)
            for path in (Path(truth), stderr_path):
                if path.exists():
                    shutil.copy(path, target / path.name)
        tmpdir.cleanup()


def _wait_ready(process: subprocess.Popen[str], stderr_path: Path) -> None:
    assert process.stdout is not None
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + READY_TIMEOUT_S
    try:
        while time.monotonic() < deadline:
            if not selector.select(timeout=0.2):
                if process.poll() is not None:
                    break
                continue
            line = process.stdout.readline()
            if line.startswith("simulator ready"):
                return
            if not line and process.poll() is not None:
                break
    finally:
        selector.close()
    stderr = stderr_path.read_text(encoding="utf-8", errors="replace")[-2000:]
    raise RuntimeError(f"simulator did not become ready (exit code {process.poll()}): {stderr}")


def _terminate(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=3.0)
    if process.stdout is not None:
        process.stdout.close()
