//! A rig's own DBC mapped onto the `RigSample` fields (`evdp import --dbc FILE --map MAP.toml`):
//! a small TOML names, for each field, the rig's message and signal, and a scale and offset to
//! SI if its units differ:
//!
//! ```toml
//! [[signal]]
//! message = "PumpFast"      # a message of the rig's DBC
//! signal = "AngleDeg"       # one of its signals
//! field = "swash_angle"     # a RigSample field, or sample_counter / sample_sequence
//! scale = 0.017453292519943295   # SI value = scale * DBC value + offset (default 1 and 0)
//! ```
//!
//! [`SignalMap::apply`] rewrites the DBC into the roles [`super::rig`] knows (transmitter
//! `Rig`; signals renamed to ours; factor, offset and range scaled), so the samples come out of
//! the same [`super::SampleAssembler`] as ours: a message with a `sample_counter` is a member of
//! the sample group (every group message needs one: the counter tells which frames belong to
//! one sample), a mapped message without one carries latest-value (slow) signals. Fields not
//! mapped are NaN (not measured). Messages without a mapped signal are ignored (counted as
//! unknown roles, logged raw).

use super::dbc::{Database, MessageDef};
use super::rig::Quantity;

/// Errors of a mapping file.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    #[error("{origin}: {source}")]
    Toml {
        origin: String,
        #[source]
        source: Box<toml::de::Error>,
    },
    /// `what` = `MESSAGE.SIGNAL -> FIELD`.
    #[error("{origin}: signal mapping {index} ({what}): {problem}")]
    Entry {
        origin: String,
        index: usize,
        what: String,
        problem: String,
    },
}

#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    message: String,
    signal: String,
    field: String,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    offset: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    signal: Vec<Entry>,
}

/// A parsed mapping.
#[derive(Debug, Clone)]
pub struct SignalMap {
    entries: Vec<Entry>,
    origin: String,
}

const COUNTER: &str = "sample_counter";
const SEQUENCE: &str = "sample_sequence";

impl SignalMap {
    /// Parses a mapping TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, MappingError> {
        let f: File = toml::from_str(text).map_err(|source| MappingError::Toml {
            origin: origin.into(),
            source: Box::new(source),
        })?;
        Ok(SignalMap {
            entries: f.signal,
            origin: origin.into(),
        })
    }

    /// The DBC rewritten into our roles and names (see the module docs).
    pub fn apply(&self, db: Database) -> Result<Database, MappingError> {
        let mut messages: Vec<MessageDef> = db.messages.clone();
        let mut mapped = vec![false; messages.len()];
        let mut renamed: Vec<Vec<Option<String>>> = messages
            .iter()
            .map(|m| vec![None; m.signals.len()])
            .collect();
        let mut fields_seen: Vec<&str> = Vec::new();
        for (index, e) in self.entries.iter().enumerate() {
            let bad = |problem: String| MappingError::Entry {
                origin: self.origin.clone(),
                index: index + 1,
                what: format!("{}.{} -> {}", e.message, e.signal, e.field),
                problem,
            };
            let target = if e.field == COUNTER {
                "SampleCounter".to_string()
            } else if e.field == SEQUENCE {
                "SampleSequence".to_string()
            } else {
                Quantity::ALL
                    .iter()
                    .find(|q| q.field_name() == e.field)
                    .map(|q| q.signal_name().to_string())
                    .ok_or_else(|| {
                        bad(format!(
                            "unknown field; expected one of {}, {COUNTER}, {SEQUENCE}",
                            Quantity::ALL
                                .iter()
                                .map(|q| q.field_name())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ))
                    })?
            };
            if e.field != COUNTER && fields_seen.contains(&e.field.as_str()) {
                return Err(bad("field mapped twice".into()));
            }
            fields_seen.push(&e.field);
            if !(e.scale.is_finite() && e.scale != 0.0 && e.offset.is_finite()) {
                return Err(bad(format!(
                    "scale {} / offset {}: expected a finite, non-zero scale and a finite offset",
                    e.scale, e.offset
                )));
            }
            let mi = messages
                .iter()
                .position(|m| m.name == e.message)
                .ok_or_else(|| bad("no such message in the DBC".into()))?;
            let si = messages[mi]
                .signal_index(&e.signal)
                .ok_or_else(|| bad("no such signal in that message".into()))?;
            if renamed[mi][si].is_some() {
                return Err(bad("signal mapped twice".into()));
            }
            if (e.field == COUNTER || e.field == SEQUENCE) && (e.scale != 1.0 || e.offset != 0.0) {
                return Err(bad("counters take no scale or offset".into()));
            }
            let s = &mut messages[mi].signals[si];
            s.factor *= e.scale;
            s.offset = s.offset * e.scale + e.offset;
            s.range = s.range.map(|(lo, hi)| {
                let (a, b) = (lo * e.scale + e.offset, hi * e.scale + e.offset);
                (a.min(b), a.max(b))
            });
            renamed[mi][si] = Some(target);
            mapped[mi] = true;
        }
        for (mi, m) in messages.iter_mut().enumerate() {
            m.transmitter = mapped[mi].then(|| "Rig".to_string());
            for (si, s) in m.signals.iter_mut().enumerate() {
                s.name = match renamed[mi][si].take() {
                    Some(n) => n,
                    None => format!("unmapped_{}", s.name),
                };
            }
            if !mapped[mi] {
                m.name = format!("unmapped_{}", m.name);
            }
        }
        Database::from_messages(messages, db.nodes.clone(), &self.origin).map_err(|e| {
            MappingError::Entry {
                origin: self.origin.clone(),
                index: 0,
                what: "the mapped DBC".into(),
                problem: e.to_string(),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::{FrameClass, RawFrame, RigCodec, SampleAssembler};

    const FOREIGN: &str = r#"VERSION ""

NS_ :

BS_:

BU_: Daq Pc

BO_ 1280 PumpFast: 8 Daq
 SG_ Cnt : 0|8@1+ (1,0) [0|255] "" Pc
 SG_ AngleDeg : 8|16@1- (0.001,0) [-30|30] "deg" Pc
 SG_ PaBar : 24|16@1+ (0.01,0) [0|600] "bar" Pc
 SG_ Spare : 40|8@1+ (1,0) [0|255] "" Pc

BO_ 1281 PumpSlow: 2 Daq
 SG_ OilC : 0|16@1- (0.01,0) [-40|200] "degC" Pc

BO_ 1500 Other: 1 Pc
 SG_ X : 0|8@1+ (1,0) [0|255] "" Daq
"#;

    const MAP: &str = r#"
[[signal]]
message = "PumpFast"
signal = "Cnt"
field = "sample_counter"
[[signal]]
message = "PumpFast"
signal = "AngleDeg"
field = "swash_angle"
scale = 0.017453292519943295
[[signal]]
message = "PumpFast"
signal = "PaBar"
field = "pressure_a"
scale = 1e5
[[signal]]
message = "PumpSlow"
signal = "OilC"
field = "case_temperature"
offset = 273.15
"#;

    #[test]
    fn a_foreign_dbc_decodes_into_si_fields() {
        let db = Database::parse(FOREIGN, "rig.dbc").expect("dbc");
        let map = SignalMap::from_toml(MAP, "map.toml").expect("map");
        let codec = RigCodec::new_partial(map.apply(db).expect("apply"), "rig.dbc").expect("codec");
        let mut asm = SampleAssembler::new(&codec);
        // raw values: angle 12.5 deg = 12500, pressure 35 bar = 3500, oil 50 degC = 5000
        let slow = RawFrame::new(1281, false, &5000i16.to_le_bytes());
        let mut d = [0u8; 8];
        d[0] = 7;
        d[1..3].copy_from_slice(&12500i16.to_le_bytes());
        d[3..5].copy_from_slice(&3500u16.to_le_bytes());
        let fast = RawFrame::new(1280, false, &d);
        let feed = |asm: &mut SampleAssembler, f: &RawFrame, t: u64| match codec.classify(f) {
            FrameClass::Known { message, .. } => asm.feed(&codec, message, f, t),
            other => panic!("{other:?}"),
        };
        assert!(feed(&mut asm, &slow, 1_000).is_none());
        let s = feed(&mut asm, &fast, 2_000).expect("sample").sample;
        assert!((s.swash_angle - 12.5f64.to_radians()).abs() < 1e-12);
        assert!((s.pressure_a - 35e5).abs() < 1e-6);
        assert!((s.case_temperature - 323.15).abs() < 1e-9);
        assert!(
            s.flow_a.is_nan() && s.shaft_torque.is_nan(),
            "not mapped: NaN"
        );
        assert_eq!(s.header.stamp.to_nanos(), 2_000);
        assert!(matches!(
            codec.classify(&RawFrame::new(1500, false, &[1])),
            FrameClass::Known { .. }
        ));
    }

    #[test]
    fn mapping_errors_name_the_entry() {
        let db = Database::parse(FOREIGN, "rig.dbc").expect("dbc");
        let bad = MAP.replace("field = \"pressure_a\"", "field = \"pressure\"");
        let e = SignalMap::from_toml(&bad, "map.toml")
            .expect("toml")
            .apply(db.clone())
            .expect_err("unknown field")
            .to_string();
        assert!(
            e.contains("map.toml") && e.contains("PaBar") && e.contains("unknown field"),
            "{e}"
        );
        let bad = MAP.replace("signal = \"OilC\"", "signal = \"Oil\"");
        let e = SignalMap::from_toml(&bad, "map.toml")
            .expect("toml")
            .apply(db)
            .expect_err("no signal")
            .to_string();
        assert!(e.contains("no such signal"), "{e}");
        assert!(SignalMap::from_toml("[[signal]]\nmessage = 1", "m.toml").is_err());
    }
}
