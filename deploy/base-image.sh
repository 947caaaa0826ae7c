#!/usr/bin/env bash
# Build a local Python 3.11 base image from Debian packages, for machines without a container
# registry (where `FROM python:3.11-slim` cannot be pulled).
#
#   deploy/base-image.sh [TAG]        # default tag: bftslam-base:<codename>; prints the tag
#
# It debootstraps a minimal root filesystem of the release this machine's apt sources name,
# with python3 and python3-venv, and imports it with `docker import`. The package mirror is
# read from this machine's apt configuration (`apt-get indextargets`), never hard-coded, so a
# site mirror or proxy configured for apt is used as is. An existing image with the tag is kept
# (delete it, or set BFTSLAM_REBUILD_BASE=1, to rebuild). Needs root (debootstrap, chroot).
set -euo pipefail

log() { echo "base-image: $*" >&2; }
die() { echo "base-image: error: $*" >&2; exit 2; }

# The release is this machine's own: its apt sources name it and its keyring signs it.
codename=""
if [[ -r /etc/os-release ]]; then
    codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
fi
[[ -n "$codename" ]] || die "cannot tell this machine's release (no VERSION_CODENAME in /etc/os-release)"
tag=${1:-bftslam-base:$codename}

if [[ "${BFTSLAM_REBUILD_BASE:-0}" != 1 ]] && docker image inspect "$tag" >/dev/null 2>&1; then
    log "$tag already exists (BFTSLAM_REBUILD_BASE=1 rebuilds it)"
    echo "$tag"
    exit 0
fi
[[ $(id -u) -eq 0 ]] || die "debootstrap needs root"

# apt's own parser reads both sources.list and deb822 .sources files; take the first
# repository that serves the release itself (not -updates or -security) with a main component.
targets=$(apt-get indextargets --format '$(REPO_URI) $(RELEASE) $(COMPONENT) $(IDENTIFIER)')
mirror=$(awk -v rel="$codename" '$2 == rel && $3 == "main" && $4 == "Packages" { print $1; exit }' <<<"$targets")
[[ -n "$mirror" ]] || die "no apt source for $codename main in /etc/apt (see apt-get indextargets)"
# Updates and security suites of the same release, when apt has them, become the image's
# sources so the packages are installed at their patched versions.
extra_suites=$(awk -v rel="$codename" '$2 ~ "^" rel "-(updates|security)$" && $3 == "main" && $4 == "Packages" { print $1 " " $2 }' <<<"$targets" | sort -u)

if ! command -v debootstrap >/dev/null 2>&1; then
    log "installing debootstrap"
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap >/dev/null
fi

keyring_args=()
for keyring in /usr/share/keyrings/debian-archive-keyring.gpg /usr/share/keyrings/ubuntu-archive-keyring.gpg; do
    if [[ -r "$keyring" ]]; then keyring_args=(--keyring "$keyring"); break; fi
done

rootfs=$(mktemp -d /tmp/bftslam-rootfs.XXXXXX)
# Unmount anything the chroot steps mounted and remove the tree, whatever happens.
cleanup() {
    umount "$rootfs/proc" 2>/dev/null || true
    rm -rf --one-file-system "$rootfs" "$rootfs.log"
}
trap cleanup EXIT

log "debootstrap $codename from $mirror into $rootfs"
start=$SECONDS
debootstrap --variant=minbase "${keyring_args[@]}" \
    --include=python3,python3-venv,ca-certificates,passwd \
    "$codename" "$rootfs" "$mirror" >"$rootfs.log" 2>&1 \
    || { tail -20 "$rootfs.log" >&2; die "debootstrap failed"; }
rm -f "$rootfs.log"

# Same sources as the host (release, updates, security), then upgrade to the patched versions.
{
    echo "deb $mirror $codename main"
    while read -r uri suite; do
        [[ -n "$uri" ]] && echo "deb $uri $suite main"
    done <<<"$extra_suites"
} >"$rootfs/etc/apt/sources.list"
cp /etc/resolv.conf "$rootfs/etc/resolv.conf"
mount -t proc proc "$rootfs/proc"
# The chroot has no _apt sandbox user with access to its cache: download as root.
chroot "$rootfs" /bin/sh -c 'apt-get -o APT::Sandbox::User=root update -q &&
    DEBIAN_FRONTEND=noninteractive apt-get -o APT::Sandbox::User=root upgrade -y -q' \
    >"$rootfs.log" 2>&1 || { tail -20 "$rootfs.log" >&2; die "apt-get upgrade in the chroot failed"; }
rm -f "$rootfs.log"
umount "$rootfs/proc"
# Slim it like the official images: no apt lists, caches, docs or man pages.
chroot "$rootfs" apt-get clean
rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* \
    "$rootfs"/var/cache/debconf/*-old "$rootfs"/var/log/*.log "$rootfs"/tmp/*
: >"$rootfs/etc/resolv.conf"

version=$(chroot "$rootfs" python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
[[ "$version" == 3.11 ]] || die "$codename ships Python $version; bftslam needs 3.11 (use python:3.11-slim)"

log "importing as $tag"
tar --numeric-owner -C "$rootfs" -c . | docker import \
    --change 'ENV LANG=C.UTF-8' \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["python3"]' \
    - "$tag" >/dev/null
log "built $tag (Python $version, $codename) in $((SECONDS - start)) s"
echo "$tag"
