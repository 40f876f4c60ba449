#!/usr/bin/env bash
# Makes librealsense available on a machine without Intel's librealsense2 packages (Debian 12
# has none), from PyPI only, for the `realsense` feature and its tests:
# - pyrealsense2 (librealsense 2.56.5 linked statically into its Python extension, which
#   exports the rs2_* C API) into target/realsense/py: the tests' .bag generator imports it;
# - a copy of that extension as target/realsense/lib/librealsense2.so, given (with PyPI's
#   patchelf) the soname librealsense2.so.2.56, a DT_NEEDED on the interpreter's libpython (the
#   extension's Py* symbols resolve there) and a RUNPATH to it, plus a realsense2.pc: so
#   `PKG_CONFIG_PATH=target/realsense/lib cargo build --features realsense` links with no
#   RUSTFLAGS (the rest of the build stays cached) and binaries run with
#   LD_LIBRARY_PATH=target/realsense/lib;
# - libusb-1.0 from Debian (librealsense needs it at run time), when apt can install it.
# Real users install librealsense2-dev from Intel's apt repository instead. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSION="2.56.5.9235"
DEST="$PWD/target/realsense"
have_libusb() {
    { ldconfig -p 2>/dev/null || /sbin/ldconfig -p 2>/dev/null; } | grep -q libusb-1.0.so.0
}
if ! have_libusb; then
    sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
    if command -v apt-get >/dev/null && { [ -z "$sudo" ] || command -v sudo >/dev/null; }; then
        ($sudo apt-get install -y -qq --no-install-recommends libusb-1.0-0 >/dev/null 2>&1 \
            || ($sudo apt-get update -qq && $sudo apt-get install -y -qq --no-install-recommends libusb-1.0-0 >/dev/null))
    else
        echo "librealsense needs libusb-1.0 (Debian: apt install libusb-1.0-0)" >&2
        exit 1
    fi
fi
STAMP="$DEST/.installed-$VERSION"
if [ ! -f "$STAMP" ]; then
    rm -rf "$DEST"
    mkdir -p "$DEST/lib"
    python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
        --only-binary=:all: --no-deps --target "$DEST/py" "pyrealsense2==$VERSION"
    python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
        --only-binary=:all: --target "$DEST/tools" "patchelf==0.17.2.4"
    EXT="$(ls "$DEST"/py/pyrealsense2/pyrealsense2.cpython-*.so | head -1)"
    PYLIB="$(python3 -c 'import sysconfig; print(sysconfig.get_config_var("LIBDIR"))')"
    PYSO="$(python3 -c 'import sysconfig; print(sysconfig.get_config_var("INSTSONAME"))')"
    if [ ! -f "$PYLIB/$PYSO" ]; then
        echo "the Python interpreter has no shared libpython ($PYLIB/$PYSO)" >&2
        exit 1
    fi
    LIB="$DEST/lib/librealsense2.so.2.56"
    cp "$EXT" "$LIB"
    "$DEST/tools/bin/patchelf" --set-soname librealsense2.so.2.56 --add-needed "$PYSO" \
        --set-rpath "$PYLIB" "$LIB"
    ln -sf librealsense2.so.2.56 "$DEST/lib/librealsense2.so"
    cat > "$DEST/lib/realsense2.pc" <<PC
libdir=$DEST/lib
Name: realsense2
Description: librealsense2 (from PyPI's pyrealsense2 wheel)
Version: 2.56.5
Libs: -L\${libdir} -lrealsense2
Cflags:
PC
    touch "$STAMP"
fi
echo "librealsense 2.56.5 in $DEST/lib (PKG_CONFIG_PATH and LD_LIBRARY_PATH), pyrealsense2 in $DEST/py"
