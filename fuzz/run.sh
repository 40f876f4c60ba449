#!/usr/bin/env bash
# Builds the fuzz targets and runs each for $1 seconds (default 20) from fresh seeds, with
# libFuzzer's memory limits and a 30 s limit per input: a panic, an abort, an allocation past
# them or an input that takes longer fails the run.
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`); the stable toolchain, no sanitizer.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-20}
export RUSTC_BOOTSTRAP=1
cargo fuzz build -s none
bash seeds.sh "${HYDRA_BIN:-target/debug/hydra}"
for t in cdr images config robot bag files align eye_in_hand camera_pair daemon_check; do
  corpus=corpus/$t
  mkdir -p "$corpus"
  cp -n seeds/$t/* "$corpus/" 2>/dev/null || true
  len=4096
  case $t in robot) len=65536 ;; bag) len=300000 ;; config | files | eye_in_hand | camera_pair | daemon_check) len=8192 ;; esac
  echo "fuzz $t: ${seconds} s"
  cargo fuzz run -s none "$t" "$corpus" -- -max_total_time="$seconds" \
    -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=30 -max_len="$len" 2>&1 | tail -n 3
done
# The bag target writes each input to a file of its own process (fuzz_targets/bag.rs).
rm -f "${TMPDIR:-/tmp}"/hydra-fuzz-bag-*.mcap
