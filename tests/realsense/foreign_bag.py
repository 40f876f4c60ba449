"""Writes a ROS 1 bag that is not a RealSense recording (three std_msgs/String on /chatter),
with rosbags' ROS 1 bag writer: `foreign_bag.py OUT.bag`."""

import sys

from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

store = get_typestore(Stores.ROS1_NOETIC)
String = store.types["std_msgs/msg/String"]
with Writer(sys.argv[1]) as w:
    c = w.add_connection("/chatter", String.__msgtype__, typestore=store)
    for i in range(3):
        w.write(c, (i + 1) * 1_000_000, store.serialize_ros1(String(data=f"hello {i}"), String.__msgtype__))
