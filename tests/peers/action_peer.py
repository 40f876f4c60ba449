"""The robot's client side as a ROS 2 node would be, written with the official zenoh Python
binding and rosbags' CDR serializer (neither is Hydra's code): it calls the
FollowJointTrajectory action that `hydra sim-node` serves, in either key layout.

- rmw layout (rmw_zenoh's docs/design.md, "Service Clients"): the send_goal and get_result
  services are found by their servers' liveliness tokens (type and hash as a client would use
  them), called with target ALL_COMPLETE and the client's attachment; joint states decoded from
  `<domain>/joint_states/...`.
- bridge layout (zenoh-bridge-ros2dds): `<action>/_action/send_goal` etc., plain CDR.

The goal (one point at GOAL over 2 s) is serialized by rosbags from control_msgs' Jazzy
definitions written below; the responses and joint states are deserialized by rosbags, and so
is every sample of TOPICS_JSON ({"/topic": "pkg/msg/Type"}: what `ros2 topic list -t` shows)
while the action runs (the action's feedback and status included).

Usage: action_peer.py PORT LAYOUT DOMAIN ACTION JOINTS_CSV GOAL_CSV TOPICS_JSON
Prints a JSON report; exits 1 listing what failed.
"""

import json
import os
import struct
import sys
import time

import numpy as np
import zenoh

sys.path.insert(0, os.path.dirname(__file__))
from common import finish, open_session, typestore  # noqa: E402

SUCCEEDED = 4


def main():
    port, layout, domain, action, joints, goal, topic_types = sys.argv[1:8]
    topic_types = json.loads(topic_types)
    joints = joints.split(",")
    goal = [float(x) for x in goal.split(",")]
    store = typestore()
    T = store.types
    session = open_session(port)
    failures, report = [], {"layout": layout}
    rmw = layout == "rmw"
    name = action.strip("/")

    latest = {}

    def on_joints(sample):
        m = store.deserialize_cdr(sample.payload.to_bytes(), "sensor_msgs/msg/JointState")
        latest["q"] = dict(zip(m.name, m.position))

    js_key = f"{domain}/joint_states/sensor_msgs::msg::dds_::JointState_/*" if rmw else "joint_states"
    sub = session.declare_subscriber(js_key, on_joints)

    decoded = {t: 0 for t in topic_types}

    def decoder(topic, ros):
        def on(sample):
            try:
                store.deserialize_cdr(sample.payload.to_bytes(), ros)
                decoded[topic] += 1
            except Exception as e:  # noqa: BLE001 - any failure of the peer is a finding
                failures.append(f"{topic} ({ros}): rosbags cannot decode a sample: {type(e).__name__}: {e}")
        return on

    subs = []
    for topic, ros in topic_types.items():
        pkg, kind, n = ros.split("/")
        key = (f"{domain}/{topic.strip('/')}/{pkg}::{kind}::dds_::{n}_/*" if rmw else topic.strip("/"))
        subs.append(session.declare_subscriber(key, decoder(topic, ros)))
    end = time.time() + 10
    while "q" not in latest and time.time() < end:
        time.sleep(0.05)
    if "q" not in latest:
        failures.append(f"no joint state on {js_key}")

    def service_key(service, dds):
        if not rmw:
            return f"{name}/_action/{service}"
        # As an rmw_zenoh client: the server's type and hash from its liveliness token.
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=3.0)
                  if r.ok is not None]
        topic = "%" + f"{name}/_action/{service}".replace("/", "%")
        for t in tokens:
            p = t.split("/")
            if len(p) == 13 and p[5] == "SS" and p[9] == topic and p[10] == dds:
                return f"{domain}/{name}/_action/{service}/{p[10]}/{p[11]}"
        failures.append(f"no service server token for {topic} {dds}")
        return f"{domain}/{name}/_action/{service}/{dds}/*"

    gid = os.urandom(16)
    seq = [0]

    def call(key, payload, resp_type, timeout):
        seq[0] += 1
        kwargs = {"payload": payload, "timeout": timeout}
        if rmw:
            kwargs["attachment"] = struct.pack("<qq", seq[0], time.time_ns()) + bytes([16]) + gid
            kwargs["target"] = zenoh.QueryTarget.ALL_COMPLETE
        replies = list(session.get(key, **kwargs))
        oks = [r.ok for r in replies if r.ok is not None]
        if len(oks) != 1:
            errs = [r.err.payload.to_bytes() for r in replies if r.ok is None]
            failures.append(f"{key}: {len(oks)} replies ({errs})")
            return None
        if rmw:
            a = oks[0].attachment
            b = a.to_bytes() if a is not None else b""
            if len(b) != 33 or struct.unpack_from("<q", b)[0] != seq[0] or b[17:] != gid:
                failures.append(f"{key}: the reply does not echo the request's sequence and GID")
        return store.deserialize_cdr(oks[0].payload.to_bytes(), resp_type)

    uuid = T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(os.urandom(16), dtype="uint8"))
    Time, Dur = T["builtin_interfaces/msg/Time"], T["builtin_interfaces/msg/Duration"]
    Header = T["std_msgs/msg/Header"]
    point = T["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=np.array(goal, dtype=np.float64), velocities=np.array([], dtype=np.float64),
        accelerations=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64),
        time_from_start=Dur(sec=2, nanosec=0))
    trajectory = T["trajectory_msgs/msg/JointTrajectory"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""), joint_names=joints, points=[point])
    multi = T["trajectory_msgs/msg/MultiDOFJointTrajectory"](
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""), joint_names=[], points=[])
    g = T["control_msgs/action/FollowJointTrajectory_Goal"](
        trajectory=trajectory, multi_dof_trajectory=multi, path_tolerance=[], component_path_tolerance=[],
        goal_tolerance=[], component_goal_tolerance=[], goal_time_tolerance=Dur(sec=0, nanosec=0))
    req = T["control_msgs/action/FollowJointTrajectory_SendGoal_Request"](goal_id=uuid, goal=g)
    payload = store.serialize_cdr(req, "control_msgs/action/FollowJointTrajectory_SendGoal_Request")
    sent = call(service_key("send_goal", "control_msgs::action::dds_::FollowJointTrajectory_SendGoal_"),
                bytes(payload), "control_msgs/action/FollowJointTrajectory_SendGoal_Response", 5.0)
    report["accepted"] = bool(sent.accepted) if sent is not None else None
    if sent is not None and not sent.accepted:
        failures.append("the goal was not accepted")
    if sent is not None and sent.accepted:
        rreq = T["control_msgs/action/FollowJointTrajectory_GetResult_Request"](goal_id=uuid)
        res = call(service_key("get_result", "control_msgs::action::dds_::FollowJointTrajectory_GetResult_"),
                   bytes(store.serialize_cdr(rreq, "control_msgs/action/FollowJointTrajectory_GetResult_Request")),
                   "control_msgs/action/FollowJointTrajectory_GetResult_Response", 20.0)
        if res is not None:
            report["status"] = int(res.status)
            report["error_code"] = int(res.result.error_code)
            if res.status != SUCCEEDED or res.result.error_code != 0:
                failures.append(f"result status {res.status}, error {res.result.error_code} {res.result.error_string!r}")
        time.sleep(0.5)
        q = latest.get("q", {})
        off = max(abs(q.get(j, float("inf")) - v) for j, v in zip(joints, goal))
        report["final_offset_rad"] = off
        if not off < 0.01:
            failures.append(f"the arm ended {off} rad from the goal")
    sub.undeclare()
    for s in subs:
        s.undeclare()
    report["decoded"] = decoded
    for topic, n in decoded.items():
        if n == 0:
            failures.append(f"{topic}: no sample decoded")
    session.close()
    finish(report, failures)


if __name__ == "__main__":
    main()
