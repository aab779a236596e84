# PX4 SITL with the SIH quadrotor (airframe 10040, no Gazebo), PACKAGED from a PX4 build that
# already exists on this machine: this Dockerfile compiles nothing and fetches nothing. Its build
# context is the PX4 build folder (build/px4_sitl_default of a PX4-Autopilot tree built with
# "make px4_sitl_default", as PX4's own documentation describes; docs/px4.md). The survey was flown
# on PX4 main v1.17.0-alpha1-755-g02e73e3b6f; PX4 main applies PX4_PARAM_<NAME> variables at
# start-up and SIH takes its home from PX4_HOME_LAT/LON/ALT.
#
#   docker build -f deploy/px4/Dockerfile -t archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f \
#       --build-arg BASE_IMAGE=local/debian:bookworm "$PX4_SITL_BUILD"
#   docker run --rm -e PX4_MAVLINK_PARTNER=172.30.40.10 -e PX4_HOME_LAT=60.169312 \
#       -e PX4_HOME_LON=24.935638 -e PX4_HOME_ALT=15 archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f
#
# PX4_MAVLINK_PARTNER is the host that receives PX4's MAVLink API link on UDP 14540 (the executor).
# The build's own binary and its start-up scripts are copied, nothing else; the binary needs only
# the C/C++ runtime of the Debian it was built on (build it on bookworm for a bookworm base).
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
    && apt-get install -y --no-install-recommends libstdc++6 procps \
    && apt-get clean && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 1000 --user-group px4
COPY bin/ /px4/build/px4_sitl_default/bin/
COPY etc/ /px4/build/px4_sitl_default/etc/
# The API/offboard link (the "-m onboard" link from UDP 14580 to 14540) is sent to
# $PX4_MAVLINK_PARTNER instead of localhost; PX4's start-up shell expands it when it runs.
RUN rc=/px4/build/px4_sitl_default/etc/init.d-posix/px4-rc.mavlink \
    && grep -q 'udp_offboard_port_local .*-m onboard' "$rc" \
    && sed -i '/udp_offboard_port_local .*-m onboard/ s/$/ -t ${PX4_MAVLINK_PARTNER:-127.0.0.1}/' "$rc" \
    && grep -q 'PX4_MAVLINK_PARTNER' "$rc" \
    && test -x /px4/build/px4_sitl_default/bin/px4 \
    && mkdir -p /px4/build/px4_sitl_default/rootfs \
    && chown -R px4:px4 /px4/build/px4_sitl_default/rootfs
# SIH quadrotor, lockstep, real time, and what the survey needs of PX4 (the capture in
# shared/px4-sitl-capture used the same): the camera trigger driven by the mission over MAVLink,
# gimbal protocol v2 in, AUX output, and a battery that lasts SIM_BAT_DRAIN seconds (SIH's default
# 60 s ends every flight at once). docker-compose.yml sets the same values; "docker run -e" wins.
ENV PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_quadx \
    PX4_PARAM_TRIG_MODE=4 PX4_PARAM_TRIG_INTERFACE=3 PX4_PARAM_MNT_MODE_IN=4 PX4_PARAM_MNT_MODE_OUT=0 \
    PX4_PARAM_SIM_BAT_DRAIN=1200 \
    PX4_HOME_LAT=60.169312 PX4_HOME_LON=24.935638 PX4_HOME_ALT=15.0
USER px4
# As PX4's own sitl_run.sh: run from the build's rootfs (a fresh one per container, so no
# parameters or dataman of an earlier run), the start-up scripts in ../etc, no interactive shell.
WORKDIR /px4/build/px4_sitl_default/rootfs
ENTRYPOINT ["/px4/build/px4_sitl_default/bin/px4", "-d", "../etc"]
