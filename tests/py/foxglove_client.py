#!/usr/bin/env python3
"""An independent Foxglove WebSocket client for tests/foxglove_cli.rs (issue 14 item 4).

It shares no code with the server (the Rust `foxglove` crate): the `websockets` package
speaks WebSocket, the Foxglove WebSocket protocol (v1: JSON text frames `serverInfo`,
`advertise`, `subscribe`; binary frames opcode 1 = message data `u32 subscription id, u64 log
time ns, payload`, opcode 2 = time `u64 ns`, little-endian) is written out here, and the CDR
payloads are decoded by `rosbags` from the advertised `ros2msg` schema text.

    foxglove_client.py listen URL OUT.json [--timeout S] [--count-only]
        connect (subprotocol foxglove.sdk.v1), read serverInfo and the advertisements,
        subscribe to every channel, print `subscribed N` on stdout, and record every message
        and time frame until the server closes the connection (or S seconds pass);
        with --count-only, only their number (for scripts/bench-foxglove.sh)
    foxglove_client.py compare OUT.json RUN.mcap
        decode what was received and the MCAP file of the same run (python `mcap` reader);
        print a JSON report: per topic counts, messages matched by (topic, log time) with
        identical payload bytes and equal decoded values, time frames, advertised schemas

Exit 3 when a module is missing (the Rust test then skips unless EVDP_REQUIRE_PYTHON=1).
"""
import asyncio
import base64
import json
import math
import struct
import sys

try:
    import websockets
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
    from mcap.reader import make_reader
except ImportError as e:  # pragma: no cover
    print(f"missing module: {e}", file=sys.stderr)
    sys.exit(3)

SUBPROTOCOL = "foxglove.sdk.v1"


async def listen(url, out, timeout, count_only=False):
    channels = {}
    server_info = None
    messages = []
    times = []
    subs = {}
    async with websockets.connect(
        url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=10
    ) as ws:
        negotiated = ws.subprotocol
        loop = asyncio.get_running_loop()
        t_end = loop.time() + timeout
        subscribed = False
        quiet_since = None
        while True:
            remaining = t_end - loop.time()
            if remaining <= 0:
                break
            # subscribe once the advertisements have stopped coming for 0.3 s
            wait = remaining if subscribed else min(remaining, 0.3)
            try:
                frame = await asyncio.wait_for(ws.recv(), wait)
            except asyncio.TimeoutError:
                if not subscribed and server_info is not None and channels:
                    subscriptions = []
                    for i, cid in enumerate(sorted(channels)):
                        subs[i + 1] = cid
                        subscriptions.append({"id": i + 1, "channelId": cid})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    subscribed = True
                    print(f"subscribed {len(subscriptions)}", flush=True)
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                op = msg.get("op")
                if op == "serverInfo":
                    server_info = msg
                elif op == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                continue
            op = frame[0]
            if op == 1:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                if count_only:
                    messages.append(None)
                    continue
                cid = subs.get(sub_id)
                topic = channels[cid]["topic"] if cid in channels else None
                messages.append(
                    {
                        "subscription": sub_id,
                        "topic": topic,
                        "log_time": log_time,
                        "payload": base64.b64encode(frame[13:]).decode(),
                    }
                )
            elif op == 2:
                (t,) = struct.unpack_from("<Q", frame, 1)
                times.append(t)
    if count_only:
        messages = len(messages)
    with open(out, "w") as f:
        json.dump(
            {
                "subprotocol": negotiated,
                "server_info": server_info,
                "channels": list(channels.values()),
                "messages": messages,
                "times": times,
            },
            f,
        )


def split_schema(type_name, text):
    """A full ros2msg text: the type's definition, then `===` lines and `MSG: pkg/Type`
    sections for every dependency."""
    parts = {}
    name = type_name
    lines = []
    for line in text.splitlines():
        if line.startswith("=" * 10):
            parts[name] = "\n".join(lines)
            name, lines = None, []
        elif name is None and line.startswith("MSG: "):
            name = line[5:].strip()
        else:
            lines.append(line)
    if name is not None:
        parts[name] = "\n".join(lines)
    return parts


def with_msg(name):
    # `pkg/Type` of a dependency section is `pkg/msg/Type` for rosbags
    p = name.split("/")
    return name if len(p) == 3 else f"{p[0]}/msg/{p[-1]}"


def typestore_for(schemas):
    ts = get_typestore(Stores.EMPTY)
    types = {}
    for type_name, text in schemas:
        for name, body in split_schema(type_name, text).items():
            types.update(get_types_from_msg(body, with_msg(name)))
    ts.register(types)
    return ts


def plain(v):
    if hasattr(v, "__dataclass_fields__"):
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


def json_safe(v):
    # NaN ("not measured", CONTRACT.md 2) is not JSON: null in the report
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def compare(received_path, mcap_path):
    with open(received_path) as f:
        rec = json.load(f)
    schemas = {}
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        mcap_msgs = {}
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = (schema.name, schema.data.decode(), schema.encoding, channel.message_encoding)
            mcap_msgs.setdefault((channel.topic, message.log_time), []).append(message.data)
    adv = {c["topic"]: c for c in rec["channels"]}
    ts = typestore_for([(c["schemaName"], c["schema"]) for c in rec["channels"]])
    counts, matched, payload_equal, values_equal, missing = {}, 0, 0, 0, 0
    mismatches = []
    samples = {}
    for m in rec["messages"]:
        topic = m["topic"]
        counts[topic] = counts.get(topic, 0) + 1
        data = base64.b64decode(m["payload"])
        decoded = plain(ts.deserialize_cdr(data, with_msg(adv[topic]["schemaName"])))
        samples.setdefault(topic, decoded)
        candidates = mcap_msgs.get((topic, m["log_time"]))
        if not candidates:
            missing += 1
            continue
        matched += 1
        if data in candidates:
            payload_equal += 1
        # decode the file's message independently and compare the values
        ref = [plain(ts.deserialize_cdr(c, with_msg(schemas[topic][0]))) for c in candidates]
        if any(same(decoded, r) for r in ref):
            values_equal += 1
        elif len(mismatches) < 5:
            mismatches.append({"topic": topic, "log_time": m["log_time"]})
    mcap_counts = {}
    for (topic, _), v in mcap_msgs.items():
        mcap_counts[topic] = mcap_counts.get(topic, 0) + len(v)
    report = {
        "subprotocol": rec["subprotocol"],
        "server_name": (rec["server_info"] or {}).get("name"),
        "capabilities": (rec["server_info"] or {}).get("capabilities", []),
        "advertised": {
            t: {
                "encoding": c["encoding"],
                "schemaName": c["schemaName"],
                "schemaEncoding": c.get("schemaEncoding"),
                "schema_equal_to_mcap": t in schemas and c["schema"] == schemas[t][1]
                and c["schemaName"] == schemas[t][0] and c.get("schemaEncoding") == schemas[t][2]
                and c["encoding"] == schemas[t][3],
            }
            for t, c in adv.items()
        },
        "received": counts,
        "mcap": mcap_counts,
        "matched": matched,
        "payload_equal": payload_equal,
        "values_equal": values_equal,
        "missing_in_mcap": missing,
        "mismatches": mismatches,
        "log_times_sorted": all(
            a["log_time"] <= b["log_time"]
            for a, b in zip(rec["messages"], rec["messages"][1:])
            if a["topic"] == b["topic"]
        ),
        "times": len(rec["times"]),
        "times_increasing": all(a <= b for a, b in zip(rec["times"], rec["times"][1:])),
        "time_first": rec["times"][0] if rec["times"] else None,
        "time_last": rec["times"][-1] if rec["times"] else None,
        "mcap_log_time_range": [min(k[1] for k in mcap_msgs), max(k[1] for k in mcap_msgs)] if mcap_msgs else None,
        "first_decoded": json_safe(samples),
    }
    print(json.dumps(report, allow_nan=False))


def main():
    if len(sys.argv) >= 4 and sys.argv[1] == "listen":
        timeout = 120.0
        if "--timeout" in sys.argv:
            timeout = float(sys.argv[sys.argv.index("--timeout") + 1])
        asyncio.run(listen(sys.argv[2], sys.argv[3], timeout, "--count-only" in sys.argv))
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        print(__doc__, file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
