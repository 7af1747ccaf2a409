#!/usr/bin/env python3
"""An independent rig recording (issue 13): a flow sweep written by another tool.

Written from the interface only (CONTRACT.md section 2: the RigSample message, SI units, NaN
for what the rig does not measure; section 4: ros2 profile, CDR, ros2msg schemas), with physics
of its own, not the twin's:

- the pump: ideal displacement flow  q_i = gain * D_max * tan(alpha) / tan(alpha_max) * n,
  gain = 1.015 (+1.5 %), minus laminar leakage  c_l * dp  and turbulent leakage  c_t * sqrt(dp)
  from each port to a case at 0.1 MPa; no compressibility, no ripple;
- the angle: the rig's controller holds the *measured* angle at the command, and the sensor
  reads 0.15 deg high, so the swashplate sits 0.15 deg below the command; it moves to a new
  set point as a first-order lag of 25 ms;
- the bench holds the oil at 40 degC (a slow 0.1 K oscillation of its controller);
- sensors: noise (angle 0.005 deg, pressure 0.01 MPa, flow 0.05 L/min, temperature 0.05 K),
  and a 30 ms first-order flow-meter lag;
- no torque meter, no servo signals (NaN).

Sweep: 14 angles (-18 ... 18 deg) at each of 3 load pressures (3.5, 10.5, 21 MPa), 2 s each
(84 s), 7000 rpm, boost 0.5 MPa, sampled at RATE_HZ.

Usage: indep_rig.py OUT.mcap [--rate-hz 500] [--seed 13]
Exit codes: 0 written, 2 bad usage, 3 a module is missing (mcap, mcap_ros2, numpy).
"""

import argparse
import math
import sys

try:
    import numpy as np
    from mcap_ros2.writer import Writer
except ImportError as e:  # the test skips (or fails under the test script)
    print(f"missing module: {e}", file=sys.stderr)
    sys.exit(3)

RIG_SAMPLE_MSGDEF = """std_msgs/Header header
float64 swash_angle_cmd
float64 swash_angle
float64 shaft_speed
float64 shaft_torque
float64 pressure_a
float64 pressure_b
float64 flow_a
float64 flow_b
float64 servo_current
float64 servo_speed
float64 case_temperature
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

# the prototype pump's data sheet (the twin's preset `prototype` describes the same pump)
D_MAX_M3_REV = 7.4e-6
ALPHA_MAX_RAD = math.radians(18.0)
SPEED_RAD_S = 7000.0 * 2.0 * math.pi / 60.0
FULL_FLOW_M3_S = D_MAX_M3_REV * SPEED_RAD_S / (2.0 * math.pi)

# this tool's pump, not the twin's
GAIN = 1.015
ANGLE_OFFSET_RAD = math.radians(0.15)
ANGLE_TAU_S = 0.025
P_CASE_PA = 0.1e6
# laminar leakage 2.5 % and turbulent 1 % of full flow at 21 MPa over the case
C_LAM = 0.025 * FULL_FLOW_M3_S / 21.0e6
C_TURB = 0.010 * FULL_FLOW_M3_S / math.sqrt(21.0e6)
FLOW_LAG_S = 0.030
BENCH_K = 313.15

ANGLES_DEG = [-18.0, -15.0, -12.0, -10.0, -8.0, -5.0, -2.5, 2.5, 5.0, 8.0, 10.0, 12.0, 15.0, 18.0]
LOADS_PA = [3.5e6, 10.5e6, 21.0e6]
BOOST_PA = 0.5e6
DWELL_S = 2.0
EPOCH_NS = 1_767_225_600_000_000_000 + 3_600_000_000_000  # 2026-01-01T01:00:00Z


def leak(p_pa):
    dp = max(p_pa - P_CASE_PA, 0.0)
    return C_LAM * dp + C_TURB * math.sqrt(dp)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--rate-hz", type=float, default=500.0)
    ap.add_argument("--seed", type=int, default=13)
    a = ap.parse_args()
    if not (a.rate_hz > 0 and a.rate_hz <= 10000):
        print(f"--rate-hz {a.rate_hz}: expected > 0 and <= 10000 Hz", file=sys.stderr)
        sys.exit(2)
    rng = np.random.default_rng(a.seed)
    dt = 1.0 / a.rate_hz
    sub = 10  # the plant's own steps per sample
    h = dt / sub
    steps = [(math.radians(ang), p) for p in LOADS_PA for ang in ANGLES_DEG]
    n = int(round(len(steps) * DWELL_S / dt))
    alpha = steps[0][0] - ANGLE_OFFSET_RAD
    q_meas = None
    with open(a.out, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("evdp_msgs/msg/RigSample", RIG_SAMPLE_MSGDEF)
        for k in range(n):
            t = k * dt
            cmd, p_load = steps[min(int(t / DWELL_S), len(steps) - 1)]
            target = cmd - ANGLE_OFFSET_RAD
            for _ in range(sub):
                alpha += (target - alpha) * (h / ANGLE_TAU_S)
            # the delivery port is A for a positive angle, B over centre
            p_a, p_b = (p_load, BOOST_PA) if cmd > 0 else (BOOST_PA, p_load)
            q_i = GAIN * D_MAX_M3_REV * math.tan(alpha) / math.tan(ALPHA_MAX_RAD) * SPEED_RAD_S / (2 * math.pi)
            # net flow out of each port: the ideal flow leaves A (enters B), each port leaks to the case
            q = np.array([q_i - leak(p_a), -q_i - leak(p_b)])
            if q_meas is None:
                q_meas = q.copy()
            q_meas += (q - q_meas) * (1.0 - math.exp(-dt / FLOW_LAG_S))
            noise = rng.normal(size=6)
            t_case = BENCH_K + 0.1 * math.sin(2 * math.pi * t / 60.0)
            stamp = EPOCH_NS + int(round(t * 1e9))
            msg = {
                "header": {
                    "stamp": {"sec": stamp // 1_000_000_000, "nanosec": stamp % 1_000_000_000},
                    "frame_id": "indep_rig",
                },
                "swash_angle_cmd": cmd,
                "swash_angle": alpha + ANGLE_OFFSET_RAD + math.radians(0.005) * noise[0],
                "shaft_speed": SPEED_RAD_S,
                "shaft_torque": float("nan"),
                "pressure_a": p_a + 0.01e6 * noise[1],
                "pressure_b": p_b + 0.01e6 * noise[2],
                "flow_a": float(q_meas[0]) + 0.05 / 60000.0 * noise[3],
                "flow_b": float(q_meas[1]) + 0.05 / 60000.0 * noise[4],
                "servo_current": float("nan"),
                "servo_speed": float("nan"),
                "case_temperature": t_case + 0.05 * noise[5],
            }
            w.write_message("/evdp/rig/sample", schema, msg, log_time=stamp + 1_000_000, publish_time=stamp)
        w.finish()


if __name__ == "__main__":
    main()
