#!/usr/bin/env bash
# Build the `master` and `worker` binaries on this host and wrap each in a
# FROM-scratch image, contacting no registry:
#
#   tolman-master:local   /usr/local/bin/master
#   tolman-worker:local   /usr/local/bin/worker, /usr/local/bin/worker-health
#
# The binaries are the host's ordinary (dynamically linked) release builds;
# each image carries the shared libraries `ldd` lists for them plus glibc's
# name-service modules (libnss_files, libnss_dns, libresolv) and an
# /etc/nsswitch.conf of `hosts: files dns`, so that names resolve through the
# /etc/hosts and /etc/resolv.conf the container runtime mounts (a compose
# service name, a Kubernetes headless Service). The build context of each
# image is a small staged folder under the cargo target directory, never the
# repository.
#
# Usage: deploy/build-images.sh [--no-cargo] [--tag TAG]
#   --no-cargo  use the binaries already built in $CARGO_TARGET_DIR/release
#   --tag TAG   image tag instead of `local`
# Environment: CARGO (default cargo), CARGO_TARGET_DIR (default ./target),
#   TOLMAN_BIN_DIR (default $CARGO_TARGET_DIR/release), DOCKER (default docker).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(dirname "$here")
target=${CARGO_TARGET_DIR:-$root/target}
case "$target" in /*) ;; *) target=$root/$target ;; esac
cargo=${CARGO:-cargo}
docker=${DOCKER:-docker}
tag=local
build=1

while [ $# -gt 0 ]; do
  case "$1" in
    --no-cargo) build=0 ;;
    --tag)
      [ $# -ge 2 ] || { echo "build-images.sh: --tag needs a value" >&2; exit 2; }
      tag=$2
      shift
      ;;
    -h | --help)
      sed -n '2,23p' "$0"
      exit 0
      ;;
    *)
      echo "build-images.sh: unknown argument '$1' (see --help)" >&2
      exit 2
      ;;
  esac
  shift
done

if [ "$build" = 1 ]; then
  (cd "$root" && "$cargo" build --release -p master -p worker --bins)
fi
bin_dir=${TOLMAN_BIN_DIR:-$target/release}

# Copy what a (symbolic) link points to, keeping its mode: the dynamic
# loader must stay executable or the kernel refuses to run the binary.
copy_file() {
  local real
  real=$(readlink -f "$1")
  install -D -m "$(stat -c %a "$real")" "$real" "$2"
}

# Copy a binary into ROOTFS/usr/local/bin and every shared library it loads
# into ROOTFS at the same path as on the host.
stage_binary() {
  local bin=$1 rootfs=$2 lib
  if [ ! -x "$bin_dir/$bin" ]; then
    echo "build-images.sh: $bin_dir/$bin is missing: build it first (drop --no-cargo)" >&2
    exit 1
  fi
  install -D -m 0755 "$bin_dir/$bin" "$rootfs/usr/local/bin/$bin"
  # Debug info stays on the host: a smaller context and image.
  if command -v strip >/dev/null 2>&1; then
    strip --strip-debug "$rootfs/usr/local/bin/$bin"
  fi
  # A static binary has no libraries to copy (ldd then fails): nothing to do.
  ldd "$bin_dir/$bin" >/dev/null 2>&1 || return 0
  for lib in $(ldd "$bin_dir/$bin" | grep -o '/[^ ]*'); do
    copy_file "$lib" "$rootfs$lib"
  done
}

# glibc loads these at run time (getaddrinfo): ldd does not list them.
stage_name_service() {
  local rootfs=$1 libc libdir so
  libc=$(find "$rootfs" -name 'libc.so.6' -print -quit)
  [ -n "$libc" ] || return 0
  libdir=$(dirname "${libc#"$rootfs"}")
  for so in libnss_files.so.2 libnss_dns.so.2 libresolv.so.2; do
    if [ -e "$libdir/$so" ]; then
      copy_file "$libdir/$so" "$rootfs$libdir/$so"
    fi
  done
  install -D -m 0644 /dev/stdin "$rootfs/etc/nsswitch.conf" <<'EOF'
hosts: files dns
EOF
}

stage=$target/deploy-images
build_image() {
  local name=$1
  shift
  local ctx=$stage/$name bin
  rm -rf "$ctx"
  mkdir -p "$ctx/rootfs" "$ctx/results"
  for bin in "$@"; do
    stage_binary "$bin" "$ctx/rootfs"
  done
  stage_name_service "$ctx/rootfs"
  cp "$here/$name.Dockerfile" "$ctx/Dockerfile"
  echo "build-images.sh: tolman-$name:$tag from $(du -sh "$ctx" | cut -f1) of context"
  "$docker" build --quiet -t "tolman-$name:$tag" "$ctx"
}

build_image worker worker worker-health
build_image master master
