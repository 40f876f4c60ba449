#!/usr/bin/env bash
# Puts ONNX Runtime's shared library (from PyPI's `onnxruntime` wheel, the only place this
# project's machines can get it) at target/onnxruntime/libonnxruntime.so, where the tests and
# `[segment.sam2] onnxruntime = "auto"` look for it. ort is built with `load-dynamic`, so
# nothing links against it at build time. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION="${ONNXRUNTIME_VERSION:-1.31.0}"
DEST=target/onnxruntime
LIB="$DEST/libonnxruntime.so.$VERSION"
if [ -f "$LIB" ]; then
    echo "onnxruntime $VERSION already at $LIB"
    exit 0
fi
mkdir -p "$DEST"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
python3 -m pip download --quiet --no-deps --only-binary=:all: \
    --platform manylinux_2_28_x86_64 --python-version 3.11 \
    "onnxruntime==$VERSION" -d "$TMP"
python3 - "$TMP" "$DEST" "$VERSION" <<'PY'
import glob, sys, zipfile
tmp, dest, version = sys.argv[1:]
wheel = glob.glob(f"{tmp}/onnxruntime-*.whl")[0]
name = f"onnxruntime/capi/libonnxruntime.so.{version}"
with zipfile.ZipFile(wheel) as z, open(f"{dest}/libonnxruntime.so.{version}", "wb") as out:
    out.write(z.read(name))
PY
ln -sf "libonnxruntime.so.$VERSION" "$DEST/libonnxruntime.so"
echo "onnxruntime $VERSION at $LIB"
