# Two commands on a fresh Debian machine with Python 3.11: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PYTEST_ARGS ?=
# Test processes (pytest-xdist). The flight tests mostly wait on the simulator's real-time clock, so
# more processes than cores pay. Tests go out one by one; a module whose tests share an expensive
# fixture (a flown run, a planned site) is one xdist_group, run by one process. TEST_WORKERS=0: serial.
TEST_WORKERS ?= 3
DEMO_ARGS ?=

.PHONY: demo test install mosquitto chromium exiftool egl bench bench-reconstruction clean docker-engine base-image images

$(STAMP): pyproject.toml
	@# a fresh Debian has python3 without venv/ensurepip (package python3-venv)
	@$(PYTHON) -c "import ensurepip, venv" 2>/dev/null || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq python3-venv; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# The tests start their own mosquitto broker; install the Debian package when it is missing.
mosquitto:
	@command -v mosquitto >/dev/null 2>&1 || test -x /usr/sbin/mosquitto || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq mosquitto; }

# The viewer's browser test drives Debian's chromium headless (playwright, bring-your-own browser).
chromium:
	@command -v chromium >/dev/null 2>&1 || test -x /usr/bin/chromium || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; }

# The dataset tests write and read tags with the real exiftool (Debian's libimage-exiftool-perl).
exiftool:
	@command -v exiftool >/dev/null 2>&1 || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libimage-exiftool-perl; }

# The reconstruction check renders offscreen with moderngl on a headless EGL context: Mesa's EGL
# and its llvmpipe driver run it on the CPU, no display. glcontext loads libGL.so.1 too: libgl1 is no
# dependency of the EGL packages (a bare Debian image without it fails "libGL.so not loaded").
egl:
	@{ ldconfig -p 2>/dev/null | grep -q libEGL_mesa.so && ldconfig -p | grep -q 'libGL\.so\.1 ' \
	   && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; } || { \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri; }

demo: $(STAMP)
	$(BIN)/archcapture demo $(DEMO_ARGS)

test: $(STAMP) mosquitto chromium exiftool egl
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_planning.py
	$(BIN)/python benchmarks/bench_executor.py
	$(BIN)/python benchmarks/bench_reconstruction.py

# The reconstruction benchmark (issue 18): archcapture's plan against independent baseline surveys on 7
# sites, by real SfM at 1600 px / 10000 features. Long (about 10-60 min per site and plan on 2 shared
# cores; tower-12 and Lasipalatsi longer), so outside CI and `make test`.
# e.g. make bench-reconstruction BENCH_RECON_ARGS="--sites synthetic-box,denhaag-3dbag-row --plans archcapture,uniform"
# (the quicker, coarser check of earlier rounds: --width 800 --features 4096)
BENCH_RECON_ARGS ?=
bench-reconstruction: $(STAMP)
	$(BIN)/python benchmarks/bench_reconstruction.py --out docs/reconstruction-benchmark.json \
	  --markdown docs/reconstruction-benchmark-table.md --img docs/img $(BENCH_RECON_ARGS)

# Containers without an image registry (docs/deployment.md). docker-engine: Debian's docker.io, a
# Compose v2 plugin and a running dockerd; base-image: local/debian:bookworm from Debian packages;
# images: every image docker-compose.yml uses, FROM that base. PX4_SITL_BUILD (a PX4 build folder,
# build/px4_sitl_default; docs/px4.md) adds the px4 image, which packages that build as it is.
BASE_IMAGE ?= local/debian:bookworm
PX4_SITL_BUILD ?=
PX4_IMAGE := archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f

docker-engine:
	sh deploy/images/docker-engine.sh

base-image: docker-engine
	sh deploy/images/debian-base.sh $(BASE_IMAGE)

images: base-image
	DOCKER_BUILDKIT=0 ARCHCAPTURE_BASE_IMAGE=$(BASE_IMAGE) docker compose --profile sim build
	@if [ -n "$(PX4_SITL_BUILD)" ]; then \
	  test -x "$(PX4_SITL_BUILD)/bin/px4" || { echo "PX4_SITL_BUILD=$(PX4_SITL_BUILD): no bin/px4 there" >&2; exit 2; }; \
	  DOCKER_BUILDKIT=0 docker build --network host --build-arg BASE_IMAGE=$(BASE_IMAGE) \
	    -f deploy/px4/Dockerfile -t $(PX4_IMAGE) "$(PX4_SITL_BUILD)"; \
	else echo "images: no PX4_SITL_BUILD given, the px4 profile's image is not built (docs/px4.md)"; fi

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
