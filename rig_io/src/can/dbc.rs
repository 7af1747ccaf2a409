//! A generic DBC codec: the [`can_dbc`] parse of a DBC file turned into per-signal bit layouts
//! and scalings, with decode (frame bytes -> SI value) and encode (SI value -> frame bytes).
//!
//! Nothing about the rig is known here; [`super::rig`] maps the rig's messages and signals (by
//! name) onto `RigSample` and the twin's outputs. Every bit position, length, byte order,
//! signedness, factor, offset, range and "not available" value comes from the DBC text.
//!
//! Conventions:
//! - `decode` gives `raw * factor + offset`; a raw value whose `VAL_` description is
//!   `NotAvailable` (or `SNA`, `NA`, `Invalid`, `Error`) decodes as NaN.
//! - `encode` clamps the physical value into the signal's `[min|max]` (when the DBC gives a
//!   range, i.e. not `[0|0]`) and into the raw range (without the NotAvailable raw value), then
//!   rounds to the nearest raw value; NaN encodes as the NotAvailable raw value (or 0 when the
//!   signal has none).
//! - Intel (`@1`, little endian) and Motorola (`@0`, big endian, start bit = MSB in the DBC's
//!   sawtooth numbering) byte orders; signed signals are two's complement.
//! - Multiplexed signals and float (`SIG_VALTYPE_`) signals are rejected when the DBC is loaded:
//!   the rig does not use them, and silently mis-decoding them would be worse.

use can_dbc::{ByteOrder, Dbc, MessageId, MultiplexIndicator, NumericValue, ValueType};
use std::collections::HashMap;

/// Errors of loading a DBC.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    #[error("{origin}: cannot parse the DBC: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}: message {message} (id {id:#x}): signal {signal}: {problem}")]
    BadSignal {
        origin: String,
        message: String,
        id: u32,
        signal: String,
        problem: String,
    },
    #[error("{origin}: message {message} (id {id:#x}): {problem}")]
    BadMessage {
        origin: String,
        message: String,
        id: u32,
        problem: String,
    },
}

/// Byte order of a signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// `@1`: Intel, little endian; start bit = LSB.
    Intel,
    /// `@0`: Motorola, big endian; start bit = MSB (sawtooth numbering).
    Motorola,
}

/// One signal's layout and scaling.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDef {
    pub name: String,
    pub start_bit: u32,
    pub size: u32,
    pub order: Order,
    pub signed: bool,
    pub factor: f64,
    pub offset: f64,
    /// Physical range from the DBC (`None` for `[0|0]`).
    pub range: Option<(f64, f64)>,
    pub unit: String,
    /// Raw value meaning "not available" (decoded as NaN).
    pub not_available: Option<i64>,
    /// `VAL_` descriptions: raw value and name.
    pub choices: Vec<(i64, String)>,
    /// Intel layout fast path: mask and shift of the little-endian u64.
    intel_mask: u64,
}

const NA_NAMES: [&str; 5] = ["NotAvailable", "SNA", "NA", "Invalid", "Error"];

impl SignalDef {
    /// Raw (integer) value range of the signal's bits.
    pub fn raw_bounds(&self) -> (i64, i64) {
        if self.signed {
            let half = 1i128 << (self.size - 1);
            ((-half) as i64, (half - 1) as i64)
        } else if self.size >= 64 {
            (0, i64::MAX)
        } else {
            (0, ((1u128 << self.size) - 1) as i64)
        }
    }

    /// Raw range usable for values (the NotAvailable raw value excluded when at an end).
    fn raw_value_bounds(&self) -> (i64, i64) {
        let (mut lo, mut hi) = self.raw_bounds();
        if let Some(na) = self.not_available {
            if na == lo {
                lo += 1;
            }
            if na == hi {
                hi -= 1;
            }
        }
        (lo, hi)
    }

    /// The unsigned bit pattern of the signal in `data` (bytes past `data` read as 0).
    pub fn bits(&self, data: &[u8]) -> u64 {
        match self.order {
            Order::Intel => {
                let mut b = [0u8; 8];
                let n = data.len().min(8);
                b[..n].copy_from_slice(&data[..n]);
                (u64::from_le_bytes(b) >> self.start_bit) & self.intel_mask
            }
            Order::Motorola => {
                let mut v = 0u64;
                let mut pos = self.start_bit;
                for _ in 0..self.size {
                    let byte = data.get((pos / 8) as usize).copied().unwrap_or(0);
                    v = (v << 1) | u64::from((byte >> (pos % 8)) & 1);
                    pos = if pos.is_multiple_of(8) {
                        pos + 15
                    } else {
                        pos - 1
                    };
                }
                v
            }
        }
    }

    /// Writes the bit pattern `v` (low `size` bits) into `data`.
    pub fn put_bits(&self, data: &mut [u8], v: u64) {
        match self.order {
            Order::Intel => {
                for i in 0..self.size {
                    let pos = self.start_bit + i;
                    if let Some(byte) = data.get_mut((pos / 8) as usize) {
                        let bit = ((v >> i) & 1) as u8;
                        *byte = (*byte & !(1 << (pos % 8))) | (bit << (pos % 8));
                    }
                }
            }
            Order::Motorola => {
                let mut pos = self.start_bit;
                for i in (0..self.size).rev() {
                    if let Some(byte) = data.get_mut((pos / 8) as usize) {
                        let bit = ((v >> i) & 1) as u8;
                        *byte = (*byte & !(1 << (pos % 8))) | (bit << (pos % 8));
                    }
                    pos = if pos.is_multiple_of(8) {
                        pos + 15
                    } else {
                        pos - 1
                    };
                }
            }
        }
    }

    /// The raw (sign-extended) value of the signal in `data`.
    pub fn raw(&self, data: &[u8]) -> i64 {
        let b = self.bits(data);
        if self.signed && self.size < 64 && (b >> (self.size - 1)) & 1 == 1 {
            (b | (!0u64 << self.size)) as i64
        } else {
            b as i64
        }
    }

    /// Writes the raw value `raw` (two's complement for signed signals).
    pub fn put_raw(&self, data: &mut [u8], raw: i64) {
        let mask = if self.size >= 64 {
            !0u64
        } else {
            (1u64 << self.size) - 1
        };
        self.put_bits(data, (raw as u64) & mask);
    }

    /// Physical (SI) value from a raw value; NaN for the NotAvailable raw value.
    pub fn physical(&self, raw: i64) -> f64 {
        if self.not_available == Some(raw) {
            return f64::NAN;
        }
        raw as f64 * self.factor + self.offset
    }

    /// Decodes the signal from `data`.
    pub fn decode(&self, data: &[u8]) -> f64 {
        self.physical(self.raw(data))
    }

    /// Raw value for a physical value (clamped; NaN -> NotAvailable or 0).
    pub fn raw_for(&self, phys: f64) -> i64 {
        if phys.is_nan() {
            return self.not_available.unwrap_or(0);
        }
        let mut x = phys;
        if let Some((lo, hi)) = self.range {
            x = x.clamp(lo, hi);
        }
        let r = ((x - self.offset) / self.factor).round();
        let (lo, hi) = self.raw_value_bounds();
        if r <= lo as f64 {
            lo
        } else if r >= hi as f64 {
            hi
        } else {
            r as i64
        }
    }

    /// Encodes `phys` into `data`.
    pub fn encode(&self, data: &mut [u8], phys: f64) {
        let raw = self.raw_for(phys);
        self.put_raw(data, raw);
    }

    /// The raw value of the choice named `name` (`VAL_`).
    pub fn choice(&self, name: &str) -> Option<i64> {
        self.choices
            .iter()
            .find(|(_, n)| n == name)
            .map(|(v, _)| *v)
    }

    /// The name of the raw value `raw` (`VAL_`).
    pub fn choice_name(&self, raw: i64) -> Option<&str> {
        self.choices
            .iter()
            .find(|(v, _)| *v == raw)
            .map(|(_, n)| n.as_str())
    }
}

/// One message (frame) of the DBC.
#[derive(Debug, Clone, PartialEq)]
pub struct MessageDef {
    pub name: String,
    /// 11- or 29-bit identifier (no flag bits).
    pub id: u32,
    pub extended: bool,
    /// Data length (DLC), bytes.
    pub size: usize,
    pub transmitter: Option<String>,
    /// `GenMsgCycleTime`, ms (None: event-driven or not given).
    pub cycle_time_ms: Option<u32>,
    pub signals: Vec<SignalDef>,
}

impl MessageDef {
    /// Index of the signal named `name`.
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }

    /// The signal named `name`.
    pub fn signal(&self, name: &str) -> Option<&SignalDef> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// A loaded DBC.
#[derive(Debug, Clone)]
pub struct Database {
    pub messages: Vec<MessageDef>,
    by_id: HashMap<(u32, bool), usize>,
    /// Nodes (`BU_`).
    pub nodes: Vec<String>,
}

fn numeric(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

impl Database {
    /// Parses and checks a DBC text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, DbcError> {
        let dbc = Dbc::try_from(text).map_err(|e| DbcError::Parse {
            origin: origin.into(),
            message: format!("{e:?}"),
        })?;
        let mut messages = Vec::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(i) => (u32::from(i), false),
                MessageId::Extended(i) => (i, true),
            };
            let bad_msg = |problem: String| DbcError::BadMessage {
                origin: origin.into(),
                message: m.name.clone(),
                id,
                problem,
            };
            if m.size > 8 {
                return Err(bad_msg(format!(
                    "length {} bytes: only classic CAN frames (at most 8 bytes) are supported",
                    m.size
                )));
            }
            let cycle_time_ms = match dbc.resolved_message_attribute(m.id, "GenMsgCycleTime") {
                Some(can_dbc::AttributeValue::Uint(v)) if *v > 0 => Some(*v as u32),
                Some(can_dbc::AttributeValue::Int(v)) if *v > 0 => Some(*v as u32),
                Some(can_dbc::AttributeValue::Double(v)) if *v > 0.0 => Some(v.round() as u32),
                _ => None,
            };
            let mut signals = Vec::new();
            for s in &m.signals {
                let bad = |problem: String| DbcError::BadSignal {
                    origin: origin.into(),
                    message: m.name.clone(),
                    id,
                    signal: s.name.clone(),
                    problem,
                };
                if !matches!(s.multiplexer_indicator, MultiplexIndicator::Plain) {
                    return Err(bad("multiplexed signals are not supported".into()));
                }
                if matches!(dbc.extended_value_type_for_signal(m.id, &s.name), Some(t) if !matches!(t, can_dbc::SignalExtendedValueType::SignedOrUnsignedInteger))
                {
                    return Err(bad("float signals (SIG_VALTYPE_) are not supported".into()));
                }
                if s.size == 0 || s.size > 64 {
                    return Err(bad(format!("length {} bits: expected 1..=64", s.size)));
                }
                if !(s.factor.is_finite() && s.factor != 0.0 && s.offset.is_finite()) {
                    return Err(bad(format!(
                        "factor {} / offset {}: expected a finite, non-zero factor",
                        s.factor, s.offset
                    )));
                }
                let order = match s.byte_order {
                    ByteOrder::LittleEndian => Order::Intel,
                    ByteOrder::BigEndian => Order::Motorola,
                };
                let size = s.size as u32;
                let start_bit = s.start_bit as u32;
                // the signal must lie inside the frame
                let bits = 8 * m.size as u32;
                let inside = match order {
                    Order::Intel => start_bit + size <= bits,
                    Order::Motorola => {
                        let msb_byte = start_bit / 8;
                        let lsb_pos = (msb_byte * 8 + 7 - start_bit % 8) + size - 1; // sequential (big-endian) bit index of the LSB
                        start_bit < bits && lsb_pos < bits
                    }
                };
                if !inside {
                    return Err(bad(format!(
                        "bits {start_bit}|{size} do not fit in the {}-byte frame",
                        m.size
                    )));
                }
                let (lo, hi) = (numeric(&s.min), numeric(&s.max));
                let range = if lo == 0.0 && hi == 0.0 {
                    None
                } else {
                    Some((lo.min(hi), lo.max(hi)))
                };
                let choices: Vec<(i64, String)> = dbc
                    .value_descriptions_for_signal(m.id, &s.name)
                    .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
                    .unwrap_or_default();
                let not_available = choices
                    .iter()
                    .find(|(_, n)| NA_NAMES.contains(&n.as_str()))
                    .map(|(v, _)| *v);
                let intel_mask = if size >= 64 {
                    !0u64
                } else {
                    (1u64 << size) - 1
                };
                signals.push(SignalDef {
                    name: s.name.clone(),
                    start_bit,
                    size,
                    order,
                    signed: matches!(s.value_type, ValueType::Signed),
                    factor: s.factor,
                    offset: s.offset,
                    range,
                    unit: s.unit.clone(),
                    not_available,
                    choices,
                    intel_mask,
                });
            }
            messages.push(MessageDef {
                name: m.name.clone(),
                id,
                extended,
                size: m.size as usize,
                transmitter: m.transmitter.clone(),
                cycle_time_ms,
                signals,
            });
        }
        let nodes = dbc.nodes.iter().map(|n| n.0.clone()).collect();
        Self::from_messages(messages, nodes, origin)
    }

    /// A database of already checked messages (e.g. a DBC with renamed signals); `origin`
    /// names it in errors. Identifiers must be distinct.
    pub fn from_messages(
        messages: Vec<MessageDef>,
        nodes: Vec<String>,
        origin: &str,
    ) -> Result<Self, DbcError> {
        let mut by_id = HashMap::new();
        for (i, m) in messages.iter().enumerate() {
            if by_id.insert((m.id, m.extended), i).is_some() {
                return Err(DbcError::BadMessage {
                    origin: origin.into(),
                    message: m.name.clone(),
                    id: m.id,
                    problem: "duplicate identifier".into(),
                });
            }
        }
        Ok(Database {
            messages,
            by_id,
            nodes,
        })
    }

    /// Index of the message with this identifier.
    pub fn index_of(&self, id: u32, extended: bool) -> Option<usize> {
        self.by_id.get(&(id, extended)).copied()
    }

    /// The message with this identifier.
    pub fn message(&self, id: u32, extended: bool) -> Option<&MessageDef> {
        self.index_of(id, extended)
            .and_then(|i| self.messages.get(i))
    }

    /// The message named `name`.
    pub fn message_by_name(&self, name: &str) -> Option<&MessageDef> {
        self.messages.iter().find(|m| m.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 100 Mixed: 8 A
 SG_ Intel12 : 0|12@1- (0.5,-10) [-1034|1013.5] "m" B
 SG_ Moto10 : 23|10@0+ (1,0) [0|1022] "" B
 SG_ Moto16s : 39|16@0- (0.01,0) [-327.67|327.67] "" B
 SG_ Bit : 63|1@1+ (1,0) [0|1] "" B

VAL_ 100 Moto10 1023 "SNA" ;
"#;

    #[test]
    fn parses_layout_scaling_and_na() {
        let db = Database::parse(SMALL, "small.dbc").expect("parse");
        let m = db.message(100, false).expect("msg");
        assert_eq!(m.size, 8);
        let s = m.signal("Moto10").expect("sig");
        assert_eq!(
            (s.start_bit, s.size, s.order, s.signed),
            (23, 10, Order::Motorola, false)
        );
        assert_eq!(s.not_available, Some(1023));
        assert!(
            s.decode(&[0, 0, 0xff, 0xc0, 0, 0, 0, 0]).is_nan(),
            "all ones = SNA"
        );
        let i = m.signal("Intel12").expect("sig");
        assert_eq!(i.raw_bounds(), (-2048, 2047));
        assert_eq!(i.range, Some((-1034.0, 1013.5)));
    }

    #[test]
    fn motorola_bits_follow_the_sawtooth() {
        let db = Database::parse(SMALL, "small.dbc").expect("parse");
        let m = db.message(100, false).expect("msg");
        let s = m.signal("Moto10").expect("sig");
        // start bit 23 = MSB of byte 2; 10 bits: byte 2 (8 bits) then bits 7..6 of byte 3
        let mut d = [0u8; 8];
        s.put_raw(&mut d, 0b10_0000_0011);
        assert_eq!(d, [0, 0, 0b1000_0000, 0b1100_0000, 0, 0, 0, 0]);
        assert_eq!(s.raw(&d), 0b10_0000_0011);
    }

    #[test]
    fn encode_decode_round_trip_clamps_and_nan() {
        let db = Database::parse(SMALL, "small.dbc").expect("parse");
        let m = db.message(100, false).expect("msg");
        for s in &m.signals {
            let mut d = [0u8; 8];
            let (lo, hi) = s.range.expect("range");
            for k in 0..=20 {
                let x = lo + (hi - lo) * k as f64 / 20.0;
                s.encode(&mut d, x);
                let y = s.decode(&d);
                assert!(
                    (y - x).abs() <= 0.5 * s.factor.abs() + 1e-9,
                    "{} {x} -> {y}",
                    s.name
                );
            }
            s.encode(&mut d, hi * 10.0 + 1.0);
            assert!(s.decode(&d) <= hi + 1e-9, "clamped high");
        }
        let s = m.signal("Moto10").expect("sig");
        let mut d = [0u8; 8];
        s.encode(&mut d, f64::NAN);
        assert!(s.decode(&d).is_nan());
        // other signals untouched by writing one
        let i = m.signal("Intel12").expect("sig");
        i.encode(&mut d, 3.0);
        assert!(s.decode(&d).is_nan());
        assert_eq!(i.decode(&d), 3.0);
    }

    #[test]
    fn bad_dbc_errors_name_the_input() {
        let e = Database::parse("BO_ what", "x.dbc")
            .expect_err("garbage")
            .to_string();
        assert!(e.contains("x.dbc"), "{e}");
        let too_long = SMALL.replace("SG_ Bit : 63|1@1+", "SG_ Bit : 63|2@1+");
        let e = Database::parse(&too_long, "y.dbc")
            .expect_err("outside")
            .to_string();
        assert!(
            e.contains("y.dbc") && e.contains("Bit") && e.contains("do not fit"),
            "{e}"
        );
    }
}
