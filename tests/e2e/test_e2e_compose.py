"""docker-compose.yml checked without a Docker engine: services, images, files, options, broker auth.

Every command line a container runs is parsed by the real ``archcapture`` parser, the broker's
config is run by a real mosquitto, and the simulator profile's command starts the real simulator.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import re
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiomqtt
import pytest
import yaml
from e2e_helpers import MOSQUITTO, REPO, Broker, dotenv, free_port, interpolate, stop, wait_port

from archcapture.cli import build_parser

SERVICES = {"mosquitto", "executor", "px4", "sim"}
CONDITIONS = {"service_started", "service_healthy", "service_completed_successfully"}
PX4_API_PORT = 14540  # PX4 SITL sends its offboard/API MAVLink link to this UDP port


def _service(compose: dict[str, Any], name: str) -> dict[str, Any]:
    return compose["services"][name]


def _option(command: list[str], flag: str) -> str:
    assert flag in command, f"{flag} missing from {command}"
    return command[command.index(flag) + 1]


def test_services_and_profiles(compose: dict[str, Any]) -> None:
    assert set(compose["services"]) == SERVICES
    assert "profiles" not in _service(compose, "mosquitto")
    assert "profiles" not in _service(compose, "executor")
    assert _service(compose, "px4")["profiles"] == ["px4"]
    assert _service(compose, "sim")["profiles"] == ["sim"]
    # A plain "docker compose up" must work with only the images this repository builds: .env
    # selects the simulator; the px4 image needs a PX4 build the repository does not ship.
    assert dotenv().get("COMPOSE_PROFILES") == "sim"


def _dockerfile(path: Path) -> list[tuple[str, str]]:
    """(KEYWORD, arguments) of a Dockerfile's instructions, continuation lines joined."""
    text = path.read_text(encoding="utf-8")
    assert "# syntax=" not in text, f"{path}: a syntax line makes BuildKit fetch a front-end from a registry"
    joined = re.sub(r"\\\n\s*", " ", "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#")))
    result = []
    for line in joined.splitlines():
        if line.strip():
            keyword, _, args = line.strip().partition(" ")
            result.append((keyword.upper(), args.strip()))
    return result


def _built_from_base_arg(path: Path) -> None:
    """Every stage starts FROM the BASE_IMAGE build argument, whose default is a public Debian bookworm."""
    steps = _dockerfile(path)
    assert steps[0][0] == "ARG" and steps[0][1].startswith("BASE_IMAGE=debian:bookworm"), steps[0]
    froms = [args.split()[0] for keyword, args in steps if keyword == "FROM"]
    assert froms and all(f == "${BASE_IMAGE}" for f in froms), froms


def test_images_build_from_a_base_image_argument_with_the_host_network(compose: dict[str, Any]) -> None:
    """No registry: every image compose builds takes its base as an argument and builds with the
    host's network (there may be no default bridge); the px4 image is never pulled or built by compose."""
    for name in ("mosquitto", "executor"):
        build = _service(compose, name)["build"]
        assert build["network"] == "host", name
        assert build["args"]["BASE_IMAGE"] == "debian:bookworm-slim", name  # the default users have
        _built_from_base_arg(REPO / build["context"] / build["dockerfile"])
    assert _service(compose, "mosquitto")["image"] == "archcapture/mosquitto:2"
    assert _service(compose, "sim")["image"] == _service(compose, "executor")["image"]
    px4 = _service(compose, "px4")
    assert "build" not in px4 and px4["pull_policy"] == "never"
    name, _, tag = px4["image"].partition(":")
    # The PX4 the survey was flown on (shared/px4-sitl-capture): main at 02e73e3b6f, 1.17.0-alpha1.
    assert name == "archcapture/px4-sitl-sih" and tag.startswith("1.17") and "02e73e3b6f" in tag
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    assert f"PX4_IMAGE := {px4['image']}" in makefile


def test_px4_image_packages_a_build_and_compiles_nothing() -> None:
    """deploy/px4/Dockerfile copies an existing build folder (its context): no clone, no compile."""
    path = REPO / "deploy/px4/Dockerfile"
    _built_from_base_arg(path)
    steps = _dockerfile(path)
    runs = " ".join(args for keyword, args in steps if keyword == "RUN")
    for word in ("git ", "make ", "cmake", "ninja", "curl", "wget", "pip "):
        assert word not in runs, f"deploy/px4/Dockerfile runs {word.strip()}"
    copies = [args.split() for keyword, args in steps if keyword == "COPY"]
    assert [c[0] for c in copies] == ["bin/", "etc/"]
    env = " ".join(args for keyword, args in steps if keyword == "ENV")
    for setting in ("PX4_SYS_AUTOSTART=10040", "PX4_SIMULATOR=sihsim", "PX4_SIM_MODEL=sihsim_quadx"):
        assert setting in env
    entry = json.loads(next(args for keyword, args in steps if keyword == "ENTRYPOINT"))
    assert entry[0] == "/px4/build/px4_sitl_default/bin/px4" and "-d" in entry


def test_px4_api_link_goes_to_the_partner_variable(tmp_path: Path) -> None:
    """The Dockerfile's edit of PX4's px4-rc.mavlink, run on the API-link line of PX4's ROMFS: PX4's
    start-up shell then sends the link to $PX4_MAVLINK_PARTNER (localhost when unset)."""
    steps = _dockerfile(REPO / "deploy/px4/Dockerfile")
    edit = next(args for keyword, args in steps if keyword == "RUN" and "px4-rc.mavlink" in args)
    sed = next(part.strip() for part in edit.split("&&") if part.strip().startswith("sed -i"))
    rc = tmp_path / "px4-rc.mavlink"
    # The line as PX4-Autopilot 02e73e3b6f ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink has it.
    api = "mavlink start -x -u $udp_offboard_port_local -r 4000000 -f -m onboard -o $udp_offboard_port_remote"
    camera = "mavlink start -x -u $udp_onboard_payload_port_local -r 4000 -f -m onboard -o $udp_onboard_payload_port_remote"
    rc.write_text(f"{api}\n{camera}\n", encoding="utf-8")
    subprocess.run(["sh", "-c", sed.replace('"$rc"', shlex.quote(str(rc)))], check=True, timeout=10)
    edited = rc.read_text(encoding="utf-8").splitlines()
    assert edited[1] == camera, "only the API link changes"
    for partner, expected in (("172.30.40.10", "172.30.40.10"), ("", "127.0.0.1")):
        shown = subprocess.run(
            ["sh", "-c", f"mavlink() {{ echo \"$@\"; }}; udp_offboard_port_local=14580; "
             f"udp_offboard_port_remote=14540; {edited[0]}"],
            env={"PATH": "/usr/bin:/bin", **({"PX4_MAVLINK_PARTNER": partner} if partner else {})},
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.split()  # fmt: skip
        assert shown[shown.index("-o") + 1] == "14540" and shown[shown.index("-t") + 1] == expected


def test_every_mounted_file_exists(compose: dict[str, Any]) -> None:
    named = set(compose.get("volumes") or {})
    for name, service in compose["services"].items():
        for volume in service.get("volumes", []):
            assert isinstance(volume, dict), f"{name}: use the long volume syntax"
            if volume["type"] == "volume":
                assert volume["source"] in named, f"{name}: undeclared volume {volume['source']}"
                continue
            assert volume["type"] == "bind"
            source = REPO / volume["source"]
            if volume.get("read_only"):
                assert source.is_file(), f"{name}: {volume['source']} does not exist"
            else:
                # Data folders (missions in, runs out) are the user's; compose creates them.
                assert volume.get("bind", {}).get("create_host_path") is True, f"{name}: {volume['source']}"
                assert not source.is_file()


def test_start_order(compose: dict[str, Any]) -> None:
    services = compose["services"]
    for name, service in services.items():
        for target, spec in (service.get("depends_on") or {}).items():
            assert target in services, f"{name} depends on unknown {target}"
            assert spec["condition"] in CONDITIONS
            if spec["condition"] == "service_healthy":
                assert "healthcheck" in services[target]
            # A service every profile starts may not wait for one only a profile starts.
            if "profiles" not in service:
                assert "profiles" not in services[target], f"{name} -> {target}"
    assert _service(compose, "executor")["depends_on"]["mosquitto"]["condition"] == "service_healthy"
    assert _service(compose, "px4")["depends_on"]["executor"]["condition"] == "service_started"
    assert _service(compose, "sim")["depends_on"]["executor"]["condition"] == "service_started"

    # No cycles.
    def reachable(start: str) -> set[str]:
        seen: set[str] = set()
        stack = [start]
        while stack:
            for target in services[stack.pop()].get("depends_on") or {}:
                if target not in seen:
                    seen.add(target)
                    stack.append(target)
        return seen

    for name in services:
        assert name not in reachable(name), f"dependency cycle through {name}"


def test_health_checks(compose: dict[str, Any]) -> None:
    for name, service in compose["services"].items():
        check = service.get("healthcheck")
        assert check, f"{name} has no health check"
        assert check["test"][0] in {"CMD", "CMD-SHELL"}
        for key in ("interval", "timeout", "start_period"):
            assert re.fullmatch(r"\d+s", check[key]), f"{name}.{key}"


def test_executor_command_is_a_valid_serve(compose: dict[str, Any]) -> None:
    command = _service(compose, "executor")["command"]
    args = build_parser().parse_args(command)
    assert args.command == "serve"
    connect = urlsplit(_option(command, "--connect"))
    assert connect.scheme == "udpin" and connect.hostname == "0.0.0.0"
    assert connect.port == PX4_API_PORT
    mqtt = urlsplit(_option(command, "--mqtt"))
    assert mqtt.hostname == "mosquitto"
    conf = (REPO / "deploy/mosquitto/mosquitto.conf").read_text(encoding="utf-8")
    assert re.search(rf"^listener {mqtt.port}$", conf, flags=re.M)
    users = [
        line.split(":")[0] for line in (REPO / "deploy/mosquitto/passwd").read_text().splitlines() if line
    ]
    assert mqtt.username in users
    # The missions and runs folders the daemon uses are the mounted ones.
    targets = {v["target"] for v in _service(compose, "executor")["volumes"]}
    assert _option(command, "--missions") in targets
    assert _option(command, "--runs") in targets


def test_vehicles_send_to_the_executor(compose: dict[str, Any]) -> None:
    subnet = ipaddress.ip_network(compose["networks"]["archcapture"]["ipam"]["config"][0]["subnet"])
    addresses = {
        name: ipaddress.ip_address(s["networks"]["archcapture"]["ipv4_address"])
        for name, s in compose["services"].items()
    }
    assert all(a in subnet for a in addresses.values())
    assert len(set(addresses.values())) == len(addresses)
    executor_ip = str(addresses["executor"])
    # deploy/px4/Dockerfile sends PX4's API link (UDP 14540) to PX4_MAVLINK_PARTNER.
    assert _service(compose, "px4")["environment"]["PX4_MAVLINK_PARTNER"] == executor_ip
    sim = _service(compose, "sim")["command"]
    assert sim[0] == "sim"
    assert _option(sim, "--host") == executor_ip
    assert int(_option(sim, "--api-port")) == PX4_API_PORT
    # Both vehicles start at the same home position.
    env = _service(compose, "px4")["environment"]
    home = [float(v) for v in _option(sim, "--home").split(",")]
    assert home == [float(env["PX4_HOME_LAT"]), float(env["PX4_HOME_LON"]), float(env["PX4_HOME_ALT"])]


def _mqtt_credentials(compose: dict[str, Any]) -> tuple[str, str]:
    url = urlsplit(_option(_service(compose, "executor")["command"], "--mqtt"))
    assert url.username and url.password
    return url.username, url.password


async def _connect(port: int, username: str | None, password: str | None) -> None:
    async with aiomqtt.Client("127.0.0.1", port, username=username, password=password, timeout=5) as client:
        await client.subscribe("$SYS/broker/uptime")
        await client.subscribe("archcapture/v1/test/#")
        await client.publish("archcapture/v1/test/status", b"online", qos=1)
        got: set[str] = set()
        async with asyncio.timeout(10):
            async for message in client.messages:
                got.add(str(message.topic).split("/")[0])
                if {"$SYS", "archcapture"} <= got:
                    return


def test_broker_requires_the_password(compose: dict[str, Any], compose_broker: Broker) -> None:
    username, password = _mqtt_credentials(compose)
    # What the executor and the health check do: log in, read $SYS, use archcapture/#.
    asyncio.run(_connect(compose_broker.port, username, password))
    for user, secret in ((None, None), (username, password + "x"), ("intruder", password)):
        with pytest.raises(aiomqtt.MqttError):
            asyncio.run(_connect(compose_broker.port, user, secret))
    health = _service(compose, "mosquitto")["healthcheck"]["test"]
    assert _option(health, "-u") == username and _option(health, "-P") == password


def test_sim_profile_command_runs_the_simulator(compose: dict[str, Any], tmp_path: Path) -> None:
    if not (REPO / "simulator" / "__main__.py").is_file():
        pytest.skip("the simulator has not landed yet (simulator/__main__.py)")
    command = list(_service(compose, "sim")["command"][1:])
    health = _service(compose, "sim")["healthcheck"]["test"]
    control_port = int(_option(command, "--control-port"))
    new_control = free_port()
    replace = {
        "--host": "127.0.0.1",
        "--api-port": str(free_port(socket.SOCK_DGRAM)),
        "--control-port": str(new_control),
        "--truth-log": str(tmp_path / "truth.jsonl"),
    }
    for flag, value in replace.items():
        command[command.index(flag) + 1] = value
    log = tmp_path / "sim.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "simulator", *command], stdout=out, stderr=subprocess.STDOUT
        )
    try:
        deadline = time.monotonic() + 30
        while "simulator ready" not in log.read_text(errors="replace"):
            assert process.poll() is None, log.read_text(errors="replace")
            assert time.monotonic() < deadline, "simulator not ready"
            time.sleep(0.05)
        # The container's health check, pointed at this simulator's control port.
        assert health[:2] == ["CMD", "python"]
        code = health[3].replace(str(control_port), str(new_control))
        assert subprocess.run([sys.executable, "-c", code], timeout=10).returncode == 0
    finally:
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def test_default_home_is_the_demo_sites_take_off(compose: dict[str, Any]) -> None:
    """Out of the box, the compose vehicle starts where the default example survey takes off.

    The executor refuses a take-off point farther than its tolerance from the vehicle, so a
    survey of the default site dropped into ./missions must fly without setting any variable.
    """
    from archcapture.demo_plan import resolve_site
    from executor.preflight import TAKEOFF_TOLERANCE_M
    from missions.geodesy import distance_m
    from planning import plan_survey
    from planning.scene import load_scene

    takeoff = plan_survey(load_scene(str(resolve_site(None)))).takeoff
    env = _service(compose, "px4")["environment"]
    lat, lon, alt = float(env["PX4_HOME_LAT"]), float(env["PX4_HOME_LON"]), float(env["PX4_HOME_ALT"])
    assert distance_m(lat, lon, takeoff.latitude_deg, takeoff.longitude_deg) < TAKEOFF_TOLERANCE_M / 2
    assert abs(alt - takeoff.altitude_amsl_m) < 2.0


# Key sets of the Compose Specification (compose-spec/compose-spec, schema/compose-spec.json):
# a misspelt key is silently ignored by some compose versions, so it is caught here.
TOP_KEYS = {"version", "name", "include", "services", "models", "networks", "volumes", "secrets", "configs"}
SERVICE_KEYS = {
    "annotations",
    "attach",
    "build",
    "blkio_config",
    "cap_add",
    "cap_drop",
    "cgroup",
    "cgroup_parent",
    "command",
    "configs",
    "container_name",
    "cpu_count",
    "cpu_percent",
    "cpu_shares",
    "cpu_quota",
    "cpu_period",
    "cpu_rt_period",
    "cpu_rt_runtime",
    "cpus",
    "cpuset",
    "credential_spec",
    "depends_on",
    "deploy",
    "develop",
    "device_cgroup_rules",
    "devices",
    "dns",
    "dns_opt",
    "dns_search",
    "domainname",
    "entrypoint",
    "env_file",
    "environment",
    "expose",
    "extends",
    "external_links",
    "extra_hosts",
    "group_add",
    "healthcheck",
    "hostname",
    "image",
    "init",
    "ipc",
    "isolation",
    "labels",
    "links",
    "logging",
    "mac_address",
    "mem_limit",
    "mem_reservation",
    "mem_swappiness",
    "memswap_limit",
    "network_mode",
    "networks",
    "oom_kill_disable",
    "oom_score_adj",
    "pid",
    "pids_limit",
    "platform",
    "ports",
    "privileged",
    "profiles",
    "pull_policy",
    "read_only",
    "restart",
    "runtime",
    "scale",
    "secrets",
    "security_opt",
    "shm_size",
    "stdin_open",
    "stop_grace_period",
    "stop_signal",
    "storage_opt",
    "sysctls",
    "tmpfs",
    "tty",
    "ulimits",
    "user",
    "userns_mode",
    "uts",
    "volumes",
    "volumes_from",
    "working_dir",
}
HEALTHCHECK_KEYS = {"disable", "interval", "retries", "test", "timeout", "start_period", "start_interval"}
VOLUME_KEYS = {"type", "source", "target", "read_only", "consistency", "bind", "volume", "tmpfs", "image"}
BIND_KEYS = {"propagation", "create_host_path", "recursive", "selinux"}
SERVICE_NETWORK_KEYS = {
    "aliases",
    "ipv4_address",
    "ipv6_address",
    "link_local_ips",
    "mac_address",
    "priority",
}
BUILD_KEYS = {"context", "dockerfile", "args", "target", "labels", "cache_from", "network", "pull", "tags"}
PULL_POLICIES = {"always", "never", "missing", "build", "if_not_present"}
RESTART = {"no", "always", "on-failure", "unless-stopped"}


def test_every_key_is_a_compose_spec_key(compose_raw: dict[str, Any]) -> None:
    assert {k for k in compose_raw if not k.startswith("x-")} <= TOP_KEYS
    for name, service in compose_raw["services"].items():
        assert set(service) <= SERVICE_KEYS, f"{name}: {set(service) - SERVICE_KEYS}"
        assert set(service["healthcheck"]) <= HEALTHCHECK_KEYS, name
        assert service["restart"] in RESTART, name
        assert set(service.get("build", {})) <= BUILD_KEYS, name
        assert service.get("pull_policy", "missing") in PULL_POLICIES, name
        for volume in service.get("volumes", []):
            assert set(volume) <= VOLUME_KEYS, f"{name}: {volume}"
            assert set(volume.get("bind", {})) <= BIND_KEYS, f"{name}: {volume}"
        for network in (service.get("networks") or {}).values():
            assert set(network) <= SERVICE_NETWORK_KEYS, name
        command = service.get("command", [])
        assert isinstance(command, list) and all(isinstance(w, str) for w in command), name
    for network in compose_raw["networks"].values():
        assert set(network) <= {"name", "driver", "driver_opts", "ipam", "external", "internal", "labels"}
        for config in network["ipam"]["config"]:
            assert set(config) <= {"subnet", "ip_range", "gateway", "aux_addresses"}


def test_px4_gets_the_camera_and_gimbal_parameters_the_survey_needs(compose: dict[str, Any]) -> None:
    """Mission-driven camera trigger over MAVLink and gimbal protocol v2, as the recorded SITL run."""
    env = _service(compose, "px4")["environment"]
    wanted = {"TRIG_MODE": "4", "TRIG_INTERFACE": "3", "MNT_MODE_IN": "4", "MNT_MODE_OUT": "0"}
    assert {name: env.get(f"PX4_PARAM_{name}") for name in wanted} == wanted


class _OverrideLoader(yaml.SafeLoader):
    """YAML loader that keeps compose's ``!reset`` tag (an override's way to drop a value)."""


def _reset(loader: yaml.SafeLoader, node: yaml.Node) -> tuple[str, Any]:
    value = loader.construct_sequence(node) if isinstance(node, yaml.SequenceNode) else loader.construct_mapping(node)  # type: ignore[arg-type]
    return ("!reset", value)


_OverrideLoader.add_constructor("!reset", _reset)


def _loopback() -> dict[str, Any]:
    text = (REPO / "deploy/compose.loopback.yml").read_text(encoding="utf-8")
    loaded: dict[str, Any] = interpolate(yaml.load(text, Loader=_OverrideLoader), {})  # noqa: S506
    return loaded


def test_loopback_override_puts_every_service_on_the_host_loopback(compose: dict[str, Any]) -> None:
    """deploy/compose.loopback.yml: host networking for every service, every address 127.0.0.1."""
    override = _loopback()["services"]
    assert set(override) == set(compose["services"])
    for name, service in override.items():
        assert service["network_mode"] == "host", name
        assert service["networks"][0] == "!reset", f"{name}: the compose network must be dropped"
    assert override["mosquitto"]["ports"][0] == "!reset"
    executor = override["executor"]["command"]
    assert build_parser().parse_args(executor).command == "serve"
    assert urlsplit(_option(executor, "--connect")).hostname == "127.0.0.1"
    assert urlsplit(_option(executor, "--mqtt")).hostname == "127.0.0.1"
    sim = override["sim"]["command"]
    assert _option(sim, "--host") == "127.0.0.1"
    assert _option(sim, "--api-port") == str(urlsplit(_option(executor, "--connect")).port)
    assert override["px4"]["environment"]["PX4_MAVLINK_PARTNER"] == "127.0.0.1"
    # Apart from the listener's address, the loopback broker is the stack's broker.
    conf = (REPO / "deploy/mosquitto/mosquitto.conf").read_text(encoding="utf-8")
    loop = (REPO / "deploy/mosquitto/mosquitto.loopback.conf").read_text(encoding="utf-8")
    settings = [line for line in conf.splitlines() if line and not line.startswith("#")]
    loop_settings = [line for line in loop.splitlines() if line and not line.startswith("#")]
    assert [s if s != "listener 1883" else "listener 1883 127.0.0.1" for s in settings] == loop_settings


def test_loopback_broker_listens_on_127_0_0_1_only_and_requires_the_password(tmp_path: Path) -> None:
    """The override's broker entrypoint (its sed, then mosquitto) run for real with a moved port."""
    if not MOSQUITTO.exists():
        pytest.skip("mosquitto is not installed (make test installs it)")
    entry = _loopback()["services"]["mosquitto"]["entrypoint"]
    assert entry[:2] == ["/bin/sh", "-c"]
    script = entry[2].replace("/mosquitto/config/", f"{REPO}/deploy/mosquitto/").replace(
        "/tmp/mosquitto.conf", str(tmp_path / "m.conf")
    )
    sed = script.split("&&")[0]
    port = free_port()
    subprocess.run(["sh", "-c", sed], env={"PATH": "/usr/bin:/bin", "ARCHCAPTURE_MQTT_PORT": str(port)},
                   check=True, timeout=10)  # fmt: skip
    conf = (tmp_path / "m.conf").read_text(encoding="utf-8")
    assert f"listener {port} 127.0.0.1" in conf.splitlines()
    conf = conf.replace("/mosquitto/config/", f"{REPO}/deploy/mosquitto/").replace("/mosquitto/data/", f"{tmp_path}/")
    conf = conf.replace("log_dest stdout", f"log_dest file {tmp_path}/mosquitto.log")
    (tmp_path / "m.conf").write_text(conf, encoding="utf-8")
    process = subprocess.Popen([str(MOSQUITTO), "-c", str(tmp_path / "m.conf")])
    try:
        wait_port(port, process)
        asyncio.run(_connect(port, "archcapture", dotenv()["ARCHCAPTURE_MQTT_PASSWORD"]))
        with pytest.raises(aiomqtt.MqttError):
            asyncio.run(_connect(port, None, None))
        # Not reachable on another address of this machine: the listener is bound to loopback.
        others = {a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)} - {"127.0.0.1"}
        for address in others:
            with socket.socket() as probe:
                probe.settimeout(1)
                assert probe.connect_ex((address, port)) != 0, f"broker reachable on {address}"
    finally:
        stop(process)


def test_make_images_uses_the_shipped_scripts_and_builds_every_compose_image(compose: dict[str, Any]) -> None:
    """``make images``: the engine script, the Debian base script, then every image compose uses."""
    for script in ("docker-engine.sh", "debian-base.sh"):
        path = REPO / "deploy/images" / script
        assert subprocess.run(["sh", "-n", str(path)], check=False, timeout=10).returncode == 0, script
    dry = subprocess.run(
        ["make", "-n", "images", "PX4_SITL_BUILD=/nonexistent/px4_sitl_default"],
        cwd=REPO, capture_output=True, text=True, check=True, timeout=30,
    ).stdout  # fmt: skip
    assert "deploy/images/docker-engine.sh" in dry and "deploy/images/debian-base.sh local/debian:bookworm" in dry
    assert "DOCKER_BUILDKIT=0 ARCHCAPTURE_BASE_IMAGE=local/debian:bookworm docker compose --profile sim build" in dry
    assert f"-t {_service(compose, 'px4')['image']}" in dry and "-f deploy/px4/Dockerfile" in dry
    # Compose builds mosquitto and executor; sim runs the executor's image; px4 comes from the build folder.
    built = {name for name, s in compose["services"].items() if "build" in s}
    assert built == {"mosquitto", "executor"}
