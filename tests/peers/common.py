"""What the test peers share: a zenoh session to Hydra's loopback router, rosbags' ROS 2 Jazzy
typestore with control_msgs' FollowJointTrajectory (Jazzy, 5.x) as ROS 2 defines it, and the
end of a peer (its JSON report and exit status)."""

import json
import os
import sys

import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

# control_msgs (Jazzy, 5.x) and the action wrappers, as ROS 2 defines them.
CONTROL_MSGS = {
    "control_msgs/msg/JointTolerance": "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration",
    "control_msgs/msg/JointComponentTolerance":
        "uint16 X_AXIS=1\nuint16 Y_AXIS=2\nuint16 Z_AXIS=3\nuint16 TRANSLATION=4\nuint16 ROTATION=5\n"
        "string joint_name\nuint16 component\nfloat64 position\nfloat64 velocity\nfloat64 acceleration",
    "control_msgs/action/FollowJointTrajectory_Goal":
        "trajectory_msgs/JointTrajectory trajectory\n"
        "trajectory_msgs/MultiDOFJointTrajectory multi_dof_trajectory\n"
        "control_msgs/JointTolerance[] path_tolerance\n"
        "control_msgs/JointComponentTolerance[] component_path_tolerance\n"
        "control_msgs/JointTolerance[] goal_tolerance\n"
        "control_msgs/JointComponentTolerance[] component_goal_tolerance\n"
        "builtin_interfaces/Duration goal_time_tolerance",
    "control_msgs/action/FollowJointTrajectory_Result": "int32 error_code\nstring error_string",
    "control_msgs/action/FollowJointTrajectory_Feedback":
        "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint desired\n"
        "trajectory_msgs/JointTrajectoryPoint actual\ntrajectory_msgs/JointTrajectoryPoint error\n"
        "string[] multi_dof_joint_names\ntrajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_desired\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_actual\n"
        "trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error",
    "control_msgs/action/FollowJointTrajectory_FeedbackMessage":
        "unique_identifier_msgs/UUID goal_id\ncontrol_msgs/action/FollowJointTrajectory_Feedback feedback",
    "control_msgs/action/FollowJointTrajectory_SendGoal_Request":
        "unique_identifier_msgs/UUID goal_id\ncontrol_msgs/action/FollowJointTrajectory_Goal goal",
    "control_msgs/action/FollowJointTrajectory_SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp",
    "control_msgs/action/FollowJointTrajectory_GetResult_Request": "unique_identifier_msgs/UUID goal_id",
    "control_msgs/action/FollowJointTrajectory_GetResult_Response":
        "int8 status\ncontrol_msgs/action/FollowJointTrajectory_Result result",
    "action_msgs/srv/CancelGoal_Request": "action_msgs/GoalInfo goal_info",
    "action_msgs/srv/CancelGoal_Response": "int8 return_code\naction_msgs/GoalInfo[] goals_canceling",
}


def typestore():
    """rosbags' Jazzy typestore with CONTROL_MSGS registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in CONTROL_MSGS.items():
        # Under the name given: rosbags files a name without `/msg/` (a service's request)
        # under `<pkg>/srv/msg/...`, where a lookup of the ROS name would not find it.
        (definition,) = get_types_from_msg(text, name).values()
        store.register({name: definition})
    return store


def open_session(port, mode="peer"):
    """A session to the router on 127.0.0.1:PORT, listening nowhere, scouting nothing."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    if mode == "peer":
        conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def finish(report, failures):
    """Prints the report (with the failures) as JSON and exits 1 when something failed.

    Ends the process at once (after the session was closed): the interpreter's finalisation
    would tear down threads still inside the zenoh binding (a reply thread, a callback), which
    aborts with "FATAL: exception not rethrown" and a failed status for a run that passed."""
    report["failures"] = failures
    print(json.dumps(report))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(1 if failures else 0)
