#!/usr/bin/env bash
# Builds the Sieve image (the Dockerfile) with Debian's podman, on a machine without a Docker
# engine or a registry:
#   scripts/build_image.sh [--tag NAME] [PODMAN_BUILD_ARGS...]   build the image (default tag sieve)
#   scripts/build_image.sh --podman ARGS...                      podman with the same settings
#                                                                (run, images, rm, ...)
# e.g. scripts/build_image.sh --build-arg SIEVE_TESTS=all, then
#      scripts/build_image.sh --podman run --rm --network host sieve serve --port 8080
# What it sets up, once (kept under $SIEVE_CONTAINER_DIR, default /var/tmp/sieve-container):
# - podman, runc and debootstrap from apt when missing;
# - its own containers.conf and storage.conf: the runc runtime (crun refuses hybrid cgroup
#   hierarchies), the cgroupfs manager, host networking, and no default ulimits (a sandbox
#   may forbid raising RLIMIT_NPROC; podman then raises none);
# - the debian:12 base image, made locally: `debootstrap --variant=minbase bookworm` from the
#   host's apt mirror, then `podman import`; nothing is pulled from a registry (--pull=never).
# Exits 77 with the reason where containers cannot run here (not root, podman not installable,
# a container that cannot start); any other failure is the build's own and exits non-zero.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
state="${SIEVE_CONTAINER_DIR:-/var/tmp/sieve-container}"
base=docker.io/library/debian:12
cannot() { echo "build_image: cannot run containers here: $*" >&2; exit 77; }
log() { echo "build_image: $*" >&2; }

[ "$(id -u)" -eq 0 ] || cannot "needs root (rootful podman with runc)"
if ! command -v podman >/dev/null || ! command -v runc >/dev/null || ! command -v debootstrap >/dev/null; then
  log "installing podman, runc and debootstrap"
  export DEBIAN_FRONTEND=noninteractive
  { apt-get update -q && apt-get install -y -q --no-install-recommends podman runc debootstrap \
      fuse-overlayfs uidmap; } >&2 || cannot "podman, runc or debootstrap could not be installed with apt-get"
fi

mkdir -p "$state"
cat >"$state/containers.conf" <<EOF
[containers]
default_ulimits = []
netns = "host"
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
tmp_dir = "$state/run/libpod"
EOF
driver=overlay
[ -f "$state/driver" ] && driver="$(cat "$state/driver")"
write_storage_conf() {
  cat >"$state/storage.conf" <<EOF
[storage]
driver = "$1"
graphroot = "$state/storage"
runroot = "$state/run/storage"
EOF
}
write_storage_conf "$driver"
export CONTAINERS_CONF="$state/containers.conf" CONTAINERS_STORAGE_CONF="$state/storage.conf"
# The run state belongs to one boot: after a restart it names processes that are gone.
boot="$(cat /proc/sys/kernel/random/boot_id 2>/dev/null || echo unknown)"
if [ "$(cat "$state/boot_id" 2>/dev/null)" != "$boot" ]; then
  rm -rf "$state/run"
  echo "$boot" >"$state/boot_id"
fi
pm() { podman --runtime runc --cgroup-manager cgroupfs "$@"; }

if [ "${1:-}" = "--podman" ]; then
  shift
  exec podman --runtime runc --cgroup-manager cgroupfs "$@"
fi

tag=sieve
if [ "${1:-}" = "--tag" ]; then tag="$2"; shift 2; fi

# The base image: a minimal Debian 12 from the host's own apt mirror.
if ! pm image exists "$base" 2>/dev/null; then
  # overlay where the kernel allows it, else vfs (slower, a full copy per layer)
  if ! pm info >/dev/null 2>&1 && [ "$driver" = overlay ]; then
    log "overlay storage unavailable; using vfs"
    driver=vfs
    echo vfs >"$state/driver"
    write_storage_conf vfs
  fi
  pm info >/dev/null 2>&1 || cannot "podman does not start: $(pm info 2>&1 | tail -1)"
  sources="$(cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources 2>/dev/null |
    sed 's/#.*//' | grep -E '^(deb|URIs:)' || true)"
  mirror="$(grep -Eo 'https?://[^ ]*/debian/?' <<<"$sources" | head -1 || true)"
  security="$(grep -Eo 'https?://[^ ]*/debian-security/?' <<<"$sources" | head -1 || true)"
  mirror="${mirror:-http://deb.debian.org/debian}"
  security="${security:-http://deb.debian.org/debian-security}"
  rootfs="$state/rootfs"
  rm -rf "$rootfs"
  log "debootstrap --variant=minbase bookworm from $mirror"
  t0=$SECONDS
  debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >"$state/debootstrap.log" 2>&1 || {
    tail -20 "$state/debootstrap.log" >&2
    cannot "debootstrap failed (is $mirror reachable?)"
  }
  cat >"$rootfs/etc/apt/sources.list.d/debian.sources" <<EOF
Types: deb
URIs: ${mirror%/}
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: ${security%/}
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
  rm -f "$rootfs/etc/apt/sources.list"
  rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/archives/*.deb
  tar -C "$rootfs" -c . | pm import - "$base" >/dev/null
  rm -rf "$rootfs"
  log "base image $base made in $((SECONDS - t0)) s"
fi
pm run --rm --network host "$base" true 2>"$state/smoke.log" ||
  cannot "a container does not start: $(tail -1 "$state/smoke.log")"

log "building $tag"
t0=$SECONDS
# A build step's open files at the host's hard limit: it would get 1024, too few for the
# proxy's maxconn (HAProxy then refuses to start, and the replicas test with it).
nofile="$(ulimit -Hn)"
[ "$nofile" = unlimited ] && nofile=1048576
pm build --pull=never --network host --format docker --ulimit "nofile=$nofile:$nofile" \
  -t "$tag" -f "$root/Dockerfile" "$@" "$root"
log "image $tag built in $((SECONDS - t0)) s"
