"""Real PX4 SITL (SIH quadrotor) for the ``px4`` tests: found, started at a survey's take-off, stopped.

The PX4 build is not part of this repository (docs/px4.md says how to build one with PX4's own
recipe); ``ARCHCAPTURE_PX4_SITL`` names its ``build/px4_sitl_default`` folder. Each test gets a
fresh PX4 process in its own working directory (no parameters or dataman of an earlier run), on
instance 1 (``ARCHCAPTURE_PX4_INSTANCE`` chooses another): its API link sends from UDP 14581 to
14541, where the executor listens with ``udpin://127.0.0.1:14541``. Everything stays on the loopback interface.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

ENV_VAR = "ARCHCAPTURE_PX4_SITL"
# PX4's own instructions clone PX4-Autopilot into the home folder and build there.
DOCUMENTED_FOLDER = Path.home() / "PX4-Autopilot" / "build" / "px4_sitl_default"
# Instance 1 unless ARCHCAPTURE_PX4_INSTANCE says otherwise (two PX4 runs on one machine must not
# share ports: instance N's API link is UDP 14580+N -> 14540+N).
INSTANCE = int(os.environ.get("ARCHCAPTURE_PX4_INSTANCE", "1"))
API_PORT = 14540 + INSTANCE
# What the survey needs of PX4 (as the capture in shared/px4-sitl-capture and docker-compose.yml):
# the camera trigger driven by the mission over MAVLink, gimbal protocol v2 in, AUX output.
SURVEY_PARAMS = {"TRIG_MODE": "4", "TRIG_INTERFACE": "3", "MNT_MODE_IN": "4", "MNT_MODE_OUT": "0"}


def find_build() -> tuple[Path | None, str]:
    """The PX4 SITL build folder to fly, or None and the reason a test skips."""
    named = os.environ.get(ENV_VAR)
    folder = Path(named) if named else DOCUMENTED_FOLDER
    if (folder / "bin" / "px4").is_file() and (folder / "etc" / "init.d-posix" / "rcS").is_file():
        return folder, ""
    where = f"{ENV_VAR}={named}" if named else f"{ENV_VAR} is not set and {DOCUMENTED_FOLDER}"
    return None, f"no PX4 SITL build: {where} holds no bin/px4 and etc/ (build one as docs/px4.md says)"


def port_in_use(port: int) -> bool:
    """True when something already holds UDP ``port`` on the loopback (another PX4 client)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


@dataclass
class Px4:
    """A running PX4 SITL: its process, console log and the URL the executor connects with."""

    process: subprocess.Popen[bytes]
    console: Path
    connect: str

    def log(self) -> str:
        return self.console.read_text(errors="replace")


@contextmanager
def running_px4(
    build: Path, workdir: Path, home: tuple[float, float, float], battery_s: float
) -> Iterator[Px4]:
    """PX4 SITL SIH at ``home`` (lat, lon, alt AMSL) with a ``battery_s`` battery; killed on exit."""
    workdir.mkdir(parents=True, exist_ok=True)
    env = {
        **os.environ,
        "PX4_SYS_AUTOSTART": "10040",
        "PX4_SIMULATOR": "sihsim",
        "PX4_SIM_MODEL": "sihsim_quadx",
        "PX4_HOME_LAT": f"{home[0]:.8f}",
        "PX4_HOME_LON": f"{home[1]:.8f}",
        "PX4_HOME_ALT": f"{home[2]:.3f}",
        # SIH's battery lasts SIM_BAT_DRAIN seconds; its default 60 s ends every flight at once.
        "PX4_PARAM_SIM_BAT_DRAIN": f"{battery_s:.0f}",
        **{f"PX4_PARAM_{name}": value for name, value in SURVEY_PARAMS.items()},
    }
    console = workdir / "px4-console.txt"
    with console.open("wb") as out:
        process = subprocess.Popen(
            [str(build / "bin" / "px4"), "-d", "-i", str(INSTANCE), "-w", str(workdir), str(build / "etc")],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,  # its own process group: stopped as one, never by name
        )
    px4 = Px4(process, console, f"udpin://127.0.0.1:{API_PORT}")
    try:
        deadline = time.monotonic() + 60
        while "Startup script returned successfully" not in px4.log():
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"PX4 SITL did not start:\n{px4.log()[-3000:]}")
            time.sleep(0.2)
        yield px4
    finally:
        stop_group(process)


def stop_group(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM the process group we started, SIGKILL it if it lingers."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
