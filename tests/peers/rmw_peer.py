"""An rmw_zenoh-like peer written with the official zenoh Python binding (eclipse-zenoh, the
zenoh crate's version), to check what Hydra's rmw layout puts on the network against an
implementation Hydra did not write. It follows rmw_zenoh's docs/design.md:

- "Publishers": every put carries the attachment (i64 sequence number, i64 source timestamp,
  the 16-byte GID as a byte sequence), one GID and one sequence counter per publisher, so
  consecutive samples of one publisher are numbered n, n+1, ...
- "Service Clients": a request is a get with target ALL_COMPLETE and the client's attachment;
  "Service Servers": the queryable is complete and the reply's attachment echoes the request's
  sequence number and client GID; a request without the attachment gets an error reply.
- "Graph Cache": every entity has a liveliness token
  `@ros2_lv/<domain>/<zid>/<nid>/<id>/<MP|MS|SS|SC>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>`
  below a node token (`NN`); the QoS field has rmw_zenoh's six `:`-separated fields, each
  empty or a number; a publisher's GID is the XXH3-128 of its token (liveliness_utils.cpp),
  computed here with the `xxhash` package (the reference C library); a type hash equals the
  one rosbags computes for its ROS 2 Jazzy typestore, for every type that store holds.
- /tf_static is transient local: a subscription that joins after the result was published
  (zenoh-ext's advanced subscriber detecting late publishers, as rmw_zenoh's transient-local
  subscriptions are) still gets it, with the attachment, decoded by rosbags.

Usage: rmw_peer.py PORT DOMAIN SERVICE_KEY REQUEST_HEX SECONDS
Prints a JSON report on stdout; exits 1 listing what failed.
"""

import json
import struct
import sys
import time

import os

import xxhash
import zenoh
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, os.path.dirname(__file__))
from common import finish, open_session  # noqa: E402


def attachment(raw):
    """(sequence, timestamp_ns, gid) of an rmw_zenoh attachment, or an error string."""
    if raw is None:
        return "no attachment"
    b = raw.to_bytes()
    if len(b) != 33 or b[16] != 16:
        return f"attachment of {len(b)} bytes (GID length byte {b[16] if len(b) > 16 else None})"
    seq, ts = struct.unpack_from("<qq", b, 0)
    return seq, ts, b[17:33].hex()


def qos_problem(qos):
    """Why rmw_zenoh's keyexpr_to_qos would refuse a token's QoS field, or None."""
    parts = qos.split(":")
    if len(parts) != 6:
        return f"{len(parts)} fields"
    shape = [1, 1, 2, 2, 2, 3]
    for part, n in zip(parts, shape):
        values = part.split(",")
        if len(values) != n or any(v and not v.isdigit() for v in values):
            return f"field {part!r}"
    return None


def ros_type(dds):
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


def check_graph(tokens, domain, topics, failures):
    """The tokens against rmw_zenoh's format, the data keys and the GIDs seen."""
    store = get_typestore(Stores.ROS2_JAZZY)
    nodes = set()
    entities = []
    hashes_checked = set()
    for key in tokens:
        p = key.split("/")
        if p[0] != "@ros2_lv" or p[1] != domain or len(p) not in (9, 13) or not all(p):
            failures.append(f"token {key}: not in rmw_zenoh's format")
            continue
        if p[5] == "NN":
            nodes.add((p[2], p[3]))
            continue
        if len(p) != 13 or p[5] not in ("MP", "MS", "SS", "SC"):
            failures.append(f"token {key}: kind {p[5]} with {len(p)} parts")
            continue
        why = qos_problem(p[12])
        if why:
            failures.append(f"token {key}: QoS {why}")
        entities.append(p)
        try:
            t = ros_type(p[10])
        except ValueError:
            failures.append(f"token {key}: type {p[10]}")
            continue
        if t in store.fielddefs:
            want = store.hash_rihs01(t)
            hashes_checked.add(t)
            if p[11] != want:
                failures.append(f"token {key}: hash of {t} is {p[11]}, rosbags says {want}")
    for p in entities:
        if (p[2], p[3]) not in nodes:
            failures.append(f"token {'/'.join(p)}: no node token for zid {p[2]} node {p[3]}")
    # Every topic put on has a publisher token whose key is the data key and whose hash is
    # the GID of its samples.
    publishers = {}
    for p in entities:
        if p[5] == "MP":
            data_key = f"{domain}/{p[9].replace('%', '/').strip('/')}/{p[10]}/{p[11]}"
            gid = xxhash.xxh3_128_intdigest("/".join(p).encode()).to_bytes(16, "little").hex()
            publishers.setdefault(data_key, set()).add(gid)
    for key, t in topics.items():
        if key not in publishers:
            failures.append(f"{key}: samples but no publisher token for it")
            continue
        for g in t["gids"]:
            if g not in publishers[key]:
                failures.append(f"{key}: GID {g} is not the XXH3-128 of a publisher token")
    return {
        "nodes": len(nodes),
        "entities": {k: sum(1 for p in entities if p[5] == k) for k in ("MP", "MS", "SS", "SC")},
        "hashes_checked": sorted(hashes_checked),
    }


def main():
    port, domain, service_key, request_hex, seconds = sys.argv[1:6]
    session = open_session(port)
    failures = []
    topics = {}
    store = get_typestore(Stores.ROS2_JAZZY)

    def on_sample(sample):
        key = str(sample.key_expr)
        a = attachment(sample.attachment)
        t = topics.setdefault(key, {"samples": 0, "gids": set(), "last": None, "gaps": 0, "decoded": 0})
        t["samples"] += 1
        # The payload, decoded by rosbags as the key's type says.
        try:
            ros = ros_type(key.split("/")[-2])
        except ValueError:
            ros = None
        if ros in store.fielddefs:
            try:
                store.deserialize_cdr(sample.payload.to_bytes(), ros)
                t["decoded"] += 1
            except Exception as e:  # noqa: BLE001 - any failure of the peer is a finding
                failures.append(f"{key}: rosbags cannot decode it: {type(e).__name__}: {e}")
        if isinstance(a, str):
            failures.append(f"{key}: {a}")
            return
        seq, _, gid = a
        t["gids"].add(gid)
        if t["last"] is not None and seq != t["last"] + 1:
            t["gaps"] += 1
            failures.append(f"{key}: sequence {t['last']} then {seq}")
        t["last"] = seq

    sub = session.declare_subscriber(f"{domain}/**", on_sample)
    time.sleep(float(seconds))
    sub.undeclare()

    # A late joiner on /tf_static (everything was published before it exists).
    late = []

    def on_late(sample):
        a = attachment(sample.attachment)
        if isinstance(a, str):
            failures.append(f"late /tf_static sample: {a}")
        m = store.deserialize_cdr(sample.payload.to_bytes(), "tf2_msgs/msg/TFMessage")
        late.append([t.child_frame_id for t in m.transforms])

    late_sub = zenoh.ext.declare_advanced_subscriber(
        session, f"{domain}/tf_static/**", on_late,
        history=zenoh.ext.HistoryConfig(detect_late_publishers=True))
    # The history query is answered by the publisher's cache; under load (CI runs the tests
    # side by side on two cores) that can take longer than a fixed pause, so wait for the
    # last result (or 15 s) instead of sleeping a guess.
    start = time.time()
    end = start + 15.0
    while time.time() < end and not any(
            "camera_3" in frames for frames in list(late)):
        time.sleep(0.05)
    late_after = round(time.time() - start, 3)
    late_sub.undeclare()
    if not late:
        # Say whether the publisher's cache answers a plain query, to tell a lost history
        # query from a cache that holds nothing.
        direct = [str(r.ok.key_expr) if r.ok is not None else f"error {r.err.payload.to_string()}"
                  for r in session.get(f"{domain}/tf_static/**/@adv/**", timeout=5.0,
                                      accept_replies=zenoh.ReplyKeyExpr.ANY)]
        failures.append(f"a late /tf_static subscriber got nothing in {late_after} s; "
                        f"a direct query of the caches got {direct}")

    tokens = [str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=3.0)
              if r.ok is not None]
    graph = check_graph(tokens, domain, topics, failures)
    service_token = any(
        t.split("/")[5:6] == ["SS"] and service_key.split("/")[1:-2] == t.split("/")[9].strip("%").split("%")
        for t in tokens if len(t.split("/")) == 13)
    if not service_token:
        failures.append(f"{service_key}: no service server token")

    gids = {}
    for key, t in topics.items():
        if len(t["gids"]) > 1:
            failures.append(f"{key}: {len(t['gids'])} GIDs for one publisher")
        for g in t["gids"]:
            gids.setdefault(g, []).append(key)
    for g, keys in gids.items():
        if len(keys) > 1:
            failures.append(f"GID {g} shared by {keys}")

    # A service call as an rmw_zenoh client makes it.
    client_gid = bytes(range(0xA0, 0xB0))
    request_att = struct.pack("<qq", 41, time.time_ns()) + bytes([16]) + client_gid
    replies = list(
        session.get(
            service_key,
            payload=bytes.fromhex(request_hex),
            attachment=request_att,
            target=zenoh.QueryTarget.ALL_COMPLETE,
            timeout=5.0,
        )
    )
    service = {"replies": len(replies)}
    if not replies:
        failures.append(f"{service_key}: no reply to an ALL_COMPLETE query")
    for r in replies:
        if r.ok is None:
            failures.append(f"{service_key}: error reply {r.err.payload.to_bytes()!r}")
            continue
        a = attachment(r.ok.attachment)
        if isinstance(a, str):
            failures.append(f"{service_key} reply: {a}")
            continue
        service["sequence"], _, service["gid"] = a
        if a[0] != 41 or a[2] != client_gid.hex():
            failures.append(
                f"{service_key} reply echoes sequence {a[0]} GID {a[2]}, "
                f"not the request's 41 {client_gid.hex()}"
            )
    # A request without the attachment (broken input): rmw_zenoh cannot match a reply to it,
    # so the server must say so rather than answer as if it could.
    bare = list(
        session.get(
            service_key,
            payload=bytes.fromhex(request_hex),
            target=zenoh.QueryTarget.ALL_COMPLETE,
            timeout=5.0,
        )
    )
    errors = [r.err.payload.to_bytes().decode("utf-8", "replace") for r in bare if r.ok is None]
    service["without_attachment"] = errors
    if len(bare) != 1 or len(errors) != 1:
        failures.append(
            f"{service_key}: a request without attachment got {len(bare)} replies, "
            f"{len(errors)} of them errors"
        )
    session.close()
    report = {
        "topics": {k: {"samples": t["samples"], "gids": len(t["gids"]), "decoded": t["decoded"]}
                   for k, t in topics.items()},
        "service": service,
        "graph": graph,
        "late_tf_static": late,
        "late_after_s": late_after,
    }
    finish(report, failures)


if __name__ == "__main__":
    main()
