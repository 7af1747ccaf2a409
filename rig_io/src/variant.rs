//! Plant variants of the virtual rig: structure a real prototype has and the twin lacks
//! (issue 13 item 2). The emulator steps the twin's model with the true parameters; a variant
//! adds, around that step, what the twin does not model:
//!
//! - **ball-screw backlash and compliance** between the actuator (where the angle sensor sits)
//!   and the swashplate: the swashplate angle is a play operator of the actuator's angle (total
//!   play `backlash_rad`) minus `compliance_rad_per_nm` x the swash load moment; the flow
//!   follows the swashplate's angle (a flow correction `q_ideal(swash) - q_ideal(actuator)`);
//! - **displacement gain** (`displacement_gain`, real displacement / the model's);
//! - **per-piston flow** (`pistons` > 0): the kinematic ripple of an odd piston count
//!   `q / q_mean = (pi / 2z) / sin(pi / 2z) cos(theta' - pi / 2z)`, `theta'` the shaft angle
//!   modulo `pi / z`, and the **pre-compression of the dead volume** `dead_volume_m3` of each
//!   piston as it opens to the delivery port: `V0 dp / K` (K = `bulk_modulus_pa`) drawn back from
//!   the port over the first quarter of the piston's pitch;
//! - **turbulent leakage** `q_t = c_t sqrt(|dp|)` out of the higher-pressure port, besides the
//!   twin's laminar one;
//! - **Coulomb and Stribeck friction** on the shaft, seen by the torque meter:
//!   `sign(w) (T_c + T_s exp(-(w / w_s)^2))`;
//! - **sensor dynamics**: an angle-sensor offset, a first-order flow-meter lag, a first-order
//!   pressure-transducer bandwidth, and a transport delay (whole samples) of the angle,
//!   torque, pressure and flow signals; the encoder's quantisation is the sensor model's
//!   `resolution`;
//! - a **bench oil-temperature controller** (`bench_temperature_k`): the oil nodes and the
//!   pump housing relax to the set point with the controller's time constant.
//!
//! Every term is off (zero, or gain 1) in the `default` variant, which is the emulator as it
//! was: its recordings are the same byte for byte.

use crate::emulator::EmulatorError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Names accepted by `evdp rig emulate --variant`.
pub const VARIANTS: [&str; 4] = ["default", "bench", "issue13", "prototype"];

/// A plant variant (all SI; zero switches a term off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Variant {
    pub name: String,
    pub description: String,
    /// Bench oil-temperature controller set point, K (0 = no controller).
    pub bench_temperature_k: f64,
    /// Time constant of the bench controller, s (default 50 ms: the leakage heats the case
    /// oil by some K/s at 21 MPa, so the drain stays within about 0.3 K of the set point).
    pub bench_time_constant_s: f64,
    /// Real displacement / the model's, -.
    pub displacement_gain: f64,
    /// Turbulent leakage coefficient c_t of `q = c_t sqrt(|dp|)`, m^3/s/Pa^0.5.
    pub turbulent_leakage_m3_s_sqrt_pa: f64,
    /// Pistons of the per-piston flow (0 = the twin's mean flow).
    pub pistons: u32,
    /// Dead volume of each piston at the start of delivery, m^3.
    pub dead_volume_m3: f64,
    /// Oil bulk modulus for the pre-compression, Pa.
    pub bulk_modulus_pa: f64,
    /// Coulomb friction torque on the shaft, N m.
    pub coulomb_torque_nm: f64,
    /// Stribeck (breakaway excess) torque, N m.
    pub stribeck_torque_nm: f64,
    /// Stribeck speed, rad/s.
    pub stribeck_speed_rad_s: f64,
    /// Total ball-screw play, in swash angle, rad.
    pub backlash_rad: f64,
    /// Swash angle lost per N m of swash load moment, rad/(N m).
    pub compliance_rad_per_nm: f64,
    /// Angle-sensor offset (measured - actual actuator angle), rad.
    pub angle_offset_rad: f64,
    /// Flow-meter first-order lag, s.
    pub flow_lag_s: f64,
    /// Pressure-transducer bandwidth (first order, -3 dB), Hz (0 = ideal).
    pub pressure_bandwidth_hz: f64,
    /// Transport delay of the angle, torque, pressure and flow signals, s (whole samples).
    pub transport_delay_s: f64,
}

impl Default for Variant {
    fn default() -> Self {
        Variant {
            name: "default".into(),
            description: "the twin's structure with the truth's parameters".into(),
            bench_temperature_k: 0.0,
            bench_time_constant_s: 0.05,
            displacement_gain: 1.0,
            turbulent_leakage_m3_s_sqrt_pa: 0.0,
            pistons: 0,
            dead_volume_m3: 0.0,
            bulk_modulus_pa: 1.6e9,
            coulomb_torque_nm: 0.0,
            stribeck_torque_nm: 0.0,
            stribeck_speed_rad_s: 5.0,
            backlash_rad: 0.0,
            compliance_rad_per_nm: 0.0,
            angle_offset_rad: 0.0,
            flow_lag_s: 0.0,
            pressure_bandwidth_hz: 0.0,
            transport_delay_s: 0.0,
        }
    }
}

impl Variant {
    /// A named variant ([`VARIANTS`]).
    pub fn named(name: &str) -> Result<Self, EmulatorError> {
        let d = Variant::default();
        let bench = Variant {
            name: "bench".into(),
            description: "bench oil-temperature controller holding the oil at 40 degC".into(),
            bench_temperature_k: 313.15,
            ..d.clone()
        };
        let issue13 = Variant {
            name: "issue13".into(),
            description: "issue 13's reproduction: bench oil at 40 degC, displacement gain \
                          +1.5 %, angle sensor offset 0.15 deg, turbulent leakage, 30 ms \
                          flow-meter lag"
                .into(),
            displacement_gain: 1.015,
            angle_offset_rad: 0.15f64.to_radians(),
            turbulent_leakage_m3_s_sqrt_pa: 1.9e-9,
            flow_lag_s: 0.030,
            ..bench.clone()
        };
        let prototype = Variant {
            name: "prototype".into(),
            description: "a prototype: issue13 plus 7-piston flow with pre-compression of a \
                          0.5 cm^3 dead volume, Coulomb and Stribeck shaft friction, ball-screw \
                          backlash 0.05 deg and compliance, 200 Hz pressure transducers, 1 ms \
                          transport delay"
                .into(),
            pistons: 7,
            dead_volume_m3: 0.5e-6,
            coulomb_torque_nm: 0.3,
            stribeck_torque_nm: 0.2,
            backlash_rad: 0.05f64.to_radians(),
            compliance_rad_per_nm: 0.02f64.to_radians() / 10.0,
            pressure_bandwidth_hz: 200.0,
            transport_delay_s: 0.001,
            ..issue13.clone()
        };
        match name {
            "default" => Ok(d),
            "bench" => Ok(bench),
            "issue13" => Ok(issue13),
            "prototype" => Ok(prototype),
            other => Err(EmulatorError::UnknownVariant { name: other.into() }),
        }
    }

    /// The default variant (nothing added to the twin's structure).
    pub fn is_default(&self) -> bool {
        *self == Variant::default()
    }

    /// Check every term (the name of the field, its value and unit in the error).
    pub fn validate(&self, origin: &str) -> Result<(), EmulatorError> {
        let bad = |name: &str, value: f64, expected: &'static str| {
            Err(EmulatorError::BadValue {
                origin: origin.into(),
                table: "variant",
                name: name.into(),
                value,
                expected,
            })
        };
        let nonneg = [
            ("bench_temperature_k", self.bench_temperature_k, "K"),
            (
                "turbulent_leakage_m3_s_sqrt_pa",
                self.turbulent_leakage_m3_s_sqrt_pa,
                "",
            ),
            ("dead_volume_m3", self.dead_volume_m3, "m^3"),
            ("coulomb_torque_nm", self.coulomb_torque_nm, "N m"),
            ("stribeck_torque_nm", self.stribeck_torque_nm, "N m"),
            ("backlash_rad", self.backlash_rad, "rad"),
            (
                "compliance_rad_per_nm",
                self.compliance_rad_per_nm,
                "rad/(N m)",
            ),
            ("flow_lag_s", self.flow_lag_s, "s"),
            ("pressure_bandwidth_hz", self.pressure_bandwidth_hz, "Hz"),
            ("transport_delay_s", self.transport_delay_s, "s"),
        ];
        for (n, v, _) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, v, "finite and >= 0 (SI units, 0 = off)");
            }
        }
        for (n, v) in [
            ("bench_time_constant_s", self.bench_time_constant_s),
            ("displacement_gain", self.displacement_gain),
            ("bulk_modulus_pa", self.bulk_modulus_pa),
            ("stribeck_speed_rad_s", self.stribeck_speed_rad_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, v, "finite and > 0 (SI units)");
            }
        }
        if !self.angle_offset_rad.is_finite() {
            return bad("angle_offset_rad", self.angle_offset_rad, "finite, rad");
        }
        if self.pistons != 0 && (self.pistons < 3 || self.pistons.is_multiple_of(2)) {
            return bad(
                "pistons",
                self.pistons as f64,
                "0 (off) or an odd count >= 3",
            );
        }
        Ok(())
    }
}

/// What the twin's step gives the variant (the true plant per the twin, SI).
#[derive(Debug, Clone, Copy, Default)]
pub struct PlantOut {
    pub angle_rad: f64,
    pub load_moment_nm: f64,
    pub shaft_angle_rad: f64,
    pub shaft_speed_rad_s: f64,
    pub shaft_torque_nm: f64,
    pub p_a_pa: f64,
    pub p_b_pa: f64,
    pub flow_a_m3_s: f64,
    pub flow_b_m3_s: f64,
}

/// Measured-side values after the variant (before the sensors' noise and quantisation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measured {
    pub angle_rad: f64,
    pub shaft_torque_nm: f64,
    pub p_a_pa: f64,
    pub p_b_pa: f64,
    pub flow_a_m3_s: f64,
    pub flow_b_m3_s: f64,
}

/// The variant's states (play operator, sensor filters, delay line).
#[derive(Debug, Clone)]
pub struct VariantState {
    v: Variant,
    dt_s: f64,
    swash_rad: Option<f64>,
    flow: Option<[f64; 2]>,
    pressure: Option<[f64; 2]>,
    delay: std::collections::VecDeque<Measured>,
    delay_n: usize,
}

impl VariantState {
    /// States of `v` read every `dt_s` (the rig's sample interval).
    pub fn new(v: Variant, dt_s: f64) -> Self {
        let delay_n = (v.transport_delay_s / dt_s).round() as usize;
        VariantState {
            v,
            dt_s,
            swash_rad: None,
            flow: None,
            pressure: None,
            delay: std::collections::VecDeque::with_capacity(delay_n + 1),
            delay_n,
        }
    }

    pub fn variant(&self) -> &Variant {
        &self.v
    }

    /// The bench controller's relaxation factor per sample (0 = no controller).
    pub fn bench_factor(&self) -> Option<(f64, f64)> {
        (self.v.bench_temperature_k > 0.0).then(|| {
            (
                self.v.bench_temperature_k,
                1.0 - (-self.dt_s / self.v.bench_time_constant_s).exp(),
            )
        })
    }

    /// The measured-side values of one reading. `displacement` is the twin's displacement
    /// (m^3/rev) at an angle.
    pub fn read(&mut self, o: &PlantOut, displacement: impl Fn(f64) -> f64) -> Measured {
        let v = &self.v;
        // backlash (play operator) and compliance between actuator and swashplate
        let a_act = o.angle_rad;
        let half = 0.5 * v.backlash_rad;
        let mut a_bl = self.swash_rad.unwrap_or(a_act);
        if a_act - a_bl > half {
            a_bl = a_act - half;
        } else if a_bl - a_act > half {
            a_bl = a_act + half;
        }
        self.swash_rad = Some(a_bl);
        let a_sw = a_bl - v.compliance_rad_per_nm * o.load_moment_nm;
        let rev_s = o.shaft_speed_rad_s / (2.0 * PI);
        let q_model = displacement(a_act) * rev_s;
        let mut q_true = v.displacement_gain * displacement(a_sw) * rev_s;
        let dp = o.p_a_pa - o.p_b_pa;
        if v.pistons > 0 {
            let z = v.pistons as f64;
            let half_pitch = PI / (2.0 * z);
            let th = o.shaft_angle_rad.rem_euclid(PI / z);
            q_true *= half_pitch / half_pitch.sin() * (th - half_pitch).cos();
            // pre-compression: each piston opening to delivery (z per revolution) draws
            // V0 dp / K back from the port over a quarter of its pitch 2 pi / z
            let th_p = o.shaft_angle_rad.rem_euclid(2.0 * PI / z);
            let window = 0.25 * 2.0 * PI / z;
            if th_p < window {
                let dv = v.dead_volume_m3 * dp.abs() / v.bulk_modulus_pa;
                q_true -= q_true.signum() * dv * o.shaft_speed_rad_s.abs() / window;
            }
        }
        let dq = q_true - q_model;
        let mut q = [o.flow_a_m3_s + dq, o.flow_b_m3_s - dq];
        let q_t = v.turbulent_leakage_m3_s_sqrt_pa * dp.abs().sqrt();
        if dp >= 0.0 {
            q[0] -= q_t;
        } else {
            q[1] -= q_t;
        }
        let w = o.shaft_speed_rad_s;
        let friction = if w == 0.0 {
            0.0
        } else {
            w.signum()
                * (v.coulomb_torque_nm
                    + v.stribeck_torque_nm * (-(w / v.stribeck_speed_rad_s).powi(2)).exp())
        };
        let lag = |state: &mut Option<[f64; 2]>, x: [f64; 2], f: f64| -> [f64; 2] {
            let y = match *state {
                Some(y) => [y[0] + f * (x[0] - y[0]), y[1] + f * (x[1] - y[1])],
                None => x,
            };
            *state = Some(y);
            y
        };
        let q = if v.flow_lag_s > 0.0 {
            lag(&mut self.flow, q, 1.0 - (-self.dt_s / v.flow_lag_s).exp())
        } else {
            q
        };
        let p = [o.p_a_pa, o.p_b_pa];
        let p = if v.pressure_bandwidth_hz > 0.0 {
            let tau = 1.0 / (2.0 * PI * v.pressure_bandwidth_hz);
            lag(&mut self.pressure, p, 1.0 - (-self.dt_s / tau).exp())
        } else {
            p
        };
        let m = Measured {
            angle_rad: a_act + v.angle_offset_rad,
            shaft_torque_nm: o.shaft_torque_nm + friction,
            p_a_pa: p[0],
            p_b_pa: p[1],
            flow_a_m3_s: q[0],
            flow_b_m3_s: q[1],
        };
        if self.delay_n == 0 {
            return m;
        }
        self.delay.push_back(m);
        if self.delay.len() > self.delay_n {
            self.delay.pop_front().unwrap_or(m)
        } else {
            // the first samples of a delayed line: the earliest value held
            self.delay.front().copied().unwrap_or(m)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_variants_validate_and_unknown_names_say_which() {
        for n in VARIANTS {
            let v = Variant::named(n).expect("named");
            assert_eq!(v.name, n);
            v.validate("test").expect("valid");
        }
        assert!(Variant::named("default").expect("d").is_default());
        let e = Variant::named("realistic")
            .expect_err("unknown")
            .to_string();
        assert!(e.contains("realistic") && e.contains("prototype"), "{e}");
        let v = Variant {
            flow_lag_s: -1.0,
            ..Variant::default()
        };
        let e = v.validate("t").expect_err("neg").to_string();
        assert!(e.contains("flow_lag_s") && e.contains("-1"), "{e}");
    }

    #[test]
    fn default_variant_passes_the_plant_through() {
        let mut s = VariantState::new(Variant::default(), 1e-3);
        let o = PlantOut {
            angle_rad: 0.2,
            load_moment_nm: 3.0,
            shaft_angle_rad: 1.0,
            shaft_speed_rad_s: 733.0,
            shaft_torque_nm: 12.0,
            p_a_pa: 21e6,
            p_b_pa: 0.5e6,
            flow_a_m3_s: 1e-3,
            flow_b_m3_s: -1e-3,
        };
        let m = s.read(&o, |a| 1e-5 * a.tan());
        assert_eq!(
            m,
            Measured {
                angle_rad: 0.2,
                shaft_torque_nm: 12.0,
                p_a_pa: 21e6,
                p_b_pa: 0.5e6,
                flow_a_m3_s: 1e-3,
                flow_b_m3_s: -1e-3,
            }
        );
    }

    #[test]
    fn issue13_terms_have_their_documented_size() {
        let v = Variant::named("issue13").expect("v");
        let mut s = VariantState::new(v, 1e-3);
        let d = |a: f64| 12.3e-6 / 18f64.to_radians().tan() * a.tan();
        let o = PlantOut {
            angle_rad: 18f64.to_radians(),
            shaft_speed_rad_s: 733.0,
            p_a_pa: 21.5e6,
            p_b_pa: 0.5e6,
            ..Default::default()
        };
        let full = d(o.angle_rad) * 733.0 / (2.0 * PI);
        // after many lag time constants: +1.5 % of full flow minus the turbulent term
        let mut m = Measured::default();
        for _ in 0..1000 {
            m = s.read(&o, d);
        }
        let want = 0.015 * full - 1.9e-9 * 21e6f64.sqrt();
        assert!(
            (m.flow_a_m3_s - want).abs() < 1e-9,
            "{} vs {want}",
            m.flow_a_m3_s
        );
        assert!((m.angle_rad - o.angle_rad - 0.15f64.to_radians()).abs() < 1e-12);
        // the 30 ms lag: one time constant after a step, 63 %
        let mut s = VariantState::new(Variant::named("issue13").expect("v"), 1e-3);
        s.read(&PlantOut::default(), d);
        let step = PlantOut {
            flow_a_m3_s: 1e-3,
            ..PlantOut::default()
        };
        for _ in 0..29 {
            s.read(&step, d);
        }
        let y = s.read(&step, d).flow_a_m3_s;
        assert!((y / 1e-3 - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{y}");
    }

    #[test]
    fn backlash_is_a_play_operator_and_delay_counts_samples() {
        let v = Variant {
            backlash_rad: 0.02,
            ..Variant::default()
        };
        let mut s = VariantState::new(v, 1e-3);
        // d(a) = a at 1 rev/s: the flow correction is swash - actuator angle
        let d = |a: f64| a;
        let at = |a: f64| PlantOut {
            angle_rad: a,
            shaft_speed_rad_s: 2.0 * PI,
            ..PlantOut::default()
        };
        let swash: Vec<f64> = [0.0, 0.05, 0.1, 0.095, 0.09, 0.07]
            .iter()
            .map(|&a| s.read(&at(a), d).flow_a_m3_s + a)
            .collect();
        let want = [0.0, 0.04, 0.09, 0.09, 0.09, 0.08];
        for (g, w) in swash.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{swash:?}");
        }
        let v = Variant {
            transport_delay_s: 0.003,
            ..Variant::default()
        };
        let mut s = VariantState::new(v, 1e-3);
        let got: Vec<f64> = (0..6)
            .map(|k| {
                let o = PlantOut {
                    flow_a_m3_s: k as f64,
                    ..PlantOut::default()
                };
                s.read(&o, d).flow_a_m3_s
            })
            .collect();
        assert_eq!(got, vec![0.0, 0.0, 0.0, 0.0, 1.0, 2.0]);
    }
}
