"""A ROS 2 monitoring tool's view of the daemon's /diagnostics, written with the official zenoh
Python binding and rosbags' CDR (neither written by Hydra): every sample on the topic's key
decoded as diagnostic_msgs/msg/DiagnosticArray (ROS 2 Jazzy's definition), and what a
diagnostic aggregator or rqt_robot_monitor relies on checked:

- the header's stamp is a time of this run (not 0, not in the future);
- every status has a level of the message's constants (OK 0, WARN 1, ERROR 2, STALE 3), a
  name, and unique keys;
- numbers are numbers: `translation_m` three of them, `quaternion_xyzw` four of unit norm,
  `stddev_mm` and `stddev_deg` three non-negative ones each (along and about x, y, z),
  `drift_mm` and `background_drift_mm` (and their noise floors `drift_noise_mm`,
  `background_noise_mm`) a non-negative number or `inconclusive`,
  `drift_matched` and `background_matched` "<matched> of <in view>" with matched <= in view,
  `pair_mm` and `pair_overlap` non-negative numbers (the overlap at most 1), and the
  counters non-negative integers. A further camera's values are the same keys under its
  name (`<name>.translation_m`, ...), checked the same way.

Usage: diagnostics_peer.py PORT KEY
Listens until its standard input is closed, then prints a JSON report on stdout (the statuses
it saw, in order, without repeats) and exits 1 listing what failed.
"""

import math
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from common import finish, open_session, typestore  # noqa: E402

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
MATCHED = re.compile(r"^(\d+) of (\d+)$")


def numbers(text, n, what, failures):
    """The `n` numbers of a value written as "a b ..." (as the daemon writes them), or None."""
    try:
        v = [float(x) for x in text.split()]
    except ValueError:
        failures.append(f"{what}: `{text}` is not a list of numbers")
        return None
    if len(v) != n or not all(math.isfinite(x) for x in v):
        failures.append(f"{what}: `{text}` is not {n} finite numbers")
        return None
    return v


def check_values(values, failures):
    """The checks above on one status's key-value pairs (a dict)."""
    for key, text in values.items():
        # `<camera>.<what>` for a further camera: the same checks on `<what>`.
        what = key.rsplit(".", 1)[-1]
        if what == "translation_m":
            numbers(text, 3, key, failures)
        if what == "quaternion_xyzw":
            v = numbers(text, 4, key, failures)
            if v is not None and abs(math.sqrt(sum(x * x for x in v)) - 1.0) > 1e-3:
                failures.append(f"{key} `{text}` is not a unit quaternion")
        if what in ("stddev_mm", "stddev_deg"):
            v = numbers(text, 3, key, failures)
            if v is not None and min(v) < 0:
                failures.append(f"{key} `{text}` has a negative entry")
        if what in ("pair_mm", "pair_overlap"):
            v = numbers(text, 1, key, failures)
            if v is not None and not (v[0] >= 0 and (what == "pair_mm" or v[0] <= 1)):
                failures.append(f"{key} `{text}` is out of range")
        if what in ("drift_mm", "background_drift_mm", "drift_noise_mm", "background_noise_mm"):
            if text != "inconclusive":
                try:
                    if not float(text) >= 0:
                        failures.append(f"{key}: `{text}` is negative or not a number")
                except ValueError:
                    failures.append(f"{key}: `{text}` is neither a number nor `inconclusive`")
        if what in ("drift_matched", "background_matched"):
            m = MATCHED.match(text)
            if m is None:
                failures.append(f"{key}: `{text}` is not `<matched> of <in view>`")
            elif int(m.group(1)) > int(m.group(2)):
                failures.append(f"{key}: `{text}` matches more than it sees")
        if key in ("detections", "requests", "recalibrations", "rest_poses") and not text.isdigit():
            failures.append(f"{key}: `{text}` is not a count")


def main():
    port, key = sys.argv[1:3]
    store = typestore()
    session = open_session(port, mode="client")
    failures = []
    seen = []
    report = {"samples": 0, "decoded": 0, "keys": []}
    keys = set()
    started = time.time()

    def on_sample(sample):
        report["samples"] += 1
        try:
            msg = store.deserialize_cdr(sample.payload.to_bytes(), "diagnostic_msgs/msg/DiagnosticArray")
        except Exception as e:  # noqa: BLE001 - any failure of the peer is a finding
            failures.append(f"rosbags cannot decode a sample: {type(e).__name__}: {e}")
            return
        report["decoded"] += 1
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if not (started - 60.0 < stamp < time.time() + 5.0):
            failures.append(f"header stamp {stamp} is not a time of this run")
        for st in msg.status:
            level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
            if level not in LEVELS:
                failures.append(f"level {level} is none of diagnostic_msgs' constants")
            if not st.name:
                failures.append("a status without a name")
            names = [kv.key for kv in st.values]
            if len(names) != len(set(names)):
                failures.append(f"repeated keys in {names}")
            values = {kv.key: kv.value for kv in st.values}
            keys.update(values)
            check_values(values, failures)
            entry = {
                "level": LEVELS.get(level, str(level)),
                "name": st.name,
                "message": st.message,
                "hardware_id": st.hardware_id,
                "values": values,
            }
            # The statuses in order, a repeat of the one before left out (the daemon
            # publishes its state again and again).
            if not seen or {k: v for k, v in seen[-1].items() if k != "values"} != {
                k: v for k, v in entry.items() if k != "values"
            }:
                seen.append(entry)
            else:
                seen[-1] = entry

    sub = session.declare_subscriber(key, on_sample)
    sys.stdin.read()
    sub.undeclare()
    session.close()
    report["statuses"] = seen
    report["keys"] = sorted(keys)
    if report["samples"] == 0:
        failures.append(f"nothing arrived on `{key}`")
    finish(report, failures)


if __name__ == "__main__":
    main()
