#!/usr/bin/env bash
# Installs the independent implementations the interoperability tests check Hydra against,
# from PyPI, into target/peers (PYTHONPATH for the tests' Python peers; nothing is installed
# into the system's Python): the official zenoh Python binding, pinned to the zenoh crate's
# version in Cargo.lock. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
ZENOH="$(awk '/^name = "zenoh"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)"
DEST=target/peers
STAMP="$DEST/.eclipse-zenoh-$ZENOH"
if [ -f "$STAMP" ]; then
    echo "eclipse-zenoh $ZENOH already in $DEST"
    exit 0
fi
rm -rf "$DEST"
mkdir -p "$DEST"
python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
    --only-binary=:all: --target "$DEST" "eclipse-zenoh==$ZENOH"
touch "$STAMP"
echo "eclipse-zenoh $ZENOH in $DEST"
