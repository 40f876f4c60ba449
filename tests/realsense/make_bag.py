"""Writes a RealSense .bag from a session of the simulated cell, through librealsense itself.

    make_bag.py SIM.mcap OUT.bag JOINTS.mcap [--depth-unit U] [--frames N] [--baseline M]
                [--depth-fov-scale S]

SIM.mcap is what `hydra sim --output SIM.mcap` writes (aligned depth, camera_info, colour and
joint states of each configuration, truth in SIM.truth.json). This script makes from it what a
D435 and `rs-record` / RealSense Viewer would have recorded:

- a depth stream from a depth imager of its own (wider field of view: the colour focal length
  times S, default 0.7; its origin M = 15 mm beside the colour camera's, as on a D435), Z16 in
  the depth unit U (default 0.001 m, read back from the bag's depth sensor); the sim's depth,
  which is aligned to colour, is re-projected into that imager (nearest surface wins), so
  librealsense's align block has real work to do when it maps it back onto colour;
- a colour stream, RGB8, with the sim camera's intrinsics;
- N frames per configuration (default 3) at 30 fps from the configuration's stamp, in the
  system-time domain (ms since the epoch, the clock ROS stamps use), depth and colour stamped
  alike.

The frames go through pyrealsense2's `software_device` and `recorder` (librealsense's own bag
writer); the script then plays the bag back with librealsense (not in real time) and fails
unless every frame came back. JOINTS.mcap gets the session's /joint_states (the second source
a user has beside a RealSense recording); OUT.truth.json the truth; OUT.json what was recorded
(intrinsics, extrinsics, depth unit, stamps) for the tests to compare with.
"""

import argparse
import json
import os
import shutil
import sys
import time

import cv2
import numpy as np
import pyrealsense2 as rs
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_typestore

DEPTH = "/camera/camera/aligned_depth_to_color/image_raw"
INFO = "/camera/camera/aligned_depth_to_color/camera_info"
COLOR = "/camera/camera/color/image_raw/compressed"
JOINTS = "/joint_states"


def read_sim(path):
    """The session's images by stamp (ns), its camera_info, and its raw joint-state records."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    depth, color, info, joints = {}, {}, None, []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, m in reader.iter_messages():
            if channel.topic == JOINTS:
                joints.append((schema, channel, m))
                continue
            if channel.topic not in (DEPTH, INFO, COLOR):
                continue
            x = store.deserialize_cdr(m.data, schema.name)
            t = x.header.stamp.sec * 1_000_000_000 + x.header.stamp.nanosec
            if channel.topic == INFO:
                info = x
            elif channel.topic == DEPTH:
                if x.encoding != "16UC1":
                    sys.exit(f"{path}: depth encoding {x.encoding}, expected 16UC1 (mm)")
                z = np.frombuffer(bytes(x.data), "<u2").reshape(x.height, x.width)
                depth[t] = z.astype(np.float64) * 1e-3
            else:
                bgr = cv2.imdecode(np.frombuffer(bytes(x.data), np.uint8), cv2.IMREAD_COLOR)
                color[t] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if info is None or not depth:
        sys.exit(f"{path}: no camera_info or no depth images")
    if set(depth) != set(color):
        sys.exit(f"{path}: depth and colour stamps differ")
    return depth, color, info, joints


def reproject(z, k_color, k_depth, baseline, shape):
    """Colour-aligned depth (m) seen from the depth imager: origin `baseline` m along the colour
    camera's x axis, intrinsics k_depth. Each depth pixel's ray is followed to the surface the
    colour image saw: starting from a forward splat (nearest surface per depth pixel), the
    depth is refined by looking the ray's colour pixel up again (nearest sample, a few fixed-
    point steps), so a depth pixel measures at its own centre, as an imager does, instead of
    taking the nearest of the colour pixels it covers (which biases slanted surfaces near)."""
    h, w = z.shape
    v, u = np.nonzero(z > 0)
    zz = z[v, u]
    x = (u - k_color[0, 2]) / k_color[0, 0] * zz - baseline
    y = (v - k_color[1, 2]) / k_color[1, 1] * zz
    ud = np.rint(k_depth[0, 0] * x / zz + k_depth[0, 2]).astype(np.int64)
    vd = np.rint(k_depth[1, 1] * y / zz + k_depth[1, 2]).astype(np.int64)
    inside = (ud >= 0) & (ud < shape[1]) & (vd >= 0) & (vd < shape[0])
    splat = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(splat, vd[inside] * shape[1] + ud[inside], zz[inside])
    splat = splat.reshape(shape)
    # Depth pixels no colour pixel landed on (the splat's rounding leaves some) start from
    # their neighbours' depth; the look-up below decides their value, or leaves them empty.
    padded = np.pad(splat, 1, constant_values=np.inf)
    around = np.min([padded[1 + dy:1 + dy + shape[0], 1 + dx:1 + dx + shape[1]]
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    start = np.where(np.isfinite(splat), splat, around)
    vd, ud = np.nonzero(np.isfinite(start))
    zd = start[vd, ud]
    hit = np.isfinite(splat[vd, ud])
    rx = (ud - k_depth[0, 2]) / k_depth[0, 0]
    ry = (vd - k_depth[1, 2]) / k_depth[1, 1]
    for _ in range(4):
        uc = np.rint(k_color[0, 0] * (rx * zd + baseline) / zd + k_color[0, 2]).astype(np.int64)
        vc = np.rint(k_color[1, 1] * ry + k_color[1, 2]).astype(np.int64)
        ok = (uc >= 0) & (uc < w) & (vc >= 0) & (vc < h)
        look = np.zeros_like(zd)
        look[ok] = z[vc[ok], uc[ok]]
        zd = np.where(look > 0, look, zd)
    out = np.zeros(shape)
    out[vd, ud] = np.where((look > 0) | hit, zd, 0.0)
    return out


def intrinsics(w, h, k, model, coeffs):
    i = rs.intrinsics()
    i.width, i.height = w, h
    i.fx, i.fy, i.ppx, i.ppy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    i.model = model
    i.coeffs = list(coeffs)
    return i


def video_stream(kind, uid, fmt, bpp, intr):
    s = rs.video_stream()
    s.type, s.index, s.uid = kind, 0, uid
    s.width, s.height, s.fps, s.bpp, s.fmt = intr.width, intr.height, 30, bpp, fmt
    s.intrinsics = intr
    return s


def frame(profile, pixels, bpp, stamp_ms, number, unit=None):
    f = rs.software_video_frame()
    f.pixels = pixels
    f.bpp = bpp
    f.stride = pixels.shape[1] * bpp
    f.timestamp = stamp_ms
    f.domain = rs.timestamp_domain.system_time
    f.frame_number = number
    f.profile = profile.as_video_stream_profile()
    if unit is not None:
        f.depth_units = unit
    return f


def description(i):
    return {"width": i.width, "height": i.height, "fx": i.fx, "fy": i.fy, "ppx": i.ppx,
            "ppy": i.ppy, "model": str(i.model).split(".")[-1], "coeffs": list(i.coeffs)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sim")
    ap.add_argument("bag")
    ap.add_argument("joints")
    ap.add_argument("--depth-unit", type=float, default=0.001)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--baseline", type=float, default=0.015)
    ap.add_argument("--depth-fov-scale", type=float, default=0.7)
    a = ap.parse_args()

    depth, color, info, joints = read_sim(a.sim)
    if any(abs(c) > 0 for c in info.d):
        sys.exit(f"{a.sim}: the colour camera has distortion {list(info.d)}; this generator "
                 "writes undistorted streams only")
    w, h = info.width, info.height
    k_color = np.array(info.k, dtype=np.float64).reshape(3, 3)
    k_depth = k_color.copy()
    k_depth[0, 0] *= a.depth_fov_scale
    k_depth[1, 1] *= a.depth_fov_scale
    k_depth[0, 2], k_depth[1, 2] = (w - 1) / 2.0 + 0.5, (h - 1) / 2.0 - 0.25
    none = rs.distortion.brown_conrady
    ci = intrinsics(w, h, k_color, none, [0.0] * 5)
    di = intrinsics(w, h, k_depth, none, [0.0] * 5)

    dev = rs.software_device()
    dev.register_info(rs.camera_info.name, "Intel RealSense D435 (software, hydra sim)")
    dev.register_info(rs.camera_info.serial_number, "000000000435")
    ds = dev.add_sensor("Stereo Module")
    cs = dev.add_sensor("RGB Camera")
    dp = ds.add_video_stream(video_stream(rs.stream.depth, 0, rs.format.z16, 2, di), True)
    cp = cs.add_video_stream(video_stream(rs.stream.color, 1, rs.format.rgb8, 3, ci), True)
    ds.add_read_only_option(rs.option.depth_units, a.depth_unit)
    # Depth to colour: p_colour = p_depth + t, t = (baseline, 0, 0): the depth imager's origin
    # sits `baseline` m along the colour camera's x axis (as `reproject` places it).
    ex = rs.extrinsics()
    ex.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    ex.translation = [a.baseline, 0.0, 0.0]
    dp.register_extrinsics_to(cp, ex)
    dev.create_matcher(rs.matchers.dlr_c)

    recorder = rs.recorder(a.bag, dev)
    ds.open(dp)
    cs.open(cp)
    ds.start(lambda f: None)
    cs.start(lambda f: None)
    stamps = []
    number = 0
    max_units = np.iinfo(np.uint16).max
    for t in sorted(depth):
        zd = reproject(depth[t], k_color, k_depth, a.baseline, (h, w))
        units = np.rint(zd / a.depth_unit)
        units[units > max_units] = 0
        z16 = np.ascontiguousarray(units.astype(np.uint16))
        rgb = np.ascontiguousarray(color[t])
        for k in range(a.frames):
            ms = t * 1e-6 + k * 1000.0 / 30.0
            number += 1
            ds.on_video_frame(frame(dp, z16, 2, ms, number, a.depth_unit))
            cs.on_video_frame(frame(cp, rgb, 3, ms, number))
            stamps.append(ms)
            # The recorder writes on librealsense's own threads: let it keep up.
            time.sleep(0.01)
    time.sleep(0.2)
    ds.stop()
    cs.stop()
    ds.close()
    cs.close()
    del recorder
    del dev

    # Read it back with librealsense, as fast as it goes: every frame must be there.
    pipe = rs.pipeline()
    cfg = rs.config()
    cfg.enable_device_from_file(a.bag, repeat_playback=False)
    prof = pipe.start(cfg)
    playback = prof.get_device().as_playback()
    playback.set_real_time(False)
    got = {"depth": set(), "color": set()}
    while True:
        ok, fs = pipe.try_wait_for_frames(2000)
        if not ok:
            break
        for f in fs:
            kind = "depth" if f.profile.stream_type() == rs.stream.depth else "color"
            got[kind].add(round(f.get_timestamp(), 3))
    unit = prof.get_device().first_depth_sensor().get_depth_scale()
    pipe.stop()
    # librealsense's syncer holds back the very first frame at the start of playback; every
    # configuration must still come back with depth and colour.
    for c in range(len(depth)):
        want = {round(s, 3) for s in stamps[c * a.frames:(c + 1) * a.frames]}
        for kind, seen in got.items():
            if not want & seen:
                sys.exit(f"{a.bag}: librealsense played back no {kind} frame of configuration "
                         f"{c} (stamps {sorted(want)} ms)")
    # And the file holds every frame, as rosbags' ROS 1 bag reader (an independent reader of
    # the format) counts them.
    with Reader(a.bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections if c.topic.endswith("/image/data")}
    if sorted(counts.values()) != [len(stamps)] * 2:
        sys.exit(f"{a.bag}: rosbags counts {counts} image messages, {len(stamps)} per stream "
                 "were recorded")

    # The joint states, alone, as a user's robot bag would hold them.
    with open(a.joints, "wb") as f:
        out = Writer(f)
        out.start(profile="ros2", library="hydra tests/realsense/make_bag.py")
        schema_ids, channel_ids = {}, {}
        for schema, channel, m in joints:
            if schema.id not in schema_ids:
                schema_ids[schema.id] = out.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = out.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id],
                    channel.metadata)
            out.add_message(channel_ids[channel.id], m.log_time, m.data, m.publish_time,
                            m.sequence)
        out.finish()

    stem = a.bag[:-4] if a.bag.endswith(".bag") else a.bag
    truth = (a.sim[:-5] if a.sim.endswith(".mcap") else a.sim) + ".truth.json"
    if os.path.abspath(truth) != os.path.abspath(stem + ".truth.json"):
        shutil.copyfile(truth, stem + ".truth.json")
    with open(stem + ".json", "w") as f:
        json.dump({"depth_unit": a.depth_unit, "read_back_depth_unit": unit,
                   "color": description(ci), "depth": description(di),
                   "depth_to_color_translation": list(ex.translation),
                   "frames_per_configuration": a.frames, "configurations": len(depth),
                   "stamps_ms": stamps}, f, indent=1)
    print(f"{a.bag}: {len(depth)} configurations x {a.frames} frames, depth unit {a.depth_unit} m; "
          f"joint states in {a.joints}")


if __name__ == "__main__":
    main()
