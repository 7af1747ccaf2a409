"""Sends N rig sample groups (RigThermal first, then RigAngle/RigHydraulic/RigDrive with the
same SampleCounter) encoded by cantools from the rig's DBC on a SocketCAN interface with
python-can, about 1 ms apart; for tests/import_vcan.rs (candump records them in the VM).

usage: vcan_send_samples.py DBC IFACE N
stdout: JSON {samples: [{<field>: value}]} (cantools' decoded values of the frames sent)
exit 3: a module is missing.
"""
import json
import math
import sys
import time

try:
    import can
    import cantools
except ImportError as e:  # pragma: no cover
    print(f"missing module: {e}", file=sys.stderr)
    sys.exit(3)

FIELDS = {
    "RigAngle": {"SwashAngleCmd": "swash_angle_cmd", "SwashAngle": "swash_angle",
                 "ServoCurrent": "servo_current", "ServoSpeed": "servo_speed"},
    "RigHydraulic": {"PressureA": "pressure_a", "PressureB": "pressure_b",
                     "FlowA": "flow_a", "FlowB": "flow_b"},
    "RigDrive": {"ShaftSpeed": "shaft_speed", "ShaftTorque": "shaft_torque"},
}


def main():
    dbc, iface, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    db = cantools.database.load_file(dbc)
    bus = can.interface.Bus(channel=iface, interface="socketcan")
    thermal = db.get_message_by_name("RigThermal")
    data = thermal.encode({"CaseTemperature": 318.25})
    temp = thermal.decode(data, decode_choices=False)["CaseTemperature"]
    bus.send(can.Message(arbitration_id=thermal.frame_id, data=data, is_extended_id=False))
    samples = []
    t_next = time.monotonic()
    for k in range(n):
        x = k / 100.0
        values = {
            "RigAngle": {"SampleCounter": k % 16, "SwashAngleCmd": 0.1 * math.sin(x),
                         "SwashAngle": 0.1 * math.sin(x - 0.1), "ServoCurrent": 2 * math.cos(x),
                         "ServoSpeed": 50 * math.sin(x)},
            "RigHydraulic": {"SampleCounter": k % 16, "PressureA": 2e6 + 1e5 * math.sin(x),
                             "PressureB": 2e5, "FlowA": 3e-4 * math.sin(x),
                             "FlowB": -3e-4 * math.sin(x)},
            "RigDrive": {"SampleCounter": k % 16, "ShaftSpeed": 150.0, "ShaftTorque": 10 + x,
                         "RigState": 1, "ProtocolSegment": 0, "SampleSequence": k},
        }
        sample = {"case_temperature": temp}
        for name in ["RigAngle", "RigHydraulic", "RigDrive"]:
            m = db.get_message_by_name(name)
            d = m.encode(values[name])
            for sig, field in FIELDS[name].items():
                sample[field] = m.decode(d, decode_choices=False)[sig]
            bus.send(can.Message(arbitration_id=m.frame_id, data=d, is_extended_id=False))
        samples.append(sample)
        t_next += 0.001
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    bus.shutdown()
    json.dump({"samples": samples}, sys.stdout)


main()
