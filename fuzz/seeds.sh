#!/usr/bin/env bash
# Seeds for the fuzz targets, made from the repository (nothing binary is committed): the
# configs, a URDF and a mesh's first bytes, the camera files and .npy arrays of the fixtures, a few CDR images, and a tiny simulated bag and a result written
# by the hydra binary given as $1 (default target/debug/hydra).
set -euo pipefail
cd "$(dirname "$0")/.."
hydra=${1:-target/debug/hydra}
out=fuzz/seeds
rm -rf "$out"
mkdir -p "$out"/{bag,images,robot,config,cdr,files,eye_in_hand,camera_pair,daemon_check}
cp config/*.toml "$out/config/"
cp tests/fixtures/camera_files/*.y*ml tests/fixtures/xarm7_realsense_folder/{joint_state_0,HT_hydra_robust}.npy "$out/files/"
head -c 2048 tests/fixtures/xarm7_realsense_folder/depth_0.npy > "$out/files/depth-head.npy"
cp tests/fixtures/example-robot-data/robots/xarm_description/urdf/xarm7.urdf "$out/robot/"
head -c 3000 tests/fixtures/example-robot-data/robots/xarm_description/meshes/xarm7/visual/link1.stl > "$out/robot/stl"
# Eye-in-hand: 3-5 views of a floor with a box, from link poses turned about spread axes (the
# target's layout: count, width, height, then per view 6 f32 of the link pose and u16 depth).
python3 - "$out/eye_in_hand" <<'PY'
import math, struct, sys
d = sys.argv[1]
for n in (3, 4, 5):
    w = h = 24
    b = bytearray([n - 3, w - 2, h - 2])
    for v in range(n):
        a = 0.25 * v
        b += struct.pack('<6f', 0.02 * v, -0.01 * v, 0.5, a * (v % 2), a * ((v + 1) % 2), 0.1 * v)
        for y in range(h):
            for x in range(w):
                z = 800 + 10 * y + 3 * x + (-60 if 8 <= x < 16 and 8 <= y < 16 else 0)
                b += struct.pack('<H', int(z + 20 * math.sin(v + x * 0.3)))
    open(f'{d}/views{n}', 'wb').write(bytes(b))
PY
# The camera pair check reads the same layout (the first two views).
cp "$out"/eye_in_hand/* "$out/camera_pair/"
# The daemon's checks: a 32x24 frame (16UC1 and 32FC1) of a camera 1.2 m in front of the
# robot looking at it (the target's layout: encoding, width, height, flags, step, 4 + 5 f32 of
# the camera, 7 + 6 f32 of the joints and the pose, then the depth bytes).
python3 - "$out/daemon_check" <<'PY'
import math, struct, sys
d = sys.argv[1]
w, h = 32, 24
a = 2 * math.pi / 3 / math.sqrt(3)
for enc, pack in ((0, '<H'), (1, '<f')):
    b = bytearray([enc, w - 1, h - 1, 0, 0])
    b += struct.pack('<4f', 30.0, 30.0, 16.0, 12.0) + struct.pack('<5f', 0, 0, 0, 0, 0)
    b += struct.pack('<7f', 0, -0.3, 0, 0.4, 0, 0.7, 0)
    b += struct.pack('<6f', 1.2, 0.0, 0.4, -a, -a, a)
    for y in range(h):
        for x in range(w):
            mm = 1200 - (500 if 12 <= x < 20 and 4 <= y < 20 else 0)
            b += struct.pack(pack, mm if enc == 0 else mm * 1e-3)
    open(f'{d}/frame{enc}', 'wb').write(bytes(b))
PY
python3 - "$out/images" <<'PY'
import struct, sys
d = sys.argv[1]
def s(x):
    b = x.encode() + b'\0'
    return struct.pack('<I', len(b)) + b
def pad(buf, n):
    while (len(buf) - 4) % n:
        buf += b'\0'
    return buf
def image(w, h, enc, bpp, data):
    b = bytearray(b'\x00\x01\x00\x00') + struct.pack('<iI', 1, 2) + s('cam')
    b = pad(b, 4) + struct.pack('<II', h, w) + s(enc) + bytes([0])
    b = pad(b, 4) + struct.pack('<I', w * bpp) + struct.pack('<I', len(data)) + data
    return bytes(b)
open(f'{d}/d16', 'wb').write(image(2, 2, '16UC1', 2, bytes([0xe8, 3, 0, 0, 0xd0, 7, 1, 0])))
open(f'{d}/m8', 'wb').write(image(3, 1, 'mono8', 1, bytes([0, 255, 128])))
open(f'{d}/f32', 'wb').write(image(1, 1, '32FC1', 4, struct.pack('<f', 1.5)))
PY
cp "$out"/images/* "$out/cdr/"
root=$(pwd)
cat > "$out/tiny-sim.toml" <<TOML
[robot]
urdf = "$root/tests/fixtures/example-robot-data/robots/xarm_description/urdf/xarm7.urdf"
root_link = "link_base"
mesh_points = 2000
[robot.packages]
example-robot-data = "$root/tests/fixtures/example-robot-data"
[sim]
camera = "ideal"
configurations = 3
width = 32
height = 24
min_robot_fraction = 0.01
boxes = 0
second_robot = false
[camera]
color = "/color"
TOML
"$hydra" sim --config "$out/tiny-sim.toml" --output "$out/bag/tiny.mcap" > /dev/null
# A stored result as the offline run writes it (the files target reads it back).
"$hydra" offline --config config/xarm7_realsense.toml --configurations 0,1,2 \
  --output "$out/files/result.json" > /dev/null
rm -f "$out/bag/tiny.truth.json" "$out/tiny-sim.toml"
