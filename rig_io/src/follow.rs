//! Which measured signals the twin follows, and the observer that keeps its thermal network
//! synchronised with the rig (issue 13 item 1).
//!
//! Per signal, `follow` (the twin takes the measured value as a boundary condition, or corrects
//! its state towards it) or `predict` (the twin runs open-loop on that quantity):
//!
//! | signal             | follow (default in brackets)                              | predict                                        |
//! |--------------------|-----------------------------------------------------------|------------------------------------------------|
//! | `case_temperature` | [follow] Kalman correction of the thermal network        | the thermal network runs open-loop             |
//! | `shaft_speed`      | [follow] measured speed drives the pump                   | held at the first sample's speed (speed-controlled drive) |
//! | `boost_pressure`   | [follow] the lower measured port pressure                 | held at the first sample's lower port pressure (boost regulator) |
//! | `load_pressure`    | [follow] the higher measured port pressure                | held at the first sample's higher port pressure |
//!
//! The defaults are what a test bench expects: the bench holds (and measures) the oil
//! temperature, the drive speed and the port pressures, so the twin follows them. A signal the
//! twin follows by correcting a state has, as its residual, the observer's innovation (the
//! measurement minus the prediction before the correction).
//!
//! The thermal observer is a scalar Kalman filter on a common-mode temperature correction of
//! the oil: the state is the offset `x` between the rig's oil and the twin's (a random walk,
//! spectral density `process_k2_per_s`), measured by the case temperature with noise variance
//! `case_temperature_sd_k^2`. At every sample with a finite case temperature:
//! `P- = P + q dt`, `K = P- / (P- + r)`, innovation `e = T_measured - T_case,predicted`, every
//! oil node (the six fluid nodes) and the pump housing move by `K e`, `P = (1 - K) P-`. The
//! motor's winding and shell keep their own (electrically driven) temperatures. With the
//! defaults (0.05 K sensor noise, 0.01 K^2/s) at 1 kHz the steady gain is about 0.06: a drift of
//! the open-loop network of 0.4 K/s (the 40 -> 73 degC climb of the issue) is followed within
//! about 0.01 K, and the sensor noise passes into the state at about 0.01 K.

use serde::{Deserialize, Serialize};

/// Follow or predict one signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FollowMode {
    /// The twin follows the measured value (boundary condition or observer correction).
    Follow,
    /// The twin predicts the quantity open-loop.
    Predict,
}

impl FollowMode {
    /// `true` for [`FollowMode::Follow`].
    pub fn follows(self) -> bool {
        self == FollowMode::Follow
    }
}

/// Per-signal follow modes and the thermal observer's tuning (a `[follow]` table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FollowOptions {
    pub case_temperature: FollowMode,
    pub shaft_speed: FollowMode,
    pub boost_pressure: FollowMode,
    pub load_pressure: FollowMode,
    /// Case temperature sensor noise the observer assumes (standard deviation), K.
    pub case_temperature_sd_k: f64,
    /// Process noise of the oil's temperature offset (random-walk spectral density), K^2/s.
    pub process_k2_per_s: f64,
}

impl Default for FollowOptions {
    fn default() -> Self {
        FollowOptions {
            case_temperature: FollowMode::Follow,
            shaft_speed: FollowMode::Follow,
            boost_pressure: FollowMode::Follow,
            load_pressure: FollowMode::Follow,
            case_temperature_sd_k: 0.05,
            process_k2_per_s: 0.01,
        }
    }
}

/// The signals `--follow` knows.
pub const FOLLOW_SIGNALS: [&str; 4] = [
    "case_temperature",
    "shaft_speed",
    "boost_pressure",
    "load_pressure",
];

/// Errors of a follow specification.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FollowError {
    #[error("follow `{spec}`: expected SIGNAL=follow|predict (signals: {})", FOLLOW_SIGNALS.join(", "))]
    Syntax { spec: String },
    #[error("follow `{spec}`: unknown signal `{signal}` (signals: {})", FOLLOW_SIGNALS.join(", "))]
    UnknownSignal { spec: String, signal: String },
    #[error("follow `{spec}`: mode `{mode}` is neither `follow` nor `predict`")]
    UnknownMode { spec: String, mode: String },
    #[error("[follow] {field} = {value} {unit}: expected {expected}")]
    BadValue {
        field: &'static str,
        value: f64,
        unit: &'static str,
        expected: &'static str,
    },
}

impl FollowOptions {
    /// Apply one `SIGNAL=MODE` specification (as given to `--follow`).
    pub fn apply_spec(&mut self, spec: &str) -> Result<(), FollowError> {
        let Some((signal, mode)) = spec.split_once('=') else {
            return Err(FollowError::Syntax { spec: spec.into() });
        };
        let mode = match mode.trim() {
            "follow" => FollowMode::Follow,
            "predict" => FollowMode::Predict,
            other => {
                return Err(FollowError::UnknownMode {
                    spec: spec.into(),
                    mode: other.into(),
                })
            }
        };
        let slot = match signal.trim() {
            "case_temperature" => &mut self.case_temperature,
            "shaft_speed" => &mut self.shaft_speed,
            "boost_pressure" => &mut self.boost_pressure,
            "load_pressure" => &mut self.load_pressure,
            other => {
                return Err(FollowError::UnknownSignal {
                    spec: spec.into(),
                    signal: other.into(),
                })
            }
        };
        *slot = mode;
        Ok(())
    }

    /// Check the observer's tuning.
    pub fn validate(&self) -> Result<(), FollowError> {
        if !(self.case_temperature_sd_k.is_finite() && self.case_temperature_sd_k > 0.0) {
            return Err(FollowError::BadValue {
                field: "case_temperature_sd_k",
                value: self.case_temperature_sd_k,
                unit: "K",
                expected: "> 0 K",
            });
        }
        if !(self.process_k2_per_s.is_finite() && self.process_k2_per_s >= 0.0) {
            return Err(FollowError::BadValue {
                field: "process_k2_per_s",
                value: self.process_k2_per_s,
                unit: "K^2/s",
                expected: ">= 0 K^2/s",
            });
        }
        Ok(())
    }

    /// The modes as `signal=mode` strings (for summaries and metadata).
    pub fn describe(&self) -> String {
        let m = |x: FollowMode| if x.follows() { "follow" } else { "predict" };
        format!(
            "case_temperature={} shaft_speed={} boost_pressure={} load_pressure={}",
            m(self.case_temperature),
            m(self.shaft_speed),
            m(self.boost_pressure),
            m(self.load_pressure)
        )
    }
}

/// The scalar Kalman filter of the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThermalObserver {
    r_k2: f64,
    q_k2_s: f64,
    p_k2: f64,
    last_t_s: Option<f64>,
}

impl ThermalObserver {
    pub fn new(opts: &FollowOptions) -> Self {
        let r = opts.case_temperature_sd_k * opts.case_temperature_sd_k;
        ThermalObserver {
            r_k2: r,
            q_k2_s: opts.process_k2_per_s,
            // the twin starts at the first measured case temperature: as uncertain as it
            p_k2: r,
            last_t_s: None,
        }
    }

    /// The correction (K) for a measurement `measured_k` at time `t_s` (s) where the twin
    /// predicts `predicted_k`; None when either is not finite (nothing corrected).
    #[inline]
    pub fn correction(&mut self, t_s: f64, measured_k: f64, predicted_k: f64) -> Option<f64> {
        let e = measured_k - predicted_k;
        if !e.is_finite() {
            return None;
        }
        let dt = self.last_t_s.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.last_t_s = Some(t_s);
        let p = self.p_k2 + self.q_k2_s * dt;
        let k = p / (p + self.r_k2);
        self.p_k2 = (1.0 - k) * p;
        Some(k * e)
    }

    /// The current gain's variance of the estimate, K^2.
    pub fn variance_k2(&self) -> f64 {
        self.p_k2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_errors_name_the_part() {
        let mut f = FollowOptions::default();
        assert!(f.case_temperature.follows());
        f.apply_spec("case_temperature=predict").expect("spec");
        assert_eq!(f.case_temperature, FollowMode::Predict);
        f.apply_spec("shaft_speed = predict").expect("spaces");
        assert_eq!(f.shaft_speed, FollowMode::Predict);
        let e = f
            .apply_spec("flow_a=follow")
            .expect_err("signal")
            .to_string();
        assert!(
            e.contains("flow_a") && e.contains("case_temperature"),
            "{e}"
        );
        let e = f
            .apply_spec("shaft_speed=maybe")
            .expect_err("mode")
            .to_string();
        assert!(e.contains("maybe"), "{e}");
        assert!(f.apply_spec("shaft_speed").is_err());
        let t: FollowOptions =
            toml::from_str("case_temperature = \"predict\"\nprocess_k2_per_s = 0.5\n")
                .expect("toml");
        assert_eq!(t.case_temperature, FollowMode::Predict);
        assert_eq!(t.shaft_speed, FollowMode::Follow);
        assert!(toml::from_str::<FollowOptions>("speed = \"follow\"\n").is_err());
        let bad = FollowOptions {
            case_temperature_sd_k: 0.0,
            ..FollowOptions::default()
        };
        let e = bad.validate().expect_err("sd").to_string();
        assert!(
            e.contains("case_temperature_sd_k") && e.contains('K'),
            "{e}"
        );
    }

    #[test]
    fn observer_follows_a_ramp_within_the_noise() {
        // the twin's prediction drifts 0.4 K/s away from a constant measurement: the corrected
        // prediction stays within a fraction of the 0.05 K noise (sampled at 1 kHz)
        let o = FollowOptions::default();
        let mut ob = ThermalObserver::new(&o);
        let (mut pred, meas) = (313.15, 313.15);
        let mut worst: f64 = 0.0;
        for k in 0..87_000 {
            let t = k as f64 * 1e-3;
            pred += 0.4e-3;
            let c = ob.correction(t, meas, pred).expect("finite");
            pred += c;
            if t > 5.0 {
                worst = worst.max((pred - meas).abs());
            }
        }
        assert!(worst < 0.02, "lag {worst} K");
        assert!(ob.correction(90.0, f64::NAN, pred).is_none());
    }
}
