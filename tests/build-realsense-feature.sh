#!/usr/bin/env bash
# Compiles and links the `realsense` feature on a machine without Intel's librealsense2
# packages (Debian 12 has none): PyPI's pyrealsense2 wheel links librealsense statically into
# its Python extension and exports the rs2_* symbols, so that extension stands in for
# librealsense2.so here (it needs libusb-1.0-0 from apt at run time). Real users install
# librealsense2-dev instead. Not part of the tests; the probe reports "no camera" without one.
set -euo pipefail
cd "$(dirname "$0")/.."
DEST="$PWD/target/realsense-shim"
mkdir -p "$DEST"
if [ ! -f "$DEST/librealsense2.so" ]; then
    TMP="$(mktemp -d)"
    python3 -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
        --platform manylinux1_x86_64 "pyrealsense2==2.56.5.9235" -d "$TMP"
    python3 - "$TMP" "$DEST" <<'PY'
import glob, sys, zipfile
tmp, dest = sys.argv[1:]
whl = glob.glob(f"{tmp}/pyrealsense2-*.whl")[0]
with zipfile.ZipFile(whl) as z:
    for n in z.namelist():
        if n.startswith("pyrealsense2/") and ".so" in n:
            z.extract(n, dest)
PY
    EXT="$(ls "$DEST"/pyrealsense2/pyrealsense2*.so | head -1)"
    ln -sf "$EXT" "$DEST/librealsense2.so"
    # The linker records the extension's SONAME; the loader must find it under that name.
    SONAME="$(readelf -d "$EXT" | sed -n 's/.*Library soname: \[\(.*\)\].*/\1/p')"
    if [ -n "$SONAME" ]; then ln -sf "$EXT" "$DEST/$SONAME"; fi
    cp -n "$DEST"/pyrealsense2/*.so* "$DEST"/ 2>/dev/null || true
    rm -rf "$TMP"
fi
PYLIB="$(python3 -c 'import sysconfig; print(sysconfig.get_config_var("LIBDIR"))')"
cat > "$DEST/realsense2.pc" <<PC
libdir=$DEST
includedir=$DEST/include
Name: realsense2
Description: librealsense2 (pyrealsense2 stand-in)
Version: 2.56.5
Libs: -L\${libdir} -lrealsense2 -L$PYLIB -lpython3.11
Cflags:
PC
export PKG_CONFIG_PATH="$DEST"
export RUSTFLAGS="${RUSTFLAGS:-} -C link-arg=-Wl,--no-as-needed,-lpython3.11,--as-needed -C link-arg=-Wl,-rpath,$DEST:$PYLIB"
cargo build -p drivers --features realsense --example realsense_probe "$@"
echo "drivers with the realsense feature built and linked against $DEST/librealsense2.so; probe:"
LD_LIBRARY_PATH="$DEST:$PYLIB" ./target/debug/examples/realsense_probe
