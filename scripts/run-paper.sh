#!/usr/bin/env bash
# The main job of socioform's README: the paper's scenario end to end, as a lab of
# separate processes over Zenoh on this machine (sim-world rendering the overhead
# camera, vlm-server localizing the robots' ArUco markers in its frames,
# virtual-center, and one agent per robot), at 4× speed. Outputs go to out/paper
# (or $1).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/paper}"
if ! command -v cargo >/dev/null 2>&1; then
  echo "error: cargo not found; install the Rust toolchain (https://rustup.rs) first" >&2
  exit 1
fi
# OpenCV 4.6 (Debian) for vlm-server and the overhead camera: the opencv crate
# builds its bindings with clang against the system's headers.
if ! pkg-config --exists opencv4 2>/dev/null || ! command -v clang >/dev/null 2>&1 \
  || ! dpkg -s libclang-dev >/dev/null 2>&1; then
  echo "==> installing OpenCV and clang (libopencv-dev clang libclang-dev pkg-config) with apt-get"
  sudo_=""
  if [ "$(id -u)" -ne 0 ]; then sudo_="sudo"; fi
  $sudo_ apt-get update
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y libopencv-dev clang libclang-dev pkg-config
fi
echo "==> building the lab (release; the first build takes several minutes)"
cargo build --release --locked -p sim-world -p agent -p virtual-center -p lab -p vlm-server
target="${CARGO_TARGET_DIR:-target}"
exec "$target/release/lab" up --scenario deploy/scenarios/paper-fig10.toml --out "$out" --time-scale 4
