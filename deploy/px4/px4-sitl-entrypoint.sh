#!/bin/sh
# Start PX4 SITL (SIH) and send its MAVLink API link (UDP 14580 -> 14540) to the host given as the
# only argument instead of localhost: the executor container on the compose network.
set -eu
partner="${1:-127.0.0.1}"
rc=/px4/build/px4_sitl_default/etc/init.d-posix/px4-rc.mavlink
# The API/onboard link is the one started with "-m onboard"; give it the partner address (-t).
if ! grep -q -- "-m onboard.* -t " "$rc"; then
    sed -i "/-m onboard/ s/\$/ -t ${partner}/" "$rc"
fi
# As PX4's own sitl_run.sh: run from the build's rootfs, the ROMFS in ../etc, no interactive shell.
mkdir -p /px4/build/px4_sitl_default/rootfs
cd /px4/build/px4_sitl_default/rootfs
exec ../bin/px4 -d ../etc
