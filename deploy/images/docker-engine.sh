#!/bin/sh
# Make "docker compose" work on a Debian machine that has no Docker yet and no image registry:
#  - the engine from Debian's docker.io package;
#  - a Compose v2 CLI plugin (bookworm's docker-compose is v1, which rejects docker-compose.yml):
#    Debian trixie's docker-compose and docker-buildx packages, unpacked as CLI plugins (they need
#    only libc6 >= 2.34), fetched with apt from the same archive with a private trixie source list;
#  - dockerd started when it is not running: overlay2 first, vfs when overlay2 cannot mount (nested
#    containers), --iptables=false (no NAT rules: builds use the host network, see compose file).
# Idempotent; needs root. Log of the engine: /var/log/archcapture-dockerd.log
set -eu
SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
plugins=/usr/local/lib/docker/cli-plugins
log=/var/log/archcapture-dockerd.log

if ! command -v dockerd >/dev/null 2>&1; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq docker.io
fi

compose_v2() { docker compose version --short 2>/dev/null | grep -q '^v\?2'; }
if ! compose_v2; then
    # The archive this machine's apt already uses (deb822 .sources or a one-line sources.list).
    mirror=$(cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '/^URIs:/ {print $2; exit}')
    [ -n "$mirror" ] || mirror=$(awk '/^deb / {sub(/\[[^]]*\] */, ""); print $2; exit}' /etc/apt/sources.list 2>/dev/null)
    [ -n "$mirror" ] || mirror=http://deb.debian.org/debian
    aptdir=$(mktemp -d /tmp/archcapture-apt.XXXXXX)
    mkdir -p "$aptdir/lists/partial" "$aptdir/archives/partial" "$aptdir/debs"
    echo "deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] $mirror trixie main" > "$aptdir/sources.list"
    opts="-o Dir::Etc::SourceList=$aptdir/sources.list -o Dir::Etc::SourceParts=/dev/null \
          -o Dir::State::Lists=$aptdir/lists -o Dir::Cache::Archives=$aptdir/archives"
    # shellcheck disable=SC2086
    $SUDO apt-get $opts update -qq
    # shellcheck disable=SC2086
    (cd "$aptdir/debs" && $SUDO apt-get $opts download docker-compose docker-buildx >/dev/null)
    $SUDO mkdir -p "$plugins"
    for deb in "$aptdir"/debs/*.deb; do
        dpkg-deb -x "$deb" "$aptdir/x"
    done
    for p in docker-compose docker-buildx; do
        src=$(find "$aptdir/x" -path '*cli-plugins*' -name "$p" -type f | head -n 1)
        [ -n "$src" ] && $SUDO install -m 0755 "$src" "$plugins/$p"
    done
    $SUDO rm -rf "$aptdir"
    # The docker CLI looks in /usr/local/lib/docker/cli-plugins too; check it sees the plugin.
    compose_v2 || { echo "docker-engine: no Compose v2 plugin after install" >&2; exit 1; }
fi

engine_up() { docker info >/dev/null 2>&1; }
pidfile=/var/run/archcapture-dockerd.pid
start_engine() {  # $1 = storage driver; the engine's own pid goes to $pidfile
    $SUDO sh -c "nohup dockerd --storage-driver=$1 --iptables=false --pidfile=$pidfile >>$log 2>&1 & echo \$! > $pidfile.launch"
    i=0
    while [ $i -lt 60 ]; do
        engine_up && return 0
        kill -0 "$(cat $pidfile.launch)" 2>/dev/null || return 1
        sleep 1; i=$((i + 1))
    done
    return 1
}
stop_engine() { [ -f "$pidfile.launch" ] && $SUDO kill "$(cat $pidfile.launch)" 2>/dev/null; sleep 3; }
if ! engine_up; then
    if ! start_engine overlay2; then
        stop_engine || true
        start_engine vfs || { echo "docker-engine: dockerd did not start, see $log" >&2; exit 1; }
    fi
fi
echo "docker-engine: $(docker version --format 'engine {{.Server.Version}}') storage $(docker info --format '{{.Driver}}'), compose $(docker compose version --short)"
