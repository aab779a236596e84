# archcapture ground station in containers: an MQTT broker that requires a password, the executor
# daemon ("archcapture serve") flying the surveys dropped into ./surveys, and a vehicle.
#
#   make images                         # every image below, from Debian packages (no registry needed)
#   docker compose up                   # vehicle = archcapture's built-in simulator (profile "sim", .env)
#   COMPOSE_PROFILES=px4 docker compose up   # vehicle = PX4 SITL, SIH quadrotor (image from a PX4 build)
#
# ".env" sets COMPOSE_PROFILES=sim: a plain "docker compose up" needs only images this repository
# builds; the px4 image packages a PX4 SITL build folder that "make images PX4_SITL_BUILD=..." is
# given (docs/px4.md: this repository ships no PX4 and no recipe that builds it).
# Copy a planned survey folder's survey.json (the output of "archcapture plan SITE -o OUT") into
# ./surveys and send "start" on archcapture/v1/<vehicle-id>/cmd (docs/deployment.md). Run
# directories (journal, geo.txt, geotag CSV) appear in ./runs, which uid 1000 must be able to write.
#
# PX4 SITL sends its MAVLink API link (UDP 14540) to PX4_MAVLINK_PARTNER: here the executor's fixed
# address on the "archcapture" network, where "serve" listens with udpin://0.0.0.0:14540. The
# built-in simulator does the same with --host/--api-port. deploy/compose.loopback.yml puts every
# service on the host's network with 127.0.0.1 addresses instead (one ground-station laptop, tests).
# Both vehicles start at ARCHCAPTURE_HOME_LAT/LON/ALT: set them to the survey's take-off point
# (docs/deployment.md prints it from survey.json); the default is the demo site's take-off.
# Images build with the host's network (no default bridge is needed) FROM ARCHCAPTURE_BASE_IMAGE,
# any Debian bookworm image: debian:bookworm-slim by default, local/debian:bookworm from "make images".

name: archcapture

x-mqtt-url: &mqtt_url "mqtt://archcapture:${ARCHCAPTURE_MQTT_PASSWORD:-archcapture-demo}@mosquitto:1883"

services:
  mosquitto:
    build:
      context: ./deploy/mosquitto
      dockerfile: Dockerfile
      network: host
      args:
        BASE_IMAGE: "${ARCHCAPTURE_BASE_IMAGE:-debian:bookworm-slim}"
    image: archcapture/mosquitto:2
    restart: unless-stopped
    ports:
      - "1883:1883"
    volumes:
      - type: bind
        source: ./deploy/mosquitto/mosquitto.conf
        target: /mosquitto/config/mosquitto.conf
        read_only: true
      - type: bind
        source: ./deploy/mosquitto/passwd
        target: /mosquitto/config/passwd
        read_only: true
      - type: bind
        source: ./deploy/mosquitto/acl
        target: /mosquitto/config/acl
        read_only: true
      - type: volume
        source: mosquitto-data
        target: /mosquitto/data
    healthcheck:
      # A logged-in subscription must receive the broker's uptime: proves the listener and the password file.
      test:
        - "CMD"
        - "mosquitto_sub"
        - "-h"
        - "127.0.0.1"
        - "-p"
        - "1883"
        - "-u"
        - "archcapture"
        - "-P"
        - "${ARCHCAPTURE_MQTT_PASSWORD:-archcapture-demo}"
        - "-t"
        - "$$SYS/broker/uptime"
        - "-C"
        - "1"
        - "-W"
        - "5"
      interval: 10s
      timeout: 8s
      retries: 5
      start_period: 5s
    networks:
      archcapture:
        ipv4_address: 172.30.40.2

  executor:
    build:
      context: .
      dockerfile: Dockerfile
      network: host
      args:
        BASE_IMAGE: "${ARCHCAPTURE_BASE_IMAGE:-debian:bookworm-slim}"
    image: archcapture:latest
    restart: unless-stopped
    user: "${ARCHCAPTURE_UID:-1000}:${ARCHCAPTURE_GID:-1000}"
    command:
      - "serve"
      - "--missions"
      - "/data/surveys"
      - "--runs"
      - "/data/runs"
      - "--connect"
      - "udpin://0.0.0.0:14540"
      - "--mqtt"
      - *mqtt_url
      - "--vehicle-id"
      - "${ARCHCAPTURE_VEHICLE_ID:-drone1}"
    environment:
      ARCHCAPTURE_LOG_LEVEL: "${ARCHCAPTURE_LOG_LEVEL:-info}"
      # PX4 SITL (SIH) answers within seconds; the first start of a fresh image takes longer.
      ARCHCAPTURE_CONNECT_TIMEOUT_S: "300"
    volumes:
      - type: bind
        source: ./surveys
        target: /data/surveys
        bind:
          create_host_path: true
      - type: bind
        source: ./runs
        target: /data/runs
        bind:
          create_host_path: true
    depends_on:
      mosquitto:
        condition: service_healthy
    healthcheck:
      # Healthy while the daemon answers a "status" command on its control socket (in the runs folder).
      # The CLI imports the whole package first: on a loaded 2-core machine that alone took 23 s
      # (the compose test saw 10 s time out mid-flight), hence the generous timeout.
      test: ["CMD", "archcapture", "control", "status", "--socket", "/data/runs/control.sock"]
      interval: 30s
      timeout: 60s
      retries: 3
      start_period: 30s
    networks:
      archcapture:
        ipv4_address: 172.30.40.10

  px4:
    profiles: ["px4"]
    # PX4 main at the commit the survey was flown on (v1.17.0-alpha1-755-g02e73e3b6f), SIH quadrotor,
    # airframe 10040, lockstep, real time. The image PACKAGES an existing PX4 SITL build folder
    # (deploy/px4/Dockerfile, no compile, no network): "make images PX4_SITL_BUILD=<PX4>/build/px4_sitl_default"
    # builds it; compose never builds or pulls it ("pull_policy: never").
    image: archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f
    pull_policy: never
    restart: unless-stopped
    environment:
      # The host that receives PX4's MAVLink API link on UDP 14540: the executor.
      PX4_MAVLINK_PARTNER: "172.30.40.10"
      # Start where the survey starts: the executor refuses a take-off point far from the vehicle.
      PX4_HOME_LAT: "${ARCHCAPTURE_HOME_LAT:-60.169312}"
      PX4_HOME_LON: "${ARCHCAPTURE_HOME_LON:-24.935638}"
      PX4_HOME_ALT: "${ARCHCAPTURE_HOME_ALT:-15.0}"
      # What the survey needs of PX4 (the capture in FINDINGS used the same): the camera trigger
      # driven by the mission over MAVLink, gimbal protocol v2 in, AUX output. PX4 main applies
      # PX4_PARAM_<NAME> variables at start-up; SIH's battery lasts the survey's flight time.
      PX4_PARAM_TRIG_MODE: "4"
      PX4_PARAM_TRIG_INTERFACE: "3"
      PX4_PARAM_MNT_MODE_IN: "4"
      PX4_PARAM_MNT_MODE_OUT: "0"
      PX4_PARAM_SIM_BAT_DRAIN: "${ARCHCAPTURE_BATTERY_S:-1200}"
    depends_on:
      executor:
        condition: service_started
    healthcheck:
      test: ["CMD-SHELL", "cat /proc/[0-9]*/comm 2>/dev/null | grep -qx px4"]
      interval: 10s
      timeout: 5s
      retries: 30
      start_period: 60s
    networks:
      archcapture:
        ipv4_address: 172.30.40.20

  sim:
    profiles: ["sim"]
    image: archcapture:latest
    restart: unless-stopped
    user: "${ARCHCAPTURE_UID:-1000}:${ARCHCAPTURE_GID:-1000}"
    command:
      - "sim"
      - "--host"
      - "172.30.40.10"
      - "--api-port"
      - "14540"
      - "--no-gcs"
      - "--speed"
      - "${ARCHCAPTURE_SIM_SPEED:-1}"
      - "--home"
      - "${ARCHCAPTURE_HOME_LAT:-60.169312},${ARCHCAPTURE_HOME_LON:-24.935638},${ARCHCAPTURE_HOME_ALT:-15.0}"
      - "--control-port"
      - "14600"
      - "--truth-log"
      - "/data/runs/simulator-truth.jsonl"
    volumes:
      - type: bind
        source: ./runs
        target: /data/runs
        bind:
          create_host_path: true
    depends_on:
      executor:
        condition: service_started
    healthcheck:
      # The simulator answers a state query on its control port once it runs.
      test:
        - "CMD"
        - "python"
        - "-c"
        - "import socket; s = socket.create_connection(('127.0.0.1', 14600), 3); s.sendall(b'{\"query\": \"state\"}\\n'); assert s.recv(4096)"
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 10s
    networks:
      archcapture:
        ipv4_address: 172.30.40.21

networks:
  archcapture:
    ipam:
      config:
        - subnet: 172.30.40.0/24

volumes:
  mosquitto-data:
