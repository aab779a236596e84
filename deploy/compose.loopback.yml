# Override: every service on the host's network, every address 127.0.0.1. For one ground-station
# laptop that runs broker, daemon and vehicle itself, and for the tests (tests/e2e/test_e2e_docker.py):
# no compose network, no published ports, nothing listens on or sends to another interface.
#
#   docker compose -f docker-compose.yml -f deploy/compose.loopback.yml up
#
# ARCHCAPTURE_MQTT_PORT (1883) moves the broker, ARCHCAPTURE_API_PORT (14540) the built-in
# simulator's API link, ARCHCAPTURE_SIM_CONTROL_PORT (14600) its control port. PX4 SITL's API link
# is UDP 14540 + instance; its instance is ARCHCAPTURE_PX4_INSTANCE (0), so the executor listens
# on 14540 + that instance in the px4 profile: set ARCHCAPTURE_API_PORT to match.
# deploy/mosquitto/mosquitto.loopback.conf binds the broker to 127.0.0.1. Relative paths here are
# relative to the project directory (the first -f file's), as in every compose override.
# PX4's own MAVLink links bind UDP on the host's wildcard address (PX4 has no bind option) but
# send only to 127.0.0.1.

x-loopback-mqtt-url: &loopback_mqtt_url "mqtt://archcapture:${ARCHCAPTURE_MQTT_PASSWORD:-archcapture-demo}@127.0.0.1:${ARCHCAPTURE_MQTT_PORT:-1883}"

services:
  mosquitto:
    network_mode: host
    networks: !reset {}
    ports: !reset []
    # The loopback config with its listener moved to ARCHCAPTURE_MQTT_PORT.
    entrypoint:
      - "/bin/sh"
      - "-c"
      - >-
        sed "s/^listener 1883 /listener $${ARCHCAPTURE_MQTT_PORT} /" /mosquitto/config/mosquitto.loopback.conf
        > /tmp/mosquitto.conf && exec /usr/sbin/mosquitto -c /tmp/mosquitto.conf
    command: !reset []
    environment:
      ARCHCAPTURE_MQTT_PORT: "${ARCHCAPTURE_MQTT_PORT:-1883}"
    volumes:
      - type: bind
        source: ./deploy/mosquitto/mosquitto.loopback.conf
        target: /mosquitto/config/mosquitto.loopback.conf
        read_only: true
    healthcheck:
      test:
        - "CMD"
        - "mosquitto_sub"
        - "-h"
        - "127.0.0.1"
        - "-p"
        - "${ARCHCAPTURE_MQTT_PORT:-1883}"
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

  executor:
    network_mode: host
    networks: !reset {}
    command:
      - "serve"
      - "--missions"
      - "/data/surveys"
      - "--runs"
      - "/data/runs"
      - "--connect"
      - "udpin://127.0.0.1:${ARCHCAPTURE_API_PORT:-14540}"
      - "--mqtt"
      - *loopback_mqtt_url
      - "--vehicle-id"
      - "${ARCHCAPTURE_VEHICLE_ID:-drone1}"

  px4:
    network_mode: host
    networks: !reset {}
    command: ["-i", "${ARCHCAPTURE_PX4_INSTANCE:-0}"]
    environment:
      PX4_MAVLINK_PARTNER: "127.0.0.1"

  sim:
    network_mode: host
    networks: !reset {}
    command:
      - "sim"
      - "--host"
      - "127.0.0.1"
      - "--api-port"
      - "${ARCHCAPTURE_API_PORT:-14540}"
      - "--no-gcs"
      - "--speed"
      - "${ARCHCAPTURE_SIM_SPEED:-1}"
      - "--home"
      - "${ARCHCAPTURE_HOME_LAT:-60.169312},${ARCHCAPTURE_HOME_LON:-24.935638},${ARCHCAPTURE_HOME_ALT:-15.0}"
      - "--control-port"
      - "${ARCHCAPTURE_SIM_CONTROL_PORT:-14600}"
      - "--truth-log"
      - "/data/runs/simulator-truth.jsonl"
    healthcheck:
      test:
        - "CMD"
        - "python"
        - "-c"
        - "import socket; s = socket.create_connection(('127.0.0.1', ${ARCHCAPTURE_SIM_CONTROL_PORT:-14600}), 3); s.sendall(b'{\"query\": \"state\"}\\n'); assert s.recv(4096)"
