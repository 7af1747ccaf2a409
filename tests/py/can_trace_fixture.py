"""Writes a CAN trace fixture for tests/import_cli.rs with python-can's writers (can.Logger by
extension: .log candump, .asc, .blf, .trc) from frames encoded by cantools from the rig's DBC,
then reads the file back with python-can's reader (the oracle of what the file holds).

usage: can_trace_fixture.py DBC OUT N [--trc-version 1.0|2.1]
stdout: JSON {samples: [{stamp_ns, <field>: value}], frames: {data, remote, error},
              first_ns, start_s}
exit 3: a module is missing (the test skips unless EVDP_REQUIRE_PYTHON=1).
"""
import json
import math
import sys

try:
    import can
    import cantools
    from can.io.trc import TRCFileVersion
except ImportError as e:  # pragma: no cover
    print(f"missing module: {e}", file=sys.stderr)
    sys.exit(3)

FIELDS = {
    "RigAngle": {"SwashAngleCmd": "swash_angle_cmd", "SwashAngle": "swash_angle",
                 "ServoCurrent": "servo_current", "ServoSpeed": "servo_speed"},
    "RigHydraulic": {"PressureA": "pressure_a", "PressureB": "pressure_b",
                     "FlowA": "flow_a", "FlowB": "flow_b"},
    "RigDrive": {"ShaftSpeed": "shaft_speed", "ShaftTorque": "shaft_torque"},
    "RigThermal": {"CaseTemperature": "case_temperature"},
}


def main():
    dbc, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    trc_version = None
    if "--trc-version" in sys.argv:
        trc_version = sys.argv[sys.argv.index("--trc-version") + 1]
    db = cantools.database.load_file(dbc)
    msgs = {name: db.get_message_by_name(name) for name in FIELDS}
    start_us = 1_797_000_000_000_000  # a whole second: every format's header keeps it
    writer = can.Logger(out)
    if trc_version == "1.0":
        writer.file_version = TRCFileVersion.V1_0
    samples = []
    latest_temp = None
    for k in range(n):
        t_us = start_us + 1000 * (k + 1)
        x = k / 1000.0
        if k % 100 == 0:
            temp = 320.0 + 5.0 * math.sin(0.3 * x)
            data = msgs["RigThermal"].encode({"CaseTemperature": temp})
            latest_temp = msgs["RigThermal"].decode(data, decode_choices=False)["CaseTemperature"]
            writer.on_message_received(can.Message(
                # the first frame at the whole-second start: every header keeps it exactly
                timestamp=(t_us - (1000 if k == 0 else 500)) / 1e6,
                arbitration_id=msgs["RigThermal"].frame_id,
                is_extended_id=False, data=data, channel=0))
        values = {
            "RigAngle": {"SampleCounter": k % 16,
                         "SwashAngleCmd": 0.2 * math.sin(2 * math.pi * 0.5 * x),
                         "SwashAngle": 0.2 * math.sin(2 * math.pi * 0.5 * x - 0.05),
                         "ServoCurrent": 3.0 * math.cos(2 * math.pi * 0.5 * x),
                         "ServoSpeed": 100.0 * math.cos(x)},
            "RigHydraulic": {"SampleCounter": k % 16,
                             "PressureA": 3.5e6 + 1e6 * math.sin(x),
                             "PressureB": 0.3e6 + 0.1e6 * math.cos(x),
                             "FlowA": 5e-4 * math.sin(2 * math.pi * 0.5 * x),
                             "FlowB": -5e-4 * math.sin(2 * math.pi * 0.5 * x)},
            "RigDrive": {"SampleCounter": k % 16, "ShaftSpeed": 157.0 + math.sin(x),
                         "ShaftTorque": 20.0 + 5 * math.sin(x), "RigState": 1,
                         "ProtocolSegment": 0, "SampleSequence": k % 65536},
        }
        sample = {"stamp_ns": t_us * 1000, "case_temperature": latest_temp}
        for j, name in enumerate(["RigAngle", "RigHydraulic", "RigDrive"]):
            m = msgs[name]
            data = m.encode(values[name])
            decoded = m.decode(data, decode_choices=False)
            for sig, field in FIELDS[name].items():
                sample[field] = decoded[sig]
            writer.on_message_received(can.Message(
                timestamp=(t_us + 100 * j) / 1e6, arbitration_id=m.frame_id,
                is_extended_id=False, data=data, channel=0))
        if k % 250 == 7:
            # a frame the DBC does not know, and a remote frame
            writer.on_message_received(can.Message(
                timestamp=(t_us + 400) / 1e6, arbitration_id=0x7F0, is_extended_id=False,
                data=bytes([k % 256, 1, 2]), channel=0))
            writer.on_message_received(can.Message(
                timestamp=(t_us + 450) / 1e6, arbitration_id=0x1ABCDE, is_extended_id=True,
                is_remote_frame=True, dlc=4, channel=0))
        samples.append(sample)
    writer.stop()
    counts = {"data": 0, "remote": 0, "error": 0}
    first = None
    kw = {}
    for msg in can.LogReader(out, **kw):
        if first is None:
            first = msg.timestamp
        if msg.is_error_frame:
            counts["error"] += 1
        elif msg.is_remote_frame:
            counts["remote"] += 1
        else:
            counts["data"] += 1
    json.dump({"samples": samples, "frames": counts, "first_s": first,
               "start_s": start_us / 1e6}, sys.stdout)


main()
