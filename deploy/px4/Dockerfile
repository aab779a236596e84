# PX4 SITL with the SIH quadrotor (airframe 10040, no Gazebo): the PX4 archcapture's survey was flown
# on (PX4 main, v1.17.0-alpha1-755-g02e73e3b6f, shared/px4-sitl-capture). PX4 main applies
# PX4_PARAM_<NAME> variables at start-up and SIH takes its home from PX4_HOME_LAT/LON/ALT, which
# the 1.14 Gazebo-classic image used before did not.
#
#   docker build -t archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f deploy/px4
#   docker run --rm -e PX4_HOME_LAT=60.169312 -e PX4_HOME_LON=24.935638 -e PX4_HOME_ALT=15 \
#       archcapture/px4-sitl-sih:1.17.0-alpha1-02e73e3b6f 172.30.40.10
#
# The one argument is the host that receives PX4's MAVLink API link on UDP 14540 (the executor).
FROM ubuntu:24.04 AS build
ARG PX4_REF=02e73e3b6f
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates git sudo lsb-release python3 \
    && git clone https://github.com/PX4/PX4-Autopilot.git /px4 \
    && git -C /px4 checkout "${PX4_REF}" \
    && git -C /px4 submodule update --init --recursive --depth 1 \
    && bash /px4/Tools/setup/ubuntu.sh --no-nuttx --no-sim-tools \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /px4
RUN make px4_sitl_default

FROM ubuntu:24.04
ENV DEBIAN_FRONTEND=noninteractive
RUN apt-get update && apt-get install -y --no-install-recommends libstdc++6 procps && rm -rf /var/lib/apt/lists/*
COPY --from=build /px4/build/px4_sitl_default /px4/build/px4_sitl_default
COPY --from=build /px4/ROMFS /px4/ROMFS
COPY px4-sitl-entrypoint.sh /usr/local/bin/px4-sitl-entrypoint
RUN chmod 0755 /usr/local/bin/px4-sitl-entrypoint
# SIH quadrotor, lockstep, real time: exactly what the recorded runs used.
ENV PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_SPEED_FACTOR=1
WORKDIR /px4/build/px4_sitl_default
ENTRYPOINT ["/usr/local/bin/px4-sitl-entrypoint"]
