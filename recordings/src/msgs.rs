//! The `evdp_msgs` message types (plus `can_msgs/msg/Frame` and the standard header types) as
//! serde structs whose fields follow their `.msg` files in order, with CDR encode/decode.
//!
//! Payloads are CDR as ROS 2 puts them on the wire and in MCAP files: a 4-byte encapsulation
//! header (`00 01 00 00` = CDR little endian) followed by the CDR body, aligned from the start of
//! the body. Decoding also accepts `00 00` (CDR big endian). Decode problems are
//! [`DecodeError`]s, never panics.
//!
//! Units are SI on every field (see the unit comment on each line of the `.msg` files); a value
//! the rig does not measure is NaN.

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::schema;

/// The 4-byte CDR encapsulation header for little-endian CDR (`CDR_LE`).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

const NANOS_PER_SEC: u64 = 1_000_000_000;

/// Default topic names (CONTRACT.md section 2 and 4). All are configurable by the caller.
pub mod topics {
    /// `evdp_msgs/msg/RigSample`: what the rig measures.
    pub const RIG_SAMPLE: &str = "/evdp/rig/sample";
    /// `evdp_msgs/msg/TwinPrediction`: what the twin predicts.
    pub const TWIN_PREDICTION: &str = "/evdp/twin/prediction";
    /// `evdp_msgs/msg/Residual`: measured minus predicted, with alarms.
    pub const TWIN_RESIDUAL: &str = "/evdp/twin/residual";
    /// `evdp_msgs/msg/Diagnostics`: runner timing and counters.
    pub const TWIN_DIAGNOSTICS: &str = "/evdp/twin/diagnostics";
    /// `evdp_msgs/msg/FaultEvent`: the fault detector's decisions, as they happen.
    pub const TWIN_FAULTS: &str = "/evdp/twin/faults";
    /// Protocol commands to the rig.
    pub const RIG_COMMAND: &str = "/evdp/rig/command";
    /// `can_msgs/msg/Frame`: raw frames received.
    pub const CAN_RX: &str = "/can/rx";
    /// `can_msgs/msg/Frame`: raw frames sent.
    pub const CAN_TX: &str = "/can/tx";
}

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer than 4 bytes: not even the encapsulation header.
    #[error(
        "{type_name}: payload is {len} bytes, shorter than the 4-byte CDR encapsulation header"
    )]
    NoEncapsulation { type_name: &'static str, len: usize },
    /// The encapsulation kind is not plain CDR.
    #[error(
        "{type_name}: unsupported CDR encapsulation {kind:#06x} \
         (expected 0x0001 CDR little endian or 0x0000 CDR big endian)"
    )]
    UnsupportedEncapsulation { type_name: &'static str, kind: u16 },
    /// The body ended before the message did.
    #[error("{type_name}: payload ends early ({len} bytes including the encapsulation header)")]
    Truncated { type_name: &'static str, len: usize },
    /// The body holds more than the message plus alignment padding.
    #[error("{type_name}: {extra} unexpected bytes after the message")]
    TrailingBytes {
        type_name: &'static str,
        extra: usize,
    },
    /// The body is malformed (bad bool, bad UTF-8, ...).
    #[error("{type_name}: invalid CDR body: {reason}")]
    Invalid {
        type_name: &'static str,
        reason: String,
    },
}

/// Why a message could not be encoded (only possible for strings or sequences over 4 GiB).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{type_name}: CDR encoding failed: {reason}")]
pub struct EncodeError {
    pub type_name: &'static str,
    pub reason: String,
}

/// A ROS 2 message type this crate can write and read.
///
/// `FIELDS` lists `(type, name)` exactly as the `.msg` file does; a test checks it against the
/// file and against the serde serialization of the struct, so the three cannot drift apart.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// Full ROS 2 type name, e.g. `evdp_msgs/msg/RigSample`.
    const TYPE_NAME: &'static str;
    /// `(type, name)` of each field in `.msg` order, e.g. `("float64", "swash_angle")`.
    const FIELDS: &'static [(&'static str, &'static str)];

    /// The `.msg` text of this type (embedded from `recordings/msg/`).
    fn definition() -> &'static str {
        schema::definition(Self::TYPE_NAME).unwrap_or("")
    }

    /// The `ros2msg` schema text: the `.msg` text followed by every dependency.
    fn schema_text() -> String {
        schema::full_text(Self::TYPE_NAME).unwrap_or_default()
    }

    /// Encodes as an MCAP/ROS 2 payload (encapsulation header + CDR little endian body).
    fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut buf = Vec::with_capacity(128);
        self.encode_into(&mut buf)?;
        Ok(buf)
    }

    /// Like [`encode`](Self::encode) into a caller's buffer, which is cleared first.
    fn encode_into(&self, buf: &mut Vec<u8>) -> Result<(), EncodeError> {
        buf.clear();
        buf.extend_from_slice(&CDR_LE_HEADER);
        // The serializer counts alignment from its own first byte, i.e. from the start of the
        // body, which is what CDR in ROS 2 requires.
        cdr_encoding::to_writer::<Self, byteorder::LittleEndian, _>(&mut *buf, self).map_err(|e| {
            EncodeError {
                type_name: Self::TYPE_NAME,
                reason: e.to_string(),
            }
        })
    }

    /// Decodes an MCAP/ROS 2 payload (encapsulation header + CDR body).
    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        decode_payload::<Self>(Self::TYPE_NAME, payload)
    }
}

/// Decodes a CDR payload with encapsulation header into any serde type.
///
/// Up to 7 trailing zero bytes (padding some writers add to reach an alignment boundary) are
/// accepted; anything else after the message is [`DecodeError::TrailingBytes`].
pub fn decode_payload<T: DeserializeOwned>(
    type_name: &'static str,
    payload: &[u8],
) -> Result<T, DecodeError> {
    let (Some(head), Some(body)) = (payload.get(..4), payload.get(4..)) else {
        return Err(DecodeError::NoEncapsulation {
            type_name,
            len: payload.len(),
        });
    };
    let kind = u16::from_be_bytes([head[0], head[1]]);
    let result = match kind {
        0x0001 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x0000 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        _ => return Err(DecodeError::UnsupportedEncapsulation { type_name, kind }),
    };
    let (value, used) = result.map_err(|e| match e {
        cdr_encoding::Error::Eof => DecodeError::Truncated {
            type_name,
            len: payload.len(),
        },
        other => DecodeError::Invalid {
            type_name,
            reason: other.to_string(),
        },
    })?;
    let rest = body.get(used..).unwrap_or(&[]);
    if rest.len() >= 8 || rest.iter().any(|b| *b != 0) {
        return Err(DecodeError::TrailingBytes {
            type_name,
            extra: rest.len(),
        });
    }
    Ok(value)
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the Unix epoch.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    /// s, valid over all int32 values.
    pub sec: i32,
    /// ns, in [0, 1e9) to be added to `sec`.
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since the epoch. Saturates at the largest time `int32` seconds can hold
    /// (2038-01-19T03:14:07.999999999Z), as ROS 2 itself cannot represent later times.
    pub const fn from_nanos(nanos: u64) -> Time {
        let sec = nanos / NANOS_PER_SEC;
        if sec > i32::MAX as u64 {
            Time {
                sec: i32::MAX,
                nanosec: (NANOS_PER_SEC - 1) as u32,
            }
        } else {
            Time {
                sec: sec as i32,
                nanosec: (nanos % NANOS_PER_SEC) as u32,
            }
        }
    }

    /// Nanoseconds since the epoch; times before the epoch give 0 (saturating).
    pub const fn to_nanos(self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        (self.sec as u64 * NANOS_PER_SEC).saturating_add(self.nanosec as u64)
    }
}

impl RosMessage for Time {
    const TYPE_NAME: &'static str = "builtin_interfaces/msg/Time";
    const FIELDS: &'static [(&'static str, &'static str)] =
        &[("int32", "sec"), ("uint32", "nanosec")];
}

/// `std_msgs/msg/Header`: a stamp and a coordinate frame id.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    /// A header stamped at `stamp_ns` (ns since the Unix epoch).
    pub fn new(stamp_ns: u64, frame_id: impl Into<String>) -> Header {
        Header {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: frame_id.into(),
        }
    }
}

impl RosMessage for Header {
    const TYPE_NAME: &'static str = "std_msgs/msg/Header";
    const FIELDS: &'static [(&'static str, &'static str)] =
        &[("builtin_interfaces/Time", "stamp"), ("string", "frame_id")];
}

/// `evdp_msgs/msg/RigSample`: what the rig measures (the twin's input). SI units; NaN where
/// the rig does not measure a quantity.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RigSample {
    /// stamp = measurement time at the source.
    pub header: Header,
    /// rad, commanded swashplate angle.
    pub swash_angle_cmd: f64,
    /// rad, measured swashplate angle.
    pub swash_angle: f64,
    /// rad/s, pump drive shaft.
    pub shaft_speed: f64,
    /// N m, pump drive shaft torque (NaN where the rig has no torque meter).
    pub shaft_torque: f64,
    /// Pa absolute, port A.
    pub pressure_a: f64,
    /// Pa absolute, port B.
    pub pressure_b: f64,
    /// m^3/s, out of the pump at port A (negative = into the pump).
    pub flow_a: f64,
    /// m^3/s, out of the pump at port B (negative = into the pump).
    pub flow_b: f64,
    /// A, servo motor q-axis / DC-equivalent current.
    pub servo_current: f64,
    /// rad/s, servo motor.
    pub servo_speed: f64,
    /// K, drain/case oil temperature.
    pub case_temperature: f64,
}

/// Physical limits of the RigSample fields: `(field, lowest, highest, unit, NaN allowed)`.
/// A value outside them (or infinite, or NaN where the field is finite by contract) is damage,
/// not data: no rig measures a pressure of 1e44 Pa or a swashplate angle of 1e300 rad. The
/// limits are wide (about ten times what any EVDP reaches) so that they only catch damage;
/// the pressures are absolute, so a negative one is damage (issue 19 item 6). NaN is "not
/// measured" (CONTRACT.md section 2) and allowed, except in the four fields that drive the twin
/// (angle command, shaft speed, both port pressures): a sample without them cannot be used.
use std::f64::consts::FRAC_PI_2;
pub const RIG_SAMPLE_LIMITS: &[(&str, f64, f64, &str, bool)] = &[
    ("swash_angle_cmd", -FRAC_PI_2, FRAC_PI_2, "rad", false),
    ("swash_angle", -FRAC_PI_2, FRAC_PI_2, "rad", true),
    ("shaft_speed", -5.0e3, 5.0e3, "rad/s", false),
    ("shaft_torque", -1.0e5, 1.0e5, "N m", true),
    ("pressure_a", 0.0, 1.0e9, "Pa", false),
    ("pressure_b", 0.0, 1.0e9, "Pa", false),
    ("flow_a", -10.0, 10.0, "m^3/s", true),
    ("flow_b", -10.0, 10.0, "m^3/s", true),
    ("servo_current", -1.0e4, 1.0e4, "A", true),
    ("servo_speed", -1.0e5, 1.0e5, "rad/s", true),
    ("case_temperature", 1.0, 1.0e3, "K", true),
];

impl RigSample {
    /// The first field outside [`RIG_SAMPLE_LIMITS`], as a readable line (`None`: plausible).
    /// `nan_ok(field)` allows NaN in fields the recording does not have (see
    /// [`crate::reader::SchemaReport::missing`]).
    pub fn implausible(&self, nan_ok: &dyn Fn(&str) -> bool) -> Option<String> {
        let values = [
            self.swash_angle_cmd,
            self.swash_angle,
            self.shaft_speed,
            self.shaft_torque,
            self.pressure_a,
            self.pressure_b,
            self.flow_a,
            self.flow_b,
            self.servo_current,
            self.servo_speed,
            self.case_temperature,
        ];
        for (v, (name, lo, hi, unit, nan)) in values.iter().zip(RIG_SAMPLE_LIMITS) {
            if v.is_nan() {
                if *nan || nan_ok(name) {
                    continue;
                }
                return Some(format!(
                    "{name} is NaN, a finite value in {unit} is required"
                ));
            }
            if !(*lo..=*hi).contains(v) {
                return Some(format!(
                    "{name} = {v:e} {unit} is outside the plausible range [{lo:e}, {hi:e}] {unit}"
                ));
            }
        }
        None
    }

    /// The same values without the `frame_id` (no allocation), for code that keeps a sample's
    /// values but not its name (the replay resampler, the calibration replays).
    pub fn without_frame_id(&self) -> RigSample {
        RigSample {
            header: Header {
                stamp: self.header.stamp,
                frame_id: String::new(),
            },
            ..*self
        }
    }
}

impl RosMessage for RigSample {
    const TYPE_NAME: &'static str = "evdp_msgs/msg/RigSample";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("float64", "swash_angle_cmd"),
        ("float64", "swash_angle"),
        ("float64", "shaft_speed"),
        ("float64", "shaft_torque"),
        ("float64", "pressure_a"),
        ("float64", "pressure_b"),
        ("float64", "flow_a"),
        ("float64", "flow_b"),
        ("float64", "servo_current"),
        ("float64", "servo_speed"),
        ("float64", "case_temperature"),
    ];
}

/// `evdp_msgs/msg/TwinPrediction`: the measured quantities of [`RigSample`] as predicted by the
/// twin, then its internal states. SI units (see the `.msg` file for each line's unit).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwinPrediction {
    pub header: Header,
    /// rad
    pub swash_angle_cmd: f64,
    /// rad
    pub swash_angle: f64,
    /// rad/s
    pub shaft_speed: f64,
    /// N m
    pub shaft_torque: f64,
    /// Pa absolute
    pub pressure_a: f64,
    /// Pa absolute
    pub pressure_b: f64,
    /// m^3/s
    pub flow_a: f64,
    /// m^3/s
    pub flow_b: f64,
    /// A
    pub servo_current: f64,
    /// rad/s
    pub servo_speed: f64,
    /// K
    pub case_temperature: f64,
    /// V
    pub servo_voltage: f64,
    /// Pa absolute
    pub pressure_drain: f64,
    /// Pa absolute
    pub pressure_transmission: f64,
    /// Pa absolute
    pub pressure_motor_volume: f64,
    /// m^3/s
    pub flow_ideal: f64,
    /// m^3/s
    pub flow_leak: f64,
    /// K
    pub temperature_port_a: f64,
    /// K
    pub temperature_port_b: f64,
    /// K
    pub temperature_drain: f64,
    /// K
    pub temperature_transmission: f64,
    /// K
    pub temperature_motor_volume: f64,
    /// K
    pub temperature_heat_sink: f64,
    /// K
    pub temperature_winding: f64,
    /// K
    pub temperature_motor_shell: f64,
    /// K
    pub temperature_pump_housing: f64,
    /// W
    pub power_shaft: f64,
    /// W
    pub power_electric: f64,
    /// W
    pub power_hydraulic: f64,
    /// W
    pub loss_copper: f64,
    /// W
    pub loss_rotor: f64,
    /// W
    pub loss_volumetric: f64,
    /// W
    pub loss_mechanical: f64,
    /// W
    pub loss_gear: f64,
    /// W
    pub loss_screw: f64,
    /// W
    pub loss_swash: f64,
    /// 1 (dimensionless)
    pub efficiency_total: f64,
    /// N
    pub screw_force: f64,
    /// N m
    pub load_moment: f64,
}

impl RosMessage for TwinPrediction {
    const TYPE_NAME: &'static str = "evdp_msgs/msg/TwinPrediction";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("float64", "swash_angle_cmd"),
        ("float64", "swash_angle"),
        ("float64", "shaft_speed"),
        ("float64", "shaft_torque"),
        ("float64", "pressure_a"),
        ("float64", "pressure_b"),
        ("float64", "flow_a"),
        ("float64", "flow_b"),
        ("float64", "servo_current"),
        ("float64", "servo_speed"),
        ("float64", "case_temperature"),
        ("float64", "servo_voltage"),
        ("float64", "pressure_drain"),
        ("float64", "pressure_transmission"),
        ("float64", "pressure_motor_volume"),
        ("float64", "flow_ideal"),
        ("float64", "flow_leak"),
        ("float64", "temperature_port_a"),
        ("float64", "temperature_port_b"),
        ("float64", "temperature_drain"),
        ("float64", "temperature_transmission"),
        ("float64", "temperature_motor_volume"),
        ("float64", "temperature_heat_sink"),
        ("float64", "temperature_winding"),
        ("float64", "temperature_motor_shell"),
        ("float64", "temperature_pump_housing"),
        ("float64", "power_shaft"),
        ("float64", "power_electric"),
        ("float64", "power_hydraulic"),
        ("float64", "loss_copper"),
        ("float64", "loss_rotor"),
        ("float64", "loss_volumetric"),
        ("float64", "loss_mechanical"),
        ("float64", "loss_gear"),
        ("float64", "loss_screw"),
        ("float64", "loss_swash"),
        ("float64", "efficiency_total"),
        ("float64", "screw_force"),
        ("float64", "load_moment"),
    ];
}

/// `evdp_msgs/msg/Residual`: measured minus predicted (SI), with alarm flags.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    pub header: Header,
    /// rad
    pub swash_angle: f64,
    /// m^3/s
    pub flow_a: f64,
    /// m^3/s
    pub flow_b: f64,
    /// Pa
    pub pressure_a: f64,
    /// Pa
    pub pressure_b: f64,
    /// N m
    pub shaft_torque: f64,
    /// A
    pub servo_current: f64,
    /// K
    pub case_temperature: f64,
    pub alarm_swash_angle: bool,
    pub alarm_flow: bool,
    pub alarm_pressure: bool,
    pub alarm_current: bool,
    pub alarm_temperature: bool,
    /// Alarms raised so far in this run.
    pub alarm_count: u32,
}

impl RosMessage for Residual {
    const TYPE_NAME: &'static str = "evdp_msgs/msg/Residual";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("float64", "swash_angle"),
        ("float64", "flow_a"),
        ("float64", "flow_b"),
        ("float64", "pressure_a"),
        ("float64", "pressure_b"),
        ("float64", "shaft_torque"),
        ("float64", "servo_current"),
        ("float64", "case_temperature"),
        ("bool", "alarm_swash_angle"),
        ("bool", "alarm_flow"),
        ("bool", "alarm_pressure"),
        ("bool", "alarm_current"),
        ("bool", "alarm_temperature"),
        ("uint32", "alarm_count"),
    ];
}

/// `evdp_msgs/msg/Diagnostics`: runner step timing and sample/frame counters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    pub header: Header,
    pub steps: u64,
    /// s
    pub step_time_mean_s: f64,
    /// s
    pub step_time_max_s: f64,
    /// s
    pub step_time_p99_s: f64,
    pub overruns: u64,
    pub samples_received: u64,
    pub samples_dropped: u64,
    pub unknown_frames: u64,
    pub error_frames: u64,
    /// Simulated time / wall time.
    pub real_time_factor: f64,
    pub status: String,
}

impl RosMessage for Diagnostics {
    const TYPE_NAME: &'static str = "evdp_msgs/msg/Diagnostics";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("uint64", "steps"),
        ("float64", "step_time_mean_s"),
        ("float64", "step_time_max_s"),
        ("float64", "step_time_p99_s"),
        ("uint64", "overruns"),
        ("uint64", "samples_received"),
        ("uint64", "samples_dropped"),
        ("uint64", "unknown_frames"),
        ("uint64", "error_frames"),
        ("float64", "real_time_factor"),
        ("string", "status"),
    ];
}

/// `evdp_msgs/msg/FaultEvent`: one decision of the fault detector (issue 15).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    pub header: Header,
    /// The test that crossed its threshold first (a fault kind name).
    pub kind: String,
    /// s after the first sample
    pub detected_at_s: f64,
    /// The isolated fault kind.
    pub isolated_as: String,
    /// s
    pub isolated_at_s: f64,
    /// s
    pub change_at_s: f64,
    /// in `unit`
    pub estimate: f64,
    pub unit: String,
    /// log-likelihood ratio
    pub statistic: f64,
    /// log-likelihood ratio
    pub threshold: f64,
}

impl RosMessage for FaultEvent {
    const TYPE_NAME: &'static str = "evdp_msgs/msg/FaultEvent";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("string", "kind"),
        ("float64", "detected_at_s"),
        ("string", "isolated_as"),
        ("float64", "isolated_at_s"),
        ("float64", "change_at_s"),
        ("float64", "estimate"),
        ("string", "unit"),
        ("float64", "statistic"),
        ("float64", "threshold"),
    ];
}

/// `can_msgs/msg/Frame`: one raw classic CAN frame, as the ROS `can_msgs` package defines it.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CanFrame {
    /// stamp = receive (or send) time of the frame.
    pub header: Header,
    /// 11-bit or 29-bit identifier (without flag bits).
    pub id: u32,
    pub is_rtr: bool,
    pub is_extended: bool,
    pub is_error: bool,
    /// Data length code, 0..=8.
    pub dlc: u8,
    /// Payload; bytes past `dlc` are zero.
    pub data: [u8; 8],
}

impl CanFrame {
    /// A data frame with `data` (at most 8 bytes are kept; `dlc` is their count).
    pub fn new(header: Header, id: u32, is_extended: bool, data: &[u8]) -> CanFrame {
        let mut bytes = [0u8; 8];
        let n = data.len().min(8);
        bytes[..n].copy_from_slice(&data[..n]);
        CanFrame {
            header,
            id,
            is_rtr: false,
            is_extended,
            is_error: false,
            dlc: n as u8,
            data: bytes,
        }
    }
}

impl RosMessage for CanFrame {
    const TYPE_NAME: &'static str = "can_msgs/msg/Frame";
    const FIELDS: &'static [(&'static str, &'static str)] = &[
        ("std_msgs/Header", "header"),
        ("uint32", "id"),
        ("bool", "is_rtr"),
        ("bool", "is_extended"),
        ("bool", "is_error"),
        ("uint8", "dlc"),
        ("uint8[8]", "data"),
    ];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn negative_absolute_pressure_and_a_1e300_rad_command_are_implausible() {
        let ok = |s: &RigSample| s.implausible(&|_| false);
        assert_eq!(ok(&sample()), None);
        let mut s = sample();
        s.pressure_b = -2.0e3;
        let why = ok(&s).expect("a negative absolute pressure is damage");
        assert!(why.starts_with("pressure_b = -2e3 Pa"), "{why}");
        let mut s = sample();
        s.swash_angle_cmd = 1e300;
        let why = ok(&s).expect("a 1e300 rad command is damage");
        assert!(why.starts_with("swash_angle_cmd = 1e300 rad"), "{why}");
        let mut s = sample();
        s.pressure_a = 0.0; // vacuum is the lowest absolute pressure, not damage
        assert_eq!(ok(&s), None);
    }

    fn sample() -> RigSample {
        RigSample {
            header: Header::new(1_700_000_000_123_456_789, "rig"),
            swash_angle_cmd: 0.15,
            swash_angle: 0.149,
            shaft_speed: 157.0,
            shaft_torque: f64::NAN,
            pressure_a: 28e6,
            pressure_b: 0.5e6,
            flow_a: 1.2e-3,
            flow_b: -1.2e-3,
            servo_current: 3.5,
            servo_speed: 300.0,
            case_temperature: 323.15,
        }
    }

    #[test]
    fn time_from_and_to_nanos() {
        let t = Time::from_nanos(1_700_000_000_123_456_789);
        assert_eq!(
            t,
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        assert_eq!(t.to_nanos(), 1_700_000_000_123_456_789);
        assert_eq!(Time::from_nanos(0), Time::default());
        assert_eq!(Time::from_nanos(u64::MAX).sec, i32::MAX);
        assert_eq!(
            Time {
                sec: -2,
                nanosec: 300_000_000
            }
            .to_nanos(),
            0
        );
        for ns in [1u64, 999_999_999, 1_000_000_000, 2_147_483_647_999_999_999] {
            assert_eq!(Time::from_nanos(ns).to_nanos(), ns);
        }
    }

    #[test]
    fn encoding_starts_with_cdr_le_header_and_round_trips() {
        let msg = sample();
        let bytes = msg.encode().unwrap();
        assert_eq!(&bytes[..4], &CDR_LE_HEADER);
        let back = RigSample::decode(&bytes).unwrap();
        // NaN != NaN, so compare bit patterns via the encoding.
        assert_eq!(back.encode().unwrap(), bytes);
        assert!(back.shaft_torque.is_nan());
        assert_eq!(back.header, msg.header);
    }

    #[test]
    fn rig_sample_layout_is_the_ros2_one() {
        // header: sec(4) nanosec(4) frame_id len(4) "rig\0"(4) -> 16 bytes, already 8-aligned,
        // then 11 float64.
        let bytes = sample().encode().unwrap();
        assert_eq!(bytes.len(), 4 + 16 + 11 * 8);
        assert_eq!(&bytes[4..8], &1_700_000_000i32.to_le_bytes());
        assert_eq!(&bytes[12..16], &4u32.to_le_bytes());
        assert_eq!(&bytes[16..20], b"rig\0");
        assert_eq!(&bytes[20..28], &0.15f64.to_le_bytes());
    }

    #[test]
    fn alignment_is_counted_from_the_body() {
        // frame_id "" -> header is 4+4+4+1 = 13 bytes, so the first float64 is padded to 16.
        let msg = RigSample {
            header: Header::new(0, ""),
            swash_angle_cmd: 1.0,
            ..Default::default()
        };
        let bytes = msg.encode().unwrap();
        assert_eq!(&bytes[4 + 16..4 + 24], &1.0f64.to_le_bytes());
    }

    #[test]
    fn decode_errors_are_typed() {
        let bytes = sample().encode().unwrap();
        assert!(matches!(
            RigSample::decode(&[]),
            Err(DecodeError::NoEncapsulation { len: 0, .. })
        ));
        assert!(matches!(
            RigSample::decode(&bytes[..3]),
            Err(DecodeError::NoEncapsulation { .. })
        ));
        for cut in [4, 10, 20, bytes.len() - 1] {
            assert!(
                matches!(
                    RigSample::decode(&bytes[..cut]),
                    Err(DecodeError::Truncated { .. })
                ),
                "cut at {cut}"
            );
        }
        let mut bad = bytes.clone();
        bad[1] = 0x07; // XCDR2
        assert!(matches!(
            RigSample::decode(&bad),
            Err(DecodeError::UnsupportedEncapsulation { kind: 0x0007, .. })
        ));
        let mut long = bytes.clone();
        long.extend_from_slice(&[1, 2, 3]);
        assert!(matches!(
            RigSample::decode(&long),
            Err(DecodeError::TrailingBytes { extra: 3, .. })
        ));
        let mut padded = bytes.clone();
        padded.extend_from_slice(&[0, 0, 0, 0]);
        assert!(
            RigSample::decode(&padded).is_ok(),
            "zero padding is accepted"
        );

        let frame = CanFrame::new(Header::new(5, ""), 0x123, false, &[1, 2]);
        let mut fb = frame.encode().unwrap();
        let bool_at = fb.len() - 8 - 1 - 3; // is_rtr
        fb[bool_at] = 7;
        assert!(matches!(
            CanFrame::decode(&fb),
            Err(DecodeError::Invalid { .. })
        ));
    }

    #[test]
    fn big_endian_payloads_decode() {
        let msg = Residual {
            alarm_count: 7,
            pressure_a: 1.5,
            ..Default::default()
        };
        let mut be = vec![0x00, 0x00, 0x00, 0x00];
        cdr_encoding::to_writer::<_, byteorder::BigEndian, _>(&mut be, &msg).unwrap();
        assert_eq!(Residual::decode(&be).unwrap(), msg);
    }

    #[test]
    fn can_frame_new_keeps_at_most_eight_bytes() {
        let f = CanFrame::new(Header::default(), 0x18FF_0001, true, &[9; 12]);
        assert_eq!(f.dlc, 8);
        assert_eq!(f.data, [9; 8]);
        assert_eq!(CanFrame::decode(&f.encode().unwrap()).unwrap(), f);
    }
}
