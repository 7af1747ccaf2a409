#!/usr/bin/env python3
"""Print every record the Python `mcap` reader yields from MCAP files, as one JSON object per
file (an independent oracle for our writer: recordings/tests/writer_conformance.rs).

    python3 dump_mcap.py RUN.mcap [RUN2.mcap ...]

For each file: the records from the stream reader (`mcap.stream_reader.StreamReader`, every
record in file order, chunks expanded) and the messages from the indexed reader
(`mcap.reader.make_reader(...).iter_messages()`, which needs the summary and the indexes):
schemas, channels, messages (payload as hex), attachments (data as hex), metadata.
Exit status 3 when the `mcap` module is missing.
"""

import json
import sys

try:
    from mcap import records as R
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader
except ImportError as exc:  # pragma: no cover - depends on the environment
    print(f"dump_mcap.py: missing Python module: {exc.name} (pip install mcap)", file=sys.stderr)
    sys.exit(3)


def dump(path):
    out = {"file": path, "schemas": {}, "channels": {}, "messages": [], "attachments": [],
           "metadata": [], "indexed_messages": []}
    with open(path, "rb") as f:
        for r in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            if isinstance(r, R.Schema):
                out["schemas"][str(r.id)] = [r.name, r.encoding, r.data.hex()]
            elif isinstance(r, R.Channel):
                out["channels"][str(r.id)] = [r.schema_id, r.topic, r.message_encoding, r.metadata]
            elif isinstance(r, R.Message):
                out["messages"].append([r.channel_id, r.sequence, r.log_time, r.publish_time,
                                        r.data.hex()])
            elif isinstance(r, R.Attachment):
                out["attachments"].append([r.name, r.media_type, r.log_time, r.create_time,
                                           r.data.hex()])
            elif isinstance(r, R.Metadata):
                out["metadata"].append([r.name, r.metadata])
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, m in reader.iter_messages(log_time_order=False):
            out["indexed_messages"].append([channel.id, m.sequence, m.log_time, m.publish_time,
                                            m.data.hex()])
    return out


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(json.dumps(dump(p)))
