# syntax=docker/dockerfile:1
# The archcapture image: the package installed from this repository, run as an unprivileged user.
# docker-compose.yml runs it as the ground-station daemon ("archcapture serve") and, in the "sim"
# profile, as the built-in vehicle simulator ("archcapture sim"). Any sub-command works:
#   docker build -t archcapture . && docker run --rm archcapture plan --help
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg \
    ARCHCAPTURE_SITES=/opt/archcapture/examples/sites

# One unprivileged account owns the data folders (missions in, run directories out).
RUN useradd --create-home --uid 1000 --user-group archcapture \
    && mkdir -p /data/missions /data/runs \
    && chown -R archcapture:archcapture /data

WORKDIR /opt/archcapture
COPY pyproject.toml README.md ./
COPY archcapture/ archcapture/
COPY missions/ missions/
COPY planning/ planning/
COPY executor/ executor/
COPY simulator/ simulator/
COPY viewer/ viewer/
COPY dataset/ dataset/
COPY reconstruction/ reconstruction/
COPY district/ district/
COPY examples/ examples/
# A plain (not editable) install; the example sites stay in /opt/archcapture/examples for "demo".
# A compiler is there only for dependencies without a wheel for this platform (scikit-fmm builds
# from source on some), and is removed again in the same layer.
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && python -m pip install . \
    && apt-get purge -y --auto-remove build-essential \
    && rm -rf /var/lib/apt/lists/* \
    && archcapture --version

USER archcapture
WORKDIR /data
VOLUME ["/data/missions", "/data/runs"]
# The executor listens for the vehicle's MAVLink API link here (PX4 SITL sends to port 14540).
EXPOSE 14540/udp
ENTRYPOINT ["archcapture"]
CMD ["--help"]
