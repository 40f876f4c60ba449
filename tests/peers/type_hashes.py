"""Checks Hydra's RIHS01 type hashes (REP-2011) against rosbags' (an implementation Hydra did
not write). Reads a JSON list of {"type", "hash", "schema"} on stdin (every message type Hydra
has a definition of, with its ros2msg schema as Hydra writes it in bags). For a type rosbags'
ROS 2 Jazzy typestore holds, the hash must be the store's (definitions and algorithm both
independent); for one it does not hold (control_msgs' FollowJointTrajectory parts), rosbags
parses Hydra's schema text and hashes it (the algorithm independent). Also checks that rosbags
parses every schema to the same fields as its store.

One known divergence is reported, not failed: rosbags hashes a `.msg` `char` as FieldType CHAR
(13), while rosidl_adapter maps `char` to uint8 (3) before the type description is made; ROS 2
Jazzy's published hash of action_msgs/srv/CancelGoal (whose event refers to
service_msgs/msg/ServiceEventInfo, the one type with a `char` field) agrees with uint8 (Hydra's
unit tests check it), so for types using `char` Hydra's hash is the one ROS publishes.

Prints a JSON report; exits 1 listing what failed.
"""

import json
import sys

from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def uses_char(store, name, seen=None):
    """Whether `name` or a type it uses has a field of base type char."""
    seen = set() if seen is None else seen
    if name in seen or name not in store.fielddefs:
        return False
    seen.add(name)
    for _, (kind, detail) in store.fielddefs[name][1]:
        base = detail[0] if kind.name in ("ARRAY", "SEQUENCE") else (kind, detail)
        bkind, bdetail = base
        if bkind.name == "BASE" and bdetail[0] == "char":
            return True
        if bkind.name == "NAME" and uses_char(store, bdetail, seen):
            return True
    return False


def main():
    items = json.load(sys.stdin)
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    failures, by_store, by_schema, char_divergent = [], [], [], []
    for item in items:
        name, want, schema = item["type"], item["hash"], item["schema"]
        if name in jazzy.fielddefs:
            got = jazzy.hash_rihs01(name)
            by_store.append(name)
            # The schema Hydra writes parses to the store's definition.
            parsed = get_types_from_msg(schema, name)
            if parsed[name] != jazzy.fielddefs[name]:
                failures.append(f"{name}: the schema parses to {parsed[name]}, Jazzy has {jazzy.fielddefs[name]}")
        else:
            store = get_typestore(Stores.EMPTY)
            store.register(get_typestore(Stores.ROS2_JAZZY).fielddefs)
            store.register(get_types_from_msg(schema, name))
            got = store.hash_rihs01(name)
            by_schema.append(name)
        if got != want and uses_char(jazzy, name):
            char_divergent.append(name)
        elif got != want:
            failures.append(f"{name}: Hydra {want}, rosbags {got}")
    print(json.dumps({"by_store": by_store, "by_schema": by_schema, "char_divergent": char_divergent,
                      "failures": failures}))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
