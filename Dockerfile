# The archcapture image: the package installed from this repository, run as an unprivileged user.
# docker-compose.yml runs it as the ground-station daemon ("archcapture serve") and, in the "sim"
# profile, as the built-in vehicle simulator ("archcapture sim"). Any sub-command works:
#   docker build -t archcapture . && docker run --rm archcapture plan --help
# BASE_IMAGE is any Debian bookworm image: the public debian:bookworm-slim by default, or the one
# deploy/images/debian-base.sh builds from Debian packages where no registry is reachable
# ("make images" passes it). Debian's python3 (3.11 in bookworm) runs the package from a venv.
# Two stages keep the compiler and pip's build files out of the final image: only the venv moves.
ARG BASE_IMAGE=debian:bookworm-slim

FROM ${BASE_IMAGE} AS build
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH
# A compiler is there only for dependencies without a wheel for this platform.
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates python3 python3-venv python3-dev build-essential \
    && update-ca-certificates \
    && apt-get clean \
    && rm -rf /var/lib/apt/lists/*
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
# A plain (not editable) install into /opt/venv. Dropped from it, as nothing at run time uses them:
# the dependencies' own test suites and byte code; pip, setuptools and wheel (the image installs
# nothing at run time, and nothing it runs imports setuptools or pkg_resources); Ray's Java
# worker jars (34 MB: Ray runs Java workers only with a java command, and the image has none).
RUN python3 -m venv /opt/venv \
    && python -m pip install . \
    && find /opt/venv -depth -type d \( -name tests -o -name __pycache__ \) -path '*/site-packages/*' -exec rm -rf {} + \
    && rm -rf /opt/venv/lib/python3*/site-packages/ray/jars \
    && python -m pip uninstall --yes --quiet wheel setuptools pip \
    && rm -f /opt/venv/bin/Activate.ps1 \
    && archcapture --version

FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH \
    MPLBACKEND=Agg \
    ARCHCAPTURE_SITES=/opt/archcapture/examples/sites
# What the package calls outside Python: exiftool (dataset geotags) and Mesa's headless EGL with
# its software (llvmpipe) driver, on which moderngl renders for "archcapture reconstruct".
# glcontext's EGL backend loads libGL.so.1 as well as libEGL.so.1: libgl1 (GLVND) is no
# dependency of the three EGL packages, and without it "reconstruct" stops at "libGL.so not loaded".
# One unprivileged account owns the data folders (surveys in, run directories out).
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates python3 libimage-exiftool-perl \
       libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libgomp1 \
    && apt-get clean \
    && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin \
    && useradd --create-home --uid 1000 --user-group archcapture \
    && mkdir -p /data/surveys /data/runs \
    && chown -R archcapture:archcapture /data
COPY --from=build /opt/venv /opt/venv
COPY --from=build /opt/archcapture/examples /opt/archcapture/examples
RUN archcapture --version && exiftool -ver

USER archcapture
WORKDIR /data
VOLUME ["/data/surveys", "/data/runs"]
# The executor listens for the vehicle's MAVLink API link here (PX4 SITL sends to port 14540).
EXPOSE 14540/udp
ENTRYPOINT ["archcapture"]
CMD ["--help"]
