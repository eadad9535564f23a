#!/usr/bin/env bash
# Builds socioform's container image without a registry: the release binaries and
# exactly the shared libraries they load (ldd of each, the dynamic loader included)
# on top of `FROM scratch`. Tags it socioform:<version> and socioform:latest and
# prints its size.
#
#   deploy/build-image.sh [--no-build] [--push]
#
#   --no-build   use the release binaries already built (in $CARGO_TARGET_DIR/release,
#                default target/release) instead of running cargo first
#   --push       push both tags afterwards (set SOCIOFORM_IMAGE to your registry's
#                name, e.g. registry.example.org/lab/socioform)
#
# Environment: SOCIOFORM_IMAGE (default socioform), CARGO_TARGET_DIR.
set -euo pipefail
cd "$(dirname "$0")/.."

# The programs the image holds: the lab's processes, its router and its health check.
BINS=(sim-world virtual-center agent vlm-server socioform-router socioform-probe)
IMAGE="${SOCIOFORM_IMAGE:-socioform}"
build=1
push=0
for arg in "$@"; do
  case "$arg" in
    --no-build) build=0 ;;
    --push) push=1 ;;
    -h | --help)
      sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "error: unknown argument $arg (see --help)" >&2
      exit 2
      ;;
  esac
done

say() { printf '==> %s\n' "$*"; }

command -v docker >/dev/null 2>&1 || {
  echo "error: docker not found" >&2
  exit 1
}
version="$(sed -n '/^\[workspace.package\]/,/^\[/s/^version *= *"\(.*\)"/\1/p' Cargo.toml)"
[[ -n "$version" ]] || {
  echo "error: no version under [workspace.package] in Cargo.toml" >&2
  exit 1
}
target="${CARGO_TARGET_DIR:-target}"
bin_dir="$target/release"

if ((build)); then
  # Every binary of the workspace (lab's too, for deploy/compose-test.sh): one
  # feature set, so later release builds reuse these artifacts.
  say "cargo build --release --workspace --bins"
  cargo build --release --locked --workspace --bins
fi
for b in "${BINS[@]}"; do
  [[ -x "$bin_dir/$b" ]] || {
    echo "error: $bin_dir/$b is missing; run without --no-build, or set CARGO_TARGET_DIR" >&2
    exit 1
  }
done

ctx="$(mktemp -d "${TMPDIR:-/tmp}/socioform-image.XXXXXX")"
trap 'rm -rf "$ctx"' EXIT
root="$ctx/rootfs"
mkdir -p "$root/usr/local/bin" "$root/tmp"
chmod 1777 "$root/tmp"

say "packing ${#BINS[@]} binaries and the libraries they load"
declare -A libs=()
for b in "${BINS[@]}"; do
  # Debug info stays on the host; the image gets stripped copies.
  if command -v strip >/dev/null 2>&1; then
    strip --strip-debug -o "$root/usr/local/bin/$b" "$bin_dir/$b"
  else
    cp "$bin_dir/$b" "$root/usr/local/bin/$b"
  fi
  # ldd lines: "libx.so.1 => /path/libx.so.1 (0x…)", "/lib64/ld-linux-x86-64.so.2 (0x…)",
  # "linux-vdso.so.1 (0x…)" (in the kernel, no file).
  ldd_out="$(ldd "$bin_dir/$b")" || {
    echo "error: ldd $bin_dir/$b failed (a static binary needs no libraries: drop it from ldd's list)" >&2
    exit 1
  }
  if grep -q 'not found' <<<"$ldd_out"; then
    echo "error: $b needs libraries this machine lacks:" >&2
    grep 'not found' <<<"$ldd_out" >&2
    exit 1
  fi
  while read -r path; do
    libs["$path"]=1
  done < <(awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }' <<<"$ldd_out")
done
lib_dirs=()
for lib in "${!libs[@]}"; do
  mkdir -p "$root$(dirname "$lib")"
  # The file itself (a symlink is followed), under the name the loader asks for.
  cp -L "$lib" "$root$lib"
  dir="$(dirname "$lib")"
  [[ " ${lib_dirs[*]} " == *" $dir "* ]] || lib_dirs+=("$dir")
done
ld_path="$(
  IFS=:
  echo "${lib_dirs[*]}"
)"
say "${#libs[@]} libraries: $(printf '%s\n' "${!libs[@]}" | xargs -n1 basename | sort | tr '\n' ' ')"

cat >"$ctx/Dockerfile" <<EOF
FROM scratch
COPY rootfs/ /
ENV PATH=/usr/local/bin LD_LIBRARY_PATH=$ld_path RUST_LOG=info
LABEL org.opencontainers.image.title="socioform" \\
      org.opencontainers.image.description="socioform's lab processes: ${BINS[*]}" \\
      org.opencontainers.image.version="$version"
EOF

say "docker build $IMAGE:$version"
if ! docker build -t "$IMAGE:$version" -t "$IMAGE:latest" "$ctx" >"$ctx/build.log" 2>&1; then
  cat "$ctx/build.log" >&2
  echo "error: docker build failed" >&2
  exit 1
fi
bytes="$(docker image inspect -f '{{.Size}}' "$IMAGE:$version")"
say "built $IMAGE:$version and $IMAGE:latest: $(awk -v b="$bytes" 'BEGIN { printf "%.1f MiB", b / 1048576 }') ($bytes bytes)"

if ((push)); then
  for tag in "$version" latest; do
    say "docker push $IMAGE:$tag"
    docker push "$IMAGE:$tag"
  done
fi
