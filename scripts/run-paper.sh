#!/usr/bin/env bash
# The main job of socioform's README: the paper's scenario end to end, as a lab of
# separate processes over Zenoh on this machine (sim-world, virtual-center, and
# one agent per robot), at 4× speed. Outputs go to out/paper (or $1).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-out/paper}"
if ! command -v cargo >/dev/null 2>&1; then
  echo "error: cargo not found; install the Rust toolchain (https://rustup.rs) first" >&2
  exit 1
fi
echo "==> building the lab (release; the first build takes several minutes)"
cargo build --release --locked -p sim-world -p agent -p virtual-center -p lab
target="${CARGO_TARGET_DIR:-target}"
exec "$target/release/lab" up --scenario deploy/scenarios/paper-fig10.toml --out "$out" --time-scale 4
