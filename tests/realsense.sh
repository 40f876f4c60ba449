#!/usr/bin/env bash
# The RealSense tests: librealsense from PyPI (tests/setup-realsense.sh), the `realsense`
# feature built against it, and tests/realsense.rs (sessions of the simulated cell recorded as
# .bags by librealsense's own recorder, played back and calibrated through realsense-rust).
# The rest of the tests and the default build never need librealsense.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup-realsense.sh
bash tests/setup-peers.sh
LIB="$PWD/target/realsense/lib"
PKG_CONFIG_PATH="$LIB" LD_LIBRARY_PATH="$LIB" cargo test --locked --features realsense --test realsense "$@"
# The test build left a librealsense-linked target/debug/hydra; put the default one back (a
# relink: the default build's objects are still there) for what runs it without librealsense.
cargo build --locked --bin hydra
