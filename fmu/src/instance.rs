//! One FMU instance in safe Rust: the FMI 2.0 co-simulation state machine over the twin.
//!
//! The parameters are applied at initialisation ([`Instance::exit_initialization_mode`]): an
//! active parameter left at its start value keeps the exported configuration exactly (the same
//! [`ModelParams`] as `evdp simulate --config`/`--preset`); changed ones are written into the
//! configuration's `[active]` table (in its units: deg, rpm) and the result goes through
//! [`Config::from_toml_str`] and [`params::estimate`], the rules and messages of `evdp params`.

use crate::vars::{self, p, INPUTS, INPUT_VR0, OUTPUTS, OUTPUT_VR0, PARAM_VR0, REAL_PARAMS};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use twin::model::{Evdp, Inputs, ModelError, Outputs, State};
use twin::params::{self, Config, ModelParams, ParamError};

/// Where an instance is in the FMI 2.0 co-simulation state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Instantiated,
    InitializationMode,
    StepMode,
    Terminated,
    /// A step failed (the model state is not usable): only getters, reset and free.
    Failed,
}

/// What went wrong in a call (the FMI layer logs it and returns fmi2Error).
#[derive(Debug, thiserror::Error)]
pub enum FmuError {
    /// The message of [`ParamError`] names the origin (the configuration in the FMU, or
    /// "FMU parameters over" it when parameters were changed).
    #[error("{source}")]
    Config {
        origin: String,
        #[source]
        source: Box<ParamError>,
    },
    #[error("the model cannot be built from these parameters: {0}")]
    Model(#[source] Box<ModelError>),
    #[error("value reference {vr} is not a {kind} variable of this FMU")]
    BadValueReference { vr: u32, kind: &'static str },
    #[error("variable `{name}` = {value} {unit}: {expected}")]
    BadValue {
        name: &'static str,
        value: f64,
        unit: &'static str,
        expected: &'static str,
    },
    #[error("{call} is not allowed {phase}")]
    WrongPhase {
        call: &'static str,
        phase: &'static str,
    },
    #[error("parameter `{name}` is applied at initialisation: it cannot be set {phase}")]
    FixedParameter {
        name: &'static str,
        phase: &'static str,
    },
    #[error("doStep: communication step {h_s} s is not a positive whole multiple of the twin's step {dt_s} s")]
    StepNotMultiple { h_s: f64, dt_s: f64 },
    #[error("doStep: communication point {t_s} s is not the FMU's time {fmu_t_s} s")]
    TimeMismatch { t_s: f64, fmu_t_s: f64 },
    #[error("doStep: the twin failed at t = {t_s} s: {source}")]
    Step {
        t_s: f64,
        #[source]
        source: Box<ModelError>,
    },
    #[error("FMU state: {0}")]
    Snapshot(String),
}

fn phase_words(ph: Phase) -> &'static str {
    match ph {
        Phase::Instantiated => "before initialisation (instantiated)",
        Phase::InitializationMode => "in initialisation mode",
        Phase::StepMode => "in step mode (after initialisation)",
        Phase::Terminated => "after terminate",
        Phase::Failed => "after a failed step (only reset or free)",
    }
}

/// The model and its state once initialised.
#[derive(Clone)]
struct Running {
    model: Evdp,
    state: State,
    out: Outputs,
    /// 1 / the twin's step, 1/s (a multiplication per doStep instead of a division).
    inv_dt: f64,
    /// Key of the parameter set (FMU states are only valid for the same set).
    key: String,
}

/// A saved FMU state ([`Instance::get_state`]), serialisable with serde.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    format: String,
    key: String,
    inputs: [f64; 5],
    state: State,
    out: Outputs,
}

const SNAPSHOT_FORMAT: &str = "evdp-fmu-state/1";

/// One FMU instance.
pub struct Instance {
    pub phase: Phase,
    config_text: String,
    origin: String,
    base: Config,
    start_time_s: f64,
    inputs: [f64; 5],
    /// Real parameters (see [`vars::REAL_PARAMS`]) and their start values.
    real_params: [f64; 10],
    real_start: [f64; 10],
    pistons: i32,
    pistons_start: i32,
    hold_temperatures: bool,
    run: Option<Running>,
}

/// Start values of the inputs and parameters for a configuration.
pub struct Starts {
    pub inputs: [f64; 5],
    pub real_params: [f64; 10],
    pub pistons: i32,
}

/// Default initial and ambient temperature, K (20 degC).
pub const DEFAULT_TEMPERATURE_K: f64 = 293.15;

/// The start values for `cfg` (the model description carries the same).
pub fn starts(cfg: &Config) -> Starts {
    let a = &cfg.active;
    let mut r = [0.0; 10];
    r[p::DISPLACEMENT_MAX] = a.displacement_max_m3_per_rev;
    r[p::SWASH_ANGLE_MAX] = a.swash_angle_max_rad;
    r[p::SPEED_NOMINAL] = a.speed_nominal_rad_s;
    r[p::PRESSURE_NOMINAL] = a.pressure_nominal_pa;
    r[p::MOTOR_TORQUE_NOMINAL] = a.motor_torque_nominal_nm;
    r[p::MOTOR_VOLTAGE_NOMINAL] = a.motor_voltage_nominal_v;
    r[p::GEAR_RATIO] = a.gear_ratio;
    r[p::BALLSCREW_LEAD] = a.ballscrew_lead_m;
    r[p::BALLSCREW_FORCE_NOMINAL] = a.ballscrew_force_nominal_n.unwrap_or(0.0);
    r[p::INITIAL_TEMPERATURE] = DEFAULT_TEMPERATURE_K;
    Starts {
        // at rest at the nominal speed, no load above the boost pressure
        inputs: [
            0.0,
            a.speed_nominal_rad_s,
            1.0e6,
            0.5e6,
            DEFAULT_TEMPERATURE_K,
        ],
        real_params: r,
        pistons: i32::try_from(a.pistons).unwrap_or(i32::MAX),
    }
}

impl Instance {
    /// A new instance of the configuration `config_text` (the FMU's `resources/config.toml`).
    pub fn new(config_text: &str, origin: &str) -> Result<Self, FmuError> {
        let base = Config::from_toml_str(config_text, origin).map_err(|e| FmuError::Config {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        let s = starts(&base);
        Ok(Instance {
            phase: Phase::Instantiated,
            config_text: config_text.to_string(),
            origin: origin.to_string(),
            base,
            start_time_s: 0.0,
            inputs: s.inputs,
            real_params: s.real_params,
            real_start: s.real_params,
            pistons: s.pistons,
            pistons_start: s.pistons,
            hold_temperatures: false,
            run: None,
        })
    }

    /// Back to the instantiated state with the start values (fmi2Reset).
    pub fn reset(&mut self) {
        let s = starts(&self.base);
        self.phase = Phase::Instantiated;
        self.start_time_s = 0.0;
        self.inputs = s.inputs;
        self.real_params = s.real_params;
        self.pistons = s.pistons;
        self.hold_temperatures = false;
        self.run = None;
    }

    fn wrong(&self, call: &'static str) -> FmuError {
        FmuError::WrongPhase {
            call,
            phase: phase_words(self.phase),
        }
    }

    /// fmi2SetupExperiment: the start time (the twin's time 0).
    pub fn setup_experiment(&mut self, start_time_s: f64) -> Result<(), FmuError> {
        if self.phase != Phase::Instantiated {
            return Err(self.wrong("fmi2SetupExperiment"));
        }
        if !start_time_s.is_finite() {
            return Err(FmuError::BadValue {
                name: "startTime",
                value: start_time_s,
                unit: "s",
                expected: "a finite time",
            });
        }
        self.start_time_s = start_time_s;
        Ok(())
    }

    pub fn enter_initialization_mode(&mut self) -> Result<(), FmuError> {
        if self.phase != Phase::Instantiated {
            return Err(self.wrong("fmi2EnterInitializationMode"));
        }
        self.phase = Phase::InitializationMode;
        Ok(())
    }

    /// The configuration with the parameters applied (the exported one when none changed).
    pub fn effective_params(&self) -> Result<(Config, ModelParams), FmuError> {
        let changed: Vec<usize> = (0..p::INITIAL_TEMPERATURE)
            .filter(|&i| self.real_params[i].to_bits() != self.real_start[i].to_bits())
            .collect();
        let pistons_changed = self.pistons != self.pistons_start;
        let (cfg, origin) = if changed.is_empty() && !pistons_changed {
            (self.base.clone(), self.origin.clone())
        } else {
            let origin = format!("FMU parameters over {}", self.origin);
            let text = self.overlay(&changed, pistons_changed, &origin)?;
            let cfg = Config::from_toml_str(&text, &origin).map_err(|e| FmuError::Config {
                origin: origin.clone(),
                source: Box::new(e),
            })?;
            (cfg, origin)
        };
        let mp = params::estimate(&cfg).map_err(|e| FmuError::Config {
            origin,
            source: Box::new(e),
        })?;
        Ok((cfg, mp))
    }

    /// The configuration text with the changed active parameters in its `[active]` table.
    fn overlay(
        &self,
        changed: &[usize],
        pistons_changed: bool,
        origin: &str,
    ) -> Result<String, FmuError> {
        let mut doc: toml::Table =
            toml::from_str(&self.config_text).map_err(|e| FmuError::Config {
                origin: origin.to_string(),
                source: Box::new(ParamError::Toml {
                    origin: origin.to_string(),
                    message: e.to_string(),
                }),
            })?;
        let active = doc
            .entry("active")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(t) = active.as_table_mut() else {
            return Err(FmuError::Config {
                origin: origin.to_string(),
                source: Box::new(ParamError::Toml {
                    origin: origin.to_string(),
                    message: "`active` is not a table".into(),
                }),
            });
        };
        if pistons_changed {
            t.insert("pistons".into(), toml::Value::Integer(self.pistons.into()));
        }
        for &i in changed {
            let v = self.real_params[i];
            let (key, x) = match i {
                p::DISPLACEMENT_MAX => ("displacement_max_m3_per_rev", v),
                p::SWASH_ANGLE_MAX => ("swash_angle_max_deg", v.to_degrees()),
                p::SPEED_NOMINAL => ("speed_nominal_rpm", v * 30.0 / PI),
                p::PRESSURE_NOMINAL => ("pressure_nominal_pa", v),
                p::MOTOR_TORQUE_NOMINAL => ("motor_torque_nominal_nm", v),
                p::MOTOR_VOLTAGE_NOMINAL => ("motor_voltage_nominal_v", v),
                p::GEAR_RATIO => ("gear_ratio", v),
                p::BALLSCREW_LEAD => ("ballscrew_lead_m", v),
                _ => ("ballscrew_force_nominal_n", v),
            };
            t.insert(key.into(), toml::Value::Float(x));
        }
        Ok(toml::to_string(&doc).unwrap_or_default())
    }

    fn twin_inputs(&self) -> Inputs {
        Inputs {
            angle_cmd_rad: self.inputs[0],
            shaft_speed_rad_s: self.inputs[1],
            load_pressure_pa: self.inputs[2],
            boost_pressure_pa: self.inputs[3],
            ambient_k: self.inputs[4],
            hold_temperatures: self.hold_temperatures,
        }
    }

    /// Build the model and its initial state from the parameters and the current inputs.
    pub fn exit_initialization_mode(&mut self) -> Result<(), FmuError> {
        if self.phase != Phase::InitializationMode {
            return Err(self.wrong("fmi2ExitInitializationMode"));
        }
        self.build()?;
        self.phase = Phase::StepMode;
        Ok(())
    }

    /// The model, its initial state and the first outputs (also the preview of the outputs
    /// that an importer may read in initialisation mode).
    fn build(&mut self) -> Result<(), FmuError> {
        let (cfg, mp) = self.effective_params()?;
        let model = Evdp::new(&mp).map_err(|e| FmuError::Model(Box::new(e)))?;
        let inp = self.twin_inputs();
        let state = model.initial_state(&inp, self.real_params[p::INITIAL_TEMPERATURE]);
        // before the first step the outputs are those the first step reports (the twin has
        // no output record of its initial state): one step on a copy of the state
        let mut probe = state;
        let mut out = Outputs::default();
        model
            .step_into(&inp, &mut probe, &mut out)
            .map_err(|e| FmuError::Step {
                t_s: self.start_time_s,
                source: Box::new(e),
            })?;
        out.t_s = state.t_s;
        let key = crate::guid_of(&params::config_toml(&cfg, &mp));
        let model_dt = model.dt;
        self.run = Some(Running {
            model,
            state,
            out,
            inv_dt: 1.0 / model_dt,
            key,
        });
        Ok(())
    }

    /// A set in initialisation mode invalidates the preview of the outputs.
    fn touched(&mut self) {
        if self.phase == Phase::InitializationMode {
            self.run = None;
        }
    }

    pub fn terminate(&mut self) -> Result<(), FmuError> {
        if !matches!(self.phase, Phase::StepMode | Phase::Failed) {
            return Err(self.wrong("fmi2Terminate"));
        }
        self.phase = Phase::Terminated;
        Ok(())
    }

    /// The twin's fixed step, s (after initialisation).
    pub fn step_s(&self) -> Option<f64> {
        self.run.as_ref().map(|r| r.model.dt)
    }

    /// The FMU's time, s.
    pub fn time_s(&self) -> f64 {
        self.start_time_s + self.run.as_ref().map_or(0.0, |r| r.state.t_s)
    }

    /// fmi2DoStep: advance by `h_s`, a whole multiple of the twin's step.
    #[inline]
    pub fn do_step(&mut self, t_s: f64, h_s: f64) -> Result<(), FmuError> {
        // the common case inline: one twin step at the FMU's time; everything else (several
        // steps, errors) in the out-of-line general path, so the hot path stays small
        if self.phase == Phase::StepMode {
            if let Some(run) = self.run.as_mut() {
                let fmu_t = self.start_time_s + run.state.t_s;
                let tol = 1e-9 * fmu_t.abs().max(1.0) + 0.5 * run.model.dt * 1e-3;
                if (h_s * run.inv_dt - 1.0).abs() <= 1e-6 && (t_s - fmu_t).abs() <= tol {
                    let inp = Inputs {
                        angle_cmd_rad: self.inputs[0],
                        shaft_speed_rad_s: self.inputs[1],
                        load_pressure_pa: self.inputs[2],
                        boost_pressure_pa: self.inputs[3],
                        ambient_k: self.inputs[4],
                        hold_temperatures: self.hold_temperatures,
                    };
                    if let Err(e) = run.model.step_into(&inp, &mut run.state, &mut run.out) {
                        return Err(self.step_failed(e));
                    }
                    return Ok(());
                }
            }
        }
        self.do_step_general(t_s, h_s)
    }

    #[cold]
    #[inline(never)]
    fn step_failed(&mut self, e: ModelError) -> FmuError {
        self.phase = Phase::Failed;
        FmuError::Step {
            t_s: self.time_s(),
            source: Box::new(e),
        }
    }

    /// [`Instance::do_step`] in general: checks with their errors, any whole multiple.
    #[cold]
    #[inline(never)]
    fn do_step_general(&mut self, t_s: f64, h_s: f64) -> Result<(), FmuError> {
        if self.phase != Phase::StepMode {
            return Err(self.wrong("fmi2DoStep"));
        }
        let fmu_t = self.time_s();
        let Some(run) = self.run.as_mut() else {
            return Err(FmuError::WrongPhase {
                call: "fmi2DoStep",
                phase: "before initialisation",
            });
        };
        let dt = run.model.dt;
        let n_f = h_s * run.inv_dt;
        // one twin step per doStep is the common case: no rounding or conversion then
        let single = (n_f - 1.0).abs() <= 1e-6;
        let n = if single { 1.0 } else { n_f.round() };
        if !(single || h_s.is_finite() && n >= 1.0 && (n_f - n).abs() <= 1e-6 && n < 1e15) {
            return Err(FmuError::StepNotMultiple { h_s, dt_s: dt });
        }
        if !t_s.is_finite() || (t_s - fmu_t).abs() > 1e-9 * fmu_t.abs().max(1.0) + 0.5 * dt * 1e-3 {
            return Err(FmuError::TimeMismatch {
                t_s,
                fmu_t_s: fmu_t,
            });
        }
        let inp = Inputs {
            angle_cmd_rad: self.inputs[0],
            shaft_speed_rad_s: self.inputs[1],
            load_pressure_pa: self.inputs[2],
            boost_pressure_pa: self.inputs[3],
            ambient_k: self.inputs[4],
            hold_temperatures: self.hold_temperatures,
        };
        // in place: a failed step leaves the instance in the Failed phase (its state is not
        // used again unless an earlier FMU state is restored)
        let st = &mut run.state;
        let res = if single {
            run.model.step_into(&inp, st, &mut run.out)
        } else {
            let n = n as u64;
            (|| {
                for _ in 1..n {
                    run.model.advance(&inp, st)?;
                }
                run.model.step_into(&inp, st, &mut run.out)
            })()
        };
        match res {
            Ok(()) => Ok(()),
            Err(e) => {
                self.phase = Phase::Failed;
                Err(FmuError::Step {
                    t_s: self.start_time_s + run.state.t_s,
                    source: Box::new(e),
                })
            }
        }
    }

    fn param_settable(&self, name: &'static str) -> Result<(), FmuError> {
        match self.phase {
            Phase::Instantiated | Phase::InitializationMode => Ok(()),
            ph => Err(FmuError::FixedParameter {
                name,
                phase: phase_words(ph),
            }),
        }
    }

    /// fmi2SetReal for one variable.
    pub fn set_real(&mut self, vr: u32, value: f64) -> Result<(), FmuError> {
        if matches!(self.phase, Phase::Terminated | Phase::Failed) {
            return Err(self.wrong("fmi2SetReal"));
        }
        if let Some(i) = vr.checked_sub(INPUT_VR0).map(|i| i as usize) {
            if i < INPUTS.len() {
                let v = &INPUTS[i];
                if !value.is_finite() {
                    return Err(FmuError::BadValue {
                        name: v.name,
                        value,
                        unit: v.unit,
                        expected: "a finite number",
                    });
                }
                self.inputs[i] = value;
                self.touched();
                return Ok(());
            }
        }
        if let Some(i) = vr.checked_sub(PARAM_VR0).map(|i| i as usize) {
            if i < REAL_PARAMS.len() {
                let v = &REAL_PARAMS[i];
                self.param_settable(v.name)?;
                let ok = value.is_finite() && (i != p::INITIAL_TEMPERATURE || value > 0.0);
                if !ok {
                    return Err(FmuError::BadValue {
                        name: v.name,
                        value,
                        unit: v.unit,
                        expected: if i == p::INITIAL_TEMPERATURE {
                            "a finite temperature > 0 K"
                        } else {
                            "a finite number"
                        },
                    });
                }
                self.real_params[i] = value;
                self.touched();
                return Ok(());
            }
        }
        Err(FmuError::BadValueReference {
            vr,
            kind: "settable Real",
        })
    }

    /// fmi2GetReal for one variable (outputs in initialisation mode: a preview computed
    /// from the current parameters and inputs).
    #[inline]
    pub fn get_real(&mut self, vr: u32) -> Result<f64, FmuError> {
        if let Some(i) = vr.checked_sub(OUTPUT_VR0).map(|i| i as usize) {
            if i < OUTPUTS.len() {
                if self.run.is_none() && self.phase == Phase::InitializationMode {
                    self.build()?;
                }
                let Some(run) = self.run.as_ref() else {
                    return Err(FmuError::WrongPhase {
                        call: "fmi2GetReal of an output",
                        phase: "before fmi2ExitInitializationMode",
                    });
                };
                return Ok((OUTPUTS[i].get)(&run.out));
            }
        }
        if let Some(i) = vr.checked_sub(INPUT_VR0).map(|i| i as usize) {
            if i < INPUTS.len() {
                return Ok(self.inputs[i]);
            }
        }
        if let Some(i) = vr.checked_sub(PARAM_VR0).map(|i| i as usize) {
            if i < REAL_PARAMS.len() {
                return Ok(self.real_params[i]);
            }
        }
        Err(FmuError::BadValueReference { vr, kind: "Real" })
    }

    pub fn set_integer(&mut self, vr: u32, value: i32) -> Result<(), FmuError> {
        if vr != vars::VR_PISTONS {
            return Err(FmuError::BadValueReference {
                vr,
                kind: "settable Integer",
            });
        }
        self.param_settable("active.pistons")?;
        self.pistons = value;
        self.touched();
        Ok(())
    }

    pub fn get_integer(&self, vr: u32) -> Result<i32, FmuError> {
        if vr != vars::VR_PISTONS {
            return Err(FmuError::BadValueReference {
                vr,
                kind: "Integer",
            });
        }
        Ok(self.pistons)
    }

    pub fn set_boolean(&mut self, vr: u32, value: bool) -> Result<(), FmuError> {
        if vr != vars::VR_HOLD_TEMPERATURES {
            return Err(FmuError::BadValueReference {
                vr,
                kind: "settable Boolean",
            });
        }
        self.param_settable("hold_temperatures")?;
        self.hold_temperatures = value;
        self.touched();
        Ok(())
    }

    pub fn get_boolean(&self, vr: u32) -> Result<bool, FmuError> {
        if vr != vars::VR_HOLD_TEMPERATURES {
            return Err(FmuError::BadValueReference {
                vr,
                kind: "Boolean",
            });
        }
        Ok(self.hold_temperatures)
    }

    /// The current state (fmi2GetFMUstate), after initialisation.
    pub fn get_state(&self) -> Result<Snapshot, FmuError> {
        let Some(run) = self.run.as_ref() else {
            return Err(FmuError::Snapshot(
                "no state before fmi2ExitInitializationMode".into(),
            ));
        };
        Ok(Snapshot {
            format: SNAPSHOT_FORMAT.into(),
            key: run.key.clone(),
            inputs: self.inputs,
            state: run.state,
            out: run.out,
        })
    }

    /// Restore a state (fmi2SetFMUstate) of the same parameter set.
    pub fn set_state(&mut self, s: &Snapshot) -> Result<(), FmuError> {
        if s.format != SNAPSHOT_FORMAT {
            return Err(FmuError::Snapshot(format!(
                "format `{}`, expected `{SNAPSHOT_FORMAT}`",
                s.format
            )));
        }
        let Some(run) = self.run.as_mut() else {
            return Err(FmuError::Snapshot(
                "a state can be restored only after fmi2ExitInitializationMode".into(),
            ));
        };
        if s.key != run.key {
            return Err(FmuError::Snapshot(format!(
                "the state belongs to parameter set {}, this instance runs {}",
                s.key, run.key
            )));
        }
        run.state = s.state;
        run.out = s.out;
        self.inputs = s.inputs;
        if self.phase == Phase::Failed {
            self.phase = Phase::StepMode;
        }
        Ok(())
    }
}

impl Snapshot {
    /// Serialised bytes (JSON through the twin's serde snapshot; exact for finite values).
    pub fn to_bytes(&self) -> Result<Vec<u8>, FmuError> {
        serde_json::to_vec(self).map_err(|e| FmuError::Snapshot(e.to_string()))
    }
    /// From [`Snapshot::to_bytes`].
    pub fn from_bytes(b: &[u8]) -> Result<Self, FmuError> {
        serde_json::from_slice(b)
            .map_err(|e| FmuError::Snapshot(format!("serialised state is not readable: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inst() -> Instance {
        Instance::new("preset = \"evdp37kw\"\n", "preset evdp37kw").unwrap()
    }

    #[test]
    fn unchanged_parameters_keep_the_exported_set() {
        let i = inst();
        let (_, mp) = i.effective_params().unwrap();
        let cfg = Config::preset("evdp37kw").unwrap();
        assert_eq!(mp, params::estimate(&cfg).unwrap());
    }

    #[test]
    fn a_changed_active_parameter_is_validated_as_evdp_params_does() {
        let mut i = inst();
        i.set_real(PARAM_VR0 + p::GEAR_RATIO as u32, 0.5).unwrap();
        i.enter_initialization_mode().unwrap();
        let e = i.exit_initialization_mode().unwrap_err().to_string();
        // the message of Config::validate (the same as `evdp params --config`)
        assert!(e.contains("[active].gear_ratio"), "{e}");
        assert!(e.contains(">= 1"), "{e}");
        assert!(e.contains("0.5"), "{e}");
        // a valid change takes effect
        let mut i = inst();
        i.set_real(PARAM_VR0 + p::GEAR_RATIO as u32, 2.0).unwrap();
        let (cfg, _) = i.effective_params().unwrap();
        assert_eq!(cfg.active.gear_ratio, 2.0);
        i.set_integer(vars::VR_PISTONS, 2).unwrap();
        let e = i.effective_params().unwrap_err().to_string();
        assert!(e.contains("pistons"), "{e}");
    }

    #[test]
    fn step_must_be_a_whole_multiple() {
        let mut i = inst();
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        let dt = i.step_s().unwrap();
        let e = i.do_step(0.0, 1.5 * dt).unwrap_err();
        assert!(matches!(e, FmuError::StepNotMultiple { .. }), "{e}");
        assert!(i.do_step(0.0, -dt).is_err());
        assert!(i.do_step(0.0, f64::NAN).is_err());
        assert_eq!(i.time_s(), 0.0);
        i.do_step(0.0, 3.0 * dt).unwrap();
        assert!((i.time_s() - 3.0 * dt).abs() < 1e-15);
        let e = i.do_step(0.0, dt).unwrap_err();
        assert!(matches!(e, FmuError::TimeMismatch { .. }), "{e}");
        // parameters are fixed after initialisation
        assert!(i.set_real(PARAM_VR0, 1e-5).is_err());
        assert!(i.set_real(999, 1.0).is_err());
        assert!(i.set_real(INPUT_VR0, f64::INFINITY).is_err());
    }

    #[test]
    fn snapshot_round_trip_is_exact() {
        let mut i = inst();
        i.set_real(INPUT_VR0, 0.2).unwrap();
        i.set_real(INPUT_VR0 + 2, 20e6).unwrap();
        i.enter_initialization_mode().unwrap();
        i.exit_initialization_mode().unwrap();
        let dt = i.step_s().unwrap();
        i.do_step(0.0, 100.0 * dt).unwrap();
        let s = i.get_state().unwrap();
        let b = s.to_bytes().unwrap();
        let s2 = Snapshot::from_bytes(&b).unwrap();
        assert_eq!(s, s2);
        let t = i.time_s();
        i.do_step(t, 50.0 * dt).unwrap();
        let a: Vec<f64> = (0..vars::N_OUTPUTS as u32)
            .map(|k| i.get_real(OUTPUT_VR0 + k).unwrap())
            .collect();
        i.set_state(&s2).unwrap();
        i.do_step(t, 50.0 * dt).unwrap();
        let b: Vec<f64> = (0..vars::N_OUTPUTS as u32)
            .map(|k| i.get_real(OUTPUT_VR0 + k).unwrap())
            .collect();
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
        assert!(Snapshot::from_bytes(b"{}").is_err());
    }
}
