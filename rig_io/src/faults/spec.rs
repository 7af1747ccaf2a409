//! Fault specifications of the virtual rig (CONTRACT 5 "Faults"):
//! `KIND:MAGNITUDE@START_S[+RAMP_S]`, e.g. `pump.leakage:+60%@120+300` (the leakage coefficient
//! grows by 60 % over 300 s from t = 120 s), `sensor.flow_a.bias:+2e-5@60`,
//! `sensor.swash_angle.stuck@90`, `motor.kt:-15%@30+600`, `pump.friction:+50%@200+400`.
//!
//! Kinds and units:
//!
//! | kind | magnitude |
//! |---|---|
//! | `pump.leakage` | relative change of the leakage coefficient E_pv, % |
//! | `pump.friction` | relative change of the friction coefficient E_pm, % |
//! | `motor.kt` | relative change of the motor torque constant, % |
//! | `sensor.<field>.bias` | offset of the reading, SI (rad, m^3/s, Pa) |
//! | `sensor.<field>.drift` | offset growing at this rate from START_S, SI per second |
//! | `sensor.<field>.stuck` | none: the reading holds its last value before START_S |
//!
//! with `<field>` one of `swash_angle`, `flow_a`, `flow_b`, `pressure_a`, `pressure_b`. Times are
//! emulated time in s from the start of the run. Without `+RAMP_S` a fault is a step; with it,
//! the change grows linearly to its magnitude over RAMP_S. Sensor faults act on the rig's
//! measurement chain (the recorded reading), not on the rig controller's own feedback.

use serde::{Deserialize, Serialize};

/// A sensor a fault can act on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorField {
    SwashAngle,
    FlowA,
    FlowB,
    PressureA,
    PressureB,
}

impl SensorField {
    pub const ALL: [SensorField; 5] = [
        SensorField::SwashAngle,
        SensorField::FlowA,
        SensorField::FlowB,
        SensorField::PressureA,
        SensorField::PressureB,
    ];
    /// The RigSample field name.
    pub fn name(self) -> &'static str {
        match self {
            SensorField::SwashAngle => "swash_angle",
            SensorField::FlowA => "flow_a",
            SensorField::FlowB => "flow_b",
            SensorField::PressureA => "pressure_a",
            SensorField::PressureB => "pressure_b",
        }
    }
    /// SI unit of the reading.
    pub fn unit(self) -> &'static str {
        match self {
            SensorField::SwashAngle => "rad",
            SensorField::FlowA | SensorField::FlowB => "m^3/s",
            SensorField::PressureA | SensorField::PressureB => "Pa",
        }
    }
    fn parse(s: &str) -> Option<Self> {
        SensorField::ALL.into_iter().find(|f| f.name() == s)
    }
}

/// What a fault changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Leakage coefficient E_pv (`pump.leakage_coefficient_m3`), relative.
    Leakage,
    /// Friction coefficient E_pm (`pump.friction_coefficient_m3`), relative.
    Friction,
    /// Motor torque constant (`motor.kt`), relative.
    Kt,
    /// Offset of a reading, SI.
    Bias(SensorField),
    /// Offset growing at a rate, SI per second.
    Drift(SensorField),
    /// Reading frozen at its last value.
    Stuck(SensorField),
}

impl FaultKind {
    /// The kind's name in specs, summaries and events.
    pub fn name(&self) -> String {
        match self {
            FaultKind::Leakage => "pump.leakage".into(),
            FaultKind::Friction => "pump.friction".into(),
            FaultKind::Kt => "motor.kt".into(),
            FaultKind::Bias(f) => format!("sensor.{}.bias", f.name()),
            FaultKind::Drift(f) => format!("sensor.{}.drift", f.name()),
            FaultKind::Stuck(f) => format!("sensor.{}.stuck", f.name()),
        }
    }
    /// Unit of the magnitude.
    pub fn unit(&self) -> String {
        match self {
            FaultKind::Leakage | FaultKind::Friction | FaultKind::Kt => "%".into(),
            FaultKind::Bias(f) => f.unit().into(),
            FaultKind::Drift(f) => format!("{}/s", f.unit()),
            FaultKind::Stuck(_) => String::new(),
        }
    }
    /// The model parameter a relative fault scales.
    pub fn parameter(&self) -> Option<&'static str> {
        match self {
            FaultKind::Leakage => Some("pump.leakage_coefficient_m3"),
            FaultKind::Friction => Some("pump.friction_coefficient_m3"),
            FaultKind::Kt => Some("motor.kt"),
            _ => None,
        }
    }
    /// The sensor a sensor fault acts on.
    pub fn sensor(&self) -> Option<SensorField> {
        match *self {
            FaultKind::Bias(f) | FaultKind::Drift(f) | FaultKind::Stuck(f) => Some(f),
            _ => None,
        }
    }
    /// Parse a kind name (`pump.leakage`, `sensor.flow_a.bias`, ...).
    pub fn parse(s: &str) -> Result<Self, FaultSpecError> {
        match s {
            "pump.leakage" => return Ok(FaultKind::Leakage),
            "pump.friction" => return Ok(FaultKind::Friction),
            "motor.kt" => return Ok(FaultKind::Kt),
            _ => {}
        }
        let unknown = || FaultSpecError::Kind {
            kind: s.to_string(),
        };
        let rest = s.strip_prefix("sensor.").ok_or_else(unknown)?;
        let (field, mode) = rest.rsplit_once('.').ok_or_else(unknown)?;
        let f = SensorField::parse(field).ok_or_else(|| FaultSpecError::Sensor {
            kind: s.to_string(),
            field: field.to_string(),
        })?;
        match mode {
            "bias" => Ok(FaultKind::Bias(f)),
            "drift" => Ok(FaultKind::Drift(f)),
            "stuck" => Ok(FaultKind::Stuck(f)),
            _ => Err(unknown()),
        }
    }
}

/// Errors of a fault spec; each names the part of the spec and its unit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultSpecError {
    #[error("fault `{spec}`: expected KIND:MAGNITUDE@START_S[+RAMP_S] (e.g. pump.leakage:+60%@120+300, sensor.flow_a.bias:+2e-5@60, sensor.swash_angle.stuck@90)")]
    Syntax { spec: String },
    #[error("fault kind `{kind}`: unknown (valid: pump.leakage, pump.friction, motor.kt, sensor.<field>.bias|drift|stuck with <field> swash_angle, flow_a, flow_b, pressure_a, pressure_b)")]
    Kind { kind: String },
    #[error("fault kind `{kind}`: unknown sensor `{field}` (valid: swash_angle, flow_a, flow_b, pressure_a, pressure_b)")]
    Sensor { kind: String, field: String },
    #[error("fault `{spec}`: magnitude `{text}`: {expected}")]
    Magnitude {
        spec: String,
        text: String,
        expected: String,
    },
    #[error("fault `{spec}`: START_S `{text}`: expected a time >= 0 s (and at most 86400 s)")]
    Start { spec: String, text: String },
    #[error("fault `{spec}`: RAMP_S `{text}`: {expected}")]
    Ramp {
        spec: String,
        text: String,
        expected: String,
    },
}

/// Longest time a fault may start at or ramp over, s (the emulator's longest run).
pub const MAX_FAULT_TIME_S: f64 = 86_400.0;

/// One injected fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The spec as given.
    pub spec: String,
    /// Kind name (`pump.leakage`, `sensor.flow_a.bias`, ...).
    pub kind: String,
    /// Magnitude in `unit`: a relative change (%), an offset (SI), a rate (SI/s), 0 for stuck.
    pub magnitude: f64,
    pub unit: String,
    /// Emulated time the fault starts at, s.
    pub start_s: f64,
    /// Time over which it grows to its magnitude, s (0 = a step).
    pub ramp_s: f64,
}

impl FaultSpec {
    /// Parse `KIND:MAGNITUDE@START_S[+RAMP_S]` (`KIND@START_S` for a stuck sensor).
    pub fn parse(spec: &str) -> Result<Self, FaultSpecError> {
        let spec_s = spec.trim().to_string();
        let syntax = || FaultSpecError::Syntax {
            spec: spec_s.clone(),
        };
        let (head, time) = spec_s.rsplit_once('@').ok_or_else(syntax)?;
        let (kind_text, mag_text) = match head.split_once(':') {
            Some((k, m)) => (k, Some(m)),
            None => (head, None),
        };
        let kind = FaultKind::parse(kind_text)?;
        let (start_text, ramp_text) = match time.split_once('+') {
            Some((s, r)) => (s, Some(r)),
            None => (time, None),
        };
        let start_s = start_text
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0 && *v <= MAX_FAULT_TIME_S)
            .ok_or_else(|| FaultSpecError::Start {
                spec: spec_s.clone(),
                text: start_text.to_string(),
            })?;
        let ramp_s = match ramp_text {
            None => 0.0,
            Some(r) => {
                if matches!(kind, FaultKind::Drift(_) | FaultKind::Stuck(_)) {
                    return Err(FaultSpecError::Ramp {
                        spec: spec_s.clone(),
                        text: r.to_string(),
                        expected: format!(
                            "{} takes no ramp (a drift grows at its rate, a stuck sensor holds)",
                            kind.name()
                        ),
                    });
                }
                r.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite() && *v > 0.0 && *v <= MAX_FAULT_TIME_S)
                    .ok_or_else(|| FaultSpecError::Ramp {
                        spec: spec_s.clone(),
                        text: r.to_string(),
                        expected: "expected a duration > 0 s and at most 86400 s".into(),
                    })?
            }
        };
        let magnitude = match (kind, mag_text) {
            (FaultKind::Stuck(_), None) => 0.0,
            (FaultKind::Stuck(_), Some(m)) => {
                return Err(FaultSpecError::Magnitude {
                    spec: spec_s.clone(),
                    text: m.to_string(),
                    expected: format!(
                        "{} takes no magnitude (write {}@START_S)",
                        kind.name(),
                        kind.name()
                    ),
                })
            }
            (_, None) => return Err(syntax()),
            (FaultKind::Leakage | FaultKind::Friction | FaultKind::Kt, Some(m)) => {
                let bad = |why: &str| FaultSpecError::Magnitude {
                    spec: spec_s.clone(),
                    text: m.to_string(),
                    expected: format!(
                        "{} is a relative change in % ({why}), e.g. +60% or -15%",
                        kind.name()
                    ),
                };
                let num = m
                    .strip_suffix('%')
                    .ok_or_else(|| bad("the % sign is missing"))?;
                let v = num
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad("not a number"))?;
                if !(v > -100.0 && v <= 1000.0) {
                    return Err(bad("expected above -100 % and at most +1000 %"));
                }
                v
            }
            (FaultKind::Bias(f) | FaultKind::Drift(f), Some(m)) => {
                let per = if matches!(kind, FaultKind::Drift(_)) {
                    " per second"
                } else {
                    ""
                };
                let bad = |why: &str| FaultSpecError::Magnitude {
                    spec: spec_s.clone(),
                    text: m.to_string(),
                    expected: format!(
                        "{} is an absolute value in {}{per} (SI, no %: {why})",
                        kind.name(),
                        f.unit()
                    ),
                };
                if m.ends_with('%') {
                    return Err(bad("a relative change is not accepted"));
                }
                m.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad("not a finite number"))?
            }
        };
        Ok(FaultSpec {
            kind: kind.name(),
            unit: kind.unit(),
            spec: spec_s,
            magnitude,
            start_s,
            ramp_s,
        })
    }

    /// The parsed kind.
    pub fn fault_kind(&self) -> Result<FaultKind, FaultSpecError> {
        FaultKind::parse(&self.kind)
    }

    /// Check a spec read from a file (the same rules as [`FaultSpec::parse`]).
    pub fn validate(&self) -> Result<(), FaultSpecError> {
        let again = FaultSpec::parse(&self.spec)?;
        if again != *self {
            return Err(FaultSpecError::Syntax {
                spec: format!(
                    "{} (its kind, magnitude, unit, start_s and ramp_s must be those of the spec)",
                    self.spec
                ),
            });
        }
        Ok(())
    }

    /// Fraction of the magnitude reached at time `t_s` (0 before the start, 1 after the ramp).
    pub fn fraction(&self, t_s: f64) -> f64 {
        if t_s < self.start_s {
            0.0
        } else if self.ramp_s > 0.0 {
            ((t_s - self.start_s) / self.ramp_s).min(1.0)
        } else {
            1.0
        }
    }

    /// Whether the fault acts at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s
    }

    /// The factor on the model parameter at `t_s` (relative kinds), `1 + m/100 x fraction`.
    pub fn factor(&self, t_s: f64) -> f64 {
        1.0 + self.magnitude / 100.0 * self.fraction(t_s)
    }

    /// The offset of the reading at `t_s` (bias and drift), SI.
    pub fn offset(&self, kind: FaultKind, t_s: f64) -> f64 {
        match kind {
            FaultKind::Bias(_) => self.magnitude * self.fraction(t_s),
            FaultKind::Drift(_) => self.magnitude * (t_s - self.start_s).max(0.0),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_contract_examples_parse() {
        let f = FaultSpec::parse("pump.leakage:+60%@120+300").expect("leak");
        assert_eq!(f.kind, "pump.leakage");
        assert_eq!((f.magnitude, f.start_s, f.ramp_s), (60.0, 120.0, 300.0));
        assert_eq!(f.factor(100.0), 1.0);
        assert!((f.factor(270.0) - 1.3).abs() < 1e-12);
        assert!((f.factor(1000.0) - 1.6).abs() < 1e-12);
        let f = FaultSpec::parse("sensor.flow_a.bias:+2e-5@60").expect("bias");
        assert_eq!(
            f.fault_kind().expect("k"),
            FaultKind::Bias(SensorField::FlowA)
        );
        assert_eq!(f.unit, "m^3/s");
        assert_eq!(f.offset(FaultKind::Bias(SensorField::FlowA), 59.9), 0.0);
        assert_eq!(f.offset(FaultKind::Bias(SensorField::FlowA), 60.0), 2e-5);
        let f = FaultSpec::parse("sensor.swash_angle.stuck@90").expect("stuck");
        assert_eq!((f.magnitude, f.start_s), (0.0, 90.0));
        let f = FaultSpec::parse("motor.kt:-15%@30+600").expect("kt");
        assert!((f.factor(330.0) - 0.925).abs() < 1e-12);
        FaultSpec::parse("pump.friction:+50%@200+400").expect("friction");
        let f = FaultSpec::parse("sensor.pressure_b.drift:1e3@10").expect("drift");
        assert_eq!(f.unit, "Pa/s");
        assert!((f.offset(FaultKind::Drift(SensorField::PressureB), 12.5) - 2.5e3).abs() < 1e-9);
        f.validate().expect("valid");
    }

    #[test]
    fn errors_name_the_part_and_the_unit() {
        let cases = [
            ("pump.leak:+60%@1", "pump.leak"),
            ("pump.leakage:+60@1", "% sign is missing"),
            ("pump.leakage:-120%@1", "above -100 %"),
            ("motor.kt:abc%@1", "not a number"),
            ("sensor.flow_c.bias:1e-5@1", "unknown sensor `flow_c`"),
            ("sensor.flow_a.bias:5%@1", "m^3/s"),
            ("sensor.pressure_a.drift:x@1", "Pa per second"),
            ("sensor.swash_angle.stuck:1@1", "takes no magnitude"),
            ("sensor.swash_angle.drift:1e-4@1+5", "takes no ramp"),
            ("pump.leakage:+60%@-1", "START_S `-1`"),
            ("pump.leakage:+60%@1+0", "RAMP_S `0`"),
            ("pump.leakage:+60%", "KIND:MAGNITUDE@START_S"),
            ("pump.leakage@5", "KIND:MAGNITUDE@START_S"),
        ];
        for (spec, want) in cases {
            let e = FaultSpec::parse(spec).expect_err(spec).to_string();
            assert!(e.contains(want), "{spec}: {e}");
        }
    }
}
