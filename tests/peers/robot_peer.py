"""A robot as Humble's rmw_zenoh shows it on the network (LAYOUT `rmw`), or as
zenoh-bridge-ros2dds shows a DDS robot (LAYOUT `bridge`: plain keys, no tokens, no
attachments), written with the official zenoh Python binding and rosbags' CDR (neither is
Hydra's code), for `hydra calibrate` to drive. In the rmw layout:

- node `robot_peer`, its entities announced by liveliness tokens with the type hash
  `TypeHashNotSupported` (Humble's rmw_zenoh has no type hashes) and keys with it;
- `/joint_states` (sensor_msgs/JointState) at 50 Hz with rmw_zenoh's attachment (sequence
  number, timestamp, GID = XXH3-128 of the publisher's token);
- the FollowJointTrajectory action's send_goal, get_result and cancel_goal services
  (complete queryables; replies echo the request's sequence number and client GID; a request
  without the attachment is refused); a goal moves the joints along its points (linear
  between them, in the points' times);
- a transient-local `/tf_static` subscription (an advanced subscriber detecting late
  publishers) that records every transform it gets, to see Hydra's result arrive on the key a
  Humble subscriber listens on.

Usage: robot_peer.py PORT LAYOUT DOMAIN ACTION JOINTS_CSV START_CSV
Runs until stdin closes, then prints a JSON report; exits 1 listing what failed.
"""

import os
import struct
import sys
import threading
import time

import numpy as np
import xxhash
import zenoh.ext

sys.path.insert(0, os.path.dirname(__file__))
from common import finish, open_session, typestore  # noqa: E402

HASH = "TypeHashNotSupported"
QOS = "::,10:,:,:,,"  # rmw_zenoh's defaults, depth 10
STATIC_QOS = ":1:,1:,:,:,,"  # transient local, depth 1
FJT = "control_msgs/action/FollowJointTrajectory"


def dds(ros):
    pkg, kind, name = ros.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def main():
    port, layout, domain, action, joints, start = sys.argv[1:7]
    rmw = layout == "rmw"
    joints = joints.split(",")
    q = np.array([float(x) for x in start.split(",")])
    store = typestore()
    T = store.types
    session = open_session(port, "client")
    zid = str(session.info.zid())
    failures, report = [], {"goals": 0, "cancels": 0, "tf_static": []}
    lock = threading.Lock()
    ids = iter(range(1, 1000))
    keep = []

    def token(kind, name, ros, qos):
        if not rmw:
            return bytes(16)
        key = (f"@ros2_lv/{domain}/{zid}/0/{next(ids)}/{kind}/%/%/robot_peer/"
               f"{name.replace('/', '%')}/{dds(ros)}/{HASH}/{qos}")
        keep.append(session.liveliness().declare_token(key))
        return xxhash.xxh3_128_intdigest(key.encode()).to_bytes(16, "little")

    if rmw:
        keep.append(session.liveliness().declare_token(f"@ros2_lv/{domain}/{zid}/0/0/NN/%/%/robot_peer"))
    name = action.strip("/")

    def data_key(topic, ros):
        return f"{domain}/{topic}/{dds(ros)}/{HASH}" if rmw else topic

    # /joint_states at 50 Hz.
    js_gid = token("MP", "/joint_states", "sensor_msgs/msg/JointState", QOS)
    js_pub = session.declare_publisher(data_key("joint_states", "sensor_msgs/msg/JointState"))
    motion = {"plan": None, "done": threading.Event(), "goal": None, "status": 4}
    stop = threading.Event()

    def publish_joints():
        seq = 0
        Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
        while not stop.is_set():
            now = time.time()
            with lock:
                plan = motion["plan"]
                if plan is not None:
                    t0, times, points, q0 = plan
                    t = now - t0
                    prev_t, prev_q = 0.0, q0
                    target = points[-1]
                    for ti, qi in zip(times, points):
                        if t < ti:
                            a = (t - prev_t) / max(ti - prev_t, 1e-9)
                            target = prev_q + a * (qi - prev_q)
                            break
                        prev_t, prev_q = ti, qi
                    q[:] = target
                    if t >= times[-1]:
                        motion["plan"] = None
                        motion["done"].set()
                moving = plan is not None
            seq += 1
            ns = time.time_ns()
            m = T["sensor_msgs/msg/JointState"](
                header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                name=joints, position=q.copy(), velocity=np.full(len(joints), 0.1 if moving else 0.0),
                effort=np.array([], dtype=np.float64))
            att = struct.pack("<qq", seq, ns) + bytes([16]) + js_gid if rmw else None
            js_pub.put(bytes(store.serialize_cdr(m, "sensor_msgs/msg/JointState")), attachment=att)
            time.sleep(0.02)

    def served(service, srv, handler, threaded=False):
        token("SS", f"/{name}/_action/{service}", srv, QOS)
        key = data_key(f"{name}/_action/{service}", srv)

        def answer(query):
            a = query.attachment
            b = a.to_bytes() if a is not None else b""
            if not rmw and b:
                failures.append(f"{service}: an attachment in the bridge layout")
            if rmw and (len(b) != 33 or b[16] != 16):
                query.reply_err("request without the rmw attachment")
                failures.append(f"{service}: a request without a valid attachment")
                return
            try:
                resp, ros = handler(query.payload.to_bytes())
            except Exception as e:  # noqa: BLE001 - a finding, said to the client
                failures.append(f"{service}: {type(e).__name__}: {e}")
                query.reply_err(str(e))
                return
            echo = b[:8] + struct.pack("<q", time.time_ns()) + b[16:] if rmw else None
            query.reply(key, bytes(store.serialize_cdr(resp, ros)), attachment=echo)

        def on_query(query):
            # A get_result waits for the move: not on zenoh's own thread.
            if threaded:
                threading.Thread(target=answer, args=(query,), daemon=True).start()
            else:
                answer(query)

        keep.append(session.declare_queryable(key, on_query, complete=True))

    def send_goal(payload):
        req = store.deserialize_cdr(payload, f"{FJT}_SendGoal_Request")
        tr = req.goal.trajectory
        ok = list(tr.joint_names) == joints and len(tr.points) > 0
        ns = time.time_ns()
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if ok:
            times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in tr.points]
            points = [np.array(p.positions, dtype=np.float64) for p in tr.points]
            with lock:
                motion["done"] = threading.Event()
                motion["plan"] = (time.time(), times, points, q.copy())
                motion["goal"] = bytes(req.goal_id.uuid)
                motion["status"] = 4
            report["goals"] += 1
        return T[f"{FJT}_SendGoal_Response"](accepted=ok, stamp=stamp), f"{FJT}_SendGoal_Response"

    def get_result(payload):
        req = store.deserialize_cdr(payload, f"{FJT}_GetResult_Request")
        with lock:
            done, goal = motion["done"], motion["goal"]
        known = goal == bytes(req.goal_id.uuid)
        if known:
            done.wait(60)
        result = T[f"{FJT}_Result"](error_code=0, error_string="")
        status = motion["status"] if known else 0
        return T[f"{FJT}_GetResult_Response"](status=status, result=result), f"{FJT}_GetResult_Response"

    def cancel_goal(payload):
        store.deserialize_cdr(payload, "action_msgs/srv/CancelGoal_Request")
        with lock:
            moving = motion["plan"] is not None
            goal = motion.get("goal")
            motion["plan"] = None
            motion["status"] = 5
            motion["done"].set()
        report["cancels"] += 1
        # As rclcpp's action server answers: the goals it is cancelling, or "unknown goal".
        canceling = []
        if moving and goal is not None:
            ns = time.time_ns()
            canceling = [T["action_msgs/msg/GoalInfo"](
                goal_id=T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(goal, dtype=np.uint8)),
                stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9))]
        return (T["action_msgs/srv/CancelGoal_Response"](return_code=0 if moving else 2, goals_canceling=canceling),
                "action_msgs/srv/CancelGoal_Response")

    served("send_goal", f"{FJT}_SendGoal", send_goal)
    served("get_result", f"{FJT}_GetResult", get_result, threaded=True)
    served("cancel_goal", "action_msgs/srv/CancelGoal", cancel_goal)

    # A Humble tf2 listener's /tf_static subscription.
    token("MS", "/tf_static", "tf2_msgs/msg/TFMessage", STATIC_QOS)

    def on_tf(sample):
        a = sample.attachment
        if rmw and (a is None or len(a.to_bytes()) != 33):
            failures.append("a /tf_static sample without the rmw attachment")
        m = store.deserialize_cdr(sample.payload.to_bytes(), "tf2_msgs/msg/TFMessage")
        for t in m.transforms:
            tr, ro = t.transform.translation, t.transform.rotation
            report["tf_static"].append({"parent": t.header.frame_id, "child": t.child_frame_id,
                                        "xyz": [tr.x, tr.y, tr.z], "xyzw": [ro.x, ro.y, ro.z, ro.w]})

    keep.append(zenoh.ext.declare_advanced_subscriber(
        session, data_key("tf_static", "tf2_msgs/msg/TFMessage"), on_tf,
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True)))

    # The graph as this robot sees it: every entity token that comes and goes.
    seen = set()

    def on_token(sample):
        p = str(sample.key_expr).split("/")
        if len(p) == 13:
            seen.add(f"{p[8]} {p[5]} {p[9].replace('%', '/')} {p[11]}")

    if rmw:
        keep.append(session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", on_token, history=True))

    publisher = threading.Thread(target=publish_joints, daemon=True)
    publisher.start()
    print("ready", flush=True)
    sys.stdin.read()
    stop.set()
    publisher.join()
    with lock:
        motion["done"].set()
    report["seen"] = sorted(seen)
    session.close()
    finish(report, failures)


if __name__ == "__main__":
    main()
