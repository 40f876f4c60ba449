#!/usr/bin/env bash
# Installs the independent implementations the interoperability tests check Hydra against,
# from PyPI, into target/peers (PYTHONPATH for the tests' Python peers; nothing is installed
# into the system's Python): the official zenoh Python binding, pinned to the zenoh crate's
# version in Cargo.lock; rosbags (CDR, the ROS 2 typestores and their RIHS01 hashes, rosbag2
# and MCAP readers); Foxglove's mcap reader and its ROS 2 decoder; xxhash (the reference
# xxHash library, for rmw_zenoh's GIDs); numpy and OpenCV (headless), which write the .npy
# arrays and FileStorage camera files Hydra reads; and Gepetto's example-robot-data (69 URDFs of
# arms, hands, legged and humanoid robots with their meshes, as pip packages it; without its
# CMake helpers), the robots nobody on the project described. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
ZENOH="$(awk '/^name = "zenoh"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)"
PEERS=("eclipse-zenoh==$ZENOH" "rosbags==0.11.9" "mcap==1.6.0" "mcap-ros2-support==0.6.0" "xxhash==4.1.0"
       "numpy==2.4.6" "opencv-python-headless==5.1.0.95")
ROBOTS=("example-robot-data==6.0.0")
DEST=target/peers
STAMP="$DEST/.installed-$(echo "${PEERS[*]} ${ROBOTS[*]}" | tr ' =' '_-')"
if [ -f "$STAMP" ]; then
    echo "${PEERS[*]} already in $DEST"
    exit 0
fi
rm -rf "$DEST"
mkdir -p "$DEST"
python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
    --only-binary=:all: --target "$DEST" "${PEERS[@]}"
python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
    --only-binary=:all: --no-deps --target "$DEST" "${ROBOTS[@]}"
touch "$STAMP"
echo "${PEERS[*]} ${ROBOTS[*]} in $DEST"
