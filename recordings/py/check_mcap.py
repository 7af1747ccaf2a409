#!/usr/bin/env python3
"""Open an MCAP recording with the Python ROS 2 tools users have, and report what they see.

    python3 check_mcap.py RUN.mcap [RUN2.mcap ...]
    python3 check_mcap.py --rewrite OUTDIR RUN.mcap

For each file it
  * decodes EVERY message with `mcap` + `mcap_ros2.decoder.DecoderFactory`
    (package mcap-ros2-support), using only the ros2msg schema text in the file;
  * opens it with `rosbags.highlevel.AnyReader` (no metadata.yaml needed; AnyReader registers
    the message types from the MCAP schemas) and deserializes EVERY message;
  * parses the `rosbag2` metadata record's `serialized_metadata` YAML and every channel's
    `offered_qos_profiles` with rosbags' own QoS parser;
and prints one JSON object per file on stdout: message counts per topic from both libraries,
metadata record names, attachment names, the profile and encodings, the first message of each
topic as decoded by both libraries (NaN as null, byte arrays as lists), and a list of problems.

With --rewrite OUTDIR it also writes every message of RUN.mcap again with each library's own
writer, as OUTDIR/mcap_ros2_writer.mcap and OUTDIR/rosbags_writer/rosbags_writer.mcap (so
that a Rust test can check it reads files made by these tools), and lists them under
"rewritten".

Exit status: 0 if every message decoded and both libraries agree, 1 if not, 3 if a required
module is missing (so callers can tell "cannot check" from "check failed").
Install the modules with:  pip install mcap mcap-ros2-support rosbags
"""

import json
import math
import sys
from pathlib import Path

try:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer as McapRos2Writer
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Rosbag2Writer
    from rosbags.rosbag2.metadata import parse_qos
    from ruamel.yaml import YAML
except ImportError as exc:  # pragma: no cover - depends on the environment
    print(f"check_mcap.py: missing Python module: {exc.name} "
          "(pip install mcap mcap-ros2-support rosbags)", file=sys.stderr)
    sys.exit(3)

# Keys rosbag2's BagMetadata decoder reads (rosbag2_storage/yaml.hpp, metadata version 9).
ROSBAG2_KEYS = {
    "version", "storage_identifier", "duration", "starting_time", "message_count",
    "topics_with_message_count", "compression_format", "compression_mode",
    "relative_file_paths", "files", "custom_data", "ros_distro",
}


def plain(value):
    """Decoded message (either library) -> JSON-able value, fields in definition order."""
    if isinstance(value, float):
        return None if math.isnan(value) or math.isinf(value) else value
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if hasattr(value, "tolist"):  # numpy arrays (rosbags)
        return plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    fields = getattr(value, "__dataclass_fields__", None)  # rosbags
    if fields is not None:
        return {k: plain(getattr(value, k)) for k in fields if not k.startswith("__")}
    slots = getattr(type(value), "__slots__", None)  # mcap_ros2 dynamic classes
    if slots:
        return {k: plain(getattr(value, k)) for k in slots}
    return str(value)


def check_with_mcap(path, report, problems):
    counts, first = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        report["profile"] = header.profile
        report["library"] = header.library
        summary = reader.get_summary()
        if summary is None:
            problems.append("mcap: no summary section")
        else:
            report["message_encodings"] = sorted({c.message_encoding for c in summary.channels.values()})
            report["schema_encodings"] = sorted({s.encoding for s in summary.schemas.values()})
            report["channels"] = {
                c.topic: {
                    "schema": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                    "metadata_keys": sorted(c.metadata),
                }
                for c in summary.channels.values()
            }
            for c in summary.channels.values():
                qos_text = c.metadata.get("offered_qos_profiles")
                if qos_text is None:
                    problems.append(f"channel {c.topic}: no offered_qos_profiles")
                    continue
                try:
                    qos = parse_qos(qos_text)
                    if not qos:
                        problems.append(f"channel {c.topic}: empty offered_qos_profiles")
                except Exception as exc:  # noqa: BLE001 - report, do not crash
                    problems.append(f"channel {c.topic}: offered_qos_profiles: {exc}")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic not in first:
                first[channel.topic] = plain(decoded)
        report["metadata"] = [m.name for m in reader.iter_metadata()]
        report["attachments"] = [a.name for a in reader.iter_attachments()]
        rosbag2 = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    report["counts"] = counts
    report["first"] = first
    return rosbag2


def check_rosbag2_record(records, report, problems):
    if not records:
        problems.append("no rosbag2 metadata record")
        return
    meta = records[-1].metadata
    info = {"keys": sorted(meta)}
    text = meta.get("serialized_metadata")
    if text is None:
        problems.append("rosbag2 record: no serialized_metadata")
    else:
        try:
            doc = YAML(typ="safe").load(text)
        except Exception as exc:  # noqa: BLE001
            problems.append(f"rosbag2 serialized_metadata is not YAML: {exc}")
            doc = None
        if isinstance(doc, dict):
            missing = sorted(ROSBAG2_KEYS - set(doc))
            if missing:
                problems.append(f"rosbag2 serialized_metadata lacks {missing}")
            info["version"] = doc.get("version")
            info["ros_distro"] = doc.get("ros_distro")
            info["message_count"] = doc.get("message_count")
            info["topics"] = {}
            for t in doc.get("topics_with_message_count") or []:
                tm = t["topic_metadata"]
                info["topics"][tm["name"]] = {"type": tm["type"], "message_count": t["message_count"]}
                try:
                    parse_qos(tm["offered_qos_profiles"])
                except Exception as exc:  # noqa: BLE001
                    problems.append(f"rosbag2 topic {tm['name']}: offered_qos_profiles: {exc}")
        elif doc is not None:
            problems.append("rosbag2 serialized_metadata is not a mapping")
    report["rosbag2"] = info


def check_with_rosbags(path, report, problems):
    counts, first, types = {}, {}, {}
    with AnyReader([Path(path)]) as reader:
        for conn in reader.connections:
            types[conn.topic] = conn.msgtype
        for conn, _timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic not in first:
                first[conn.topic] = plain(msg)
    report["counts"] = counts
    report["types"] = types
    report["first"] = first


def rewrite(path, outdir):
    """Writes every message of `path` again with mcap_ros2's and rosbags' writers."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    target = outdir / "mcap_ros2_writer.mcap"
    with open(path, "rb") as f, open(target, "wb") as out:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        writer = McapRos2Writer(out)
        schemas = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if schema.name not in schemas:
                schemas[schema.name] = writer.register_msgdef(schema.name, schema.data.decode())
            writer.write_message(channel.topic, schemas[schema.name], decoded,
                                 log_time=message.log_time, publish_time=message.publish_time,
                                 sequence=message.sequence)
        writer.finish()
    written.append(str(target))
    bag = outdir / "rosbags_writer"
    with AnyReader([Path(path)]) as reader:
        with Rosbag2Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {}
            for conn, timestamp, raw in reader.messages():
                if conn.topic not in conns:
                    conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype,
                                                              typestore=reader.typestore)
                msg = reader.deserialize(raw, conn.msgtype)
                writer.write(conns[conn.topic], timestamp,
                             reader.typestore.serialize_cdr(msg, conn.msgtype))
    written.extend(str(p) for p in sorted(bag.glob("*.mcap")))
    return written


def check(path):
    problems = []
    report = {"file": str(path), "mcap": {}, "rosbags": {}, "problems": problems}
    try:
        records = check_with_mcap(path, report["mcap"], problems)
        check_rosbag2_record(records, report, problems)
    except Exception as exc:  # noqa: BLE001
        problems.append(f"mcap/mcap_ros2: {type(exc).__name__}: {exc}")
    try:
        check_with_rosbags(path, report["rosbags"], problems)
    except Exception as exc:  # noqa: BLE001
        problems.append(f"rosbags: {type(exc).__name__}: {exc}")
    if report["mcap"].get("counts") != report["rosbags"].get("counts"):
        problems.append("mcap_ros2 and rosbags disagree on message counts")
    if report["mcap"].get("profile") not in (None, "ros2"):
        problems.append(f"profile is {report['mcap'].get('profile')!r}, not 'ros2'")
    return report


def main(argv):
    args = argv[1:]
    outdir = None
    if args[:1] == ["--rewrite"]:
        if len(args) != 3:
            print(__doc__, file=sys.stderr)
            return 2
        outdir, args = args[1], args[2:]
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    ok = True
    for path in args:
        report = check(path)
        if outdir is not None:
            try:
                report["rewritten"] = rewrite(path, outdir)
            except Exception as exc:  # noqa: BLE001
                report["problems"].append(f"rewrite: {type(exc).__name__}: {exc}")
        print(json.dumps(report, sort_keys=False))
        ok = ok and not report["problems"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
