#!/usr/bin/env bash
# The test command of socioform's README: format check, clippy with -D warnings,
# and every test of the workspace. Installs what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf '\n==> %s\n' "$*"; }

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
for component in rustfmt clippy; do
  if ! cargo "${component/rustfmt/fmt}" --version >/dev/null 2>&1; then
    say "installing the Rust component $component"
    rustup component add "$component"
  fi
done

say "cargo fmt --check"
cargo fmt --all -- --check

say "cargo clippy (all targets, -D warnings)"
cargo clippy --workspace --all-targets --locked -- -D warnings

say "building the binaries the tests run"
cargo build --workspace --bins --locked

say "tests"
if cargo nextest --version >/dev/null 2>&1; then
  # nextest does not run doc tests; run them first so its summary closes the run.
  cargo test --workspace --locked --doc
  cargo nextest run --workspace --locked --no-fail-fast
else
  cargo test --workspace --locked --no-fail-fast
fi
# The one test that needs root: it kills a lab's TCP connections with `ss -K`
# to see the links come back (tests/tests/mesh.rs).
if [ "$(id -u)" -eq 0 ] && command -v ss >/dev/null 2>&1; then
  say "tests that need root (ss -K kills TCP connections)"
  if cargo nextest --version >/dev/null 2>&1; then
    cargo nextest run --locked -p socioform-tests --test mesh --run-ignored only
  else
    cargo test --locked -p socioform-tests --test mesh -- --ignored
  fi
else
  say "SKIPPED the tests that need root: not root, or no ss (iproute2)"
fi
