"""Reads a ROS 2 MCAP bag Hydra wrote with two readers Hydra did not write, as `ros2 bag info`
and `ros2 bag play` (MCAP storage plugin) would need it:

- Foxglove's `mcap` reader with its ROS 2 decoder (`mcap-ros2-support`): the summary, every
  message decoded from the ros2msg schema in the file, each channel's `offered_qos_profiles`
  (YAML, rosbag2's integer form, which every rosbag2 from Humble on parses) and
  `topic_type_hash`; the `rosbag2` metadata record's `serialized_metadata` (rosbag2's bag
  metadata, version 9) parsed as YAML with the fields rosbag2_storage's decoder requires, and
  agreeing with the file (topics, types, hashes, counts, times).
- rosbags: its rosbag2 reader on a bag directory holding the file (rosbags needs a
  metadata.yaml: written here from the record's `serialized_metadata`, as rosbag2 would) and
  its CDR deserializer (ROS 2 Jazzy typestore) on every message; each channel's type hash
  against rosbags' RIHS01 hash of the type.

Usage: bag_reader.py BAG.mcap. Prints a JSON report; exits 1 listing what failed.
"""

import json
import shutil
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

QOS_KEYS = ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
METADATA_KEYS = ["version", "storage_identifier", "duration", "starting_time", "message_count",
                 "topics_with_message_count", "compression_format", "compression_mode",
                 "relative_file_paths", "files", "custom_data", "ros_distro"]


def check_qos(where, profiles, names, failures):
    if not isinstance(profiles, list) or not profiles:
        failures.append(f"{where}: offered_qos_profiles is not a list of profiles")
        return
    for p in profiles:
        missing = [k for k in QOS_KEYS if k not in p]
        if missing:
            failures.append(f"{where}: QoS lacks {missing}")
            continue
        for k in ("history", "reliability", "durability", "liveliness"):
            if names != isinstance(p[k], str):
                failures.append(f"{where}: QoS {k} = {p[k]!r} ({'names' if names else 'integers'} expected)")
        for k in ("deadline", "lifespan", "liveliness_lease_duration"):
            if set(p[k]) != {"sec", "nsec"}:
                failures.append(f"{where}: QoS {k} = {p[k]!r}")


def main():
    path = Path(sys.argv[1])
    failures = []
    yaml = YAML(typ="safe")
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    report = {"topics": {}}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        if header.profile != "ros2":
            failures.append(f"profile {header.profile!r}")
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, c in channels.items():
            md = c.metadata
            check_qos(topic, yaml.load(md.get("offered_qos_profiles", "")), False, failures)
            schema = summary.schemas[c.schema_id]
            h = md.get("topic_type_hash")
            if not h:
                failures.append(f"{topic}: no topic_type_hash")
            elif schema.name in jazzy.fielddefs and h != jazzy.hash_rihs01(schema.name):
                failures.append(f"{topic}: topic_type_hash {h}, rosbags says {jazzy.hash_rihs01(schema.name)}")
            report["topics"][topic] = {"type": schema.name, "hash": h, "decoded": 0}
        decoded = 0
        for _, channel, _, msg in reader.iter_decoded_messages():
            report["topics"][channel.topic]["decoded"] += 1
            decoded += 1
        report["decoded"] = decoded
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    if len(records) != 1:
        failures.append(f"{len(records)} rosbag2 metadata records")
        meta = None
    else:
        text = records[0].metadata.get("serialized_metadata", "")
        meta = yaml.load(text)
        report["ros_distro"] = records[0].metadata.get("ROS_DISTRO")
    if meta is not None:
        missing = [k for k in METADATA_KEYS if k not in meta]
        if missing:
            failures.append(f"serialized_metadata lacks {missing}")
        if meta.get("version") != 9 or meta.get("storage_identifier") != "mcap":
            failures.append(f"serialized_metadata version {meta.get('version')} storage {meta.get('storage_identifier')}")
        if meta.get("message_count") != decoded:
            failures.append(f"serialized_metadata counts {meta.get('message_count')} messages, the file has {decoded}")
        if meta.get("relative_file_paths") != [path.name]:
            failures.append(f"relative_file_paths {meta.get('relative_file_paths')}")
        if not isinstance(meta.get("custom_data"), dict):
            failures.append("custom_data is not a map (rosbag2 decodes it as one)")
        for t in meta.get("topics_with_message_count", []):
            tm = t["topic_metadata"]
            have = report["topics"].get(tm["name"])
            if have is None:
                failures.append(f"serialized_metadata names {tm['name']}, which the file lacks")
                continue
            if (tm["type"], tm["type_description_hash"], t["message_count"]) != (have["type"], have["hash"], have["decoded"]):
                failures.append(f"{tm['name']}: serialized_metadata says {tm['type']} {tm['type_description_hash']} x{t['message_count']}")
            if tm.get("serialization_format") != "cdr":
                failures.append(f"{tm['name']}: serialization_format {tm.get('serialization_format')}")
            check_qos(f"serialized_metadata {tm['name']}", tm["offered_qos_profiles"], True, failures)
        # rosbags reads the bag as rosbag2 would: a directory with metadata.yaml beside the file.
        with tempfile.TemporaryDirectory() as d:
            bag = Path(d) / "bag"
            bag.mkdir()
            shutil.copy(path, bag / path.name)
            with open(bag / "metadata.yaml", "w") as f:
                YAML().dump({"rosbag2_bagfile_information": meta}, f)
            try:
                with Reader(bag) as r:
                    n = 0
                    for conn, _, raw in r.messages():
                        jazzy.deserialize_cdr(raw, conn.msgtype)
                        n += 1
                    report["rosbags_deserialized"] = n
                    if n != decoded:
                        failures.append(f"rosbags read {n} messages, mcap {decoded}")
            except Exception as e:  # noqa: BLE001 - any failure of the peer is a finding
                failures.append(f"rosbags: {type(e).__name__}: {e}")
    report["failures"] = failures
    print(json.dumps(report))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
