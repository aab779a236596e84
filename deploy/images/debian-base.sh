#!/bin/sh
# Build the base image every archcapture Dockerfile can start FROM without an image registry:
# a minimal Debian bookworm root filesystem made by debootstrap from this machine's own apt
# sources, imported into the local Docker engine as local/debian:bookworm.
#
#   deploy/images/debian-base.sh [IMAGE]        (default IMAGE: local/debian:bookworm)
#
# The machine's apt sources and its extra CA certificates (/usr/local/share/ca-certificates) are
# copied in: behind a TLS-inspecting proxy, pip and apt inside the containers fail certificate
# verification without them. Like Debian's own "slim" images, dpkg leaves out documentation,
# manual pages and translations (copyright files stay), in the base and in every package a
# Dockerfile installs on it, and apt keeps no package it downloaded. Needs root (debootstrap),
# ~2.5 min and ~210 MB. An image made by an older recipe (its org.archcapture.base label) is rebuilt.
set -eu
image="${1:-local/debian:bookworm}"
suite=bookworm
recipe=3  # raise when the root filesystem made below changes (3: its top folder is 0755)
made_by=$(docker image inspect -f '{{index .Config.Labels "org.archcapture.base"}}' "$image" 2>/dev/null || true)
if [ "$made_by" = "$recipe" ]; then
    echo "debian-base: $image already present"
    exit 0
fi
command -v debootstrap >/dev/null 2>&1 || {
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap
}
# The archive this machine's apt already uses (deb822 .sources or a one-line sources.list).
mirror=$(cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '/^URIs:/ {print $2; exit}')
[ -n "$mirror" ] || mirror=$(awk '/^deb / {sub(/\[[^]]*\] */, ""); print $2; exit}' /etc/apt/sources.list 2>/dev/null)
[ -n "$mirror" ] || mirror=http://deb.debian.org/debian
rootfs=$(mktemp -d /tmp/archcapture-rootfs.XXXXXX)
# debootstrap mounts /proc (and /sys) in the root filesystem while it runs: never delete or pack
# through a mount left behind by an interrupted run.
release() { for m in proc sys dev/pts dev; do umount "$rootfs/$m" 2>/dev/null || true; done; }
trap 'release; rm -rf --one-file-system "$rootfs"' EXIT
echo "debian-base: debootstrap --variant=minbase $suite from $mirror"
debootstrap --variant=minbase "$suite" "$rootfs" "$mirror" >/dev/null
# Apt inside the image uses the same sources and trusts the same extra CAs as this machine.
rm -f "$rootfs/etc/apt/sources.list"
cp -a /etc/apt/sources.list "$rootfs/etc/apt/" 2>/dev/null || true
mkdir -p "$rootfs/etc/apt/sources.list.d"
cp -a /etc/apt/sources.list.d/. "$rootfs/etc/apt/sources.list.d/" 2>/dev/null || true
cp -a /etc/apt/apt.conf.d/. "$rootfs/etc/apt/apt.conf.d/" 2>/dev/null || true
if [ -d /usr/local/share/ca-certificates ]; then
    mkdir -p "$rootfs/usr/local/share/ca-certificates"
    cp -a /usr/local/share/ca-certificates/. "$rootfs/usr/local/share/ca-certificates/"
fi
# Debian's slim variant: dpkg skips these paths in every package installed from now on, and what
# debootstrap put there goes; apt deletes the packages it downloaded once they are installed.
[ -n "$rootfs" ] && [ "$rootfs" != / ] || { echo "debian-base: no root filesystem folder" >&2; exit 1; }
cp "$(dirname "$0")/dpkg-slim.cfg" "$rootfs/etc/dpkg/dpkg.cfg.d/archcapture-slim"
cp "$(dirname "$0")/apt-clean.conf" "$rootfs/etc/apt/apt.conf.d/archcapture-clean"
find "$rootfs/usr/share/doc" -mindepth 1 ! -type d ! -name copyright -delete
find "$rootfs/usr/share/doc" -mindepth 1 -type d -empty -delete
for d in man groff info lintian linda locale; do
    if [ -d "${rootfs:?}/usr/share/$d" ]; then find "$rootfs/usr/share/$d" -mindepth 1 -delete; fi
done
rm -rf "$rootfs/var/cache/apt/archives/"*.deb "$rootfs/var/cache/apt/"*.bin "$rootfs/var/lib/apt/lists/"*
# The image's / is the tar's "./", mktemp's 0700 folder: overlay2 did not apply that entry here,
# but vfs does, and then no unprivileged container user (archcapture, mosquitto) can run anything.
chmod 0755 "$rootfs"
release
tar -C "$rootfs" --one-file-system -c . \
    | docker import -c "LABEL org.archcapture.base=$recipe" - "$image" >/dev/null
echo "debian-base: imported $image"
