# The broker of the compose stack: Debian's mosquitto (2.0.x) in the layout of the public
# eclipse-mosquitto image (config in /mosquitto/config, data in /mosquitto/data), so that
# docker-compose.yml mounts the same files either way and no registry image is needed.
#   docker build --build-arg BASE_IMAGE=local/debian:bookworm -t archcapture/mosquitto:2 deploy/mosquitto
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
    && apt-get install -y --no-install-recommends mosquitto mosquitto-clients \
    && apt-get clean && rm -rf /var/lib/apt/lists/* \
    && mkdir -p /mosquitto/config /mosquitto/data /mosquitto/log \
    && chown -R mosquitto:mosquitto /mosquitto/data /mosquitto/log
USER mosquitto
EXPOSE 1883
ENTRYPOINT ["/usr/sbin/mosquitto"]
CMD ["-c", "/mosquitto/config/mosquitto.conf"]
