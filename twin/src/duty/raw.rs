//! The raw (serde) form of a duty-cycle file, before validation.

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use toml::Spanned;

pub(super) type RawSegs = Vec<Spanned<toml::Value>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawDuty {
    pub(super) name: Spanned<String>,
    pub(super) label: Spanned<String>,
    #[serde(default)]
    pub(super) description: String,
    #[serde(default)]
    pub(super) assumptions: Vec<String>,
    pub(super) repeat_until_s: Option<Spanned<f64>>,
    pub(super) initial_temperature_degc: Spanned<f64>,
    #[serde(default)]
    pub(super) hold_temperatures: bool,
    pub(super) angle: Spanned<RawSegs>,
    pub(super) load_pressure: Option<Spanned<RawSegs>>,
    pub(super) load_pressure_mpa: Option<Spanned<f64>>,
    pub(super) boost_pressure: Option<Spanned<RawSegs>>,
    pub(super) boost_pressure_mpa: Option<Spanned<f64>>,
    pub(super) shaft_speed: Option<Spanned<RawSegs>>,
    pub(super) shaft_speed_rpm: Option<Spanned<f64>>,
    pub(super) ambient_temperature: Option<Spanned<RawSegs>>,
    pub(super) ambient_temperature_degc: Option<Spanned<f64>>,
    #[serde(default)]
    pub(super) windows: RawSegs,
    pub(super) set_point_windows: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWindow {
    pub(super) name: String,
    pub(super) t0_s: f64,
    pub(super) t1_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSetPointWindows {
    pub(super) name: String,
    pub(super) discard_fraction: f64,
}

/// `dwell_s`: one number for every level, or one per level.
#[derive(Debug, Clone)]
pub(super) enum Dwell {
    Each(f64),
    List(Vec<f64>),
}

impl<'de> Deserialize<'de> for Dwell {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Dwell;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a number of seconds, or an array of numbers of seconds (one per level)",
                )
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Dwell, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(Dwell::List(v))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
pub(super) enum SweepLaw {
    Linear,
    Log,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub(super) enum AngleSeg {
    Constant {
        duration_s: f64,
        angle_deg: f64,
    },
    Ramp {
        duration_s: f64,
        from_deg: f64,
        to_deg: f64,
    },
    Sine {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    Square {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    SweptSine {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        f0_hz: f64,
        f1_hz: f64,
        law: SweepLaw,
        #[serde(default)]
        phase_deg: f64,
    },
    Steps {
        levels_deg: Vec<f64>,
        dwell_s: Dwell,
    },
    SteppedSine {
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: Vec<f64>,
        settle_periods: u32,
        estimate_periods: u32,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub(super) enum PressureSeg {
    Constant {
        duration_s: f64,
        pressure_mpa: f64,
    },
    Ramp {
        duration_s: f64,
        from_mpa: f64,
        to_mpa: f64,
    },
    Steps {
        levels_mpa: Vec<f64>,
        dwell_s: Dwell,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub(super) enum SpeedSeg {
    Constant {
        duration_s: f64,
        speed_rpm: f64,
    },
    Ramp {
        duration_s: f64,
        from_rpm: f64,
        to_rpm: f64,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub(super) enum TemperatureSeg {
    Constant {
        duration_s: f64,
        temperature_degc: f64,
    },
    Ramp {
        duration_s: f64,
        from_degc: f64,
        to_degc: f64,
    },
}
