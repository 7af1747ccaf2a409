#!/usr/bin/env python3
"""A plain Cyclone DDS peer of the twin, with ROS 2 naming (no ROS installation).

The IDL types below mirror recordings/msg/evdp_msgs/msg/*.msg field by field, named as every
ROS 2 RMW names them on the wire: type `evdp_msgs::msg::dds_::RigSample_` on topic
`rt/evdp/rig/sample`, and so on. QoS: reliable, volatile, keep-last 100 (CONTRACT.md section 2).

Modes (JSON summary on stdout):
  publish  --domain D --count N [--rate HZ] [--wait-match S] [--linger S]
           publish N RigSamples at HZ (default 1000) once the twin's sample reader matched
           (waiting at most S s), collect the predictions/residuals/diagnostics that come back
           until every sample is answered or S s after the last one; report counts, the stamps
           answered and the round-trip latency (publish -> prediction received).
  listen   --domain D --seconds S
           only listen on the twin's topics for S s.
  command  --domain D TEXT... [--pause S]
           send each TEXT as std_msgs/String on /evdp/rig/command once the rig's reader matched,
           S s apart (default 1), counting the rig samples heard meanwhile.
Used by tests/ros2_netns.rs inside a network namespace.
"""
import argparse
import json
import math
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, uint32, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class RigSample(IdlStruct, typename="evdp_msgs::msg::dds_::RigSample_"):
    header: Header
    swash_angle_cmd: float64
    swash_angle: float64
    shaft_speed: float64
    shaft_torque: float64
    pressure_a: float64
    pressure_b: float64
    flow_a: float64
    flow_b: float64
    servo_current: float64
    servo_speed: float64
    case_temperature: float64


@dataclass
class TwinPrediction(IdlStruct, typename="evdp_msgs::msg::dds_::TwinPrediction_"):
    header: Header
    swash_angle_cmd: float64
    swash_angle: float64
    shaft_speed: float64
    shaft_torque: float64
    pressure_a: float64
    pressure_b: float64
    flow_a: float64
    flow_b: float64
    servo_current: float64
    servo_speed: float64
    case_temperature: float64
    servo_voltage: float64
    pressure_drain: float64
    pressure_transmission: float64
    pressure_motor_volume: float64
    flow_ideal: float64
    flow_leak: float64
    temperature_port_a: float64
    temperature_port_b: float64
    temperature_drain: float64
    temperature_transmission: float64
    temperature_motor_volume: float64
    temperature_heat_sink: float64
    temperature_winding: float64
    temperature_motor_shell: float64
    temperature_pump_housing: float64
    power_shaft: float64
    power_electric: float64
    power_hydraulic: float64
    loss_copper: float64
    loss_rotor: float64
    loss_volumetric: float64
    loss_mechanical: float64
    loss_gear: float64
    loss_screw: float64
    loss_swash: float64
    efficiency_total: float64
    screw_force: float64
    load_moment: float64


@dataclass
class Residual(IdlStruct, typename="evdp_msgs::msg::dds_::Residual_"):
    header: Header
    swash_angle: float64
    flow_a: float64
    flow_b: float64
    pressure_a: float64
    pressure_b: float64
    shaft_torque: float64
    servo_current: float64
    case_temperature: float64
    alarm_swash_angle: bool
    alarm_flow: bool
    alarm_pressure: bool
    alarm_current: bool
    alarm_temperature: bool
    alarm_count: uint32


@dataclass
class Diagnostics(IdlStruct, typename="evdp_msgs::msg::dds_::Diagnostics_"):
    header: Header
    steps: uint64
    step_time_mean_s: float64
    step_time_max_s: float64
    step_time_p99_s: float64
    overruns: uint64
    samples_received: uint64
    samples_dropped: uint64
    unknown_frames: uint64
    error_frames: uint64
    real_time_factor: float64
    status: str


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(100),
)


def stamp_ns(h):
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def sample_at(t_ns, i):
    """A plausible rig reading: 1500 rpm, 0.1 rad command, 10 MPa at port A."""
    return RigSample(
        header=Header(stamp=Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id="cyclone_peer"),
        swash_angle_cmd=0.1,
        swash_angle=0.1 + 1e-4 * math.sin(i / 10.0),
        shaft_speed=157.08,
        shaft_torque=float("nan"),
        pressure_a=10.0e6,
        pressure_b=0.5e6,
        flow_a=1.0e-3,
        flow_b=-1.0e-3,
        servo_current=0.5,
        servo_speed=0.0,
        case_temperature=313.15,
    )


class TwinTopics:
    def __init__(self, dp):
        self.pred = DataReader(dp, Topic(dp, "rt/evdp/twin/prediction", TwinPrediction), qos=QOS)
        self.res = DataReader(dp, Topic(dp, "rt/evdp/twin/residual", Residual), qos=QOS)
        self.diag = DataReader(dp, Topic(dp, "rt/evdp/twin/diagnostics", Diagnostics), qos=QOS)
        self.pred_stamps = {}
        self.residuals = 0
        self.diagnostics = []

    def poll(self):
        now = time.monotonic_ns()
        n = 0
        for p in self.pred.take(N=1000):
            self.pred_stamps.setdefault(stamp_ns(p.header), now)
            n += 1
        for _ in self.res.take(N=1000):
            self.residuals += 1
            n += 1
        for d in self.diag.take(N=100):
            self.diagnostics.append({"samples_received": d.samples_received, "steps": d.steps, "overruns": d.overruns, "status": d.status})
            n += 1
        return n

    def matched_twin_writers(self):
        return self.pred.get_subscription_matched_status().current_count


def percentile(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, math.ceil(q * len(xs)) - 1))]


def cmd_publish(a):
    dp = DomainParticipant(a.domain)
    writer = DataWriter(dp, Topic(dp, "rt/evdp/rig/sample", RigSample), qos=QOS)
    twin = TwinTopics(dp)
    t_wait = time.monotonic()
    while time.monotonic() - t_wait < a.wait_match:
        if writer.get_publication_matched_status().current_count > 0 and twin.matched_twin_writers() > 0:
            break
        time.sleep(0.01)
    matched_after = time.monotonic() - t_wait
    matched = writer.get_publication_matched_status().current_count
    sent = {}
    t0_ns = time.time_ns() // 1_000_000 * 1_000_000  # whole ms
    period = 1.0 / a.rate
    start = time.monotonic()
    for i in range(a.count):
        due = start + i * period
        while True:
            d = due - time.monotonic()
            if d <= 0:
                break
            time.sleep(min(d, 0.002))
        t_ns = t0_ns + i * int(round(period * 1e9))
        writer.write(sample_at(t_ns, i))
        sent[t_ns] = time.monotonic_ns()
        if i % 50 == 0:
            twin.poll()
    t_last = time.monotonic()
    while time.monotonic() - t_last < a.linger:
        twin.poll()
        # the twin publishes each residual right after its prediction: wait for both
        if matched and twin.residuals >= len(sent) and all(s in twin.pred_stamps for s in sent):
            break
        time.sleep(0.005)
    time.sleep(0.05)
    twin.poll()
    answered = [s for s in sent if s in twin.pred_stamps]
    rtt = [(twin.pred_stamps[s] - sent[s]) * 1e-9 for s in answered]
    out = {
        "domain": a.domain,
        "matched_readers": matched,
        "matched_after_s": matched_after,
        "sent": len(sent),
        "stamps": sorted(sent),
        "answered": len(answered),
        "predictions": len(twin.pred_stamps),
        "residuals": twin.residuals,
        "diagnostics": twin.diagnostics,
        "rtt_p50_s": percentile(rtt, 0.5),
        "rtt_p99_s": percentile(rtt, 0.99),
        "rtt_max_s": max(rtt) if rtt else None,
    }
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")


def cmd_listen(a):
    dp = DomainParticipant(a.domain)
    twin = TwinTopics(dp)
    t0 = time.monotonic()
    while time.monotonic() - t0 < a.seconds:
        twin.poll()
        time.sleep(0.01)
    json.dump(
        {
            "domain": a.domain,
            "matched_twin_writers": twin.matched_twin_writers(),
            "predictions": len(twin.pred_stamps),
            "residuals": twin.residuals,
            "diagnostics": len(twin.diagnostics),
        },
        sys.stdout,
    )
    sys.stdout.write("\n")


def cmd_command(a):
    dp = DomainParticipant(a.domain)
    writer = DataWriter(dp, Topic(dp, "rt/evdp/rig/command", String), qos=QOS)
    samples = DataReader(dp, Topic(dp, "rt/evdp/rig/sample", RigSample), qos=QOS)
    t0 = time.monotonic()
    while writer.get_publication_matched_status().current_count == 0 and time.monotonic() - t0 < 10:
        time.sleep(0.01)
    matched = writer.get_publication_matched_status().current_count
    heard = []
    for text in a.text:
        writer.write(String(data=text))
        t = time.monotonic()
        n = 0
        while time.monotonic() - t < a.pause:
            n += len(samples.take(N=1000))
            time.sleep(0.01)
        heard.append(n)
    json.dump({"domain": a.domain, "matched_readers": matched, "sent": a.text, "samples_heard_after": heard}, sys.stdout)
    sys.stdout.write("\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    p = sub.add_parser("publish")
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--wait-match", type=float, default=10.0)
    p.add_argument("--linger", type=float, default=3.0)
    p.set_defaults(func=cmd_publish)
    l = sub.add_parser("listen")
    l.add_argument("--domain", type=int, required=True)
    l.add_argument("--seconds", type=float, default=2.0)
    l.set_defaults(func=cmd_listen)
    c = sub.add_parser("command")
    c.add_argument("--domain", type=int, required=True)
    c.add_argument("--pause", type=float, default=1.0)
    c.add_argument("text", nargs="+")
    c.set_defaults(func=cmd_command)
    a = ap.parse_args()
    a.func(a)


if __name__ == "__main__":
    main()
