"""``docker compose up`` for real: a Docker engine, the images ``make images`` builds, a survey over MQTT.

Opt-in (``pytest -m docker``): it needs root (to start dockerd), builds every image from Debian
packages on the first run (minutes) and flies a whole survey in real time. It runs the project's
own scripts as a user would (``deploy/images/docker-engine.sh``, ``make images``), then
``docker compose up`` with ``deploy/compose.loopback.yml`` in a scratch project folder (the
compose file, ``.env`` and ``deploy/`` of this tree; ``./surveys`` and ``./runs`` beside them),
drops a planned box survey into ``./surveys``, sends ``start`` over MQTT with the broker's password
(and ``continue`` after a battery swap), and checks that ``./runs`` holds a geo.txt with every
planned photo once. ``docker compose down`` must leave no container and no process behind. Every
service uses the host's network on 127.0.0.1: nothing is sent to another address.

The PX4 profile runs as well when a PX4 SITL build folder is found (``ARCHCAPTURE_PX4_SITL``, see
docs/px4.md): ``make images PX4_SITL_BUILD=...`` packages it, no compile, no network.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import shutil
import socket
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import aiomqtt
import pytest
import yaml
from e2e_helpers import REPO, dotenv, free_port

from missions.export import write_outputs
from planning import plan_survey
from planning.scene import load_scene

pytestmark = pytest.mark.docker

SURVEY_FILE = "box.json"
# PX4 SITL -i N, API link on UDP 14540 + N: 5 unless ARCHCAPTURE_PX4_INSTANCE says otherwise (the
# variable tests/px4 reads too), clear of instance 1, the default of tests/px4.
PX4_INSTANCE = int(os.environ.get("ARCHCAPTURE_PX4_INSTANCE", "5"))
BUILD_TIMEOUT_S = 3600  # the first "make images" on the vfs storage driver takes tens of minutes


def _px4_build() -> Path | None:
    """The PX4 SITL build folder named by ARCHCAPTURE_PX4_SITL (docs/px4.md), if it holds bin/px4."""
    folder = os.environ.get("ARCHCAPTURE_PX4_SITL")
    if folder and (Path(folder) / "bin" / "px4").is_file():
        return Path(folder)
    return None


@pytest.fixture(scope="module")
def docker_engine() -> None:
    """A running engine with Compose v2, started by the project's script, or a skip saying why not."""
    if shutil.which("docker") is None and shutil.which("apt-get") is None:
        pytest.skip("no docker CLI and no apt-get to install Debian's docker.io")
    if os.geteuid() != 0 and subprocess.run(["docker", "info"], capture_output=True).returncode != 0:
        pytest.skip("no running Docker engine, and starting dockerd needs root")
    result = subprocess.run(
        ["sh", str(REPO / "deploy/images/docker-engine.sh")], capture_output=True, text=True, timeout=900
    )
    if result.returncode != 0:
        pytest.skip(f"no Docker engine could start: {(result.stderr or result.stdout).strip()[-400:]}")


@pytest.fixture(scope="module")
def images(docker_engine: None) -> float:
    """``make images`` (with the px4 image when a PX4 build is there); returns its wall time."""
    started = time.monotonic()
    command = ["make", "images"]
    px4 = _px4_build()
    if px4 is not None:
        command.append(f"PX4_SITL_BUILD={px4}")
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert result.returncode == 0, (result.stdout[-3000:], result.stderr[-3000:])
    return time.monotonic() - started


@dataclass
class Stack:
    """A scratch compose project: its folder, its name, the variables compose gets."""

    folder: Path
    name: str
    env: dict[str, str]

    def compose(self, *args: str, timeout_s: float = 600) -> subprocess.CompletedProcess[str]:
        command = ["docker", "compose", "-p", self.name, "-f", "docker-compose.yml", "-f",
                   "deploy/compose.loopback.yml", *args]  # fmt: skip
        return subprocess.run(
            command, cwd=self.folder, env={**os.environ, **self.env}, capture_output=True, text=True,
            timeout=timeout_s,
        )  # fmt: skip

    def containers(self) -> list[str]:
        label = f"label=com.docker.compose.project={self.name}"
        out = subprocess.run(["docker", "ps", "-aq", "--filter", label], capture_output=True, text=True)
        return out.stdout.split()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _project(tmp_path: Path, profile: str, survey_json: Path, home: tuple[float, float, float]) -> Stack:
    """The folder a user has: compose file, .env, deploy/; ./surveys and ./runs (uid 1000) beside."""
    folder = tmp_path / f"stack-{profile}"
    folder.mkdir()
    for name in ("docker-compose.yml", ".env"):
        shutil.copy2(REPO / name, folder / name)
    (folder / "deploy").symlink_to(REPO / "deploy", target_is_directory=True)
    for data in ("surveys", "runs"):
        (folder / data).mkdir()
        os.chown(folder / data, 1000, 1000)
    env = {
        "COMPOSE_PROFILES": profile,
        "ARCHCAPTURE_MQTT_PORT": str(free_port()),
        "ARCHCAPTURE_SIM_CONTROL_PORT": str(free_port()),
        "ARCHCAPTURE_API_PORT": str(14540 + PX4_INSTANCE if profile == "px4" else _free_udp_port()),
        "ARCHCAPTURE_PX4_INSTANCE": str(PX4_INSTANCE),
        "ARCHCAPTURE_HOME_LAT": f"{home[0]:.7f}",
        "ARCHCAPTURE_HOME_LON": f"{home[1]:.7f}",
        "ARCHCAPTURE_HOME_ALT": f"{home[2]:.2f}",
    }
    return Stack(folder, f"archcapture-test-{profile}-{uuid.uuid4().hex[:6]}", env)


async def _operate(port: int, password: str, deadline_s: float) -> list[str]:
    """The operator over MQTT: ``start`` once the daemon is idle, ``continue`` after each swap.

    Returns the event kinds seen, up to ``survey_done`` or ``error``, or up to a refused command."""
    events: list[str] = []
    async with aiomqtt.Client("127.0.0.1", port, username="archcapture", password=password) as client:
        await client.subscribe("archcapture/v1/drone1/#")
        started = False
        async with asyncio.timeout(deadline_s):
            async for message in client.messages:
                leaf = str(message.topic).removeprefix("archcapture/v1/drone1/")
                body = json.loads(message.payload)
                if leaf == "status" and body["state"] == "online" and body["phase"] == "idle" and not started:
                    start = {"command": "start", "survey": SURVEY_FILE, "id": "1"}
                    await client.publish("archcapture/v1/drone1/cmd", json.dumps(start), qos=1)
                    started = True
                elif leaf == "cmd/reply" and not body["accepted"]:
                    # A refused command (say a survey the daemon cannot find in its inbox) ends the run
                    # now rather than at the deadline.
                    events.append(f"refused {body.get('command')}: {body.get('error')}")
                    return events
                elif leaf == "event":
                    events.append(body["kind"])
                    if body["kind"] == "battery_swap":
                        await client.publish("archcapture/v1/drone1/cmd", '{"command": "continue"}', qos=1)
                    if body["kind"] in {"survey_done", "error"}:
                        return events
    return events


def _geo_txt_photos(runs: Path) -> tuple[list[str], list[str]]:
    """(image names in geo.txt, photo ids in geotags.csv) of the one run directory in ``runs``."""
    (run_dir,) = [p for p in runs.iterdir() if p.is_dir() and p.name.startswith("box-")]
    lines = (run_dir / "geo.txt").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "EPSG:4326"
    with (run_dir / "geotags.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted(line.split()[0] for line in lines[1:]) == sorted(row["file_name"] for row in rows)
    return [line.split()[0] for line in lines[1:]], [row["photo_id"] for row in rows]


@pytest.fixture(scope="module")
def box_survey(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[Path, list[str], tuple[float, float, float]]:
    """A planned survey of examples/sites/synthetic-box: its survey.json, photo ids and take-off."""
    out = tmp_path_factory.mktemp("plan")
    survey = plan_survey(load_scene(str(REPO / "examples" / "sites" / "synthetic-box" / "site.yaml")))
    write_outputs(survey, out)
    t = survey.takeoff
    return out / "survey.json", list(survey.photo_ids), (t.latitude_deg, t.longitude_deg, t.altitude_amsl_m)


def _full_ids(ids: list[str]) -> list[str]:
    if not ids:
        return []
    out = subprocess.run(["docker", "inspect", "-f", "{{.Id}}", *ids], capture_output=True, text=True)
    return out.stdout.split()


def _processes_of(containers: list[str]) -> list[int]:
    """Host processes still in the cgroup of one of ``containers`` (their /proc/PID/cgroup names it)."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cgroup = (proc / "cgroup").read_text()
            except OSError:
                continue
            if any(cid in cgroup for cid in containers):
                found.append(int(proc.name))
    return found


def _fly(stack: Stack, survey_json: Path, photo_ids: list[str], deadline_s: float) -> dict[str, float]:
    """compose up, fly over MQTT, check geo.txt, compose down; the figures for docs/deployment.md."""
    figures: dict[str, float] = {}
    started = time.monotonic()
    containers: list[str] = []
    try:
        up = stack.compose("up", "-d", "--no-build", "--wait", "--wait-timeout", "300", timeout_s=420)
        assert up.returncode == 0, (
            up.stdout[-2000:],
            up.stderr[-2000:],
            stack.compose("logs").stdout[-4000:],
        )
        figures["up_s"] = time.monotonic() - started
        containers = _full_ids(stack.containers())
        assert len(containers) == 3, "mosquitto, executor and the vehicle"
        for cid in containers:
            mode = subprocess.run(["docker", "inspect", "-f", "{{.HostConfig.NetworkMode}}", cid],
                                  capture_output=True, text=True).stdout.strip()  # fmt: skip
            assert mode == "host", f"container {cid} is on network {mode}, not the host's loopback"
        # As docs/deployment.md: readable by the container's user ("plan" writes survey.json 0600).
        dropped = stack.folder / "surveys" / SURVEY_FILE
        shutil.copyfile(survey_json, dropped)
        dropped.chmod(0o644)
        flying = time.monotonic()
        password = dotenv()["ARCHCAPTURE_MQTT_PASSWORD"]
        events = asyncio.run(_operate(int(stack.env["ARCHCAPTURE_MQTT_PORT"]), password, deadline_s))
        figures["flight_s"] = time.monotonic() - flying
        assert "survey_done" in events, (events, stack.compose("logs", "--tail", "80").stdout[-6000:])
        names, ids = _geo_txt_photos(stack.folder / "runs")
        assert len(names) == len(set(names)) == len(photo_ids)
        assert sorted(ids) == sorted(photo_ids)
        figures["photos"] = len(names)
        figures["swaps"] = events.count("battery_swap")
    finally:
        down = stack.compose("down", "-v", "--remove-orphans", "-t", "30", timeout_s=300)
    assert down.returncode == 0, down.stderr[-2000:]
    assert stack.containers() == [], "docker compose down left containers"
    leftover = _processes_of(containers)
    assert not leftover, f"processes of the stack's containers still run after down: {leftover}"
    figures["total_s"] = time.monotonic() - started
    return figures


@pytest.mark.timeout(BUILD_TIMEOUT_S + 1800)
def test_sim_profile_flies_the_box_survey_started_over_mqtt(
    images: float, box_survey: tuple[Path, list[str], tuple[float, float, float]], tmp_path: Path
) -> None:
    survey_json, photo_ids, home = box_survey
    stack = _project(tmp_path, "sim", survey_json, home)
    figures = _fly(stack, survey_json, photo_ids, deadline_s=1500)
    print(f"\nmake images {images:.0f} s; sim profile: {figures}")


@pytest.mark.timeout(BUILD_TIMEOUT_S + 1800)
def test_px4_profile_flies_the_box_survey_started_over_mqtt(
    images: float, box_survey: tuple[Path, list[str], tuple[float, float, float]], tmp_path: Path
) -> None:
    if _px4_build() is None:
        pytest.skip(
            "no PX4 SITL build: set ARCHCAPTURE_PX4_SITL to a build/px4_sitl_default folder (docs/px4.md)"
        )
    survey_json, photo_ids, home = box_survey
    stack = _project(tmp_path, "px4", survey_json, home)
    figures = _fly(stack, survey_json, photo_ids, deadline_s=1500)
    print(f"\nmake images {images:.0f} s; px4 profile: {figures}")


IMAGE = "archcapture:latest"  # docker-compose.yml's executor image, built by "make images"


def _in_image(out: Path, *args: str, timeout_s: float) -> subprocess.CompletedProcess[str]:
    """One ``archcapture`` command in a throw-away container with no network, ``out`` at /data/out."""
    command = ["docker", "run", "--rm", "--network", "none", "-v", f"{out}:/data/out", IMAGE, *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.timeout(BUILD_TIMEOUT_S + 1800)
def test_reconstruct_in_the_image_gives_one_model(images: float, tmp_path: Path) -> None:
    """Issue 21: ``plan`` then ``reconstruct`` (realistic, the default) of the box inside the image,
    as its unprivileged user with no network: exit 0, every planned photo rendered, one model. The
    image's headless EGL (Mesa llvmpipe) is what renders; a missing GL library fails here.

    The box is planned for reconstruction (``plan: {for_reconstruction: true}``, opt-in, README
    "Planning"): the default coverage plan is predicted to fall into several SfM models, and did
    (49 photos, models of 33 and 16, in this image on 2026-12-24)."""
    out = tmp_path / "out"
    shutil.copytree(REPO / "examples" / "sites" / "synthetic-box", out / "site")
    site_yaml = out / "site" / "site.yaml"
    config = yaml.safe_load(site_yaml.read_text(encoding="utf-8"))
    config["plan"] = {**config.get("plan", {}), "for_reconstruction": True}
    site_yaml.write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    for folder in (out, out / "site"):
        os.chown(folder, 1000, 1000)  # the image's user
    site = "/data/out/site/site.yaml"
    plan = _in_image(out, "plan", site, "-o", "/data/out/plan", "--no-progress", timeout_s=900)
    assert plan.returncode == 0, plan.stderr[-3000:]
    missions = json.loads((out / "plan" / "survey.json").read_text(encoding="utf-8"))["missions"]
    planned = sum(item["kind"] == "photo" for mission in missions for item in mission["items"])
    started = time.monotonic()
    recon = ("reconstruct", "/data/out/plan/survey.json", "-o", "/data/out/rec", "--width", "800", "--json")
    done = _in_image(out, *recon, timeout_s=1800)
    seconds = time.monotonic() - started
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    assert report["settings"]["mode"] == "realistic"
    assert report["photos"] == planned == len(list((out / "rec" / "images").glob("*.jpg")))
    (result,) = report["results"]
    assert result["models"] == 1, result["model_sizes"]
    assert sum(result["model_sizes"]) == result["registered_photos"] <= planned
    wall = {c["tolerance_m"]: c["walls"] for c in result["completeness"]}
    print(f"\nreconstruct in {IMAGE}: {seconds:.0f} s, {result['registered_photos']}/{planned} registered, "
          f"1 model, walls within 0.2 m {wall[0.2]:.1%}")  # fmt: skip
