//! The rig's signal set on CAN: which DBC messages carry which `RigSample` quantities, how
//! frames become samples ([`SampleAssembler`]), and how the twin's outputs, the emulated rig's
//! samples and protocol commands become frames ([`RigCodec`]).
//!
//! The code knows messages and signals **by name and by role only**; identifiers, lengths, bit
//! positions, byte orders, scalings, ranges, cycle times and NotAvailable values all come from
//! the DBC ([`super::dbc`]). Roles:
//! - transmitter `Rig` with a `SampleCounter` signal: a member of the **sample group** (in
//!   identifier order; the first is the group's first frame);
//! - transmitter `Rig` without `SampleCounter`: a **latest-value** message (slow signals);
//! - transmitter `Twin`: `TwinStatus`; messages with a `SampleCounter` are sent once per sample,
//!   the others every `GenMsgCycleTime` of sample time; names starting `TwinResidual` carry
//!   residuals, the others predictions;
//! - `RigCommand`: the protocol command frame.
//!
//! Signal names map onto message fields: `SwashAngleCmd` -> `swash_angle_cmd`, ... (the
//! `RigSample` field in CamelCase), `Alarm<Quantity>` -> the residual's alarm flag.

use super::dbc::{Database, DbcError, MessageDef};
use recordings::msgs::{Header, Residual, RigSample, TwinPrediction};

/// A classic CAN frame, independent of the socket layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawFrame {
    /// 11- or 29-bit identifier (no flag bits).
    pub id: u32,
    pub extended: bool,
    /// Data length, 0..=8.
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl RawFrame {
    /// A data frame (at most 8 bytes of `data` are kept).
    pub fn new(id: u32, extended: bool, data: &[u8]) -> RawFrame {
        let mut d = [0u8; 8];
        let n = data.len().min(8);
        d[..n].copy_from_slice(&data[..n]);
        RawFrame {
            id,
            extended,
            len: n as u8,
            data: d,
        }
    }
    /// The payload bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len.min(8))]
    }
}

/// The quantities of a `RigSample`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    SwashAngleCmd,
    SwashAngle,
    ShaftSpeed,
    ShaftTorque,
    PressureA,
    PressureB,
    FlowA,
    FlowB,
    ServoCurrent,
    ServoSpeed,
    CaseTemperature,
}

impl Quantity {
    /// All quantities, in `RigSample` order.
    pub const ALL: [Quantity; 11] = [
        Quantity::SwashAngleCmd,
        Quantity::SwashAngle,
        Quantity::ShaftSpeed,
        Quantity::ShaftTorque,
        Quantity::PressureA,
        Quantity::PressureB,
        Quantity::FlowA,
        Quantity::FlowB,
        Quantity::ServoCurrent,
        Quantity::ServoSpeed,
        Quantity::CaseTemperature,
    ];

    /// The DBC signal name of the quantity.
    pub fn signal_name(self) -> &'static str {
        match self {
            Quantity::SwashAngleCmd => "SwashAngleCmd",
            Quantity::SwashAngle => "SwashAngle",
            Quantity::ShaftSpeed => "ShaftSpeed",
            Quantity::ShaftTorque => "ShaftTorque",
            Quantity::PressureA => "PressureA",
            Quantity::PressureB => "PressureB",
            Quantity::FlowA => "FlowA",
            Quantity::FlowB => "FlowB",
            Quantity::ServoCurrent => "ServoCurrent",
            Quantity::ServoSpeed => "ServoSpeed",
            Quantity::CaseTemperature => "CaseTemperature",
        }
    }

    /// The `RigSample` field name.
    pub fn field_name(self) -> &'static str {
        match self {
            Quantity::SwashAngleCmd => "swash_angle_cmd",
            Quantity::SwashAngle => "swash_angle",
            Quantity::ShaftSpeed => "shaft_speed",
            Quantity::ShaftTorque => "shaft_torque",
            Quantity::PressureA => "pressure_a",
            Quantity::PressureB => "pressure_b",
            Quantity::FlowA => "flow_a",
            Quantity::FlowB => "flow_b",
            Quantity::ServoCurrent => "servo_current",
            Quantity::ServoSpeed => "servo_speed",
            Quantity::CaseTemperature => "case_temperature",
        }
    }

    fn from_signal(name: &str) -> Option<Quantity> {
        Quantity::ALL.into_iter().find(|q| q.signal_name() == name)
    }

    /// The value in a sample.
    pub fn get(self, s: &RigSample) -> f64 {
        match self {
            Quantity::SwashAngleCmd => s.swash_angle_cmd,
            Quantity::SwashAngle => s.swash_angle,
            Quantity::ShaftSpeed => s.shaft_speed,
            Quantity::ShaftTorque => s.shaft_torque,
            Quantity::PressureA => s.pressure_a,
            Quantity::PressureB => s.pressure_b,
            Quantity::FlowA => s.flow_a,
            Quantity::FlowB => s.flow_b,
            Quantity::ServoCurrent => s.servo_current,
            Quantity::ServoSpeed => s.servo_speed,
            Quantity::CaseTemperature => s.case_temperature,
        }
    }

    fn set(self, s: &mut RigSample, v: f64) {
        let f = match self {
            Quantity::SwashAngleCmd => &mut s.swash_angle_cmd,
            Quantity::SwashAngle => &mut s.swash_angle,
            Quantity::ShaftSpeed => &mut s.shaft_speed,
            Quantity::ShaftTorque => &mut s.shaft_torque,
            Quantity::PressureA => &mut s.pressure_a,
            Quantity::PressureB => &mut s.pressure_b,
            Quantity::FlowA => &mut s.flow_a,
            Quantity::FlowB => &mut s.flow_b,
            Quantity::ServoCurrent => &mut s.servo_current,
            Quantity::ServoSpeed => &mut s.servo_speed,
            Quantity::CaseTemperature => &mut s.case_temperature,
        };
        *f = v;
    }

    fn predicted(self, p: &TwinPrediction) -> f64 {
        match self {
            Quantity::SwashAngleCmd => p.swash_angle_cmd,
            Quantity::SwashAngle => p.swash_angle,
            Quantity::ShaftSpeed => p.shaft_speed,
            Quantity::ShaftTorque => p.shaft_torque,
            Quantity::PressureA => p.pressure_a,
            Quantity::PressureB => p.pressure_b,
            Quantity::FlowA => p.flow_a,
            Quantity::FlowB => p.flow_b,
            Quantity::ServoCurrent => p.servo_current,
            Quantity::ServoSpeed => p.servo_speed,
            Quantity::CaseTemperature => p.case_temperature,
        }
    }

    fn residual(self, r: &Residual) -> f64 {
        match self {
            Quantity::SwashAngle => r.swash_angle,
            Quantity::FlowA => r.flow_a,
            Quantity::FlowB => r.flow_b,
            Quantity::PressureA => r.pressure_a,
            Quantity::PressureB => r.pressure_b,
            Quantity::ShaftTorque => r.shaft_torque,
            Quantity::ServoCurrent => r.servo_current,
            Quantity::CaseTemperature => r.case_temperature,
            _ => f64::NAN,
        }
    }
}

/// A residual alarm flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Alarm {
    SwashAngle,
    Flow,
    Pressure,
    Current,
    Temperature,
}

impl Alarm {
    fn from_signal(name: &str) -> Option<Alarm> {
        Some(match name {
            "AlarmSwashAngle" => Alarm::SwashAngle,
            "AlarmFlow" => Alarm::Flow,
            "AlarmPressure" => Alarm::Pressure,
            "AlarmCurrent" => Alarm::Current,
            "AlarmTemperature" => Alarm::Temperature,
            _ => return None,
        })
    }
    fn get(self, r: &Residual) -> bool {
        match self {
            Alarm::SwashAngle => r.alarm_swash_angle,
            Alarm::Flow => r.alarm_flow,
            Alarm::Pressure => r.alarm_pressure,
            Alarm::Current => r.alarm_current,
            Alarm::Temperature => r.alarm_temperature,
        }
    }
}

/// What a signal means to the code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Rig(Quantity),
    Predicted(Quantity),
    Residual(Quantity),
    Alarm(Alarm),
    SampleCounter,
    SampleSequence,
    RigState,
    ProtocolSegment,
    TwinState,
    AlarmCount,
    Overruns,
    SamplesDropped,
    StepTimeMax,
    CommandCounter,
    Command,
    Protocol,
    Duration,
    /// A signal the code does not use: decoded into nothing, sent as NotAvailable.
    Unused,
}

/// The role of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Member `n` of the rig's sample group.
    RigGroup(usize),
    /// Rig message with slow signals (latest value used).
    RigLatest(usize),
    /// Twin message sent once per sample.
    TwinSample,
    /// Twin message sent every `GenMsgCycleTime` of sample time.
    TwinSlow,
    /// The twin's status message.
    TwinStatus,
    /// The protocol command.
    Command,
    /// Known to the DBC, no role for the code.
    Other,
}

#[derive(Debug, Clone)]
struct Plan {
    role: Role,
    slots: Vec<Slot>,
}

/// How a received frame relates to the DBC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameClass {
    /// An identifier the DBC does not know.
    Unknown,
    /// A known identifier with the wrong data length (not decoded).
    WrongLength { message: usize, expected: usize },
    /// A known message with the right length.
    Known { message: usize, role: Role },
}

/// A protocol command.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    pub counter: u8,
    pub kind: CommandKind,
    /// Protocol name (`flow-angle`, ...), for `Start`.
    pub protocol: Option<String>,
    /// Stop after this long, s (None: the whole protocol).
    pub duration_s: Option<f64>,
}

/// What a command asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    None,
    Start,
    Stop,
    /// A command value the DBC names but this program does not implement.
    Other(i64),
}

/// The twin's status values for the `TwinStatus` frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinStatusValues<'a> {
    /// `Starting`, `Running`, `Gap` or `Stopping` (the DBC's `TwinState` choices).
    pub state: &'a str,
    pub alarm_count: u64,
    pub overruns: u64,
    pub samples_dropped: u64,
    pub step_time_max_s: f64,
}

/// Errors of building the rig codec from a DBC.
#[derive(Debug, thiserror::Error)]
pub enum RigCodecError {
    #[error(transparent)]
    Dbc(#[from] DbcError),
    #[error("{origin}: {problem}")]
    Layout { origin: String, problem: String },
    #[error("{origin}: {what}")]
    Encode { origin: String, what: String },
}

/// The rig's signal set on CAN (see the module docs).
#[derive(Debug, Clone)]
pub struct RigCodec {
    db: Database,
    plans: Vec<Plan>,
    group: Vec<usize>,
    latest: Vec<usize>,
    twin_sample: Vec<usize>,
    twin_slow: Vec<usize>,
    twin_status: Option<usize>,
    command: Option<usize>,
    counter_modulus: u32,
    /// Bits of the `SampleSequence` signal (0: none).
    sequence_bits: u32,
    origin: String,
}

fn camel_to_kebab(s: &str) -> String {
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('-');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

impl RigCodec {
    /// Builds the codec from a DBC text (`origin` names it in errors).
    pub fn from_dbc(text: &str, origin: &str) -> Result<Self, RigCodecError> {
        let db = Database::parse(text, origin)?;
        Self::new(db, origin)
    }

    /// The codec of the DBC kept in the repository ([`super::DBC_TEXT`]).
    pub fn builtin() -> Result<Self, RigCodecError> {
        Self::from_dbc(super::DBC_TEXT, super::DBC_FILE_NAME)
    }

    /// Builds the codec from a loaded DBC.
    pub fn new(db: Database, origin: &str) -> Result<Self, RigCodecError> {
        Self::build(db, origin, false)
    }

    /// Like [`RigCodec::new`], but a `RigSample` field without a signal is allowed (the rig
    /// does not measure it; it decodes as NaN): for a rig's own DBC mapped onto our fields
    /// (`evdp import --dbc --map`).
    pub fn new_partial(db: Database, origin: &str) -> Result<Self, RigCodecError> {
        Self::build(db, origin, true)
    }

    fn build(db: Database, origin: &str, partial: bool) -> Result<Self, RigCodecError> {
        let layout = |problem: String| RigCodecError::Layout {
            origin: origin.into(),
            problem,
        };
        let mut order: Vec<usize> = (0..db.messages.len()).collect();
        order.sort_by_key(|&i| (db.messages[i].extended, db.messages[i].id));
        let mut plans: Vec<Plan> = db
            .messages
            .iter()
            .map(|_| Plan {
                role: Role::Other,
                slots: Vec::new(),
            })
            .collect();
        let (mut group, mut latest, mut twin_sample, mut twin_slow) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut twin_status, mut command) = (None, None);
        let mut counter_modulus = 0u32;
        let mut sequence_bits = 0u32;
        let mut seen = [0usize; 11];
        for &i in &order {
            let m = &db.messages[i];
            let tx = m.transmitter.as_deref().unwrap_or("");
            let has_counter = m.signal("SampleCounter").is_some();
            let role = if m.name == "RigCommand" {
                command = Some(i);
                Role::Command
            } else if tx == "Rig" && has_counter {
                group.push(i);
                Role::RigGroup(group.len() - 1)
            } else if tx == "Rig" {
                latest.push(i);
                Role::RigLatest(latest.len() - 1)
            } else if tx == "Twin" && m.name == "TwinStatus" {
                twin_status = Some(i);
                Role::TwinStatus
            } else if tx == "Twin" && has_counter {
                twin_sample.push(i);
                Role::TwinSample
            } else if tx == "Twin" {
                twin_slow.push(i);
                Role::TwinSlow
            } else {
                Role::Other
            };
            let residual = m.name.starts_with("TwinResidual");
            let slots = m
                .signals
                .iter()
                .map(|s| {
                    let q = Quantity::from_signal(&s.name);
                    match (role, s.name.as_str()) {
                        (_, "SampleCounter") => Slot::SampleCounter,
                        (Role::RigGroup(_), "SampleSequence") => Slot::SampleSequence,
                        (Role::RigGroup(_) | Role::RigLatest(_), "RigState") => Slot::RigState,
                        (Role::RigGroup(_) | Role::RigLatest(_), "ProtocolSegment") => {
                            Slot::ProtocolSegment
                        }
                        (Role::RigGroup(_) | Role::RigLatest(_), _) => {
                            q.map_or(Slot::Unused, Slot::Rig)
                        }
                        (Role::TwinStatus, "TwinState") => Slot::TwinState,
                        (Role::TwinStatus, "AlarmCount") => Slot::AlarmCount,
                        (Role::TwinStatus, "Overruns") => Slot::Overruns,
                        (Role::TwinStatus, "SamplesDropped") => Slot::SamplesDropped,
                        (Role::TwinStatus, "StepTimeMax") => Slot::StepTimeMax,
                        (Role::TwinSample | Role::TwinSlow, n)
                            if Alarm::from_signal(n).is_some() =>
                        {
                            Alarm::from_signal(n).map_or(Slot::Unused, Slot::Alarm)
                        }
                        (Role::TwinSample | Role::TwinSlow, _) if residual => {
                            q.map_or(Slot::Unused, Slot::Residual)
                        }
                        (Role::TwinSample | Role::TwinSlow, _) => {
                            q.map_or(Slot::Unused, Slot::Predicted)
                        }
                        (Role::Command, "CommandCounter") => Slot::CommandCounter,
                        (Role::Command, "Command") => Slot::Command,
                        (Role::Command, "Protocol") => Slot::Protocol,
                        (Role::Command, "Duration") => Slot::Duration,
                        _ => Slot::Unused,
                    }
                })
                .collect::<Vec<_>>();
            for (s, slot) in m.signals.iter().zip(&slots) {
                if let Slot::Rig(q) = slot {
                    seen[Quantity::ALL.iter().position(|x| x == q).unwrap_or(0)] += 1;
                }
                if *slot == Slot::SampleSequence {
                    sequence_bits = s.size;
                }
                if *slot == Slot::SampleCounter && matches!(role, Role::RigGroup(_)) {
                    let modulus = 1u32 << s.size.min(16);
                    if counter_modulus != 0 && counter_modulus != modulus {
                        return Err(layout(format!("message {}: SampleCounter has {} bits, other sample-group messages have {}", m.name, s.size, counter_modulus.trailing_zeros())));
                    }
                    counter_modulus = modulus;
                }
            }
            plans[i] = Plan { role, slots };
        }
        if group.is_empty() {
            return Err(layout(
                "no sample-group message (transmitter Rig with a SampleCounter signal)".into(),
            ));
        }
        if group.len() > 32 || latest.len() > 32 {
            return Err(layout("more than 32 rig messages in a role".into()));
        }
        for (q, n) in Quantity::ALL.iter().zip(seen) {
            if n > 1 || (n == 0 && !partial) {
                return Err(layout(format!(
                    "RigSample field `{}` needs exactly one signal `{}` in the rig's messages (transmitter Rig), found {n}",
                    q.field_name(),
                    q.signal_name()
                )));
            }
        }
        Ok(RigCodec {
            db,
            plans,
            group,
            latest,
            twin_sample,
            twin_slow,
            twin_status,
            command,
            counter_modulus,
            sequence_bits,
            origin: origin.into(),
        })
    }

    /// The loaded DBC.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// Number of distinct `SampleCounter` values (16 for a 4-bit counter).
    pub fn counter_modulus(&self) -> u32 {
        self.counter_modulus
    }

    /// The sample-group messages, in order.
    pub fn group_messages(&self) -> impl Iterator<Item = &MessageDef> {
        self.group.iter().filter_map(|&i| self.db.messages.get(i))
    }

    /// The rig's nominal sample period, s (`GenMsgCycleTime` of the group's first message).
    pub fn nominal_period_s(&self) -> Option<f64> {
        self.group
            .first()
            .and_then(|&i| self.db.messages[i].cycle_time_ms)
            .map(|ms| ms as f64 * 1e-3)
    }

    /// Longest cycle time of the latest-value messages, s.
    pub fn latest_period_s(&self) -> Option<f64> {
        self.latest
            .iter()
            .filter_map(|&i| self.db.messages[i].cycle_time_ms)
            .max()
            .map(|ms| ms as f64 * 1e-3)
    }

    /// Cycle time of the twin's slow frames, s (shortest of them; default 10 ms).
    pub fn twin_slow_period_s(&self) -> f64 {
        self.twin_slow
            .iter()
            .filter_map(|&i| self.db.messages[i].cycle_time_ms)
            .min()
            .map_or(0.01, |ms| ms as f64 * 1e-3)
    }

    /// Cycle time of the twin's status frame, s (default 100 ms).
    pub fn twin_status_period_s(&self) -> f64 {
        self.twin_status
            .and_then(|i| self.db.messages[i].cycle_time_ms)
            .map_or(0.1, |ms| ms as f64 * 1e-3)
    }

    /// The identifiers the twin may send when passive (its own prediction, residual and status
    /// frames), as (id, extended).
    pub fn twin_ids(&self) -> Vec<(u32, bool)> {
        self.twin_sample
            .iter()
            .chain(&self.twin_slow)
            .chain(self.twin_status.iter())
            .map(|&i| (self.db.messages[i].id, self.db.messages[i].extended))
            .collect()
    }

    /// The command message's identifier.
    pub fn command_id(&self) -> Option<(u32, bool)> {
        self.command
            .map(|i| (self.db.messages[i].id, self.db.messages[i].extended))
    }

    /// Classifies a received frame.
    pub fn classify(&self, f: &RawFrame) -> FrameClass {
        match self.db.index_of(f.id, f.extended) {
            None => FrameClass::Unknown,
            Some(i) => {
                let m = &self.db.messages[i];
                if usize::from(f.len) != m.size {
                    FrameClass::WrongLength {
                        message: i,
                        expected: m.size,
                    }
                } else {
                    FrameClass::Known {
                        message: i,
                        role: self.plans[i].role,
                    }
                }
            }
        }
    }

    /// Every signal of a known frame, decoded (name, SI value; NaN = NotAvailable).
    pub fn decode_signals(&self, f: &RawFrame) -> Option<(&MessageDef, Vec<(&str, f64)>)> {
        let m = self.db.message(f.id, f.extended)?;
        let v = m
            .signals
            .iter()
            .map(|s| (s.name.as_str(), s.decode(f.bytes())))
            .collect();
        Some((m, v))
    }

    fn blank(&self, i: usize) -> RawFrame {
        let m = &self.db.messages[i];
        let mut f = RawFrame {
            id: m.id,
            extended: m.extended,
            len: m.size as u8,
            data: [0; 8],
        };
        // every signal starts as NotAvailable (unused signals stay so)
        for s in &m.signals {
            s.encode(&mut f.data, f64::NAN);
        }
        f
    }

    fn fill(&self, i: usize, value: &dyn Fn(Slot) -> f64) -> RawFrame {
        let mut f = self.blank(i);
        let m = &self.db.messages[i];
        for (s, slot) in m.signals.iter().zip(&self.plans[i].slots) {
            if *slot != Slot::Unused {
                s.encode(&mut f.data, value(*slot));
            }
        }
        f
    }

    fn choice(&self, i: usize, signal: &str, name: &str) -> f64 {
        self.db.messages[i]
            .signal(signal)
            .and_then(|s| s.choice(name))
            .map_or(f64::NAN, |raw| raw as f64)
    }

    /// The twin's per-sample frames (prediction and residual with alarms) for the rig sample
    /// with counter `counter`.
    pub fn twin_sample_frames(
        &self,
        counter: u8,
        p: &TwinPrediction,
        r: &Residual,
        out: &mut Vec<RawFrame>,
    ) {
        for &i in &self.twin_sample {
            out.push(self.fill(i, &|slot| twin_value(slot, counter, p, r)));
        }
    }

    /// The twin's slow frames (sent every [`twin_slow_period_s`](Self::twin_slow_period_s)).
    pub fn twin_slow_frames(&self, p: &TwinPrediction, r: &Residual, out: &mut Vec<RawFrame>) {
        for &i in &self.twin_slow {
            out.push(self.fill(i, &|slot| twin_value(slot, 0, p, r)));
        }
    }

    /// The twin's status frame.
    pub fn twin_status_frame(&self, st: &TwinStatusValues<'_>) -> Option<RawFrame> {
        let i = self.twin_status?;
        let state = self.choice(i, "TwinState", st.state);
        Some(self.fill(i, &|slot| match slot {
            Slot::TwinState => state,
            Slot::AlarmCount => st.alarm_count as f64,
            Slot::Overruns => st.overruns as f64,
            Slot::SamplesDropped => st.samples_dropped as f64,
            Slot::StepTimeMax => st.step_time_max_s,
            _ => f64::NAN,
        }))
    }

    /// The rig's sample-group frames for `s`, the `index`-th sample of the run (what the rig
    /// sends every sample), in order. `state` is a `RigState` choice name (`Idle`, `Running`,
    /// `Fault`).
    pub fn rig_group_frames(
        &self,
        s: &RigSample,
        index: u64,
        state: &str,
        segment: Option<u8>,
        out: &mut Vec<RawFrame>,
    ) {
        let counter = (index % u64::from(self.counter_modulus.max(1))) as f64;
        let sequence = (index % (1 << self.sequence_bits.min(52))) as f64;
        for &i in &self.group {
            let st = self.choice(i, "RigState", state);
            out.push(self.fill(i, &|slot| match slot {
                Slot::Rig(q) => q.get(s),
                Slot::SampleCounter => counter,
                Slot::SampleSequence => sequence,
                Slot::RigState => st,
                Slot::ProtocolSegment => segment.map_or(f64::NAN, f64::from),
                _ => f64::NAN,
            }));
        }
    }

    /// The rig's latest-value frames for `s` (slow signals).
    pub fn rig_latest_frames(&self, s: &RigSample, out: &mut Vec<RawFrame>) {
        for &i in &self.latest {
            out.push(self.fill(i, &|slot| match slot {
                Slot::Rig(q) => q.get(s),
                _ => f64::NAN,
            }));
        }
    }

    /// Encodes a protocol command. Errors name the value the DBC does not know.
    pub fn command_frame(&self, c: &Command) -> Result<RawFrame, RigCodecError> {
        let enc = |what: String| RigCodecError::Encode {
            origin: self.origin.clone(),
            what,
        };
        let i = self
            .command
            .ok_or_else(|| enc("the DBC has no RigCommand message".into()))?;
        let kind = match c.kind {
            CommandKind::None => "None",
            CommandKind::Start => "Start",
            CommandKind::Stop => "Stop",
            CommandKind::Other(_) => return Err(enc("cannot send an unnamed command".into())),
        };
        let kind_raw = self.choice(i, "Command", kind);
        if kind_raw.is_nan() {
            return Err(enc(format!("RigCommand.Command has no choice `{kind}`")));
        }
        let proto_raw = match &c.protocol {
            None => f64::NAN,
            Some(p) => {
                let m = &self.db.messages[i];
                let s = m
                    .signal("Protocol")
                    .ok_or_else(|| enc("RigCommand has no Protocol signal".into()))?;
                let raw = s
                    .choices
                    .iter()
                    .find(|(_, n)| camel_to_kebab(n) == *p)
                    .map(|(v, _)| *v)
                    .ok_or_else(|| {
                        enc(format!(
                            "protocol `{p}`: the DBC's RigCommand.Protocol knows {}",
                            s.choices
                                .iter()
                                .map(|(_, n)| camel_to_kebab(n))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ))
                    })?;
                raw as f64
            }
        };
        Ok(self.fill(i, &|slot| match slot {
            Slot::CommandCounter => f64::from(c.counter),
            Slot::Command => kind_raw,
            Slot::Protocol => proto_raw,
            Slot::Duration => c.duration_s.unwrap_or(0.0),
            _ => f64::NAN,
        }))
    }

    /// Decodes a protocol command frame (None for other frames or a wrong length).
    pub fn decode_command(&self, f: &RawFrame) -> Option<Command> {
        let FrameClass::Known {
            message,
            role: Role::Command,
        } = self.classify(f)
        else {
            return None;
        };
        let m = &self.db.messages[message];
        let mut c = Command {
            counter: 0,
            kind: CommandKind::None,
            protocol: None,
            duration_s: None,
        };
        for (s, slot) in m.signals.iter().zip(&self.plans[message].slots) {
            let raw = s.raw(f.bytes());
            match slot {
                Slot::CommandCounter => c.counter = raw as u8,
                Slot::Command => {
                    c.kind = match s.choice_name(raw) {
                        Some("None") => CommandKind::None,
                        Some("Start") => CommandKind::Start,
                        Some("Stop") => CommandKind::Stop,
                        _ => CommandKind::Other(raw),
                    }
                }
                Slot::Protocol => c.protocol = s.choice_name(raw).map(camel_to_kebab),
                Slot::Duration => {
                    let d = s.physical(raw);
                    c.duration_s = if d.is_finite() && d > 0.0 {
                        Some(d)
                    } else {
                        None
                    };
                }
                _ => {}
            }
        }
        Some(c)
    }

    /// The rig's state and protocol segment in a group frame, if it carries them.
    pub fn rig_state(&self, f: &RawFrame) -> Option<(Option<String>, Option<u8>)> {
        let FrameClass::Known {
            message,
            role: Role::RigGroup(_),
        } = self.classify(f)
        else {
            return None;
        };
        let m = &self.db.messages[message];
        let mut state = None;
        let mut seg = None;
        for (s, slot) in m.signals.iter().zip(&self.plans[message].slots) {
            match slot {
                Slot::RigState => state = s.choice_name(s.raw(f.bytes())).map(str::to_string),
                Slot::ProtocolSegment => {
                    let v = s.decode(f.bytes());
                    seg = if v.is_finite() { Some(v as u8) } else { None };
                }
                _ => {}
            }
        }
        if state.is_none() && seg.is_none() {
            return None;
        }
        Some((state, seg))
    }
}

fn twin_value(slot: Slot, counter: u8, p: &TwinPrediction, r: &Residual) -> f64 {
    match slot {
        Slot::SampleCounter => f64::from(counter),
        Slot::Predicted(q) => q.predicted(p),
        Slot::Residual(q) => q.residual(r),
        Slot::Alarm(a) => {
            if a.get(r) {
                1.0
            } else {
                0.0
            }
        }
        _ => f64::NAN,
    }
}

/// Counters of a [`SampleAssembler`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AssemblerStats {
    /// Samples emitted.
    pub samples: u64,
    /// Samples missing: counter jumps, resolved against the time between samples (so gaps of
    /// more than a counter period are counted too).
    pub missing: u64,
    /// Groups abandoned incomplete (a frame of the group was lost).
    pub incomplete_groups: u64,
    /// Frames that repeated a frame of the current group.
    pub duplicates: u64,
    /// Samples held back while waiting for the first latest-value frames.
    pub waiting: u64,
    /// Complete samples not newer than the last one by their sequence number (delivered late:
    /// the kernel reordered frames, as vcan can when a sender moves between CPUs, or a
    /// repeated group): counted, not emitted; a late sample already counted as missing is taken
    /// off `missing`.
    pub late: u64,
}

/// One assembled sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Assembled {
    /// stamp = kernel receive time of the group's first frame (made strictly increasing).
    pub sample: RigSample,
    pub counter: u8,
    /// Kernel receive time of the frame that completed the group, ns.
    pub completed_rx_ns: u64,
    /// Samples missing between the previous sample and this one.
    pub missing_before: u64,
}

#[derive(Debug, Clone)]
struct Group {
    counter: u8,
    sequence: Option<u64>,
    mask: u32,
    sample: RigSample,
    first_rx_ns: u64,
    /// Receive time of the group's first frame, whichever it was, ns.
    created_rx_ns: u64,
    have_first: bool,
}

/// Frames -> samples (see [`super`] for the rules).
#[derive(Debug, Clone)]
pub struct SampleAssembler {
    full_mask: u32,
    latest_mask: u32,
    latest_seen: u32,
    latest: RigSample,
    current: Option<Group>,
    last_counter: Option<u8>,
    last_sequence: Option<u64>,
    sequence_modulus: u64,
    last_stamp_ns: u64,
    period_est_s: Option<f64>,
    run_sum_s: f64,
    run_n: u32,
    first_group_rx_ns: Option<u64>,
    hold_ns: u64,
    modulus: u32,
    stats: AssemblerStats,
    frame_id: String,
    /// See [`SampleAssembler::mark_boundary`].
    boundary_ns: u64,
}

fn nan_sample() -> RigSample {
    RigSample {
        header: Header::default(),
        swash_angle_cmd: f64::NAN,
        swash_angle: f64::NAN,
        shaft_speed: f64::NAN,
        shaft_torque: f64::NAN,
        pressure_a: f64::NAN,
        pressure_b: f64::NAN,
        flow_a: f64::NAN,
        flow_b: f64::NAN,
        servo_current: f64::NAN,
        servo_speed: f64::NAN,
        case_temperature: f64::NAN,
    }
}

impl SampleAssembler {
    /// An assembler for `codec`'s sample group. Samples are held back until every latest-value
    /// message has been seen once, for at most 10 of their cycle times (default 1 s) after the
    /// first group.
    pub fn new(codec: &RigCodec) -> Self {
        let full_mask = if codec.group.len() >= 32 {
            u32::MAX
        } else {
            (1u32 << codec.group.len()) - 1
        };
        let latest_mask = if codec.latest.len() >= 32 {
            u32::MAX
        } else {
            (1u32 << codec.latest.len()) - 1
        };
        let hold_s = codec.latest_period_s().map_or(1.0, |p| 10.0 * p);
        SampleAssembler {
            full_mask,
            latest_mask,
            latest_seen: 0,
            latest: nan_sample(),
            current: None,
            last_counter: None,
            last_sequence: None,
            sequence_modulus: if codec.sequence_bits > 0 {
                1u64 << codec.sequence_bits.min(52)
            } else {
                0
            },
            last_stamp_ns: 0,
            period_est_s: codec.nominal_period_s(),
            run_sum_s: 0.0,
            run_n: 0,
            first_group_rx_ns: None,
            hold_ns: (hold_s * 1e9) as u64,
            modulus: codec.counter_modulus.max(1),
            stats: AssemblerStats::default(),
            frame_id: "evdp_rig".into(),
            boundary_ns: 0,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> AssemblerStats {
        self.stats
    }

    /// Estimated sample period, s (from the intervals between consecutive samples).
    pub fn period_s(&self) -> Option<f64> {
        self.period_est_s
    }

    /// Follows the rig's actual rate (it may differ from the DBC's cycle time): the mean
    /// interval over runs of 64 consecutive samples (no counter gap; or a run of at least 16
    /// that a gap ends), so a sender that bunches
    /// its frames (catching up after a stall) still averages to its true rate.
    fn observe_period(&mut self, dt: f64) {
        self.run_sum_s += dt;
        self.run_n += 1;
        if self.run_n >= 64 {
            self.period_est_s = Some(self.run_sum_s / self.run_n as f64);
            self.run_sum_s = 0.0;
            self.run_n = 0;
        }
    }

    /// A link problem at `at_ns` (the interface went down or away, bus-off): frames received
    /// after it never complete a group begun at or before it. (Not for a mere pause of the
    /// rig: a slow sender's frames may be far apart.)
    pub fn mark_boundary(&mut self, at_ns: u64) {
        self.boundary_ns = self.boundary_ns.max(at_ns);
    }

    /// Forgets the counter history (after a reported gap: the next sample's missing count is
    /// then the caller's to estimate).
    pub fn reset_sequence(&mut self) {
        self.last_counter = None;
        self.last_sequence = None;
        self.current = None;
    }

    /// Feeds one known rig frame (`message` and `role` from [`RigCodec::classify`]) received at
    /// `rx_ns`; returns a sample when the frame completes a group.
    pub fn feed(
        &mut self,
        codec: &RigCodec,
        message: usize,
        f: &RawFrame,
        rx_ns: u64,
    ) -> Option<Assembled> {
        let plan = codec.plans.get(message)?;
        let m = codec.db.messages.get(message)?;
        match plan.role {
            Role::RigLatest(n) => {
                for (s, slot) in m.signals.iter().zip(&plan.slots) {
                    if let Slot::Rig(q) = slot {
                        q.set(&mut self.latest, s.decode(f.bytes()));
                    }
                }
                self.latest_seen |= 1 << n;
                None
            }
            Role::RigGroup(n) => {
                let counter = m
                    .signals
                    .iter()
                    .zip(&plan.slots)
                    .find(|(_, slot)| **slot == Slot::SampleCounter)
                    .map_or(0, |(s, _)| s.raw(f.bytes()) as u8);
                // a group begun before a link problem is not completed by frames after it
                // (they belong to a later group whose counter aliases)
                let b = self.boundary_ns;
                if let Some(g) = &self.current {
                    if g.counter != counter || (g.created_rx_ns <= b && rx_ns > b) {
                        self.stats.incomplete_groups += 1;
                        self.current = None;
                    }
                }
                let g = self.current.get_or_insert_with(|| Group {
                    counter,
                    sequence: None,
                    mask: 0,
                    sample: nan_sample(),
                    first_rx_ns: rx_ns,
                    created_rx_ns: rx_ns,
                    have_first: false,
                });
                if g.mask & (1 << n) != 0 {
                    self.stats.duplicates += 1;
                }
                g.mask |= 1 << n;
                if n == 0 && !g.have_first {
                    g.first_rx_ns = rx_ns;
                    g.have_first = true;
                }
                for (s, slot) in m.signals.iter().zip(&plan.slots) {
                    match slot {
                        Slot::Rig(q) => q.set(&mut g.sample, s.decode(f.bytes())),
                        Slot::SampleSequence => g.sequence = Some(s.bits(f.bytes())),
                        _ => {}
                    }
                }
                if g.mask != self.full_mask {
                    return None;
                }
                let g = self.current.take()?;
                self.complete(g, rx_ns, codec)
            }
            _ => None,
        }
    }

    fn complete(&mut self, g: Group, rx_ns: u64, codec: &RigCodec) -> Option<Assembled> {
        let first = *self.first_group_rx_ns.get_or_insert(g.first_rx_ns);
        if self.latest_seen != self.latest_mask
            && g.first_rx_ns.saturating_sub(first) < self.hold_ns
        {
            self.stats.waiting += 1;
            return None;
        }
        let mut sample = g.sample;
        for &i in &codec.latest {
            for slot in &codec.plans[i].slots {
                if let Slot::Rig(q) = slot {
                    q.set(&mut sample, q.get(&self.latest));
                }
            }
        }
        let stamp = if self.last_stamp_ns == 0 {
            g.first_rx_ns
        } else {
            g.first_rx_ns.max(self.last_stamp_ns + 1)
        };
        let mut missing = 0u64;
        if let (Some(seq), Some(last_seq), true) =
            (g.sequence, self.last_sequence, self.sequence_modulus > 0)
        {
            // exact: the 16-bit sequence number
            let m = self.sequence_modulus;
            let ahead = (seq + m - last_seq) % m;
            let dt = (stamp - self.last_stamp_ns) as f64 * 1e-9;
            if (ahead == 0 || ahead > m / 2) && dt < 1.0 {
                // not newer than the last sample, and right after it: late (or repeated), not
                // a new sample (a loss of more than half the sequence takes much longer)
                self.stats.late += 1;
                if ahead != 0 {
                    self.stats.missing = self.stats.missing.saturating_sub(1);
                }
                return None;
            }
            missing = (ahead + m - 1) % m;
            if missing == 0 && dt > 0.0 {
                self.observe_period(dt);
            }
        } else if let Some(last) = self.last_counter {
            let m = u64::from(self.modulus);
            let cgap = (u64::from(g.counter) + m - u64::from(last) - 1) % m;
            let dt = (stamp - self.last_stamp_ns) as f64 * 1e-9;
            missing = cgap;
            if let Some(p) = self.period_est_s {
                // counter aliasing: the true count is cgap + k * modulus; take the k closest to
                // the time elapsed
                let k = ((dt / p - 1.0 - cgap as f64) / m as f64).round();
                if k > 0.0 {
                    missing += (k as u64) * m;
                }
            }
            if cgap == 0 && dt > 0.0 {
                self.observe_period(dt);
            } else {
                // a run of consecutive samples ends at a gap: long enough, it is an estimate
                if self.run_n >= 16 {
                    self.period_est_s = Some(self.run_sum_s / f64::from(self.run_n));
                }
                self.run_sum_s = 0.0;
                self.run_n = 0;
            }
        }
        self.stats.missing += missing;
        self.stats.samples += 1;
        self.last_counter = Some(g.counter);
        self.last_sequence = g.sequence;
        self.last_stamp_ns = stamp;
        sample.header = Header::new(stamp, self.frame_id.clone());
        Some(Assembled {
            sample,
            counter: g.counter,
            completed_rx_ns: rx_ns,
            missing_before: missing,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn codec() -> RigCodec {
        RigCodec::builtin().expect("the repository DBC builds a codec")
    }

    fn sample(t_ns: u64) -> RigSample {
        RigSample {
            header: Header::new(t_ns, "x"),
            swash_angle_cmd: 0.15,
            swash_angle: 0.1492,
            shaft_speed: 733.0,
            shaft_torque: f64::NAN,
            pressure_a: 3.5e6,
            pressure_b: 0.5e6,
            flow_a: 8.3e-5,
            flow_b: -8.1e-5,
            servo_current: 1.25,
            servo_speed: -12.5,
            case_temperature: 313.15,
        }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a.is_nan() && b.is_nan()) || (a - b).abs() <= tol
    }

    #[test]
    fn builtin_dbc_roles() {
        let c = codec();
        let names: Vec<&str> = c.group_messages().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["RigAngle", "RigHydraulic", "RigDrive"]);
        assert_eq!(c.counter_modulus(), 16);
        assert_eq!(c.nominal_period_s(), Some(1e-3));
        assert_eq!(c.latest_period_s(), Some(0.1));
        assert_eq!(c.twin_slow_period_s(), 0.01);
        assert_eq!(c.twin_ids().len(), 5);
        assert_eq!(c.command_id(), Some((0x80, false)));
    }

    #[test]
    fn group_frames_assemble_into_the_sample() {
        let c = codec();
        let mut a = SampleAssembler::new(&c);
        let mut frames = Vec::new();
        let s = sample(1_000_000_000);
        c.rig_latest_frames(&s, &mut frames);
        c.rig_group_frames(&s, 5, "Running", Some(2), &mut frames);
        let mut out = None;
        for (k, f) in frames.iter().enumerate() {
            let FrameClass::Known { message, .. } = c.classify(f) else {
                panic!("known")
            };
            let r = a.feed(&c, message, f, 1_000_000_000 + 100 * k as u64);
            if k + 1 < frames.len() {
                assert!(r.is_none());
            } else {
                out = r;
            }
        }
        let got = out.expect("complete group");
        assert_eq!(got.counter, 5);
        assert_eq!(
            got.sample.header.stamp.to_nanos(),
            1_000_000_100,
            "stamped by the first group frame"
        );
        for q in Quantity::ALL {
            let m = c
                .database()
                .messages
                .iter()
                .flat_map(|m| m.signals.iter())
                .find(|x| x.name == q.signal_name())
                .expect("signal");
            assert!(
                close(q.get(&got.sample), q.get(&s), 0.5 * m.factor + 1e-12),
                "{q:?}: {} vs {}",
                q.get(&got.sample),
                q.get(&s)
            );
        }
        assert!(got.sample.shaft_torque.is_nan(), "NotAvailable -> NaN");
        assert_eq!(
            c.rig_state(&frames[3]),
            Some((Some("Running".into()), Some(2)))
        );
    }

    #[test]
    fn missing_frames_and_counter_gaps_are_counted() {
        let c = codec();
        let mut a = SampleAssembler::new(&c);
        let mut lat = Vec::new();
        c.rig_latest_frames(&sample(0), &mut lat);
        let FrameClass::Known { message, .. } = c.classify(&lat[0]) else {
            panic!()
        };
        a.feed(&c, message, &lat[0], 1);
        let mut emitted = 0;
        let period = 1_000_000u64;
        // 60 samples; #10's middle frame lost, #20..=54 lost entirely (more than a counter
        // period: 35 samples)
        for k in 0..60u64 {
            if (20..55).contains(&k) {
                continue;
            }
            let mut fr = Vec::new();
            c.rig_group_frames(&sample(k * period), k, "Running", None, &mut fr);
            for (j, f) in fr.iter().enumerate() {
                if k == 10 && j == 1 {
                    continue;
                }
                let FrameClass::Known { message, .. } = c.classify(f) else {
                    panic!()
                };
                if a.feed(&c, message, f, 10 + k * period + j as u64 * 100)
                    .is_some()
                {
                    emitted += 1;
                }
            }
        }
        let st = a.stats();
        assert_eq!(emitted, 60 - 35 - 1);
        assert_eq!(st.samples, emitted);
        assert_eq!(st.incomplete_groups, 1);
        assert_eq!(st.missing, 36, "{st:?}");
    }

    #[test]
    fn the_period_follows_the_rig_rate_and_ignores_bunching() {
        // with the DBC's SampleSequence, and without it (counter + time between samples)
        let without = crate::can::DBC_TEXT.replace(
            " SG_ SampleSequence : 48|16@1+ (1,0) [0|65535] \"\" Twin\n",
            "",
        );
        assert_ne!(without, crate::can::DBC_TEXT);
        period_and_loss(codec());
        period_and_loss(
            RigCodec::from_dbc(&without, "no-sequence.dbc").expect("codec without SampleSequence"),
        );
    }

    fn period_and_loss(c: RigCodec) {
        let mut a = SampleAssembler::new(&c);
        let mut lat = Vec::new();
        c.rig_latest_frames(&sample(0), &mut lat);
        let FrameClass::Known { message, .. } = c.classify(&lat[0]) else {
            panic!()
        };
        a.feed(&c, message, &lat[0], 1);
        // 4 ms rig (250 Hz), frames arriving in bunches of 8 samples 50 us apart
        let mut t = 1_000u64;
        let mut k = 0u64;
        let feed = |a: &mut SampleAssembler, k: u64, t: u64| {
            let mut fr = Vec::new();
            c.rig_group_frames(&sample(0), k, "Running", None, &mut fr);
            for f in &fr {
                let FrameClass::Known { message, .. } = c.classify(f) else {
                    panic!()
                };
                a.feed(&c, message, f, t);
            }
        };
        for burst in 0..40u64 {
            for j in 0..8u64 {
                feed(&mut a, k, t + j * 50_000);
                k += 1;
            }
            t = 1_000 + (burst + 1) * 8 * 4_000_000;
        }
        let p = a.period_s().expect("estimate");
        assert!((p / 4e-3 - 1.0).abs() < 0.05, "period {p}");
        // then a 1 s loss (250 samples): counted from the time, not only the counter
        let before = a.stats().missing;
        let t_end = t - 8 * 4_000_000 + 7 * 50_000;
        feed(&mut a, k + 250, t_end + 251 * 4_000_000);
        let missed = a.stats().missing - before;
        assert!((missed as i64 - 250).abs() <= 8, "missed {missed}");
    }

    #[test]
    fn samples_wait_for_the_slow_frames_then_go_without() {
        let c = codec();
        let mut a = SampleAssembler::new(&c);
        let mut n = 0;
        for k in 0..1200u64 {
            let mut fr = Vec::new();
            c.rig_group_frames(&sample(0), k, "Running", None, &mut fr);
            for f in &fr {
                let FrameClass::Known { message, .. } = c.classify(f) else {
                    panic!()
                };
                if let Some(s) = a.feed(&c, message, f, 1 + k * 1_000_000) {
                    assert!(s.sample.case_temperature.is_nan());
                    n += 1;
                }
            }
        }
        assert_eq!(a.stats().waiting, 1000, "held back for 10 x 100 ms");
        assert_eq!(n, 200);
    }

    #[test]
    fn wrong_length_and_unknown_frames_are_classified() {
        let c = codec();
        assert_eq!(
            c.classify(&RawFrame::new(0x7ff, false, &[1, 2])),
            FrameClass::Unknown
        );
        assert_eq!(
            c.classify(&RawFrame::new(0x100, true, &[0; 8])),
            FrameClass::Unknown,
            "extended id 0x100 is another frame"
        );
        assert!(matches!(
            c.classify(&RawFrame::new(0x100, false, &[0; 4])),
            FrameClass::WrongLength { expected: 8, .. }
        ));
    }

    #[test]
    fn twin_frames_carry_prediction_residual_and_alarms() {
        let c = codec();
        let p = TwinPrediction {
            swash_angle: 0.1,
            flow_a: 1e-4,
            flow_b: -1e-4,
            servo_current: 2.0,
            pressure_a: 3.5e6,
            pressure_b: 0.5e6,
            shaft_torque: 5.0,
            case_temperature: 320.0,
            ..Default::default()
        };
        let r = Residual {
            swash_angle: 1e-3,
            flow_a: 2e-6,
            alarm_flow: true,
            servo_current: f64::NAN,
            ..Default::default()
        };
        let mut out = Vec::new();
        c.twin_sample_frames(9, &p, &r, &mut out);
        assert_eq!(out.len(), 2);
        let (m, v) = c.decode_signals(&out[0]).expect("known");
        assert_eq!(m.name, "TwinPrediction");
        let get = |v: &[(&str, f64)], n: &str| v.iter().find(|x| x.0 == n).map(|x| x.1).expect(n);
        assert_eq!(get(&v, "SampleCounter"), 9.0);
        assert!(close(get(&v, "SwashAngle"), 0.1, 1.25e-5));
        let (_, v) = c.decode_signals(&out[1]).expect("known");
        assert_eq!(get(&v, "AlarmFlow"), 1.0);
        assert_eq!(get(&v, "AlarmSwashAngle"), 0.0);
        assert!(get(&v, "ServoCurrent").is_nan());
        assert!(close(get(&v, "FlowA"), 2e-6, 5e-8));
        out.clear();
        c.twin_slow_frames(&p, &r, &mut out);
        assert_eq!(out.len(), 2);
        let st = c
            .twin_status_frame(&TwinStatusValues {
                state: "Gap",
                alarm_count: 3,
                overruns: 70_000,
                samples_dropped: 12,
                step_time_max_s: 4.2e-5,
            })
            .expect("status"); // 10 us resolution
        let (_, v) = c.decode_signals(&st).expect("known");
        assert_eq!(get(&v, "TwinState"), 2.0);
        assert_eq!(get(&v, "Overruns"), 65535.0, "saturates");
        assert!(close(get(&v, "StepTimeMax"), 4.0e-5, 1e-12));
    }

    #[test]
    fn commands_round_trip_and_unknown_protocols_are_named() {
        let c = codec();
        let cmd = Command {
            counter: 7,
            kind: CommandKind::Start,
            protocol: Some("frequency-sweep".into()),
            duration_s: Some(12.5),
        };
        let f = c.command_frame(&cmd).expect("encode");
        assert_eq!(c.decode_command(&f), Some(cmd));
        let stop = Command {
            counter: 8,
            kind: CommandKind::Stop,
            protocol: None,
            duration_s: None,
        };
        assert_eq!(
            c.decode_command(&c.command_frame(&stop).expect("encode"))
                .map(|x| x.kind),
            Some(CommandKind::Stop)
        );
        let e = c
            .command_frame(&Command {
                protocol: Some("warp".into()),
                ..stop
            })
            .expect_err("unknown")
            .to_string();
        assert!(e.contains("warp") && e.contains("flow-angle"), "{e}");
    }

    #[test]
    fn burst_losses_over_many_sequence_wraps_are_counted_exactly() {
        use rand::{Rng, SeedableRng};
        let c = codec();
        let mut asm = SampleAssembler::new(&c);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut frames = Vec::new();
        let n = 300_000u64;
        let (mut lost_frames, mut t) = (0u64, 1_000_000_000u64);
        let mut drop_left = 0u32;
        for k in 0..n {
            frames.clear();
            if k % 100 == 0 {
                c.rig_latest_frames(&sample(t), &mut frames);
            }
            c.rig_group_frames(&sample(t), k, "Running", Some(0), &mut frames);
            for f in &frames {
                t += 333_000;
                if drop_left == 0 && rng.gen_bool(2e-4) {
                    drop_left = rng.gen_range(1..200);
                }
                if drop_left > 0 {
                    drop_left -= 1;
                    lost_frames += 1;
                    continue;
                }
                let FrameClass::Known { message, .. } = c.classify(f) else {
                    panic!("known")
                };
                let _ = asm.feed(&c, message, f, t);
            }
        }
        let st = asm.stats();
        assert!(lost_frames > 1000, "{lost_frames}");
        assert!(
            st.samples + st.missing <= n && st.samples + st.missing + 2 >= n,
            "{st:?} for {n} samples sent, {lost_frames} frames lost"
        );
    }

    #[test]
    fn a_reordered_sample_is_late_not_65535_missing() {
        let c = codec();
        let mut asm = SampleAssembler::new(&c);
        let mut groups = Vec::new();
        for k in 0..6u64 {
            let mut f = Vec::new();
            if k == 0 {
                c.rig_latest_frames(&sample(1), &mut f);
            }
            c.rig_group_frames(&sample(1), k, "Running", Some(0), &mut f);
            groups.push(f);
        }
        // delivered 0, 1, 3, 2, 4, 5: sample 2 arrives after 3
        let mut out = Vec::new();
        let mut t = 1_000_000_000u64;
        for k in [0usize, 1, 3, 2, 4, 5] {
            for f in &groups[k] {
                t += 1000;
                let FrameClass::Known { message, .. } = c.classify(f) else {
                    panic!("known")
                };
                if let Some(a) = asm.feed(&c, message, f, t) {
                    out.push((a.counter, a.missing_before));
                }
            }
        }
        assert_eq!(out, [(0, 0), (1, 0), (3, 1), (4, 0), (5, 0)]);
        let st = asm.stats();
        assert_eq!((st.samples, st.missing, st.late), (5, 0, 1), "{st:?}");
    }

    #[test]
    fn frames_across_a_link_problem_do_not_make_one_sample_even_when_counters_alias() {
        let c = codec();
        let mut asm = SampleAssembler::new(&c);
        let group = |k: u64| {
            let mut f = Vec::new();
            if k == 0 {
                c.rig_latest_frames(&sample(1), &mut f);
            }
            c.rig_group_frames(&sample(1), k, "Running", Some(0), &mut f);
            f
        };
        let mut out = Vec::new();
        let mut feed = |asm: &mut SampleAssembler, f: &RawFrame, t: u64| {
            let FrameClass::Known { message, .. } = c.classify(f) else {
                panic!("known")
            };
            if let Some(a) = asm.feed(&c, message, f, t) {
                out.push((
                    a.counter,
                    a.missing_before,
                    a.sample.header.stamp.to_nanos(),
                ));
            }
        };
        let mut t = 1_000_000_000u64;
        for k in 0..4 {
            for f in &group(k) {
                t += 1000;
                feed(&mut asm, f, t);
            }
            t += 1_000_000;
        }
        // RigAngle of sample 4, the link goes down for 1 s; after it, RigHydraulic and RigDrive
        // of sample 20 (same counter, 20 % 16 = 4), then sample 21
        let g4 = group(4);
        feed(&mut asm, &g4[0], t);
        asm.mark_boundary(t + 1000); // the receiver saw the link go down
        let t_up = t + 1_000_000_000;
        let g20 = group(20);
        feed(&mut asm, &g20[1], t_up);
        feed(&mut asm, &g20[2], t_up + 1000);
        for f in &group(21) {
            feed(&mut asm, f, t_up + 1_000_000);
        }
        let counters: Vec<u8> = out.iter().map(|x| x.0).collect();
        assert_eq!(counters, [0, 1, 2, 3, 5], "{out:?}");
        assert_eq!(out[4].1, 17, "samples 4..=20 missing: {out:?}");
        assert!(out[4].2 >= t_up, "stamped after the gap: {out:?}");
        assert!(asm.stats().incomplete_groups >= 1);
    }
}
