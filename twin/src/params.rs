//! Active parameters (seed Step 1) and the generation of every driven and empirical
//! parameter from them (seed Step 2, MODEL.md sections 1-2).
//!
//! A configuration is TOML:
//! ```toml
//! name = "my-pump"            # optional
//! preset = "evdp37kw"         # optional: start from a preset; then every [active] key is optional
//! [active]
//! pistons = 9
//! displacement_max_m3_per_rev = 12.3e-6
//! swash_angle_max_deg = 18.0
//! speed_nominal_rpm = 7000.0
//! pressure_nominal_pa = 28.0e6
//! motor_torque_nominal_nm = 0.386
//! motor_voltage_nominal_v = 28.0
//! gear_ratio = 1.0
//! ballscrew_lead_m = 0.005
//! ballscrew_force_nominal_n = 5460.0     # optional: default = what the motor can push
//! [options]
//! motor_model = "dc"                     # "dc" (DC-equivalent, default) | "dq"
//! load_moment = "averaged"               # "averaged" (default) | "per_piston"
//! [overrides]                            # any generated parameter by its name (SI units)
//! "pump.fit_temperature_k" = 323.15
//! "controller.position_bandwidth_hz" = 35.0
//! ```
//! Every [estimate] or [assumption] of MODEL.md is an entry of [`ModelParams`] with its
//! default and can be changed through `[overrides]`; an override of an upstream value (e.g.
//! `pump.eta_v_nominal`) propagates to everything derived from it.

use crate::catalogue::{Catalogue, CatalogueError};
use crate::fluid::{Fluid, FluidCoefficients};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Parameter class (seed Step 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    /// Chosen by the designer.
    Active,
    /// Follows from actives by a scaling law or a catalogue look-up.
    Driven,
    /// Fitted or estimated loss/empirical coefficient.
    Empirical,
}

/// One generated value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    pub name: String,
    pub value: f64,
    pub unit: String,
    pub class: Class,
    /// Scaling law, catalogue row, fit, estimate or override that produced the value.
    pub source: String,
}

/// Errors of configuration and parameter generation.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{origin}: TOML error: {message}")]
    Toml { origin: String, message: String },
    #[error("{origin}: [active].{field} is missing ({expected})")]
    Missing {
        origin: String,
        field: String,
        expected: String,
    },
    #[error("{origin}: {field} = {value} {unit} is out of range: {expected}")]
    OutOfRange {
        origin: String,
        field: String,
        value: f64,
        unit: String,
        expected: String,
    },
    #[error("unknown preset `{name}` (valid: {valid})")]
    UnknownPreset { name: String, valid: String },
    #[error("{origin}: [overrides] names unknown parameter `{name}`{hint}")]
    UnknownParameter {
        origin: String,
        name: String,
        hint: String,
    },
    #[error("parameter `{name}` is not defined")]
    NotDefined { name: String },
    #[error(transparent)]
    Catalogue(#[from] CatalogueError),
    #[error("no catalogue row fits: {what}")]
    NoCatalogueRow { what: String },
}

/// Largest gear ratio accepted (`[active].gear_ratio` and the `gear.ratio` override).
pub const MAX_GEAR_RATIO: f64 = 1000.0;

/// Generated parameters that only make sense positive, by name (an override of one to 0 or
/// below is refused like a bad active parameter): unit and what it is.
fn positive_override(name: &str) -> Option<(&'static str, &'static str)> {
    const EXACT: [(&str, &str, &str); 6] = [
        ("motor.kt", "N m/A", "a torque constant"),
        ("screw.lead_m", "m/rev", "a lead"),
        ("swash.lever_arm_m", "m", "a lever arm"),
        ("pump.pistons", "-", "a piston count"),
        (
            "pump.displacement_max_m3_per_rev",
            "m^3/rev",
            "a displacement",
        ),
        ("numerics.step_s", "s", "a step"),
    ];
    if let Some((_, u, w)) = EXACT.iter().find(|(n, _, _)| *n == name) {
        return Some((u, w));
    }
    const SUFFIX: [(&str, &str, &str); 5] = [
        ("_kgm2", "kg m^2", "an inertia"),
        ("_kg", "kg", "a mass"),
        ("_ohm", "ohm", "a resistance"),
        ("inductance_h", "H", "an inductance"),
        ("_hz", "Hz", "a frequency"),
    ];
    SUFFIX
        .iter()
        .find(|(sfx, _, _)| name.ends_with(sfx))
        .map(|(_, u, w)| (*u, *w))
}

/// Motor model selector (MODEL.md 3.2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotorModel {
    /// DC-equivalent (terminal values; reproduces the catalogue thermal rating).
    #[default]
    Dc,
    /// dq model of a surface-magnet PMSM with field-oriented current control.
    Dq,
}

/// Swashplate load-moment model (MODEL.md 3.2.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LoadMomentModel {
    /// Revolution-averaged closed forms.
    #[default]
    Averaged,
    /// Sum over pistons at the shaft angle, with the pump node and the pressures on a sub-step
    /// (`numerics.piston_substep_s`) that resolves the kidney switching: flow, pressure and
    /// moment ripple at 2 z n for odd z (twin/src/model/ripple.rs).
    PerPiston,
}

/// Modelling options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Options {
    pub motor_model: MotorModel,
    pub load_moment: LoadMomentModel,
}

/// Active parameters (SI inside; the TOML keys say their unit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActiveParams {
    pub pistons: u32,
    pub displacement_max_m3_per_rev: f64,
    pub swash_angle_max_rad: f64,
    pub speed_nominal_rad_s: f64,
    pub pressure_nominal_pa: f64,
    pub motor_torque_nominal_nm: f64,
    pub motor_voltage_nominal_v: f64,
    pub gear_ratio: f64,
    pub ballscrew_lead_m: f64,
    /// None: derived from what the motor can push through the screw.
    pub ballscrew_force_nominal_n: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ActiveToml {
    pistons: Option<i64>,
    displacement_max_m3_per_rev: Option<f64>,
    swash_angle_max_deg: Option<f64>,
    speed_nominal_rpm: Option<f64>,
    pressure_nominal_pa: Option<f64>,
    motor_torque_nominal_nm: Option<f64>,
    motor_voltage_nominal_v: Option<f64>,
    gear_ratio: Option<f64>,
    ballscrew_lead_m: Option<f64>,
    ballscrew_force_nominal_n: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigToml {
    name: Option<String>,
    description: Option<String>,
    preset: Option<String>,
    active: Option<ActiveToml>,
    #[serde(default)]
    options: Options,
    #[serde(default)]
    overrides: BTreeMap<String, f64>,
    #[serde(default)]
    fluid: Option<FluidCoefficients>,
}

/// A complete configuration: actives, options, overrides.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub name: String,
    pub description: String,
    pub active: ActiveParams,
    pub options: Options,
    pub overrides: BTreeMap<String, f64>,
    pub fluid: FluidCoefficients,
    /// Where the configuration came from (file name or `preset NAME`), for messages.
    pub origin: String,
}

const PRESET_PROTOTYPE: &str = include_str!("../data/presets/prototype.toml");
const PRESET_EVDP37KW: &str = include_str!("../data/presets/evdp37kw.toml");

/// Preset names.
pub const PRESETS: [&str; 2] = ["prototype", "evdp37kw"];

impl Config {
    /// A built-in preset.
    pub fn preset(name: &str) -> Result<Config, ParamError> {
        let text = match name {
            "prototype" => PRESET_PROTOTYPE,
            "evdp37kw" => PRESET_EVDP37KW,
            _ => {
                return Err(ParamError::UnknownPreset {
                    name: name.to_string(),
                    valid: PRESETS.join(", "),
                })
            }
        };
        Self::from_toml_str(text, &format!("preset {name}"))
    }

    /// Parse a configuration (an overlay with `preset = ...` or a full set of actives).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ParamError> {
        let raw: ConfigToml = toml::from_str(text).map_err(|e| ParamError::Toml {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let base = match &raw.preset {
            Some(p) => Some(Self::preset(p)?),
            None => None,
        };
        let a = raw.active.clone().unwrap_or_default();
        let miss = |field: &str, expected: &str| ParamError::Missing {
            origin: origin.to_string(),
            field: field.to_string(),
            expected: expected.to_string(),
        };
        let b = base.as_ref().map(|c| c.active);
        let pistons = match (a.pistons, b) {
            (Some(v), _) => v,
            (None, Some(b)) => b.pistons as i64,
            (None, None) => return Err(miss("pistons", "piston count, integer 3..=15")),
        };
        macro_rules! take {
            ($field:ident, $bfield:ident, $conv:expr, $expected:expr) => {
                match (a.$field, b) {
                    (Some(v), _) => $conv(v),
                    (None, Some(b)) => b.$bfield,
                    (None, None) => return Err(miss(stringify!($field), $expected)),
                }
            };
        }
        let id = |v: f64| v;
        let active = ActiveParams {
            pistons: u32::try_from(pistons).unwrap_or(0),
            displacement_max_m3_per_rev: take!(
                displacement_max_m3_per_rev,
                displacement_max_m3_per_rev,
                id,
                "maximum displacement in m^3/rev, > 0"
            ),
            swash_angle_max_rad: take!(
                swash_angle_max_deg,
                swash_angle_max_rad,
                f64::to_radians,
                "maximum swashplate angle in deg, 0 < x < 90"
            ),
            speed_nominal_rad_s: take!(
                speed_nominal_rpm,
                speed_nominal_rad_s,
                |v: f64| v * PI / 30.0,
                "nominal shaft speed in rpm, > 0"
            ),
            pressure_nominal_pa: take!(
                pressure_nominal_pa,
                pressure_nominal_pa,
                id,
                "nominal pressure in Pa, > 0"
            ),
            motor_torque_nominal_nm: take!(
                motor_torque_nominal_nm,
                motor_torque_nominal_nm,
                id,
                "servo motor nominal torque in N m, > 0"
            ),
            motor_voltage_nominal_v: take!(
                motor_voltage_nominal_v,
                motor_voltage_nominal_v,
                id,
                "servo motor nominal voltage in V, > 0"
            ),
            gear_ratio: take!(
                gear_ratio,
                gear_ratio,
                id,
                "gearbox ratio, >= 1 (1 = no gearbox)"
            ),
            ballscrew_lead_m: take!(
                ballscrew_lead_m,
                ballscrew_lead_m,
                id,
                "ball-screw lead in m/rev, > 0"
            ),
            ballscrew_force_nominal_n: match (a.ballscrew_force_nominal_n, b) {
                (Some(v), _) => Some(v),
                (None, Some(b)) => b.ballscrew_force_nominal_n,
                (None, None) => None,
            },
        };
        let mut overrides = base
            .as_ref()
            .map(|c| c.overrides.clone())
            .unwrap_or_default();
        overrides.extend(raw.overrides.clone());
        let cfg = Config {
            name: raw
                .name
                .or_else(|| base.as_ref().map(|c| c.name.clone()))
                .unwrap_or_else(|| "custom".into()),
            description: raw
                .description
                .or_else(|| base.as_ref().map(|c| c.description.clone()))
                .unwrap_or_default(),
            active,
            options: if text_has_table(text, "options") {
                raw.options
            } else {
                base.as_ref().map(|b| b.options).unwrap_or_default()
            },
            overrides,
            fluid: raw
                .fluid
                .or(base.as_ref().map(|c| c.fluid))
                .unwrap_or_default(),
            origin: origin.to_string(),
        };
        cfg.validate(pistons)?;
        Ok(cfg)
    }

    fn validate(&self, pistons_raw: i64) -> Result<(), ParamError> {
        let a = &self.active;
        let o = &self.origin;
        let bad = |field: &str, value: f64, unit: &str, expected: &str| {
            Err(ParamError::OutOfRange {
                origin: o.clone(),
                field: format!("[active].{field}"),
                value,
                unit: unit.into(),
                expected: expected.into(),
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(3..=15).contains(&pistons_raw) {
            return bad(
                "pistons",
                pistons_raw as f64,
                "",
                "an integer piston count from 3 to 15",
            );
        }
        if !pos(a.displacement_max_m3_per_rev) || a.displacement_max_m3_per_rev > 1e-2 {
            return bad(
                "displacement_max_m3_per_rev",
                a.displacement_max_m3_per_rev,
                "m^3/rev",
                "> 0 and <= 0.01 m^3/rev (note: 12.3 mL/rev = 12.3e-6)",
            );
        }
        let deg = a.swash_angle_max_rad.to_degrees();
        if !(deg.is_finite() && deg > 0.0 && deg < 90.0) {
            return bad(
                "swash_angle_max_deg",
                deg,
                "deg",
                "> 0 deg and < 90 deg (typical 15-21 deg)",
            );
        }
        if deg > 45.0 {
            return bad(
                "swash_angle_max_deg",
                deg,
                "deg",
                "<= 45 deg for an axial piston swashplate pump",
            );
        }
        if !pos(a.speed_nominal_rad_s) {
            return bad(
                "speed_nominal_rpm",
                a.speed_nominal_rad_s * 30.0 / PI,
                "rpm",
                "> 0 rpm",
            );
        }
        if !pos(a.pressure_nominal_pa) || a.pressure_nominal_pa > 1e8 {
            return bad(
                "pressure_nominal_pa",
                a.pressure_nominal_pa,
                "Pa",
                "> 0 Pa and <= 100 MPa (note: 28 MPa = 28e6)",
            );
        }
        if !pos(a.motor_torque_nominal_nm) {
            return bad(
                "motor_torque_nominal_nm",
                a.motor_torque_nominal_nm,
                "N m",
                "> 0 N m",
            );
        }
        if !pos(a.motor_voltage_nominal_v) {
            return bad(
                "motor_voltage_nominal_v",
                a.motor_voltage_nominal_v,
                "V",
                "> 0 V",
            );
        }
        if !(a.gear_ratio.is_finite() && (1.0..=MAX_GEAR_RATIO).contains(&a.gear_ratio)) {
            return bad(
                "gear_ratio",
                a.gear_ratio,
                "-",
                ">= 1 and <= 1000 (1 = no gearbox; the gearbox reduces speed)",
            );
        }
        if !pos(a.ballscrew_lead_m) || a.ballscrew_lead_m > 0.1 {
            return bad(
                "ballscrew_lead_m",
                a.ballscrew_lead_m,
                "m/rev",
                "> 0 and <= 0.1 m/rev (note: 5 mm = 0.005)",
            );
        }
        if let Some(f) = a.ballscrew_force_nominal_n {
            if !pos(f) {
                return bad("ballscrew_force_nominal_n", f, "N", "> 0 N");
            }
        }
        for (k, v) in &self.overrides {
            let out = |unit: &str, expected: String| {
                Err(ParamError::OutOfRange {
                    origin: o.clone(),
                    field: format!("[overrides].\"{k}\""),
                    value: *v,
                    unit: unit.into(),
                    expected,
                })
            };
            if !v.is_finite() {
                return out("", "a finite number".into());
            }
            if k == "gear.ratio" && !(1.0..=MAX_GEAR_RATIO).contains(v) {
                return out(
                    "-",
                    ">= 1 and <= 1000 (as [active].gear_ratio; 1 = no gearbox)".into(),
                );
            }
            if let Some((unit, what)) = positive_override(k) {
                if *v <= 0.0 {
                    return out(unit, format!("> 0 {unit} ({what} must be positive)"));
                }
            }
        }
        self.fluid
            .validate()
            .map_err(|(field, value, unit, expected)| ParamError::OutOfRange {
                origin: o.clone(),
                field: format!("[fluid].{field}"),
                value,
                unit: unit.into(),
                expected: expected.into(),
            })?;
        Ok(())
    }

    /// Load a preset name or a TOML file's text (the caller reads the file).
    pub fn with_overrides(mut self, extra: &BTreeMap<String, f64>) -> Self {
        self.overrides
            .extend(extra.iter().map(|(k, v)| (k.clone(), *v)));
        self
    }
}

fn text_has_table(text: &str, table: &str) -> bool {
    let needle = format!("[{table}]");
    text.lines().any(|l| l.trim_start().starts_with(&needle))
}

/// The full generated parameter set, in generation order, with lookup by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelParams {
    pub name: String,
    pub options: Options,
    pub fluid: FluidCoefficients,
    pub params: Vec<Param>,
    #[serde(skip)]
    index: BTreeMap<String, usize>,
}

impl ModelParams {
    fn rebuild_index(&mut self) {
        self.index = self
            .params
            .iter()
            .enumerate()
            .map(|(i, p)| (p.name.clone(), i))
            .collect();
    }
    /// Value by name.
    pub fn get(&self, name: &str) -> Result<f64, ParamError> {
        self.index
            .get(name)
            .map(|&i| self.params[i].value)
            .ok_or_else(|| ParamError::NotDefined {
                name: name.to_string(),
            })
    }
    /// Entry by name.
    pub fn entry(&self, name: &str) -> Option<&Param> {
        self.index.get(name).map(|&i| &self.params[i])
    }
    /// Change one value after generation (nothing downstream is re-derived: used by studies that
    /// perturb the plant while the controller stays tuned to the nominal parameters).
    pub fn set(&mut self, name: &str, value: f64, source: &str) -> Result<(), ParamError> {
        let i = *self
            .index
            .get(name)
            .ok_or_else(|| ParamError::UnknownParameter {
                origin: "set".into(),
                name: name.to_string(),
                hint: suggest(name, self.params.iter().map(|p| p.name.as_str())),
            })?;
        self.params[i].value = value;
        self.params[i].source = source.to_string();
        Ok(())
    }
    /// All names.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.params.iter().map(|p| p.name.as_str())
    }
    /// Fluid model.
    pub fn fluid_model(&self) -> Fluid {
        Fluid { c: self.fluid }
    }
    /// Re-index after deserialisation.
    pub fn reindexed(mut self) -> Self {
        self.rebuild_index();
        self
    }
    /// Total mass, kg.
    pub fn mass_total_kg(&self) -> f64 {
        self.get("mass.total_kg").unwrap_or(f64::NAN)
    }
    /// TOML text of the whole set (an `[overrides]`-style overlay: loading it with the preset
    /// reproduces the set). Used as the MCAP `params.toml` attachment.
    pub fn to_toml_string(&self) -> String {
        let mut s = format!("# evdp-twin generated parameter set `{}`\n# name = value  # unit | class | source\n[generated]\n", self.name);
        for p in &self.params {
            s.push_str(&format!(
                "\"{}\" = {:e}  # {} | {:?} | {}\n",
                p.name,
                p.value,
                p.unit,
                p.class,
                p.source.replace('\n', " ")
            ));
        }
        s
    }
}

/// "did you mean" hint from a list of names.
pub fn suggest<'a>(name: &str, names: impl Iterator<Item = &'a str>) -> String {
    let all: Vec<&str> = names.collect();
    let prefix = name.split('.').next().unwrap_or("");
    let close: Vec<&str> = all
        .iter()
        .copied()
        .filter(|n| {
            n.starts_with(prefix) || n.contains(name.split('.').next_back().unwrap_or(name))
        })
        .take(12)
        .collect();
    if close.is_empty() {
        format!(" (see `evdp params` for the {} valid names)", all.len())
    } else {
        format!(" (similar valid names: {})", close.join(", "))
    }
}

/// Wilson-type split of the pump's nominal loss torque (issue 12 item 2, [assumption], a typical
/// split for axial piston units at their rating point): share proportional to the pressure
/// (`pump.friction_pressure_coeff`), constant share (`pump.friction_constant_nm`); the rest is
/// viscous (`pump.friction_coefficient_m3`, fitted on the running model).
pub const FRICTION_PRESSURE_SHARE: f64 = 0.40;
/// See [`FRICTION_PRESSURE_SHARE`].
pub const FRICTION_CONSTANT_SHARE: f64 = 0.10;
/// Default `pump.friction_displacement_slope` k_m (see its source text).
pub const FRICTION_DISPLACEMENT_SLOPE: f64 = 0.30;

/// Builder that records every value and consumes overrides.
struct Builder<'a> {
    params: Vec<Param>,
    overrides: &'a BTreeMap<String, f64>,
    used: Vec<String>,
}

impl Builder<'_> {
    fn put(&mut self, name: &str, value: f64, unit: &str, class: Class, source: &str) -> f64 {
        let (v, src) = match self.overrides.get(name) {
            Some(&ov) => {
                self.used.push(name.to_string());
                (
                    ov,
                    format!("override from configuration (generated value {value:.6e}: {source})"),
                )
            }
            None => (value, source.to_string()),
        };
        self.params.push(Param {
            name: name.to_string(),
            value: v,
            unit: unit.to_string(),
            class,
            source: src,
        });
        v
    }
}

/// Generate every parameter from the configuration (seed Step 2).
pub fn estimate(cfg: &Config) -> Result<ModelParams, ParamError> {
    use Class::*;
    let cat = Catalogue::embedded()?;
    let a = &cfg.active;
    let mut b = Builder {
        params: Vec::with_capacity(200),
        overrides: &cfg.overrides,
        used: Vec::new(),
    };
    let fluid = Fluid { c: cfg.fluid };

    // ---------------------------------------------------------------- actives
    let z = b.put(
        "pump.pistons",
        a.pistons as f64,
        "-",
        Active,
        "active parameter",
    );
    let d_max = b.put(
        "pump.displacement_max_m3_per_rev",
        a.displacement_max_m3_per_rev,
        "m^3/rev",
        Active,
        "active parameter",
    );
    let alpha_max = b.put(
        "pump.swash_angle_max_rad",
        a.swash_angle_max_rad,
        "rad",
        Active,
        "active parameter",
    );
    let w_nom = b.put(
        "pump.speed_nominal_rad_s",
        a.speed_nominal_rad_s,
        "rad/s",
        Active,
        "active parameter",
    );
    let p_nom = b.put(
        "pump.pressure_nominal_pa",
        a.pressure_nominal_pa,
        "Pa",
        Active,
        "active parameter",
    );
    let t_mn = b.put(
        "motor.torque_nominal_nm",
        a.motor_torque_nominal_nm,
        "N m",
        Active,
        "active parameter",
    );
    let u_n = b.put(
        "motor.voltage_nominal_v",
        a.motor_voltage_nominal_v,
        "V",
        Active,
        "active parameter",
    );
    let i_g = b.put(
        "gear.ratio",
        a.gear_ratio,
        "-",
        Active,
        "active parameter (1 = no gearbox)",
    );
    let lead = b.put(
        "screw.lead_m",
        a.ballscrew_lead_m,
        "m/rev",
        Active,
        "active parameter",
    );

    // ---------------------------------------------------------------- servo motor (Eq. 1-3, MODEL.md 2.1.1)
    let mref = cat.motor("393023")?;
    let src_m = format!(
        "scaling law from maxon 393023 ({}; {})",
        mref.status, mref.source
    );
    let t_star = t_mn / mref.nominal_torque_nm;
    let l_star_m = b.put(
        "motor.length_ratio",
        t_star.powf(1.0 / 3.5),
        "-",
        Driven,
        &format!(
            "l* = T*^(1/3.5), T* = T_mn/{:.4} N m; {src_m}",
            mref.nominal_torque_nm
        ),
    );
    let u_star = u_n / mref.nominal_voltage_v;
    let m_motor = b.put(
        "motor.mass_kg",
        mref.mass_kg * t_star.powf(3.0 / 3.5),
        "kg",
        Driven,
        &format!("M* = T*^(3/3.5); {src_m}"),
    );
    let j_m = b.put(
        "motor.inertia_kgm2",
        mref.rotor_inertia_kgm2 * t_star.powf(5.0 / 3.5),
        "kg m^2",
        Driven,
        &format!("J* = T*^(5/3.5); {src_m}"),
    );
    let kt_star = u_star * l_star_m;
    let kt = b.put(
        "motor.kt",
        mref.kt_nm_a * kt_star,
        "N m/A",
        Driven,
        &format!("Kt* = U_n* T*^(1/3.5) (winding tracks max speed at U_n) [assumption]; {src_m}"),
    );
    let kt_star = kt / mref.kt_nm_a;
    let r_m = b.put(
        "motor.resistance_ohm",
        mref.terminal_resistance_ohm * kt_star * kt_star * t_star.powf(-5.0 / 3.5),
        "ohm",
        Driven,
        &format!("terminal (phase-to-phase) R* = Kt*^2 T*^(-5/3.5) (Km law); {src_m}"),
    );
    let l_m = b.put(
        "motor.inductance_h",
        mref.terminal_inductance_h * kt_star * kt_star * t_star.powf(-3.0 / 3.5),
        "H",
        Driven,
        &format!("terminal L* = Kt*^2 T*^(-3/3.5); {src_m}"),
    );
    let w_max_m = b.put(
        "motor.speed_max_rad_s",
        mref.max_permissible_speed_rpm * PI / 30.0 * t_star.powf(-1.0 / 3.5),
        "rad/s",
        Driven,
        &format!("w_max* = T*^(-1/3.5); {src_m}"),
    );
    let t0 = b.put("motor.friction_torque_nm", mref.kt_nm_a * mref.no_load_current_a * t_star, "N m", Empirical, &format!("rotor (friction+iron) loss torque T_0 = Kt I_0 of the reference, scaled as T* [assumption]; {src_m}"));
    let i_0 = t0 / kt;
    b.put(
        "motor.speed_no_load_rad_s",
        (u_n - r_m * i_0) / kt,
        "rad/s",
        Driven,
        "(U_n - R I_0)/Kt",
    );
    let i_nom = b.put(
        "motor.current_nominal_a",
        t_mn / kt + i_0,
        "A",
        Driven,
        "T_mn/Kt + I_0",
    );
    let rth_wh = b.put(
        "motor.rth_winding_housing_k_w",
        mref.rth_wh_k_w * t_star.powf(-1.0 / 3.5),
        "K/W",
        Driven,
        &format!("Eq. 8: R_sst = R_ref T*^(-1/3.5) (conduction); {src_m}"),
    );
    b.put("motor.rth_housing_ambient_k_w", mref.rth_ha_k_w * t_star.powf(-2.0 / 3.5), "K/W", Driven, &format!("R* = T*^(-2/3.5) (convection in air; listed for reference, the submerged motor uses Eq. 9); {src_m}"));
    let wind_frac = b.put(
        "motor.winding_mass_fraction",
        0.15,
        "-",
        Empirical,
        "[estimate] MODEL.md 3.6.1",
    );
    let cp_cu = b.put(
        "motor.cp_copper_j_kg_k",
        385.0,
        "J/(kg K)",
        Empirical,
        "copper, MODEL.md 3.6.1",
    );
    let cp_shell = b.put(
        "motor.cp_shell_j_kg_k",
        600.0,
        "J/(kg K)",
        Empirical,
        "[estimate] steel/aluminium mix, MODEL.md 3.6.1",
    );
    b.put(
        "motor.winding_capacity_j_k",
        wind_frac * m_motor * cp_cu,
        "J/K",
        Driven,
        "winding mass fraction x motor mass x cp copper",
    );
    b.put(
        "motor.shell_capacity_j_k",
        (1.0 - wind_frac) * m_motor * cp_shell,
        "J/K",
        Driven,
        "rest of motor mass x cp shell",
    );
    b.put(
        "motor.copper_temp_coeff_per_k",
        0.00393,
        "1/K",
        Empirical,
        "copper resistivity temperature coefficient at 20 degC (IEC 60028)",
    );
    b.put(
        "motor.resistance_ref_temperature_k",
        298.15,
        "K",
        Empirical,
        "[assumption] catalogue resistance at 25 degC",
    );
    b.put(
        "motor.pole_pairs",
        1.0,
        "-",
        Empirical,
        "[estimate] MODEL.md 3.2.1 (irrelevant in the DC-equivalent model)",
    );
    let i_max = b.put(
        "motor.current_max_a",
        3.5 * i_nom,
        "A",
        Empirical,
        "[estimate] 3.5 x nominal current (controller_defaults)",
    );
    b.put(
        "motor.rotor_smoothing_speed_rad_s",
        1.0,
        "rad/s",
        Empirical,
        "[assumption] smoothing speed of sgn(w) in the rotor friction torque, sgn ~ x/sqrt(1+x^2)",
    );

    // ---------------------------------------------------------------- pump (MODEL.md 2.1.2)
    let pref = cat.pump(18)?;
    let src_p = format!(
        "scaling law from Rexroth {} size {} ({}; {})",
        pref.series, pref.size, pref.status, pref.source
    );
    let d_star = d_max / pref.displacement_m3_per_rev;
    let m_pump = b.put(
        "pump.mass_kg",
        pref.mass_kg * d_star,
        "kg",
        Driven,
        &format!("M* = D* (geometric similarity); {src_p}"),
    );
    b.put(
        "pump.inertia_kgm2",
        pref.moment_of_inertia_kgm2 * d_star.powf(5.0 / 3.0),
        "kg m^2",
        Driven,
        &format!(
            "J* = D*^(5/3); reference inertia is an {} ({src_p})",
            pref.moment_of_inertia_status
        ),
    );
    b.put(
        "pump.torque_max_nm",
        pref.max_torque_nm * d_star,
        "N m",
        Driven,
        &format!("T_max* = D*; {src_p}"),
    );
    b.put("pump.speed_max_industrial_rad_s", pref.max_speed_rpm * PI / 30.0 * d_star.powf(-1.0 / 3.0), "rad/s", Driven, &format!("n_max* = D*^(-1/3), industrial reference; informative only, the nominal speed is active; {src_p}"));
    // geometry: reference layout is the 12.3 cc design (thermal_defaults)
    let l_d = b.put("pump.length_ratio_design", (d_max / 12.3e-6).powf(1.0 / 3.0), "-", Driven, "l* = (D_max/12.3 cc)^(1/3): geometry defaults are for the 12.3 cc design (reference-components [thermal_defaults])");
    let r_pitch = b.put(
        "pump.pitch_radius_m",
        0.0195 * l_d,
        "m",
        Driven,
        "[estimate] 19.5 mm at 12.3 cc (block diameter 55 mm) scaled with l*",
    );
    let zapr = d_max / (2.0 * alpha_max.tan());
    let a_p = b.put(
        "pump.piston_area_m2",
        zapr / (z * r_pitch),
        "m^2",
        Driven,
        "z A_p R = D_max/(2 tan alpha_max) (MODEL.md 3.2.4)",
    );
    let d_p = (4.0 * a_p / PI).sqrt();
    b.put(
        "pump.piston_mass_kg",
        7850.0 * a_p * 3.2 * d_p,
        "kg",
        Empirical,
        "[estimate] steel piston + slipper, length 3.2 bores",
    );
    b.put(
        "pump.timing_delta_rad",
        4f64.to_radians(),
        "rad",
        Empirical,
        "[estimate] port-switch delay after dead centre, 3-5 deg (MODEL.md 3.2.4)",
    );
    b.put("pump.port_transition_rad", 10f64.to_radians(), "rad", Empirical, "[estimate] shaft angle over which a cylinder's pressure changes at a kidney switch (relief grooves); per-piston load moment only");
    b.put(
        "pump.pivot_offset_m",
        0.0,
        "m",
        Empirical,
        "[estimate] tilt-axis offset e_s from the slipper plane (MODEL.md 3.2.4), 0 = none",
    );
    b.put(
        "swash.inertia_kgm2",
        2.0e-4 * (d_max / 12.3e-6).powf(5.0 / 3.0),
        "kg m^2",
        Driven,
        "[estimate] 2e-4 kg m^2 at 12.3 cc, scaled D*^(5/3) (MODEL.md 3.2.2)",
    );
    b.put(
        "swash.viscous_nms_rad",
        0.02,
        "N m s/rad",
        Empirical,
        "[estimate] cradle viscous coefficient c_sw, small",
    );
    b.put(
        "swash.coulomb_nm",
        0.2,
        "N m",
        Empirical,
        "[estimate] cradle Coulomb friction M_fric, small",
    );
    b.put(
        "swash.coulomb_smoothing_rad_s",
        0.005,
        "rad/s",
        Empirical,
        "[assumption] smoothing rate of sgn(dalpha/dt), sgn ~ x/sqrt(1+x^2)",
    );
    let l_arm = b.put(
        "swash.lever_arm_m",
        0.030 * l_d,
        "m",
        Driven,
        "[estimate] 30 mm at 12.3 cc scaled with l* (MODEL.md 3.2.4: >= 25-35 mm)",
    );
    b.put(
        "swash.stop_angle_rad",
        alpha_max + 1f64.to_radians(),
        "rad",
        Empirical,
        "[assumption] mechanical end stop 1 deg beyond the max angle",
    );
    b.put(
        "swash.bar_mass_kg",
        0.05 * l_d.powi(3),
        "kg",
        Empirical,
        "[estimate] linkage bar, moves with the nut",
    );

    // efficiency fits (Eq. 4-5)
    let eta_v = b.put(
        "pump.eta_v_nominal",
        0.95,
        "-",
        Empirical,
        "seed Step 2.3.1 (assumed)",
    );
    let eta_m = b.put(
        "pump.eta_m_nominal",
        0.90,
        "-",
        Empirical,
        "seed Step 2.3.1 (assumed)",
    );
    let t_fit = b.put(
        "pump.fit_temperature_k",
        323.15,
        "K",
        Empirical,
        "[assumption] 50 degC rating temperature (MODEL.md 2.3)",
    );
    let mu_fit = fluid.viscosity(p_nom * 0.5, t_fit);
    b.put(
        "pump.fit_viscosity_pa_s",
        mu_fit,
        "Pa s",
        Driven,
        "mu(T_fit, p_nom/2) from the fluid model",
    );
    let q_pv_nom = (1.0 - eta_v) * d_max * w_nom / (2.0 * PI);
    let e_pv = b.put(
        "pump.leakage_coefficient_m3",
        q_pv_nom * mu_fit / p_nom,
        "m^3",
        Empirical,
        "Eq. 4 fit: E_pv = (1-eta_v) D_max S_nom/(2 pi) mu_nom/dp_nom",
    );
    let t_th_nom = d_max * p_nom / (2.0 * PI);
    // Wilson-type split of the nominal loss torque T_pm,nom = T_th,nom (1/eta_m - 1) (issue 12
    // item 2, MODEL.md 2.3): pressure-proportional (Coulomb) friction, constant drag, and the
    // viscous rest that the fit on the running model adjusts
    let t_pm_nom = t_th_nom * (1.0 / eta_m - 1.0);
    let c_f_default = FRICTION_PRESSURE_SHARE * (1.0 / eta_m - 1.0);
    let t_c_default = FRICTION_CONSTANT_SHARE * t_pm_nom;
    b.put(
        "pump.friction_coefficient_m3",
        (1.0 - FRICTION_PRESSURE_SHARE - FRICTION_CONSTANT_SHARE) * t_pm_nom / (mu_fit * w_nom),
        "m^3",
        Empirical,
        "Eq. 5 fit: E_pm = (viscous share) T_th,nom (1/eta_m - 1)/(mu_nom S_nom)",
    );
    b.put(
        "pump.leakage_displacement_slope",
        0.0,
        "-",
        Empirical,
        "[assumption] k_v of g_v(x) = 1 + k_v (x - 1), default 0: laminar gap leakage (piston-bore at its mean engagement, slippers, valve plate) is to first order independent of the stroke (MODEL.md 2.3)",
    );
    b.put(
        "pump.turbulent_leakage_coefficient_m2",
        0.0,
        "m^2",
        Empirical,
        "[assumption] E_pt of the turbulent leakage E_pt sign(dp) sqrt(2 |dp| / rho) (orifice-type gap flow), default 0",
    );
    b.put(
        "pump.friction_displacement_slope",
        FRICTION_DISPLACEMENT_SLOPE,
        "-",
        Empirical,
        "[assumption] k_m of h_m(x) = 1 + k_m (x - 1): the piston-bore share (~30 %) of the viscous drag scales with the piston speed, i.e. with the stroke x; slipper and valve-plate drag do not",
    );
    b.put(
        "pump.friction_pressure_coeff",
        c_f_default,
        "-",
        Empirical,
        "[assumption] Wilson C_f = 0.40 (1/eta_m - 1): 40 % of the nominal loss torque pressure-proportional (typical split for axial piston units; Wilson 1950, McCandlish & Dorey 1984 form, not readable here)",
    );
    b.put(
        "pump.friction_constant_nm",
        t_c_default,
        "N m",
        Empirical,
        "[assumption] Wilson T_c = 10 % of the nominal loss torque (seals, bearings: typical split)",
    );
    b.put(
        "pump.displacement_gain",
        1.0,
        "-",
        Empirical,
        "[assumption] actual / nominal displacement at the same swash angle, default 1 (calibrate fits it, issue 13)",
    );
    b.put(
        "swash.angle_sensor_offset_rad",
        0.0,
        "rad",
        Empirical,
        "[assumption] swash-angle sensor reading minus the true angle, default 0 (calibrate fits it, issue 13); the twin's swash angle is the reading, the displacement follows the true angle",
    );

    // ---------------------------------------------------------------- gearbox (MODEL.md 2.2 step 1, Eq. 6)
    if i_g > 1.0 + 1e-9 {
        let (g, ok) =
            cat.select_gearhead(i_g, t_mn * i_g)
                .ok_or_else(|| ParamError::NoCatalogueRow {
                    what: format!("gearhead for ratio {i_g}"),
                })?;
        let src_g = format!(
            "maxon {} {} ({}-stage, catalogue ratio {:.4}{}{}; {}; {})",
            g.family,
            g.part_number,
            g.stages,
            g.ratio,
            if (g.ratio - i_g).abs() > 1e-6 {
                ", nearest to the active ratio; kinematics use the active ratio"
            } else {
                ""
            },
            if ok {
                ""
            } else {
                "; WARNING: rating below T_mn x ratio"
            },
            g.status,
            g.source
        );
        b.put("gear.mass_kg", g.mass_kg, "kg", Driven, &src_g);
        b.put(
            "gear.inertia_input_kgm2",
            g.inertia_input_kgm2,
            "kg m^2",
            Driven,
            &src_g,
        );
        let e_g = b.put("gear.max_efficiency", g.max_efficiency, "-", Driven, &src_g);
        let t_g = b.put(
            "gear.max_torque_out_nm",
            g.max_continuous_torque_nm,
            "N m",
            Driven,
            &src_g,
        );
        let s_g = b.put(
            "gear.max_input_speed_rad_s",
            g.max_input_speed_rpm * PI / 30.0,
            "rad/s",
            Driven,
            &format!("{} ({})", src_g, g.max_input_speed_status),
        );
        b.put("gear.viscous_nms_rad", (t_g / i_g) * (1.0 - e_g) / (e_g * s_g), "N m s/rad", Empirical, "Eq. 6 with the rated torque referred to the input: f_g = (T_max/i)(1-E_max)/(E_max S_max)");
    } else {
        for (n, u) in [
            ("gear.mass_kg", "kg"),
            ("gear.inertia_input_kgm2", "kg m^2"),
            ("gear.viscous_nms_rad", "N m s/rad"),
        ] {
            b.put(n, 0.0, u, Driven, "no gearbox (ratio 1)");
        }
        b.put(
            "gear.max_efficiency",
            1.0,
            "-",
            Driven,
            "no gearbox (ratio 1)",
        );
    }
    let j_g = b
        .params
        .iter()
        .rev()
        .find(|p| p.name == "gear.inertia_input_kgm2")
        .map(|p| p.value)
        .unwrap_or(0.0);
    let f_g = b
        .params
        .iter()
        .rev()
        .find(|p| p.name == "gear.viscous_nms_rad")
        .map(|p| p.value)
        .unwrap_or(0.0);
    let m_gear = b
        .params
        .iter()
        .rev()
        .find(|p| p.name == "gear.mass_kg")
        .map(|p| p.value)
        .unwrap_or(0.0);

    // ---------------------------------------------------------------- ball screw (MODEL.md 2.2 step 2, Eq. 6)
    let eta_s = b.put(
        "screw.max_efficiency",
        0.90,
        "-",
        Empirical,
        "seed Step 2.3.2 (assumed)",
    );
    let f_motor = 2.0 * PI * t_mn * i_g * eta_s / lead;
    let f_req = match a.ballscrew_force_nominal_n {
        Some(f) => b.put("screw.force_nominal_n", f, "N", Active, "active parameter"),
        None => b.put(
            "screw.force_nominal_n",
            f_motor,
            "N",
            Driven,
            "[assumption] not given: 2 pi T_mn i_g E_max / lead (what the motor can push)",
        ),
    };
    let (s, exact, ok) =
        cat.select_ballscrew(lead, f_req)
            .ok_or_else(|| ParamError::NoCatalogueRow {
                what: format!("ball screw lead {lead} m"),
            })?;
    let src_s = format!(
        "{} {} (lead {} m{}{}; {}; {})",
        s.manufacturer,
        s.article,
        s.lead_m,
        if exact {
            ""
        } else {
            ", nearest catalogue lead; kinematics use the active lead"
        },
        if ok {
            ""
        } else {
            "; WARNING: Ca below the requested force"
        },
        s.status,
        s.source
    );
    let ca = b.put("screw.ca_n", s.ca_n, "N", Driven, &src_s);
    b.put("screw.c0a_n", s.c0a_n, "N", Driven, &src_s);
    b.put("screw.diameter_m", s.diameter_m, "m", Driven, &src_s);
    let m_nut = b.put("screw.nut_mass_kg", s.nut_mass_kg, "kg", Driven, &src_s);
    let x_max = l_arm * alpha_max.tan();
    let l_shaft = b.put(
        "screw.shaft_length_m",
        2.0 * x_max + 0.05,
        "m",
        Driven,
        "[estimate] full stroke 2 L_arm tan(alpha_max) + 50 mm for nut and bearings",
    );
    let m_shaft = b.put(
        "screw.shaft_mass_kg",
        s.shaft_mass_per_length_kg_per_m * l_shaft,
        "kg",
        Driven,
        &format!("mass per length x length ({})", s.shaft_mass_inertia_status),
    );
    let j_s = b.put(
        "screw.shaft_inertia_kgm2",
        s.shaft_inertia_per_length_kgm2_per_m * l_shaft,
        "kg m^2",
        Driven,
        &format!(
            "inertia per length x length ({})",
            s.shaft_mass_inertia_status
        ),
    );
    let v_max = b.put(
        "screw.max_nut_speed_m_s",
        w_max_m / i_g * lead / (2.0 * PI),
        "m/s",
        Driven,
        "motor max speed through gear and lead",
    );
    let f_s = b.put("screw.viscous_ns_m", ca * (1.0 - eta_s) / (eta_s * v_max), "N s/m", Empirical, "Eq. 6: f_s = F_max (1-E_max)/(E_max S_max) with F_max = Ca [assumption], S_max = max nut speed");
    let _ = f_s;

    // ---------------------------------------------------------------- hydraulic network (MODEL.md 3.5)
    let dd = d_max / 12.3e-6;
    let q_max = d_max * w_nom / (2.0 * PI);
    b.put(
        "hyd.flow_ideal_max_m3_s",
        q_max,
        "m^3/s",
        Driven,
        "D_max S_nom/(2 pi)",
    );
    b.put(
        "hyd.volume_port_a_m3",
        20e-6 * dd,
        "m^3",
        Driven,
        "[estimate] 20 cm^3 at 12.3 cc, scaled D* (MODEL.md 3.5)",
    );
    b.put(
        "hyd.volume_port_b_m3",
        20e-6 * dd,
        "m^3",
        Driven,
        "[estimate] 20 cm^3 at 12.3 cc, scaled D*",
    );
    b.put(
        "hyd.volume_drain_m3",
        150e-6 * dd,
        "m^3",
        Driven,
        "[estimate] 0.15 L at 12.3 cc, scaled D*",
    );
    b.put(
        "hyd.volume_transmission_m3",
        50e-6 * dd,
        "m^3",
        Driven,
        "[estimate] 0.05 L at 12.3 cc, scaled D*",
    );
    b.put(
        "hyd.volume_motor_m3",
        50e-6 * dd,
        "m^3",
        Driven,
        "[estimate] 0.05 L at 12.3 cc, scaled D*",
    );
    b.put(
        "hyd.volume_sink_m3",
        10e-3,
        "m^3",
        Driven,
        "seed Step 5.1: 10 L heat sink",
    );
    let dp_cv = b.put(
        "hyd.check_valve_dp_at_max_flow_pa",
        0.05e6,
        "Pa",
        Empirical,
        "[estimate] suction (inner-port) path drop at full flow",
    );
    b.put(
        "hyd.check_valve_conductance_m3_s_pa",
        q_max / dp_cv,
        "m^3/(s Pa)",
        Driven,
        "full flow / drop",
    );
    let dp_lv = b.put("hyd.load_valve_override_pa", 0.1e6, "Pa", Empirical, "[estimate] load-valve pressure rise above set point at full flow (stiffness of the pressure-setting boundary)");
    b.put(
        "hyd.load_valve_conductance_m3_s_pa",
        q_max / dp_lv,
        "m^3/(s Pa)",
        Driven,
        "full flow / override",
    );
    let dp_case = b.put("hyd.case_dp_nominal_pa", 0.2e6, "Pa", Empirical, "[estimate] drain-to-sink pressure drop at nominal leakage, split equally over the three fluid paths");
    let e_path = q_pv_nom * mu_fit / (dp_case / 3.0);
    b.put(
        "hyd.path_drain_transmission_m3",
        e_path,
        "m^3",
        Empirical,
        "Eq. 4 orifice sized for dp_case/3 at nominal leakage",
    );
    b.put(
        "hyd.path_transmission_motor_m3",
        e_path,
        "m^3",
        Empirical,
        "Eq. 4 orifice sized for dp_case/3 at nominal leakage",
    );
    b.put(
        "hyd.path_motor_sink_m3",
        e_path,
        "m^3",
        Empirical,
        "Eq. 4 orifice sized for dp_case/3 at nominal leakage",
    );
    b.put(
        "hyd.pressure_min_pa",
        1.0e3,
        "Pa",
        Empirical,
        "[assumption] pressure floor (cavitation not modelled below it)",
    );
    let _ = e_pv;

    // ---------------------------------------------------------------- thermal network (Eq. 8-9, MODEL.md 3.6)
    b.put(
        "thermal.port_length_m",
        0.04 * l_d,
        "m",
        Driven,
        "[estimate] thermal_defaults, scaled l*",
    );
    b.put(
        "thermal.port_diameter_m",
        0.012 * l_d,
        "m",
        Driven,
        "[estimate] thermal_defaults, scaled l*",
    );
    b.put(
        "thermal.case_wall_area_m2",
        0.030 * l_d * l_d,
        "m^2",
        Driven,
        "[estimate] thermal_defaults, scaled l*^2",
    );
    b.put(
        "thermal.block_diameter_m",
        0.055 * l_d,
        "m",
        Driven,
        "[estimate] thermal_defaults, scaled l*",
    );
    b.put(
        "thermal.transmission_area_m2",
        0.010 * l_d * l_d,
        "m^2",
        Driven,
        "[estimate] housing wall of the screw chamber",
    );
    b.put(
        "thermal.transmission_length_m",
        0.05 * l_d,
        "m",
        Driven,
        "[estimate] characteristic length of the screw chamber",
    );
    b.put(
        "thermal.motor_rotor_diameter_m",
        0.02 * l_star_m,
        "m",
        Driven,
        "[estimate] 20 mm rotor in a 40 mm frame, scaled motor l*",
    );
    b.put(
        "thermal.motor_fluid_area_m2",
        PI * 0.04 * 0.07 * l_star_m * l_star_m,
        "m^2",
        Driven,
        "[estimate] 40 x 70 mm frame surface, scaled motor l*^2",
    );
    b.put(
        "thermal.shell_area_m2",
        0.09 * l_d * l_d,
        "m^2",
        Driven,
        "[estimate] thermal_defaults, shell area scaled D*^(2/3)",
    );
    b.put(
        "thermal.h_shell_ambient_w_m2_k",
        20.0,
        "W/(m^2 K)",
        Empirical,
        "seed Step 5.1",
    );
    b.put("thermal.sink_area_m2", 5.0, "m^2", Driven, "seed Step 5.1");
    b.put(
        "thermal.h_sink_ambient_w_m2_k",
        50.0,
        "W/(m^2 K)",
        Empirical,
        "seed Step 5.1",
    );
    b.put(
        "thermal.h_min_w_m2_k",
        30.0,
        "W/(m^2 K)",
        Empirical,
        "[assumption] floor on Eq. 9 coefficients (natural convection) when the fluid is still",
    );
    let cp_h = b.put(
        "thermal.cp_housing_j_kg_k",
        500.0,
        "J/(kg K)",
        Empirical,
        "[estimate] steel/cast iron (MODEL.md 3.6.1)",
    );
    b.put(
        "thermal.housing_capacity_j_k",
        m_pump * cp_h,
        "J/K",
        Driven,
        "pump mass x cp housing",
    );
    b.put(
        "thermal.rsst_winding_shell_k_w",
        rth_wh,
        "K/W",
        Driven,
        "Eq. 8 (= motor.rth_winding_housing_k_w)",
    );
    b.put("thermal.decimation", 20.0, "-", Empirical, "[assumption] thermal network and fluid properties updated every N fast steps (multirate split; 2 ms at the default step, a whole number of mechanical steps)");

    // ---------------------------------------------------------------- mass (Step 3.1)
    let m_misc = b.put("mass.misc_kg", 0.8 * (d_max / 12.3e-6).powf(2.0 / 3.0), "kg", Empirical, "[estimate] housing extension, bearings, bar: 0.8 kg at 12.3 cc scaled D*^(2/3) (MODEL.md 3.1: 0.3-1.0 kg)");
    let m_screw = m_nut + m_shaft;
    b.put("mass.pump_kg", m_pump, "kg", Driven, "pump.mass_kg");
    b.put("mass.motor_kg", m_motor, "kg", Driven, "motor.mass_kg");
    b.put("mass.gear_kg", m_gear, "kg", Driven, "gear.mass_kg");
    b.put("mass.screw_kg", m_screw, "kg", Driven, "nut + shaft");
    b.put(
        "mass.total_kg",
        m_pump + m_motor + m_gear + m_screw + m_misc,
        "kg",
        Driven,
        "Step 3.1: sum of components",
    );

    // ---------------------------------------------------------------- controller (MODEL.md 3.2.5)
    let m_bar = b
        .params
        .iter()
        .rev()
        .find(|p| p.name == "swash.bar_mass_kg")
        .map(|p| p.value)
        .unwrap_or(0.0);
    let j_sw = b
        .params
        .iter()
        .rev()
        .find(|p| p.name == "swash.inertia_kgm2")
        .map(|p| p.value)
        .unwrap_or(0.0);
    let k_lin = lead / (2.0 * PI * i_g); // nut m per motor rad
    let k0 = k_lin / l_arm; // swash rad per motor rad at alpha = 0
    let j_tot = j_m + j_g + j_s / (i_g * i_g) + (m_nut + m_bar) * k_lin * k_lin + j_sw * k0 * k0;
    let jt = b.put(
        "controller.inertia_total_kgm2",
        j_tot,
        "kg m^2",
        Driven,
        "J_m + J_g + J_screw/i^2 + m_nut (l/2 pi i)^2 + J_sw k0^2 (at alpha = 0)",
    );
    let f_ci = b.put(
        "controller.current_bandwidth_hz",
        1500.0,
        "Hz",
        Empirical,
        "[estimate] controller_defaults",
    );
    let sep_w = b.put(
        "controller.speed_separation",
        10.0,
        "-",
        Empirical,
        "[assumption] bandwidth-separation rule: speed loop = current loop / 10",
    );
    let sep_a = b.put(
        "controller.position_separation",
        5.0,
        "-",
        Empirical,
        "[assumption] position loop = speed loop / 5",
    );
    let f_cw = b.put(
        "controller.speed_bandwidth_hz",
        f_ci / sep_w,
        "Hz",
        Driven,
        "current bandwidth / speed separation",
    );
    let f_ca = b.put(
        "controller.position_bandwidth_hz",
        f_cw / sep_a,
        "Hz",
        Driven,
        "speed bandwidth / position separation",
    );
    let (wci, wcw, wca) = (2.0 * PI * f_ci, 2.0 * PI * f_cw, 2.0 * PI * f_ca);
    b.put(
        "controller.kp_current_v_a",
        l_m * wci,
        "V/A",
        Driven,
        "K_pi = L w_ci (pole-zero cancellation of L/R)",
    );
    b.put(
        "controller.ki_current_v_as",
        r_m * wci,
        "V/(A s)",
        Driven,
        "K_ii = R w_ci",
    );
    let kpw = b.put(
        "controller.kp_speed_a_s_rad",
        jt * wcw / kt,
        "A s/rad",
        Driven,
        "K_pw = J_tot w_cw / Kt",
    );
    b.put(
        "controller.ki_speed_a_rad",
        kpw * wcw / 4.0,
        "A/rad",
        Driven,
        "K_iw = K_pw w_cw / 4",
    );
    let kpa = b.put(
        "controller.kp_position_1_s",
        wca / k0,
        "1/s",
        Driven,
        "K_pa = w_ca / k0, k0 = dalpha/dtheta_m = lead/(2 pi i_g L_arm)",
    );
    b.put(
        "controller.ki_position_1_s2",
        kpa * wca / 8.0,
        "1/s^2",
        Driven,
        "K_ia = K_pa w_ca / 8",
    );
    b.put(
        "controller.kd_position",
        0.0,
        "-",
        Driven,
        "[assumption] no derivative action by default (motor rad/s per swash rad/s)",
    );
    b.put("controller.backemf_constant_v_s_rad", kt, "V s/rad", Driven, "back-EMF feed-forward of the current loop = generated Kt (stays nominal when the plant is perturbed)");
    b.put("sensor.angle_resolution_rad", 0.0, "rad", Empirical, "[assumption] swash angle sensor resolution seen by the controller; 0 = ideal (e.g. 2 pi/2^14 for a 14-bit encoder)");
    b.put("controller.current_sample_hz", 10000.0, "Hz", Empirical, "[estimate] 10 kHz (controller_defaults suggests 10-20 kHz; the FRF 8-20 Hz differs by < 0.02 dB / 0.05 deg from 20 kHz)");
    b.put(
        "controller.speed_sample_hz",
        5000.0,
        "Hz",
        Empirical,
        "[estimate] controller_defaults",
    );
    b.put(
        "controller.position_sample_hz",
        2000.0,
        "Hz",
        Empirical,
        "[estimate] controller_defaults",
    );
    b.put(
        "controller.current_limit_a",
        i_max,
        "A",
        Driven,
        "motor.current_max_a",
    );
    b.put(
        "controller.speed_limit_rad_s",
        w_max_m,
        "rad/s",
        Driven,
        "motor.speed_max_rad_s",
    );
    b.put(
        "controller.voltage_limit_v",
        u_n,
        "V",
        Driven,
        "bus voltage = motor nominal voltage",
    );
    b.put(
        "numerics.step_s",
        100e-6,
        "s",
        Empirical,
        "fixed real-time step = current-loop sample period (10 kHz)",
    );
    b.put(
        "numerics.mechanical_decimation",
        2.0,
        "-",
        Empirical,
        "[assumption] mechanics, pump node and pressures advance every N fast steps (multirate split: the current loop and the motor's electrical state every step)",
    );
    if cfg.options.load_moment == LoadMomentModel::PerPiston {
        b.put(
            "numerics.piston_substep_s",
            20e-6,
            "s",
            Empirical,
            "[assumption] per-piston option: the pump node and the pressures advance on sub-steps of at most this length (0.84 deg of shaft at 7000 rpm: the kidney switching resolved; amplitude within 1 % of 10 us, twin/tests/ripple.rs)",
        );
    }

    // ---------------------------------------------------------------- life (MODEL.md 3.7)
    b.put(
        "life.screw_sn_exponent",
        3.0,
        "-",
        Empirical,
        "[assumption] ISO 3408-5 consistent",
    );
    b.put(
        "life.screw_sn_reference_revolutions",
        1.0e6,
        "rev",
        Empirical,
        "ISO 3408-5 basic rating life definition",
    );
    b.put("life.screw_sn_two_point_n_min", 0.0, "cycles", Empirical, "[estimate] seed-literal two-point S-N line through (C0a, N_min) and (Ca, 1e6): set N_min > 0 (e.g. 1e3) to use it instead of the ISO 3408-5 line");
    b.put(
        "life.pump_alpha",
        10.0 / 3.0,
        "-",
        Empirical,
        "[estimate] bearing-life analogy (roller)",
    );
    b.put(
        "life.pump_beta",
        1.0,
        "-",
        Empirical,
        "[estimate] bearing-life analogy",
    );
    b.put(
        "life.pump_reference_life_h",
        5000.0,
        "h",
        Empirical,
        "[estimate] aerospace high-speed pump at nominal",
    );
    b.put(
        "life.weibull_slope",
        1.5,
        "-",
        Empirical,
        "[estimate] supported by the HIWIN reliability factors",
    );
    b.put(
        "life.reliability_reference",
        0.90,
        "-",
        Empirical,
        "seed Step 3.4.2",
    );
    b.put(
        "life.reliability_eval_time_h",
        50000.0,
        "h",
        Empirical,
        "seed Step 3.4.2",
    );

    // unknown overrides
    for k in cfg.overrides.keys() {
        if !b.used.iter().any(|u| u == k) {
            return Err(ParamError::UnknownParameter {
                origin: cfg.origin.clone(),
                name: k.clone(),
                hint: suggest(k, b.params.iter().map(|p| p.name.as_str())),
            });
        }
    }
    let mut mp = ModelParams {
        name: cfg.name.clone(),
        options: cfg.options,
        fluid: cfg.fluid,
        params: b.params,
        index: BTreeMap::new(),
    };
    mp.rebuild_index();
    crate::model::fit_losses_on_running_model(
        &mut mp,
        !cfg.overrides.contains_key("pump.leakage_coefficient_m3"),
        !cfg.overrides.contains_key("pump.friction_coefficient_m3"),
    );
    let _ = (f_g, u_n);
    Ok(mp)
}

/// The configuration and every generated value as TOML that `--config` accepts: actives,
/// options and the configuration's own overrides are live; every other generated value is
/// listed as a commented-out override (value, unit, class, source) so the file documents the
/// whole set and reproduces it exactly when loaded.
pub fn config_toml(cfg: &Config, mp: &ModelParams) -> String {
    let a = &cfg.active;
    let mut s = String::new();
    s.push_str(&format!(
        "# evdp-twin parameter set `{}` ({})\n",
        cfg.name, cfg.origin
    ));
    s.push_str(&format!("name = {:?}\n", cfg.name));
    if !cfg.description.is_empty() {
        s.push_str(&format!("description = {:?}\n", cfg.description));
    }
    s.push_str("\n[active]\n");
    s.push_str(&format!("pistons = {}\n", a.pistons));
    s.push_str(&format!(
        "displacement_max_m3_per_rev = {:e}\n",
        a.displacement_max_m3_per_rev
    ));
    s.push_str(&format!(
        "swash_angle_max_deg = {:?}\n",
        a.swash_angle_max_rad.to_degrees()
    ));
    s.push_str(&format!(
        "speed_nominal_rpm = {:?}\n",
        a.speed_nominal_rad_s * 30.0 / PI
    ));
    s.push_str(&format!(
        "pressure_nominal_pa = {:e}\n",
        a.pressure_nominal_pa
    ));
    s.push_str(&format!(
        "motor_torque_nominal_nm = {:?}\n",
        a.motor_torque_nominal_nm
    ));
    s.push_str(&format!(
        "motor_voltage_nominal_v = {:?}\n",
        a.motor_voltage_nominal_v
    ));
    s.push_str(&format!("gear_ratio = {:?}\n", a.gear_ratio));
    s.push_str(&format!("ballscrew_lead_m = {:e}\n", a.ballscrew_lead_m));
    if let Some(f) = a.ballscrew_force_nominal_n {
        s.push_str(&format!("ballscrew_force_nominal_n = {f:?}\n"));
    }
    let opt = |v: &dyn std::fmt::Debug| {
        format!("{v:?}")
            .to_lowercase()
            .replace("perpiston", "per_piston")
    };
    s.push_str(&format!(
        "\n[options]\nmotor_model = \"{}\"\nload_moment = \"{}\"\n",
        opt(&cfg.options.motor_model),
        opt(&cfg.options.load_moment)
    ));
    s.push_str("\n# Every generated value (SI). Lines without '#' are this configuration's overrides;\n# uncomment a line to pin that value.\n[overrides]\n");
    for p in &mp.params {
        let live = cfg.overrides.contains_key(&p.name);
        s.push_str(&format!(
            "{}\"{}\" = {:e}  # {} | {:?} | {}\n",
            if live { "" } else { "# " },
            p.name,
            p.value,
            p.unit,
            p.class,
            p.source.replace('\n', " ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn motor_scaling_worked_example_of_model_md_2_1_1() {
        let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
        let g = |n: &str| p.get(n).expect(n);
        assert!(
            rel(g("motor.mass_kg"), 1.22) < 0.01,
            "{}",
            g("motor.mass_kg")
        );
        assert!(rel(g("motor.inertia_kgm2"), 1.85e-5) < 0.01);
        assert!(rel(g("motor.kt"), 0.0347) < 0.01);
        assert!(rel(g("motor.resistance_ohm"), 0.136) < 0.01);
        assert!(rel(g("motor.inductance_h"), 8.9e-5) < 0.01);
        assert!(rel(g("motor.speed_max_rad_s") * 30.0 / PI, 14060.0) < 0.01);
        assert!(rel(g("motor.speed_no_load_rad_s") * 30.0 / PI, 7690.0) < 0.01);
        assert!(rel(g("motor.rth_winding_housing_k_w"), 0.82) < 0.01);
        assert!(rel(g("motor.rth_housing_ambient_k_w"), 3.18) < 0.01);
    }

    #[test]
    fn regression_exponents_cross_check_theory_within_series_spread() {
        // MGDB regression (338 maxon BLDC motors) vs theory: the theory mass law must lie within
        // 20 % of the regression line over the design's torque ratio (MODEL.md 2.1.1).
        let t_star: f64 = 0.386 / 0.1625;
        let theory = t_star.powf(3.0 / 3.5);
        let regression = t_star.powf(0.712);
        assert!(rel(theory, regression) < 0.2);
    }

    #[test]
    fn every_value_has_unit_class_and_source_and_is_finite() {
        for preset in PRESETS {
            let p = estimate(&Config::preset(preset).expect("preset")).expect("estimate");
            assert!(p.params.len() > 100);
            for e in &p.params {
                assert!(e.value.is_finite(), "{preset}: {} = {}", e.name, e.value);
                assert!(!e.unit.is_empty() && !e.source.is_empty(), "{}", e.name);
            }
            let names: std::collections::BTreeSet<_> = p.names().collect();
            assert_eq!(names.len(), p.params.len(), "duplicate names");
        }
    }

    #[test]
    fn mass_within_10_percent_of_seed() {
        let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
        let m = p.mass_total_kg();
        assert!(rel(m, 10.82) < 0.10, "mass {m}");
    }

    #[test]
    fn seed_ball_screw_selected_and_friction_from_eq6() {
        let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
        assert_eq!(p.get("screw.ca_n").expect("ca"), 5500.0);
        let f = p.get("screw.viscous_ns_m").expect("f");
        let v = p.get("screw.max_nut_speed_m_s").expect("v");
        // Eq. 7 at (Ca, v_max) gives back E_max = 0.9
        assert!(rel(5500.0 / (5500.0 + f * v), 0.9) < 1e-12);
    }

    #[test]
    fn overrides_propagate_and_unknown_names_are_rejected() {
        let cfg = Config::from_toml_str(
            "preset = \"evdp37kw\"\n[overrides]\n\"pump.eta_v_nominal\" = 0.90\n",
            "t",
        )
        .expect("cfg");
        let p = estimate(&cfg).expect("est");
        let base = estimate(&Config::preset("evdp37kw").expect("p")).expect("e");
        // the leakage is fitted on the running model (compressibility takes ~2 % of the
        // volumetric loss): eta_v 0.90 instead of 0.95 gives the running model 0.90 there, and
        // needs well over twice the leakage (the closed form's exact 2x before issue 12)
        let m = crate::model::Evdp::new(&p).expect("model");
        let np = m.nominal_point(&p).expect("nominal");
        assert!((np.eta_v - 0.90).abs() < 2e-4, "eta_v {}", np.eta_v);
        let ratio = p.get("pump.leakage_coefficient_m3").expect("e")
            / base.get("pump.leakage_coefficient_m3").expect("e");
        assert!((2.2..3.5).contains(&ratio), "E_pv ratio {ratio}");
        let cfg = Config::from_toml_str(
            "preset = \"evdp37kw\"\n[overrides]\n\"motor.ktt\" = 0.03\n",
            "t",
        )
        .expect("cfg");
        let e = estimate(&cfg).expect_err("unknown");
        let msg = e.to_string();
        assert!(
            msg.contains("motor.ktt") && msg.contains("motor.kt"),
            "{msg}"
        );
    }

    #[test]
    fn bad_inputs_name_field_value_and_unit() {
        let full = PRESET_EVDP37KW;
        let cases: [(&str, &str, &[&str]); 6] = [
            (
                "displacement_max_m3_per_rev = 12.3e-6",
                "displacement_max_m3_per_rev = -1e-6",
                &["displacement_max_m3_per_rev", "-0.000001", "m^3/rev"],
            ),
            (
                "swash_angle_max_deg = 18.0",
                "swash_angle_max_deg = 90.0",
                &["swash_angle_max_deg", "90", "deg"],
            ),
            (
                "gear_ratio = 1.0",
                "gear_ratio = 0.5",
                &["gear_ratio", "0.5", ">= 1"],
            ),
            (
                "pistons = 9",
                "pistons = 9\nfoo = 1",
                &["unknown field", "foo"],
            ),
            ("pistons = 9", "", &["pistons", "missing"]),
            ("gear_ratio = 1.0", "gear_ratio = \"one\"", &["gear_ratio"]),
        ];
        for (from, to, needles) in cases {
            assert!(full.contains(from), "preset text lacks {from}");
            let text = full.replacen(from, to, 1);
            let e = Config::from_toml_str(&text, "bad.toml").expect_err(to);
            let msg = e.to_string();
            for n in needles {
                assert!(msg.contains(n), "`{to}`: message `{msg}` lacks `{n}`");
            }
            assert!(msg.contains("bad.toml"), "{msg}");
        }
    }
}
