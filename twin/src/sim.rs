//! Running a duty cycle through the model and reducing it to the figures of seed Step 5
//! (efficiency, losses, peak temperatures, tracking accuracy, swept-sine response, life and
//! reliability). Pure computation: the caller supplies callbacks for recording and progress.

use crate::duty::{DutyCursor, DutyCycle, DutyError, DutySample, SteppedSineInfo};
use crate::life::{self, BallScrewLife, LifeError, PumpWearLife};
use crate::model::{Evdp, Inputs, ModelError, Outputs, State, FLUID_NODES, SOLID_NODES};
use crate::params::{ModelParams, ParamError};
use crate::rainflow::ResiduePolicy;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Integrator description written into summaries and recordings.
pub const INTEGRATOR: &str = "fixed-step multirate: controller and exact-exponential RL current (every step); semi-implicit Euler mechanics and piecewise-exact backward Euler pressures (every mechanical_decimation steps, on the interval's mean motor torque); implicit Gauss-Seidel thermal network and fluid properties (every thermal.decimation steps)";

/// Errors of a run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Duty(#[from] DutyError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("life evaluation: {0}")]
    Life(#[from] LifeError),
    #[error("run stopped by the caller at t = {t_s:.3} s")]
    Cancelled { t_s: f64 },
}

/// Mean powers over a window, W.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PowerLevels {
    pub shaft_w: f64,
    pub electric_w: f64,
    pub hydraulic_w: f64,
    pub losses_w: f64,
    pub loss_copper_w: f64,
    pub loss_rotor_w: f64,
    pub loss_volumetric_w: f64,
    pub loss_mechanical_w: f64,
    pub loss_gear_w: f64,
    pub loss_screw_w: f64,
    pub loss_swash_w: f64,
    pub loss_compression_w: f64,
}

/// Pair of full-load / part-load figures (None when the duty has no such window).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LoadPair<T> {
    pub full_load: Option<T>,
    pub part_load: Option<T>,
}

/// Tracking error over the duty's `settled` windows.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Tracking {
    pub max_abs_error_rad: Option<f64>,
    pub rms_error_rad: Option<f64>,
    pub samples: u64,
}

/// One frequency of a stepped-sine response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrfPoint {
    pub freq_hz: f64,
    pub gain_db: f64,
    pub phase_deg: f64,
    /// True for points of the duty itself, false for the bandwidth probe beyond it.
    pub in_duty: bool,
}

/// Swept-sine figures (seed Fig. 12B).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Frf {
    /// Minimum gain over the duty's frequencies, dB.
    pub worst_gain_db: f64,
    /// Minimum phase over the duty's frequencies, deg.
    pub worst_phase_deg: f64,
    /// First frequency where the gain reaches -3 dB or the phase -90 deg (log-interpolated),
    /// found by probing beyond the duty's frequencies, Hz.
    pub bandwidth_hz: Option<f64>,
    /// Which criterion set the bandwidth ("gain -3 dB" or "phase -90 deg").
    pub bandwidth_criterion: Option<String>,
    pub amplitude_rad: f64,
    pub mean_rad: f64,
    pub points: Vec<FrfPoint>,
}

/// Life figures, h (which method each is: [`LIFE_METHODS`], also in [`Summary::life_methods`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Life {
    /// Ball-screw rated life L10, the primary figure: ISO 3408-5,
    /// `L = (Ca / F_m)^3 1e6` revolutions with the revolution-weighted cubic mean load `F_m`
    /// ([`life::ball_screw_life_cubic_mean_h`]), h.
    pub ball_screw: f64,
    /// Pump wear life, Eq. 18 in the time domain (primary), h.
    pub pump: f64,
    /// The smaller of `ball_screw` and `pump` (seed Step 3.4), h.
    pub evdp: f64,
    /// Ball-screw life by MODEL.md Eq. 17 (Palmgren-Miner over rainflow cycles of the force,
    /// Goodman-corrected), the cross-check: it weights cycles by their amplitude, so a steady
    /// load carried over travel adds no damage, h.
    pub ball_screw_eq17: f64,
    /// Eq. 18 over rainflow cycles of pressure (cross-check of `pump`), h.
    pub pump_rainflow: f64,
}

/// What each field of [`Life`] is: (field, method); the first figure of each item is primary.
pub const LIFE_METHODS: [(&str, &str); 5] = [
    ("ball_screw", "primary: ISO 3408-5 L10 = (Ca/F_m)^3 x 1e6 rev, F_m the cubic mean of |F| weighted by the revolutions rolled, at the run's mean revolution rate"),
    ("ball_screw_eq17", "cross-check: MODEL.md Eq. 17, Palmgren-Miner over rainflow cycles of the screw force (Goodman mean correction, ISO-consistent S-N line); ignores a steady load carried over travel"),
    ("pump", "primary: MODEL.md Eq. 18, time domain over the pressure and speed history"),
    ("pump_rainflow", "cross-check: MODEL.md Eq. 18 over rainflow cycles of the pressure"),
    ("evdp", "the smaller of ball_screw and pump (seed Step 3.4)"),
];

/// The heat sink's temperature and the pump's own heating, reported apart: the drain (case)
/// temperature is the inlet oil's (which follows the heat sink) plus the rise the pump's losses
/// give it, and the two have different causes (the sink's UA and the duty's heat against the
/// case's leakage and friction heat).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ThermalSplit {
    /// Heat-sink fluid temperature, peak over the run, K.
    pub heat_sink_peak_k: f64,
    /// Heat-sink fluid temperature at the end of the run, K.
    pub heat_sink_final_k: f64,
    /// Drain (case) oil temperature minus the inlet (suction: the lower-pressure port) oil
    /// temperature, peak over the run, K.
    pub drain_rise_over_inlet_peak_k: f64,
    /// Time of that peak, s.
    pub drain_rise_over_inlet_peak_time_s: f64,
    /// The same rise, mean over the run (over the thermal updates), K.
    pub drain_rise_over_inlet_mean_k: f64,
    /// The same rise at the end of the run, K.
    pub drain_rise_over_inlet_final_k: f64,
}

/// Reliability at the evaluation time (Eq. 19).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Reliability {
    pub ball_screw: f64,
    pub pump: f64,
    /// The smaller of the two (seed Step 3.4).
    pub evdp: f64,
    /// Series-system product, the stricter alternative.
    pub evdp_series: f64,
}

/// Run summary (CONTRACT.md `simulate` keys and more).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub preset: String,
    pub duty: String,
    pub duty_label: String,
    pub duration_s: f64,
    pub step_s: f64,
    pub steps: u64,
    pub integrator: String,
    pub mass_total_kg: f64,
    pub efficiency_total: LoadPair<f64>,
    pub losses_w: LoadPair<f64>,
    pub power_levels: LoadPair<PowerLevels>,
    pub temperature_peak_k: BTreeMap<String, f64>,
    pub temperature_peak_time_s: BTreeMap<String, f64>,
    pub temperature_final_k: BTreeMap<String, f64>,
    pub hottest_fluid_node: String,
    pub tracking: Tracking,
    pub frf: Option<Frf>,
    pub life_h: Option<Life>,
    pub reliability_at_50000h: Option<Reliability>,
    /// Life evaluated over this window (the last full duty cycle), s.
    pub life_window_s: Option<[f64; 2]>,
    /// Which figure of `life_h` is primary and which a cross-check ([`LIFE_METHODS`]).
    #[serde(default)]
    pub life_methods: Option<BTreeMap<String, String>>,
    /// Heat-sink temperature and drain-over-inlet rise, apart.
    #[serde(default)]
    pub thermal: Option<ThermalSplit>,
}

/// Options of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Call the record callback every this many steps (0 = never).
    pub record_every: u64,
    /// Call the progress callback every this many steps.
    pub progress_every: u64,
    /// Probe beyond the duty's stepped-sine frequencies for the bandwidth.
    pub probe_bandwidth: bool,
    /// Evaluate life and reliability.
    pub life: bool,
    /// Stop after this simulated time (None = the duty's duration), s.
    pub max_time_s: Option<f64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            record_every: 0,
            progress_every: 20_000,
            probe_bandwidth: true,
            life: true,
            max_time_s: None,
        }
    }
}

/// Model inputs from a duty sample.
pub fn inputs_at(duty: &DutyCycle, t_s: f64) -> Inputs {
    inputs_of(duty, duty.sample(t_s))
}

/// [`inputs_at`] through a cursor (bit for bit the same, O(1) amortised for a forward time).
#[inline]
pub fn inputs_at_cursor(cursor: &mut DutyCursor, t_s: f64) -> Inputs {
    let s = cursor.sample(t_s);
    inputs_of(cursor.duty(), s)
}

#[inline]
fn inputs_of(duty: &DutyCycle, s: DutySample) -> Inputs {
    Inputs {
        angle_cmd_rad: s.angle_cmd_rad,
        shaft_speed_rad_s: s.shaft_speed_rad_s,
        load_pressure_pa: s.load_pressure_pa,
        boost_pressure_pa: s.boost_pressure_pa,
        ambient_k: s.ambient_k,
        hold_temperatures: duty.hold_temperatures(),
    }
}

#[derive(Default, Clone, Copy)]
struct WindowAcc {
    n: u64,
    p: PowerLevels,
}

impl WindowAcc {
    fn add(&mut self, o: &Outputs) {
        self.n += 1;
        let p = &mut self.p;
        p.shaft_w += o.power_shaft_w;
        p.electric_w += o.power_electric_w;
        p.hydraulic_w += o.power_hydraulic_w;
        p.loss_copper_w += o.loss_copper_w;
        p.loss_rotor_w += o.loss_rotor_w;
        p.loss_volumetric_w += o.loss_volumetric_w;
        p.loss_mechanical_w += o.loss_mechanical_w;
        p.loss_gear_w += o.loss_gear_w;
        p.loss_screw_w += o.loss_screw_w;
        p.loss_swash_w += o.loss_swash_w;
        p.loss_compression_w += o.loss_compression_w;
    }
    fn mean(&self) -> Option<PowerLevels> {
        if self.n == 0 {
            return None;
        }
        let k = 1.0 / self.n as f64;
        let p = self.p;
        let mut m = PowerLevels {
            shaft_w: p.shaft_w * k,
            electric_w: p.electric_w * k,
            hydraulic_w: p.hydraulic_w * k,
            losses_w: 0.0,
            loss_copper_w: p.loss_copper_w * k,
            loss_rotor_w: p.loss_rotor_w * k,
            loss_volumetric_w: p.loss_volumetric_w * k,
            loss_mechanical_w: p.loss_mechanical_w * k,
            loss_gear_w: p.loss_gear_w * k,
            loss_screw_w: p.loss_screw_w * k,
            loss_swash_w: p.loss_swash_w * k,
            loss_compression_w: p.loss_compression_w * k,
        };
        // total loss = power in - fluid power out (seed definition), which also contains the
        // small leakage-return and check-valve terms not in Eq. 10
        m.losses_w = m.shaft_w + m.electric_w - m.hydraulic_w;
        Some(m)
    }
}

/// Single-frequency correlation accumulator (synchronous demodulation over whole periods).
#[derive(Default, Clone, Copy)]
struct Correl {
    ys: f64,
    yc: f64,
    us: f64,
    uc: f64,
}

impl Correl {
    fn h(&self) -> (f64, f64) {
        // Y = yc - j ys (projection on e^{-j w t}); H = Y/U
        let (yr, yi) = (self.yc, -self.ys);
        let (ur, ui) = (self.uc, -self.us);
        let den = ur * ur + ui * ui;
        let hr = (yr * ur + yi * ui) / den;
        let hi = (yi * ur - yr * ui) / den;
        let gain_db = 20.0 * (hr * hr + hi * hi).sqrt().log10();
        let phase_deg = hi.atan2(hr).to_degrees();
        (gain_db, phase_deg)
    }
}

/// Gain and phase of the angle response at one frequency, from `state` (cloned), dwelling
/// `settle` + `estimate` periods of a sine of `amplitude` around `mean` (MODEL.md 5 item 2).
#[allow(clippy::too_many_arguments)]
pub fn frf_probe(
    model: &Evdp,
    state: &State,
    base: &Inputs,
    mean_rad: f64,
    amplitude_rad: f64,
    freq_hz: f64,
    settle_periods: u32,
    estimate_periods: u32,
) -> Result<(f64, f64), ModelError> {
    let mut st = *state;
    let dt = model.dt;
    let w = 2.0 * PI * freq_hz;
    let t_settle = settle_periods as f64 / freq_hz;
    let t_end = t_settle + estimate_periods as f64 / freq_hz;
    let n = (t_end / dt).round() as u64;
    let mut c = Correl::default();
    for k in 0..n {
        let t = k as f64 * dt;
        let u = amplitude_rad * (w * t).sin();
        let inp = Inputs {
            angle_cmd_rad: mean_rad + u,
            ..*base
        };
        let o = model.step(&inp, &mut st)?;
        let t1 = t + dt;
        if t >= t_settle - 1e-12 {
            let (s0, c0) = (w * t).sin_cos();
            c.us += u * s0;
            c.uc += u * c0;
        }
        if t1 > t_settle + 1e-12 && t1 <= t_end + 1e-12 {
            let (s1, c1) = (w * t1).sin_cos();
            let y = o.angle_rad - mean_rad;
            c.ys += y * s1;
            c.yc += y * c1;
        }
    }
    Ok(c.h())
}

/// Run `duty` on `model`.
pub fn simulate(
    model: &Evdp,
    params: &ModelParams,
    duty: &DutyCycle,
    opts: RunOptions,
    on_record: &mut dyn FnMut(&Outputs),
    on_progress: &mut dyn FnMut(f64, f64) -> bool,
) -> Result<Summary, SimError> {
    duty.validate_against(params.get("pump.swash_angle_max_rad")?)?;
    let dt = model.dt;
    let duration = opts
        .max_time_s
        .map_or(duty.duration_s(), |m| m.min(duty.duration_s()));
    let n_steps = (duration / dt).round() as u64;
    let cycle = duty.cycle_s();
    // the last complete duty cycle (or the whole run when it is shorter than one cycle)
    let n_complete = (duration / cycle + 1e-9).floor();
    let (last_cycle_start, last_cycle_end) = if n_complete >= 1.0 {
        ((n_complete - 1.0) * cycle, n_complete * cycle)
    } else {
        (0.0, duration)
    };

    let id_full = duty.window_id("full_load");
    let id_part = duty.window_id("part_load");
    let id_settled = duty.window_id("settled");
    let sine = duty.stepped_sine();

    let inp0 = inputs_at(duty, 0.0);
    let mut st = model.initial_state(&inp0, duty.initial_temperature_k());
    let mut peak_t = [f64::NEG_INFINITY; 9];
    let mut peak_time = [0.0; 9];
    // drain over inlet (the lower-pressure port's oil): peak, its time, sum and count
    let (mut rise_peak, mut rise_peak_t, mut rise_sum, mut rise_n) =
        (f64::NEG_INFINITY, 0.0f64, 0.0f64, 0u64);
    let mut acc_full = WindowAcc::default();
    let mut acc_part = WindowAcc::default();
    let (mut trk_max, mut trk_sq, mut trk_n) = (0.0f64, 0.0f64, 0u64);
    let mut correl: Vec<Correl> =
        vec![Correl::default(); sine.as_ref().map_or(0, |s| s.frequencies.len())];
    let mut f_idx = 0usize;
    // the life histories hold one sample per mechanical step (the steps in between repeat the
    // mechanical outputs, and a repeated sample would shift the rainflow reversals' indices)
    let dt_life = model.mechanical_step_s();
    let hist_cap = if opts.life {
        ((last_cycle_end - last_cycle_start) / dt_life).ceil() as usize + 2
    } else {
        0
    };
    let mut h_force = Vec::with_capacity(hist_cap);
    let mut h_pos = Vec::with_capacity(hist_cap);
    let mut h_dp = Vec::with_capacity(hist_cap);
    let mut h_speed = Vec::with_capacity(hist_cap);
    // the outputs are written in place each step (no copy of the large struct)
    let mut o = Outputs::default();
    let (mut rec_countdown, mut prog_countdown) = (0u64, 0u64);
    // the duty's piece and window lookups, remembered from step to step (same values)
    let mut cursor = duty.cursor();

    for k in 0..n_steps {
        let t = k as f64 * dt;
        let inp = inputs_at_cursor(&mut cursor, t);
        model.step_into(&inp, &mut st, &mut o)?;
        let t1 = o.t_s;
        // peaks (temperatures change only on thermal updates, which leave the accumulator empty)
        if st.acc.n == 0 || k == 0 {
            for (j, &v) in o.t_fluid_k.iter().chain(o.t_solid_k.iter()).enumerate() {
                if v > peak_t[j] {
                    peak_t[j] = v;
                    peak_time[j] = t1;
                }
            }
            let rise = drain_rise_over_inlet_k(&o);
            if rise > rise_peak {
                rise_peak = rise;
                rise_peak_t = t1;
            }
            rise_sum += rise;
            rise_n += 1;
        }
        let in_last = t >= last_cycle_start - 1e-12 && t < last_cycle_end - 1e-12;
        if in_last {
            if let Some(id) = id_full {
                if cursor.in_window_id(id, t) {
                    acc_full.add(&o);
                }
            }
            if let Some(id) = id_part {
                if cursor.in_window_id(id, t) {
                    acc_part.add(&o);
                }
            }
            if opts.life && model.stepped_mechanics(&st) {
                h_force.push(o.screw_force_n);
                h_pos.push(o.nut_position_m);
                h_dp.push((o.p_a_pa - o.p_b_pa).abs());
                h_speed.push(o.shaft_speed_rad_s);
            }
        }
        if let Some(id) = id_settled {
            if cursor.in_window_id(id, t) {
                let e = (o.angle_cmd_rad - o.angle_rad).abs();
                trk_max = trk_max.max(e);
                trk_sq += e * e;
                trk_n += 1;
            }
        }
        if let Some(s) = &sine {
            // stepped-sine correlation over the estimation periods of each frequency
            while f_idx < s.frequencies.len() && t >= s.frequencies[f_idx].t_end_s - 1e-12 {
                f_idx += 1;
            }
            if f_idx < s.frequencies.len() {
                let fs = &s.frequencies[f_idx];
                let w = 2.0 * PI * fs.freq_hz;
                if t >= fs.settle_end_s - 1e-12 {
                    let tau = t - fs.t_start_s;
                    let (s0, c0) = (w * tau).sin_cos();
                    let u = o.angle_cmd_rad - fs.mean_rad;
                    correl[f_idx].us += u * s0;
                    correl[f_idx].uc += u * c0;
                }
                if t1 > fs.settle_end_s + 1e-12 && t1 <= fs.t_end_s + 1e-12 {
                    let tau1 = t1 - fs.t_start_s;
                    let (s1, c1) = (w * tau1).sin_cos();
                    let y = o.angle_rad - fs.mean_rad;
                    correl[f_idx].ys += y * s1;
                    correl[f_idx].yc += y * c1;
                }
            }
        }
        // countdown counters instead of a modulo per step (k % n == 0 exactly)
        if opts.record_every > 0 {
            if rec_countdown == 0 {
                on_record(&o);
                rec_countdown = opts.record_every;
            }
            rec_countdown -= 1;
        }
        if opts.progress_every > 0 {
            if prog_countdown == 0 {
                if !on_progress(t1, duration) {
                    return Err(SimError::Cancelled { t_s: t1 });
                }
                prog_countdown = opts.progress_every;
            }
            prog_countdown -= 1;
        }
    }
    on_progress(duration, duration);

    let names: Vec<&str> = FLUID_NODES
        .iter()
        .chain(SOLID_NODES.iter())
        .copied()
        .collect();
    let mut temperature_peak_k = BTreeMap::new();
    let mut temperature_peak_time_s = BTreeMap::new();
    let mut temperature_final_k = BTreeMap::new();
    for (j, n) in names.iter().enumerate() {
        temperature_peak_k.insert(n.to_string(), peak_t[j]);
        temperature_peak_time_s.insert(n.to_string(), peak_time[j]);
        let fin = if j < 6 {
            o.t_fluid_k[j]
        } else {
            o.t_solid_k[j - 6]
        };
        temperature_final_k.insert(n.to_string(), fin);
    }
    let hottest = FLUID_NODES
        .iter()
        .enumerate()
        .max_by(|a, b| peak_t[a.0].total_cmp(&peak_t[b.0]))
        .map(|(_, n)| n.to_string())
        .unwrap_or_default();

    let full = acc_full.mean();
    let part = acc_part.mean();
    let eff = |p: &Option<PowerLevels>| p.map(|p| p.hydraulic_w / (p.shaft_w + p.electric_w));

    let frf = match &sine {
        Some(s) if !s.frequencies.is_empty() => Some(finish_frf(
            model,
            &st,
            &inputs_at(duty, duration),
            s,
            &correl,
            opts.probe_bandwidth,
        )?),
        _ => None,
    };

    let (life_h, reliability, life_window) = if opts.life && h_force.len() >= 2 {
        let (l, r) = evaluate_life(params, &h_force, &h_pos, &h_dp, &h_speed, dt_life)?;
        (Some(l), Some(r), Some([last_cycle_start, last_cycle_end]))
    } else {
        (None, None, None)
    };

    Ok(Summary {
        preset: params.name.clone(),
        duty: duty.name().to_string(),
        duty_label: duty.label().to_string(),
        duration_s: n_steps as f64 * dt,
        step_s: dt,
        steps: n_steps,
        integrator: INTEGRATOR.to_string(),
        mass_total_kg: params.mass_total_kg(),
        efficiency_total: LoadPair {
            full_load: eff(&full),
            part_load: eff(&part),
        },
        losses_w: LoadPair {
            full_load: full.map(|p| p.losses_w),
            part_load: part.map(|p| p.losses_w),
        },
        power_levels: LoadPair {
            full_load: full,
            part_load: part,
        },
        temperature_peak_k,
        temperature_peak_time_s,
        temperature_final_k,
        hottest_fluid_node: hottest,
        tracking: Tracking {
            max_abs_error_rad: (trk_n > 0).then_some(trk_max),
            rms_error_rad: (trk_n > 0).then(|| (trk_sq / trk_n as f64).sqrt()),
            samples: trk_n,
        },
        frf,
        life_h,
        reliability_at_50000h: reliability,
        life_window_s: life_window,
        life_methods: life_h.map(|_| {
            LIFE_METHODS
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        }),
        thermal: (n_steps > 0).then(|| ThermalSplit {
            heat_sink_peak_k: peak_t[5],
            heat_sink_final_k: o.t_fluid_k[5],
            drain_rise_over_inlet_peak_k: rise_peak,
            drain_rise_over_inlet_peak_time_s: rise_peak_t,
            drain_rise_over_inlet_mean_k: rise_sum / rise_n.max(1) as f64,
            drain_rise_over_inlet_final_k: drain_rise_over_inlet_k(&o),
        }),
    })
}

/// Drain (case) oil temperature over the inlet oil's, K: the inlet is the suction side, the
/// port at the lower pressure (port B when the pump strokes positive; at equal pressures the
/// mean of the two ports).
pub fn drain_rise_over_inlet_k(o: &Outputs) -> f64 {
    let (ta, tb) = (o.t_fluid_k[0], o.t_fluid_k[1]);
    let t_in = if o.p_a_pa < o.p_b_pa {
        ta
    } else if o.p_b_pa < o.p_a_pa {
        tb
    } else {
        0.5 * (ta + tb)
    };
    o.t_fluid_k[2] - t_in
}

fn finish_frf(
    model: &Evdp,
    st: &State,
    base: &Inputs,
    s: &SteppedSineInfo,
    correl: &[Correl],
    probe: bool,
) -> Result<Frf, ModelError> {
    let mut points: Vec<FrfPoint> = s
        .frequencies
        .iter()
        .zip(correl)
        .map(|(f, c)| {
            let (g, p) = c.h();
            FrfPoint {
                freq_hz: f.freq_hz,
                gain_db: g,
                phase_deg: p,
                in_duty: true,
            }
        })
        .collect();
    unwrap_phase(&mut points);
    let worst_gain_db = points
        .iter()
        .map(|p| p.gain_db)
        .fold(f64::INFINITY, f64::min);
    let worst_phase_deg = points
        .iter()
        .map(|p| p.phase_deg)
        .fold(f64::INFINITY, f64::min);
    let f_max = s.frequencies.iter().map(|f| f.freq_hz).fold(0.0, f64::max);
    if probe && crossing(&points).is_none() {
        let mut f = f_max;
        let mut base_in = *base;
        base_in.hold_temperatures = true;
        while f < 2000.0 {
            f *= 1.25;
            let (g, p) = frf_probe(model, st, &base_in, s.mean_rad, s.amplitude_rad, f, 3, 10)?;
            points.push(FrfPoint {
                freq_hz: f,
                gain_db: g,
                phase_deg: p,
                in_duty: false,
            });
            unwrap_phase(&mut points);
            if crossing(&points).is_some() {
                break;
            }
        }
    }
    let bw = crossing(&points);
    Ok(Frf {
        worst_gain_db,
        worst_phase_deg,
        bandwidth_hz: bw.map(|b| b.0),
        bandwidth_criterion: bw.map(|b| b.1.to_string()),
        amplitude_rad: s.amplitude_rad,
        mean_rad: s.mean_rad,
        points,
    })
}

fn unwrap_phase(points: &mut [FrfPoint]) {
    for i in 1..points.len() {
        let prev = points[i - 1].phase_deg;
        let mut p = points[i].phase_deg;
        while p - prev > 180.0 {
            p -= 360.0;
        }
        while p - prev < -180.0 {
            p += 360.0;
        }
        points[i].phase_deg = p;
    }
}

/// First -3 dB / -90 deg crossing, log-interpolated between points (sorted by frequency).
fn crossing(points: &[FrfPoint]) -> Option<(f64, &'static str)> {
    let mut pts: Vec<&FrfPoint> = points.iter().collect();
    pts.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    let interp = |f0: f64, f1: f64, v0: f64, v1: f64, lvl: f64| {
        let x = ((lvl - v0) / (v1 - v0)).clamp(0.0, 1.0);
        (f0.ln() + x * (f1.ln() - f0.ln())).exp()
    };
    if let Some(p) = pts.first() {
        if p.gain_db <= -3.0 {
            return Some((p.freq_hz, "gain -3 dB"));
        }
        if p.phase_deg <= -90.0 {
            return Some((p.freq_hz, "phase -90 deg"));
        }
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let g =
            (b.gain_db <= -3.0).then(|| interp(a.freq_hz, b.freq_hz, a.gain_db, b.gain_db, -3.0));
        let p = (b.phase_deg <= -90.0)
            .then(|| interp(a.freq_hz, b.freq_hz, a.phase_deg, b.phase_deg, -90.0));
        match (g, p) {
            (Some(g), Some(p)) => {
                return Some(if g <= p {
                    (g, "gain -3 dB")
                } else {
                    (p, "phase -90 deg")
                })
            }
            (Some(g), None) => return Some((g, "gain -3 dB")),
            (None, Some(p)) => return Some((p, "phase -90 deg")),
            _ => {}
        }
    }
    None
}

/// Life (Eq. 17, 18) and reliability (Eq. 19) from histories over one duty cycle.
pub fn evaluate_life(
    params: &ModelParams,
    force_n: &[f64],
    nut_position_m: &[f64],
    dp_pa: &[f64],
    speed_rad_s: &[f64],
    dt_s: f64,
) -> Result<(Life, Reliability), SimError> {
    let g = |n: &str| params.get(n);
    let mut bs =
        BallScrewLife::from_ratings(g("screw.ca_n")?, g("screw.c0a_n")?, g("screw.lead_m")?);
    let n_min = g("life.screw_sn_two_point_n_min")?;
    bs.sn = if n_min > 0.0 {
        life::SnLine::TwoPoint {
            n_min_cycles: n_min,
        }
    } else {
        life::SnLine::Iso3408 {
            exponent: g("life.screw_sn_exponent")?,
            reference_revolutions: g("life.screw_sn_reference_revolutions")?,
        }
    };
    let duration = (force_n.len().saturating_sub(1)) as f64 * dt_s;
    let d_bs = life::ball_screw_damage(force_n, nut_position_m, &bs, ResiduePolicy::HalfCycles)?;
    let l_bs_eq17 = life::life_from_damage_h(d_bs, duration);
    // primary: ISO 3408-5 (the histories were checked by the damage sum above)
    let l_bs =
        life::try_ball_screw_life_cubic_mean_h(force_n, nut_position_m, dt_s, bs.ca_n, bs.lead_m)?;
    let pw = PumpWearLife {
        alpha: g("life.pump_alpha")?,
        beta: g("life.pump_beta")?,
        reference_life_h: g("life.pump_reference_life_h")?,
        reference_pressure_pa: g("pump.pressure_nominal_pa")?,
        reference_speed_rad_s: g("pump.speed_nominal_rad_s")?,
    };
    let d_p = life::pump_wear_damage_time_domain(dp_pa, speed_rad_s, dt_s, &pw)?;
    let l_p = life::life_from_damage_h(d_p, duration);
    let d_pr =
        life::pump_wear_damage_rainflow(dp_pa, speed_rad_s, dt_s, &pw, ResiduePolicy::HalfCycles)?;
    let l_pr = life::life_from_damage_h(d_pr, duration);
    let (r_ref, slope, t_eval) = (
        g("life.reliability_reference")?,
        g("life.weibull_slope")?,
        g("life.reliability_eval_time_h")?,
    );
    let r = |l: f64| {
        if l.is_infinite() {
            1.0
        } else {
            life::weibull_reliability(t_eval, l, r_ref, slope)
        }
    };
    let (r_bs, r_p) = (r(l_bs), r(l_p));
    Ok((
        Life {
            ball_screw: l_bs,
            pump: l_p,
            evdp: life::evdp_life_h(l_bs, l_p),
            ball_screw_eq17: l_bs_eq17,
            pump_rainflow: l_pr,
        },
        Reliability {
            ball_screw: r_bs,
            pump: r_p,
            evdp: r_bs.min(r_p),
            evdp_series: life::series_reliability(&[r_bs, r_p]),
        },
    ))
}
