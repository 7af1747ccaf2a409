//! The rig emulator: the twin's plant run with "true" parameters that differ from the generated
//! ones, plus sensor models (noise, quantisation, latency, dropouts), sampled at the rig rate.
//! Everything it produces is synthetic and is labelled so by the callers (MCAP metadata).
//!
//! Default truth (documented perturbation, after the seed's note that its prototype used
//! in-house parts outside the reference series): leakage coefficient +30 %, friction coefficient
//! -20 %, motor Kt -10 %, motor rotor inertia +25 %. The rig's controller keeps the gains tuned
//! to the generated parameters (the plant is perturbed after generation).

use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use recordings::msgs::{Header, RigSample};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use twin::duty::DutyCycle;
use twin::model::{Evdp, ModelError, Outputs, State};
use twin::params::{ModelParams, ParamError};
use twin::sim::inputs_at;

use crate::faults::spec::{FaultKind, FaultSpec, FaultSpecError, SensorField};
use crate::variant::{PlantOut, Variant, VariantState};

/// Errors of the emulator.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("{origin}: TOML error: {message}")]
    Toml { origin: String, message: String },
    #[error("{origin}: [{table}] \"{name}\" = {value}: {expected}")]
    BadValue {
        origin: String,
        table: &'static str,
        name: String,
        value: f64,
        expected: &'static str,
    },
    #[error("{origin}: {source}")]
    Param {
        origin: String,
        source: Box<ParamError>,
    },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("unknown protocol `{name}` (valid: flow-angle, flow-pressure, frequency-sweep, all)")]
    UnknownProtocol { name: String },
    #[error(transparent)]
    Duty(#[from] twin::duty::DutyError),
    #[error("unknown variant `{name}` (valid: {})", crate::variant::VARIANTS.join(", "))]
    UnknownVariant { name: String },
    #[error("{origin}: {source}")]
    Fault {
        origin: String,
        #[source]
        source: FaultSpecError,
    },
}

/// How the emulated plant differs from the generated parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    /// What this truth represents.
    #[serde(default)]
    pub description: String,
    /// Multiply generated parameters by these factors.
    #[serde(default)]
    pub scale: BTreeMap<String, f64>,
    /// Set generated parameters to these values (SI), after scaling.
    #[serde(default)]
    pub set: BTreeMap<String, f64>,
    /// Sensor models.
    #[serde(default)]
    pub sensors: SensorModels,
    /// Pump wear: the plant's leakage coefficient after the operating history of [`Wear`]
    /// (absent: a new pump).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wear: Option<Wear>,
    /// Structure the plant has and the twin lacks ([`crate::variant`]; absent: the default
    /// variant, the twin's own structure).
    #[serde(default, skip_serializing_if = "Variant::is_default")]
    pub variant: Variant,
    /// Faults injected during the run ([`crate::faults::spec`], `rig emulate --fault`; empty:
    /// a healthy rig).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultSpec>,
}

/// One block of a pump's operating history: hours run at a pressure difference and speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WearBlock {
    /// Hours run, h.
    pub hours: f64,
    /// Pump pressure difference, Pa.
    pub pressure_pa: f64,
    /// Shaft speed, rad/s.
    pub speed_rad_s: f64,
}

/// The emulator's documented wear law (MODEL.md Eq. 18, time-domain form).
///
/// The pump accumulates Miner damage `D = sum_k h_k / L_h(dp_k, S_k)` over its operating
/// history, with the Eq. 18 life `L_h(dp, S) = L_ref (dp / dp_ref)^-alpha (S / S_ref)^-beta`
/// (`p = L_ref dp_ref^alpha S_ref^beta`), and the leakage gaps open with the damage: the leakage
/// coefficient grows linearly, `E_pv(D) = E_pv,new (1 + (r_eol - 1) D)`, so that end of life
/// (D = 1) is the point where leakage has reached `r_eol` times that of the new pump (a
/// volumetric-efficiency criterion). Applied after `[scale]` and `[set]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wear {
    /// Pressure exponent alpha of Eq. 18, -.
    pub alpha: f64,
    /// Speed exponent beta of Eq. 18, -.
    pub beta: f64,
    /// Life at the reference point, h.
    pub reference_life_h: f64,
    /// Reference pressure difference, Pa.
    pub reference_pressure_pa: f64,
    /// Reference speed, rad/s.
    pub reference_speed_rad_s: f64,
    /// Leakage ratio at end of life r_eol (> 1), -.
    pub end_of_life_leakage_ratio: f64,
    /// Operating history before the recording.
    #[serde(default)]
    pub history: Vec<WearBlock>,
}

impl Wear {
    /// Eq. 18 life at a constant operating point, h.
    pub fn life_h(&self, dp_pa: f64, speed_rad_s: f64) -> f64 {
        self.reference_life_h
            * (dp_pa / self.reference_pressure_pa).powf(-self.alpha)
            * (speed_rad_s.abs() / self.reference_speed_rad_s).powf(-self.beta)
    }
    /// Accumulated damage of the history, -.
    pub fn damage(&self) -> f64 {
        self.history
            .iter()
            .filter(|b| b.hours > 0.0 && b.pressure_pa > 0.0 && b.speed_rad_s != 0.0)
            .map(|b| b.hours / self.life_h(b.pressure_pa, b.speed_rad_s))
            .sum()
    }
    /// Accumulated hours, h.
    pub fn hours(&self) -> f64 {
        self.history.iter().map(|b| b.hours).sum()
    }
    /// Leakage factor `1 + (r_eol - 1) D`.
    pub fn leakage_factor(&self) -> f64 {
        1.0 + (self.end_of_life_leakage_ratio - 1.0) * self.damage()
    }
    fn validate(&self, origin: &str) -> Result<(), EmulatorError> {
        let bad = |name: &str, value: f64, expected: &'static str| {
            Err(EmulatorError::BadValue {
                origin: origin.into(),
                table: "wear",
                name: name.into(),
                value,
                expected,
            })
        };
        for (n, v) in [("alpha", self.alpha), ("beta", self.beta)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, v, "finite and >= 0");
            }
        }
        for (n, v) in [
            ("reference_life_h", self.reference_life_h),
            ("reference_pressure_pa", self.reference_pressure_pa),
            ("reference_speed_rad_s", self.reference_speed_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, v, "> 0");
            }
        }
        if !(self.end_of_life_leakage_ratio.is_finite() && self.end_of_life_leakage_ratio > 1.0) {
            return bad(
                "end_of_life_leakage_ratio",
                self.end_of_life_leakage_ratio,
                "> 1",
            );
        }
        for b in &self.history {
            if !(b.hours.is_finite()
                && b.hours >= 0.0
                && b.pressure_pa.is_finite()
                && b.pressure_pa >= 0.0
                && b.speed_rad_s.is_finite())
            {
                return bad(
                    "history.hours",
                    b.hours,
                    "hours >= 0, pressure_pa >= 0, finite speed_rad_s",
                );
            }
        }
        Ok(())
    }
}

impl Default for Truth {
    fn default() -> Self {
        let scale = [
            ("pump.leakage_coefficient_m3", 1.30),
            ("pump.friction_coefficient_m3", 0.80),
            ("motor.kt", 0.90),
            ("motor.inertia_kgm2", 1.25),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        Truth {
            description: "default truth: leakage +30 %, friction -20 %, motor Kt -10 %, rotor inertia +25 % (in-house parts outside the reference series)".into(),
            scale,
            set: BTreeMap::new(),
            sensors: SensorModels::default(),
            wear: None,
            variant: Variant::default(),
            faults: Vec::new(),
        }
    }
}

impl Truth {
    /// Truth equal to the generated parameters (sensor models kept).
    pub fn nominal() -> Self {
        Truth {
            description: "nominal: truth equals the generated parameters".into(),
            scale: BTreeMap::new(),
            set: BTreeMap::new(),
            sensors: SensorModels::default(),
            wear: None,
            variant: Variant::default(),
            faults: Vec::new(),
        }
    }

    /// Parse a truth TOML (`description`, `[scale]`, `[set]`, `[sensors]`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, EmulatorError> {
        let t: Truth = toml::from_str(text).map_err(|e| EmulatorError::Toml {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        for (k, v) in &t.scale {
            if !(v.is_finite() && *v > 0.0) {
                return Err(EmulatorError::BadValue {
                    origin: origin.into(),
                    table: "scale",
                    name: k.clone(),
                    value: *v,
                    expected: "a factor > 0",
                });
            }
        }
        for (k, v) in &t.set {
            if !v.is_finite() {
                return Err(EmulatorError::BadValue {
                    origin: origin.into(),
                    table: "set",
                    name: k.clone(),
                    value: *v,
                    expected: "a finite SI value",
                });
            }
        }
        t.sensors.validate(origin)?;
        t.variant.validate(origin)?;
        if let Some(w) = &t.wear {
            w.validate(origin)?;
        }
        for f in &t.faults {
            f.validate().map_err(|source| EmulatorError::Fault {
                origin: origin.into(),
                source,
            })?;
        }
        Ok(t)
    }

    /// The true plant parameters.
    pub fn apply(&self, nominal: &ModelParams, origin: &str) -> Result<ModelParams, EmulatorError> {
        let mut p = nominal.clone();
        for (k, f) in &self.scale {
            let v = p.get(k).map_err(|e| EmulatorError::Param {
                origin: origin.into(),
                source: Box::new(unknown(k, nominal, e)),
            })?;
            p.set(k, v * f, &format!("emulator truth: generated x {f}"))
                .map_err(|e| EmulatorError::Param {
                    origin: origin.into(),
                    source: Box::new(e),
                })?;
        }
        for (k, v) in &self.set {
            p.set(k, *v, "emulator truth: set")
                .map_err(|e| EmulatorError::Param {
                    origin: origin.into(),
                    source: Box::new(e),
                })?;
        }
        if let Some(w) = &self.wear {
            let name = "pump.leakage_coefficient_m3";
            let e = p.get(name).map_err(|e| EmulatorError::Param {
                origin: origin.into(),
                source: Box::new(e),
            })?;
            let f = w.leakage_factor();
            p.set(
                name,
                e * f,
                &format!(
                    "emulator truth: worn pump, {:.0} h, damage {:.3}, leakage x {f:.4}",
                    w.hours(),
                    w.damage()
                ),
            )
            .map_err(|e| EmulatorError::Param {
                origin: origin.into(),
                source: Box::new(e),
            })?;
        }
        Ok(p)
    }

    /// TOML text of this truth (for the recording's metadata/attachments).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# could not serialise truth: {e}\n"))
    }
}

fn unknown(name: &str, p: &ModelParams, e: ParamError) -> ParamError {
    match e {
        ParamError::NotDefined { .. } => ParamError::UnknownParameter {
            origin: "truth".into(),
            name: name.to_string(),
            hint: twin::params::suggest(name, p.names()),
        },
        other => other,
    }
}

/// One sensor: Gaussian noise then quantisation (both SI, 0 = ideal).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    pub noise_sd: f64,
    pub resolution: f64,
}

impl Sensor {
    const fn new(noise_sd: f64, resolution: f64) -> Self {
        Sensor {
            noise_sd,
            resolution,
        }
    }
    fn read(&self, x: f64, rng: &mut StdRng) -> f64 {
        let mut y = x;
        if self.noise_sd > 0.0 {
            if let Ok(n) = Normal::new(0.0, self.noise_sd) {
                y += n.sample(rng);
            }
        }
        if self.resolution > 0.0 {
            y = (y / self.resolution).round() * self.resolution;
        }
        y
    }
}

/// The rig's sensor set (defaults: typical industrial test-rig instruments).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModels {
    /// Swash angle sensor, rad (16-bit absolute encoder; 0.005 deg noise).
    pub swash_angle: Sensor,
    /// Shaft speed, rad/s.
    pub shaft_speed: Sensor,
    /// Torque meter, N m.
    pub shaft_torque: Sensor,
    /// The rig has a shaft torque meter (else `shaft_torque` is NaN).
    pub has_torque_meter: bool,
    /// Port pressure transducers, Pa (0.025 % of 40 MPa).
    pub pressure: Sensor,
    /// Flow meters, m^3/s (about 0.05 L/min).
    pub flow: Sensor,
    /// Servo current, A.
    pub servo_current: Sensor,
    /// Servo speed, rad/s.
    pub servo_speed: Sensor,
    /// Case temperature, K.
    pub case_temperature: Sensor,
    /// Sampling rate of the rig, Hz.
    pub rate_hz: f64,
    /// Delay from measurement to reception (log time - stamp), s.
    pub latency_s: f64,
    /// Probability that a sample is lost, -.
    pub dropout_probability: f64,
    /// RNG seed (noise and dropouts are reproducible).
    pub seed: u64,
}

impl Default for SensorModels {
    fn default() -> Self {
        SensorModels {
            swash_angle: Sensor::new(0.005f64.to_radians(), 2.0 * PI / 65536.0),
            shaft_speed: Sensor::new(0.1, 0.01),
            shaft_torque: Sensor::new(0.05, 0.01),
            has_torque_meter: true,
            pressure: Sensor::new(0.01e6, 1.0e3),
            flow: Sensor::new(0.05 / 60_000.0, 0.01 / 60_000.0),
            servo_current: Sensor::new(0.02, 0.01),
            servo_speed: Sensor::new(0.5, 0.1),
            case_temperature: Sensor::new(0.05, 0.01),
            rate_hz: 1000.0,
            latency_s: 1.0e-3,
            dropout_probability: 0.0,
            seed: 20_221_105,
        }
    }
}

impl SensorModels {
    /// Ideal sensors at the same rate (no noise, no quantisation, no dropouts).
    pub fn ideal(self) -> Self {
        let z = Sensor::new(0.0, 0.0);
        SensorModels {
            swash_angle: z,
            shaft_speed: z,
            shaft_torque: z,
            pressure: z,
            flow: z,
            servo_current: z,
            servo_speed: z,
            case_temperature: z,
            dropout_probability: 0.0,
            ..self
        }
    }

    fn validate(&self, origin: &str) -> Result<(), EmulatorError> {
        let bad = |name: &str, value: f64, expected: &'static str| {
            Err(EmulatorError::BadValue {
                origin: origin.into(),
                table: "sensors",
                name: name.into(),
                value,
                expected,
            })
        };
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 10_000.0) {
            return bad(
                "rate_hz",
                self.rate_hz,
                "> 0 and <= 10000 Hz (the twin steps at 10 kHz)",
            );
        }
        if !(self.latency_s.is_finite() && self.latency_s >= 0.0) {
            return bad("latency_s", self.latency_s, ">= 0 s");
        }
        if !(0.0..1.0).contains(&self.dropout_probability) {
            return bad("dropout_probability", self.dropout_probability, "in [0, 1)");
        }
        for (n, s, expected) in self.sensors() {
            for (field, v) in [("noise_sd", s.noise_sd), ("resolution", s.resolution)] {
                if !(v.is_finite() && v >= 0.0) {
                    return bad(&format!("{n}.{field}"), v, expected);
                }
            }
        }
        Ok(())
    }

    /// Every sensor with its TOML name and the check of its noise and resolution (in its unit).
    /// The struct is destructured without `..`, so a sensor added to it fails to compile until
    /// it is listed here (and so validated).
    fn sensors(&self) -> [(&'static str, Sensor, &'static str); 8] {
        let SensorModels {
            swash_angle,
            shaft_speed,
            shaft_torque,
            has_torque_meter: _,
            pressure,
            flow,
            servo_current,
            servo_speed,
            case_temperature,
            rate_hz: _,
            latency_s: _,
            dropout_probability: _,
            seed: _,
        } = *self;
        [
            ("swash_angle", swash_angle, "finite and >= 0 rad"),
            ("shaft_speed", shaft_speed, "finite and >= 0 rad/s"),
            ("shaft_torque", shaft_torque, "finite and >= 0 N m"),
            ("pressure", pressure, "finite and >= 0 Pa"),
            ("flow", flow, "finite and >= 0 m^3/s"),
            ("servo_current", servo_current, "finite and >= 0 A"),
            ("servo_speed", servo_speed, "finite and >= 0 rad/s"),
            ("case_temperature", case_temperature, "finite and >= 0 K"),
        ]
    }
}

/// Protocol names accepted by `evdp rig emulate --protocol`.
pub const PROTOCOLS: [&str; 4] = ["flow-angle", "flow-pressure", "frequency-sweep", "all"];

/// Duty cycles of a protocol (seed Step 4.2).
pub fn protocol_duties(name: &str) -> Result<Vec<DutyCycle>, EmulatorError> {
    let names: Vec<&str> = match name {
        "flow-angle" | "flow-pressure" | "frequency-sweep" => vec![name],
        "all" => vec!["flow-angle", "flow-pressure", "frequency-sweep"],
        other => {
            return Err(EmulatorError::UnknownProtocol {
                name: other.to_string(),
            })
        }
    };
    names
        .into_iter()
        .map(|n| DutyCycle::builtin(n).map_err(EmulatorError::from))
        .collect()
}

/// One emitted sample: reception (log) time and the message (stamp = measurement time).
#[derive(Debug, Clone, PartialEq)]
pub struct Emitted {
    pub log_time_ns: u64,
    pub sample: RigSample,
    /// Which protocol segment produced it.
    pub protocol: usize,
}

/// The emulator: steps the true plant and reads its sensors at the rig rate.
pub struct Emulator {
    model: Evdp,
    duties: Vec<DutyCycle>,
    sensors: SensorModels,
    rng: StdRng,
    state: State,
    duty_idx: usize,
    t_offset_s: f64,
    steps_per_sample: u64,
    step_in_duty: u64,
    epoch_ns: u64,
    last: Outputs,
    dropped: u64,
    produced: u64,
    /// The plant variant's states (None: the default variant, nothing added).
    variant: Option<VariantState>,
    /// Injected faults (None: a healthy rig, the emulator as before byte for byte).
    faults: Option<Box<FaultState>>,
}

/// The faults of a run and what they need: the true parameters they scale, the factors applied
/// to the plant so far and the readings a stuck sensor holds.
struct FaultState {
    specs: Vec<(FaultSpec, FaultKind)>,
    base: ModelParams,
    /// Factors on E_pv, E_pm and Kt in the plant now.
    applied: [f64; 3],
    /// The last reading of each sensor of [`SensorField::ALL`] before it stuck.
    last_read: [f64; 5],
}

/// Relative change of a fault's factor after which the plant is rebuilt (a ramp of +60 % over
/// 300 s: one rebuild every 50 ms of emulated time).
const FAULT_FACTOR_STEP: f64 = 1e-4;

impl FaultState {
    fn factors(&self, t_s: f64) -> [f64; 3] {
        let mut f = [1.0; 3];
        for (spec, kind) in &self.specs {
            let i = match kind {
                FaultKind::Leakage => 0,
                FaultKind::Friction => 1,
                FaultKind::Kt => 2,
                _ => continue,
            };
            f[i] *= spec.factor(t_s);
        }
        f
    }
}

/// Default epoch of emulated recordings: 2026-01-01T00:00:00Z (fixed so runs are reproducible).
pub const DEFAULT_EPOCH_NS: u64 = 1_767_225_600_000_000_000;

impl Emulator {
    /// An emulator over `duties` run back to back with the true parameters `truth_params`.
    pub fn new(
        truth_params: &ModelParams,
        duties: Vec<DutyCycle>,
        sensors: SensorModels,
        epoch_ns: u64,
    ) -> Result<Self, EmulatorError> {
        sensors.validate("emulator")?;
        let model = Evdp::new(truth_params)?;
        let first = duties
            .first()
            .ok_or_else(|| EmulatorError::UnknownProtocol {
                name: "(none)".into(),
            })?;
        let max_a =
            truth_params
                .get("pump.swash_angle_max_rad")
                .map_err(|e| EmulatorError::Param {
                    origin: "params".into(),
                    source: Box::new(e),
                })?;
        for d in &duties {
            d.validate_against(max_a)?;
        }
        let state = model.initial_state(&inputs_at(first, 0.0), first.initial_temperature_k());
        let steps = (1.0 / (sensors.rate_hz * model.dt)).round().max(1.0) as u64;
        Ok(Emulator {
            model,
            duties,
            rng: StdRng::seed_from_u64(sensors.seed),
            sensors,
            state,
            duty_idx: 0,
            t_offset_s: 0.0,
            steps_per_sample: steps,
            step_in_duty: 0,
            epoch_ns,
            last: Outputs::default(),
            dropped: 0,
            produced: 0,
            variant: None,
            faults: None,
        })
    }

    /// An emulator of `truth` (its sensors and its variant) with the true parameters
    /// `truth_params` (= `truth.apply(generated)`).
    pub fn for_truth(
        truth: &Truth,
        truth_params: &ModelParams,
        duties: Vec<DutyCycle>,
        epoch_ns: u64,
    ) -> Result<Self, EmulatorError> {
        Emulator::new(truth_params, duties, truth.sensors, epoch_ns)?
            .with_variant(truth.variant.clone())?
            .with_faults(&truth.faults, truth_params)
    }

    /// Inject `faults` ([`crate::faults::spec`]) into the plant of the true parameters
    /// `truth_params` (none: the emulator as it is, byte for byte).
    pub fn with_faults(
        mut self,
        faults: &[FaultSpec],
        truth_params: &ModelParams,
    ) -> Result<Self, EmulatorError> {
        if faults.is_empty() {
            self.faults = None;
            return Ok(self);
        }
        let mut specs = Vec::with_capacity(faults.len());
        for f in faults {
            let kind = f.fault_kind().map_err(|source| EmulatorError::Fault {
                origin: "emulator".into(),
                source,
            })?;
            if let Some(name) = kind.parameter() {
                truth_params.get(name).map_err(|e| EmulatorError::Param {
                    origin: format!("fault {}", f.spec),
                    source: Box::new(e),
                })?;
            }
            specs.push((f.clone(), kind));
        }
        self.faults = Some(Box::new(FaultState {
            specs,
            base: truth_params.clone(),
            applied: [1.0; 3],
            last_read: [f64::NAN; 5],
        }));
        Ok(self)
    }

    /// Rebuild the plant when a parameter fault's factor at `t_s` has moved.
    fn apply_parameter_faults(&mut self, t_s: f64) -> Result<(), EmulatorError> {
        let Some(fs) = self.faults.as_mut() else {
            return Ok(());
        };
        let f = fs.factors(t_s);
        if f.iter()
            .zip(fs.applied)
            .all(|(a, b)| (a - b).abs() <= FAULT_FACTOR_STEP * b.abs())
        {
            return Ok(());
        }
        let mut p = fs.base.clone();
        for (name, factor) in [
            "pump.leakage_coefficient_m3",
            "pump.friction_coefficient_m3",
            "motor.kt",
        ]
        .into_iter()
        .zip(f)
        {
            if factor != 1.0 {
                let v = fs.base.get(name).map_err(|e| EmulatorError::Param {
                    origin: "fault".into(),
                    source: Box::new(e),
                })?;
                p.set(name, v * factor, "emulator fault")
                    .map_err(|e| EmulatorError::Param {
                        origin: "fault".into(),
                        source: Box::new(e),
                    })?;
            }
        }
        self.model = Evdp::new(&p)?;
        fs.applied = f;
        Ok(())
    }

    /// The plant with the structure of `variant` around the twin's step (the default variant
    /// leaves the emulator as it is, byte for byte).
    pub fn with_variant(mut self, variant: Variant) -> Result<Self, EmulatorError> {
        variant.validate("emulator")?;
        self.variant = (!variant.is_default())
            .then(|| VariantState::new(variant, self.steps_per_sample as f64 * self.model.dt));
        Ok(self)
    }

    /// Total duration of all protocol segments, s.
    pub fn duration_s(&self) -> f64 {
        self.duties.iter().map(|d| d.duration_s()).sum()
    }

    /// Simulated time so far, s.
    pub fn time_s(&self) -> f64 {
        self.t_offset_s + self.step_in_duty as f64 * self.model.dt
    }

    /// Samples produced and dropped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.produced, self.dropped)
    }

    /// The duties being run.
    pub fn duties(&self) -> &[DutyCycle] {
        &self.duties
    }

    /// Advance to the next sample instant and read the sensors. `None` at the end.
    pub fn next_sample(&mut self) -> Result<Option<Emitted>, EmulatorError> {
        loop {
            if self.faults.is_some() {
                self.apply_parameter_faults(self.time_s())?;
            }
            let Some(duty) = self.duties.get(self.duty_idx) else {
                return Ok(None);
            };
            let n_duty = (duty.duration_s() / self.model.dt).round() as u64;
            if self.step_in_duty >= n_duty {
                self.t_offset_s += duty.duration_s();
                self.duty_idx += 1;
                self.step_in_duty = 0;
                continue;
            }
            let mut k = 0;
            while k < self.steps_per_sample && self.step_in_duty < n_duty {
                let inp = inputs_at(duty, self.step_in_duty as f64 * self.model.dt);
                // only the step before a reading needs the outputs
                if k + 1 == self.steps_per_sample || self.step_in_duty + 1 == n_duty {
                    self.model
                        .step_into(&inp, &mut self.state, &mut self.last)?;
                } else {
                    self.model.advance(&inp, &mut self.state)?;
                }
                self.step_in_duty += 1;
                k += 1;
            }
            let t_meas = self.time_s();
            if let Some((t_set, f)) = self.variant.as_ref().and_then(|v| v.bench_factor()) {
                // the bench's oil-temperature controller: oil and pump housing relax to the set
                // point
                for t in self.state.t_fluid_k.iter_mut() {
                    *t += f * (t_set - *t);
                }
                self.state.t_solid_k[2] += f * (t_set - self.state.t_solid_k[2]);
            }
            let sample = self.read(t_meas);
            if self.sensors.dropout_probability > 0.0
                && rand::Rng::gen::<f64>(&mut self.rng) < self.sensors.dropout_probability
            {
                self.dropped += 1;
                continue;
            }
            self.produced += 1;
            let stamp_ns = self.epoch_ns + (t_meas * 1e9).round() as u64;
            return Ok(Some(Emitted {
                log_time_ns: stamp_ns + (self.sensors.latency_s * 1e9).round() as u64,
                sample: RigSample {
                    header: Header::new(stamp_ns, "evdp_rig"),
                    ..sample
                },
                protocol: self.duty_idx,
            }));
        }
    }

    fn read(&mut self, t_s: f64) -> RigSample {
        let mut o = self.last;
        if let Some(v) = self.variant.as_mut() {
            let p = PlantOut {
                angle_rad: o.angle_rad,
                load_moment_nm: o.load_moment_nm,
                shaft_angle_rad: self.state.shaft_angle_rad,
                shaft_speed_rad_s: o.shaft_speed_rad_s,
                shaft_torque_nm: o.shaft_torque_nm,
                p_a_pa: o.p_a_pa,
                p_b_pa: o.p_b_pa,
                flow_a_m3_s: o.flow_a_m3_s,
                flow_b_m3_s: o.flow_b_m3_s,
            };
            let model = &self.model;
            let m = v.read(&p, |a| model.displacement(a));
            o.angle_rad = m.angle_rad;
            o.shaft_torque_nm = m.shaft_torque_nm;
            o.p_a_pa = m.p_a_pa;
            o.p_b_pa = m.p_b_pa;
            o.flow_a_m3_s = m.flow_a_m3_s;
            o.flow_b_m3_s = m.flow_b_m3_s;
        }
        if let Some(fs) = self.faults.as_ref() {
            // bias and drift: an offset in the transducer, before its noise and quantisation
            for (spec, kind) in &fs.specs {
                let Some(field) = kind.sensor() else { continue };
                let off = spec.offset(*kind, t_s);
                if off != 0.0 {
                    match field {
                        SensorField::SwashAngle => o.angle_rad += off,
                        SensorField::FlowA => o.flow_a_m3_s += off,
                        SensorField::FlowB => o.flow_b_m3_s += off,
                        SensorField::PressureA => o.p_a_pa += off,
                        SensorField::PressureB => o.p_b_pa += off,
                    }
                }
            }
        }
        let s = self.sensors;
        let r = &mut self.rng;
        let mut sample = RigSample {
            header: Header::default(),
            swash_angle_cmd: o.angle_cmd_rad,
            swash_angle: s.swash_angle.read(o.angle_rad, r),
            shaft_speed: s.shaft_speed.read(o.shaft_speed_rad_s, r),
            shaft_torque: if s.has_torque_meter {
                s.shaft_torque.read(o.shaft_torque_nm, r)
            } else {
                f64::NAN
            },
            pressure_a: s.pressure.read(o.p_a_pa, r),
            pressure_b: s.pressure.read(o.p_b_pa, r),
            flow_a: s.flow.read(o.flow_a_m3_s, r),
            flow_b: s.flow.read(o.flow_b_m3_s, r),
            servo_current: s.servo_current.read(o.current_a, r),
            servo_speed: s.servo_speed.read(o.motor_speed_rad_s, r),
            case_temperature: s.case_temperature.read(o.t_fluid_k[2], r),
        };
        if let Some(fs) = self.faults.as_mut() {
            // a stuck sensor holds its last reading before the fault
            for (i, field) in SensorField::ALL.into_iter().enumerate() {
                let stuck = fs
                    .specs
                    .iter()
                    .any(|(sp, k)| *k == FaultKind::Stuck(field) && sp.active(t_s));
                let v = match field {
                    SensorField::SwashAngle => &mut sample.swash_angle,
                    SensorField::FlowA => &mut sample.flow_a,
                    SensorField::FlowB => &mut sample.flow_b,
                    SensorField::PressureA => &mut sample.pressure_a,
                    SensorField::PressureB => &mut sample.pressure_b,
                };
                if stuck && fs.last_read[i].is_finite() {
                    *v = fs.last_read[i];
                } else {
                    fs.last_read[i] = *v;
                }
            }
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use twin::params::{estimate, Config};

    #[test]
    fn default_truth_perturbs_the_documented_parameters() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let t = Truth::default().apply(&p, "t").expect("apply");
        let r = |n: &str| t.get(n).expect(n) / p.get(n).expect(n);
        assert!((r("pump.leakage_coefficient_m3") - 1.3).abs() < 1e-12);
        assert!((r("pump.friction_coefficient_m3") - 0.8).abs() < 1e-12);
        assert!((r("motor.kt") - 0.9).abs() < 1e-12);
        assert!((r("motor.inertia_kgm2") - 1.25).abs() < 1e-12);
        // the controller stays tuned to the generated parameters
        assert_eq!(
            t.get("controller.kp_speed_a_s_rad").expect("k"),
            p.get("controller.kp_speed_a_s_rad").expect("k")
        );
    }

    #[test]
    fn wear_law_scales_the_leakage_by_the_miner_damage() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let text = "[wear]\nalpha = 3.0\nbeta = 1.0\nreference_life_h = 4000.0\nreference_pressure_pa = 21e6\nreference_speed_rad_s = 733.0\nend_of_life_leakage_ratio = 2.0\nhistory = [ { hours = 1000.0, pressure_pa = 21e6, speed_rad_s = 733.0 }, { hours = 2000.0, pressure_pa = 10.5e6, speed_rad_s = 733.0 } ]\n";
        let t = Truth::from_toml_str(text, "wear.toml").expect("parse");
        let w = t.wear.as_ref().expect("wear");
        // 1000/4000 + 2000/(4000 * 8) = 0.25 + 0.0625
        assert!((w.damage() - 0.3125).abs() < 1e-12, "{}", w.damage());
        assert_eq!(w.hours(), 3000.0);
        let tp = t.apply(&p, "wear.toml").expect("apply");
        let r = tp.get("pump.leakage_coefficient_m3").expect("e")
            / p.get("pump.leakage_coefficient_m3").expect("e");
        assert!((r - 1.3125).abs() < 1e-12, "{r}");
        let back = Truth::from_toml_str(&t.to_toml_string(), "round trip").expect("round trip");
        assert_eq!(back, t);
        let e =
            Truth::from_toml_str(&text.replace("= 2.0", "= 0.5"), "wear.toml").expect_err("ratio");
        assert!(e.to_string().contains("end_of_life_leakage_ratio"), "{e}");
    }

    #[test]
    fn truth_file_errors_name_the_entry() {
        let e =
            Truth::from_toml_str("[scale]\n\"motor.kt\" = -1\n", "truth.toml").expect_err("neg");
        assert!(e.to_string().contains("motor.kt") && e.to_string().contains("truth.toml"));
        let e = Truth::from_toml_str("[scal]\n", "truth.toml").expect_err("unknown");
        assert!(e.to_string().contains("scal"));
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let t = Truth::from_toml_str("[scale]\n\"motor.kk\" = 1.1\n", "truth.toml").expect("parse");
        let e = t
            .apply(&p, "truth.toml")
            .expect_err("unknown name")
            .to_string();
        assert!(e.contains("motor.kk") && e.contains("motor.kt"), "{e}");
    }

    #[test]
    fn emulator_samples_at_the_rig_rate_with_noise_and_is_reproducible() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let truth = Truth::default().apply(&p, "t").expect("apply");
        let run = || {
            let mut em = Emulator::new(
                &truth,
                protocol_duties("flow-angle").expect("d"),
                SensorModels::default(),
                DEFAULT_EPOCH_NS,
            )
            .expect("em");
            let mut v = Vec::new();
            while let Some(s) = em.next_sample().expect("sample") {
                v.push(s);
                if v.len() == 3000 {
                    break;
                }
            }
            v
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b);
        let dt: Vec<u64> = a
            .windows(2)
            .map(|w| w[1].sample.header.stamp.to_nanos() - w[0].sample.header.stamp.to_nanos())
            .collect();
        assert!(dt.iter().all(|&d| d == 1_000_000), "1 kHz");
        assert_eq!(
            a[0].log_time_ns - a[0].sample.header.stamp.to_nanos(),
            1_000_000,
            "1 ms latency"
        );
        // at -18 deg the pump delivers at port B; quantised angle readings are on the grid
        let last = &a[2999].sample;
        assert!(last.flow_b > 0.0 && last.flow_a < 0.0, "{last:?}");
        let q = 2.0 * PI / 65536.0;
        assert!(((last.swash_angle / q) - (last.swash_angle / q).round()).abs() < 1e-6);
    }

    #[test]
    fn dropouts_are_counted() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let sensors = SensorModels {
            dropout_probability: 0.1,
            ..SensorModels::default()
        };
        let duties = protocol_duties("flow-angle").expect("d");
        // sample instants of the whole protocol at the rig rate, from its duration alone
        let duration_s: f64 = duties.iter().map(|d| d.duration_s()).sum();
        let instants = (duration_s * sensors.rate_hz).round() as u64;
        assert_eq!(instants, 21_000, "flow-angle: 14 x 1.5 s at 1 kHz");
        let period_ns = (1e9 / sensors.rate_hz).round() as u64;
        let mut em = Emulator::new(&p, duties, sensors, 0).expect("em");
        let mut delivered = 0u64;
        while let Some(e) = em.next_sample().expect("s") {
            delivered += 1;
            let (prod, drop) = em.counts();
            assert_eq!(prod, delivered, "produced = samples delivered");
            // a delivered sample is stamped at the instant it was read, the (prod + drop)-th of
            // the 1 kHz grid: the dropped samples are missing from the stream, not just counted
            assert_eq!(
                e.sample.header.stamp.to_nanos(),
                (prod + drop) * period_ns,
                "sample {delivered}: produced {prod}, dropped {drop}"
            );
        }
        let (prod, drop) = em.counts();
        // every instant of the protocol is either delivered or counted as dropped
        assert_eq!(prod + drop, instants, "produced {prod} + dropped {drop}");
        // about 10 % of 21000 (binomial sd 43)
        assert!(drop > 1900 && drop < 2300, "{drop}");
    }

    #[test]
    fn every_sensor_noise_and_resolution_is_validated() {
        let units = [
            ("swash_angle", "rad"),
            ("shaft_speed", "rad/s"),
            ("shaft_torque", "N m"),
            ("pressure", "Pa"),
            ("flow", "m^3/s"),
            ("servo_current", "A"),
            ("servo_speed", "rad/s"),
            ("case_temperature", "K"),
        ];
        for (sensor, unit) in units {
            for (field, other) in [("noise_sd", "resolution"), ("resolution", "noise_sd")] {
                for (text, shown) in [("-0.5", "-0.5"), ("nan", "NaN"), ("inf", "inf")] {
                    let toml = format!("[sensors.{sensor}]\n{field} = {text}\n{other} = 0.0\n");
                    let e = Truth::from_toml_str(&toml, "truth.toml")
                        .expect_err(&toml)
                        .to_string();
                    assert_eq!(
                        e,
                        format!(
                            "truth.toml: [sensors] \"{sensor}.{field}\" = {shown}: finite and >= 0 {unit}"
                        ),
                        "{toml}"
                    );
                }
                let ok = format!("[sensors.{sensor}]\n{field} = 0.0\n{other} = 0.0\n");
                Truth::from_toml_str(&ok, "truth.toml").expect(&ok);
            }
        }
        // the emulator itself refuses sensors that were not read from a file
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let mut sensors = SensorModels::default();
        sensors.servo_speed.noise_sd = -1.0;
        let e = Emulator::new(&p, protocol_duties("flow-angle").expect("d"), sensors, 0)
            .err()
            .expect("negative noise")
            .to_string();
        assert!(
            e.contains("servo_speed.noise_sd") && e.contains("rad/s"),
            "{e}"
        );
        for r in [0.0, f64::NAN, 20_000.0] {
            let sensors = SensorModels {
                rate_hz: r,
                ..SensorModels::default()
            };
            let e = Emulator::new(&p, protocol_duties("flow-angle").expect("d"), sensors, 0)
                .err()
                .expect("bad rate")
                .to_string();
            assert!(e.contains("\"rate_hz\"") && e.contains("Hz"), "{e}");
        }
    }
}
