"""An rmw_zenoh-like peer written with the official zenoh Python binding (eclipse-zenoh, the
zenoh crate's version), to check what Hydra's rmw layout puts on the network against an
implementation Hydra did not write. It follows rmw_zenoh's docs/design.md:

- "Publishers": every put carries the attachment (i64 sequence number, i64 source timestamp,
  the 16-byte GID as a byte sequence), one GID and one sequence counter per publisher, so
  consecutive samples of one publisher are numbered n, n+1, ...
- "Service Clients": a request is a get with target ALL_COMPLETE and the client's attachment;
  "Service Servers": the queryable is complete and the reply's attachment echoes the request's
  sequence number and client GID; a request without the attachment gets an error reply.

Usage: rmw_peer.py PORT DOMAIN SERVICE_KEY REQUEST_HEX SECONDS
Prints a JSON report on stdout; exits 1 listing what failed.
"""

import json
import struct
import sys
import time

import zenoh


def attachment(raw):
    """(sequence, timestamp_ns, gid) of an rmw_zenoh attachment, or an error string."""
    if raw is None:
        return "no attachment"
    b = raw.to_bytes()
    if len(b) != 33 or b[16] != 16:
        return f"attachment of {len(b)} bytes (GID length byte {b[16] if len(b) > 16 else None})"
    seq, ts = struct.unpack_from("<qq", b, 0)
    return seq, ts, b[17:33].hex()


def main():
    port, domain, service_key, request_hex, seconds = sys.argv[1:6]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    failures = []
    topics = {}

    def on_sample(sample):
        key = str(sample.key_expr)
        a = attachment(sample.attachment)
        t = topics.setdefault(key, {"samples": 0, "gids": set(), "last": None, "gaps": 0})
        t["samples"] += 1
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
        "topics": {k: {"samples": t["samples"], "gids": len(t["gids"])} for k, t in topics.items()},
        "service": service,
        "failures": failures,
    }
    print(json.dumps(report))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
