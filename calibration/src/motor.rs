//! Servo motor torque constant Kt, rotor inertia and drivetrain viscous damping from a
//! frequency sweep (seed Step 4.2.5, Fig. 9).
//!
//! Why this method: the rig measures the swash angle, the motor speed and current, but not the
//! drive voltage, and the rig's controller is the twin's (gains tuned to the generated
//! parameters). In the linear range the closed loop depends on Kt/J only; what separates Kt
//! from J is the drive's limits (current limit: acceleration Kt I_max / J; voltage limit: peak
//! speed (U - R i)/Kt), which the prototype's sweep reaches above about 10 Hz, exactly where the
//! generated parameters miss the measured response (seed Fig. 9A). An equation-error fit on
//! the measured current cannot use those limits and needs the voltage, so the fit is
//! output-error (grey-box, like `nlgreyest`) on short simulated segments:
//!
//! * the sinusoidal dwells of the sweep are detected from the command; the upper part of the
//!   sweep (dwells above [`MotorFitOptions::min_freq_fraction`] of the highest frequency, by
//!   default 4.6-20.5 Hz: about 6 s of rig time) is replayed through the twin (the `replay`
//!   code path, command resampled to 1 kHz) for each trial parameter set, starting
//!   [`MotorFitOptions::lead_s`] before the first dwell so the twin's start-up transient has
//!   died out, and with the node temperatures (the winding's sets the motor resistance) that
//!   a replay of the recording up to the segment reaches, not the measured case temperature
//!   everywhere;
//! * residuals: the complex responses (first harmonic, correlated over the settled whole
//!   periods) of the swash angle and the motor speed to the command, simulated minus measured,
//!   relative to the measured magnitude;
//! * parameters: `Kt = Kt0 e^t1`, `J_motor = J0 e^t2`, and a common factor `e^t3` on the three
//!   viscous coefficients of the drivetrain (gear, screw, cradle), reported as the equivalent
//!   motor-side damping `b = f_g + f_s k^2 + c_sw k_a^2`;
//! * start: the best point of a coarse (Kt, J) grid (the limits make the response jump between
//!   two branches at some frequencies, so a local method alone could start on the wrong one),
//!   then Levenberg-Marquardt with forward differences (steps of 1 %, evaluated in parallel).

use crate::data::{replay_resampled_opts, thermal_state_after, RigData, Signal};
use crate::error::CalibError;
use crate::fit::{least_squares, rms, LsqOptions};
use crate::forms::{lack_of_fit, Correlation, LackOfFit, ModelSelection};
use crate::frf::{
    detect_dwells, fit_sine, index_at, stepped_sine_frf_settled, Dwell, FrfPoint,
    SteppedSineOptions,
};
use crate::motor_uq::{percentile, Linearised};
use rayon::prelude::*;
use rig_io::runner::RunnerOptions;
use rustfft::num_complex::Complex64;
use serde::Serialize;
use std::f64::consts::PI;
use twin::params::ModelParams;

/// Options of the motor fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorFitOptions {
    /// Dwells at or above this fraction of the highest dwell frequency are used.
    pub min_freq_fraction: f64,
    /// The simulated segment starts this long before the first used dwell, s.
    pub lead_s: f64,
    /// Minimum rate the replayed samples are resampled to, Hz.
    pub replay_rate_hz: f64,
    /// Fewest dwells, and the highest frequency the sweep must reach, Hz.
    pub min_dwells: usize,
    /// Which measured signals the replayed segments follow (`--follow`; the same as replay).
    pub follow: rig_io::follow::FollowOptions,
}

impl Default for MotorFitOptions {
    fn default() -> Self {
        MotorFitOptions {
            min_freq_fraction: 0.2,
            lead_s: 0.6,
            replay_rate_hz: 1000.0,
            min_dwells: 3,
            follow: rig_io::follow::FollowOptions::default(),
        }
    }
}

/// A fitted servo parameter.
#[derive(Debug, Clone, Serialize)]
pub struct ServoParam {
    pub parameter: String,
    pub unit: String,
    pub value: f64,
    /// The larger of the block bootstrap's standard deviation and the Jacobian's.
    pub std_error: f64,
    /// 95 % interval (CONTRACT.md section 5); for a held parameter the 2.5-97.5 % range of
    /// the bootstrap replicates that chose it (the generated value where none did).
    pub ci95: [f64; 2],
    /// `bootstrap-blocks` (over the sweep's dwells), or `held` (not chosen: at its value).
    pub ci_method: String,
    /// Standard error from `s^2 (J^T J)^-1` (white-noise assumption), for comparison.
    pub std_error_jacobian: f64,
    pub before: f64,
    pub after: f64,
    pub relative_change: f64,
    /// Why the parameter was held at its generated value (None: fitted).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held: Option<String>,
}

/// Frequency response point before and after the fit.
#[derive(Debug, Clone, Serialize)]
pub struct FrfCompare {
    pub freq_hz: f64,
    pub measured: FrfPoint,
    pub before_gain_db: f64,
    pub before_phase_deg: f64,
    pub after_gain_db: f64,
    pub after_phase_deg: f64,
}

/// Result of the motor fit.
#[derive(Debug, Clone, Serialize)]
pub struct MotorFit {
    pub kt: ServoParam,
    pub inertia: ServoParam,
    /// Equivalent viscous damping at the motor, N m s/rad.
    pub damping: ServoParam,
    /// The factor applied to `gear.viscous_nms_rad`, `screw.viscous_ns_m`, `swash.viscous_nms_rad`.
    pub damping_factor: f64,
    pub damping_factor_std_error: f64,
    /// CONTRACT.md section 5: candidates (damping free or held at its generated value) and
    /// their AICc scores.
    pub model_selection: ModelSelection,
    /// Correlation of the chosen parameters (from the Jacobian at the solution).
    pub correlation: Correlation,
    /// CONTRACT.md section 5: residuals against the responses' own noise and the frequency.
    pub lack_of_fit: LackOfFit,
    /// Bootstrap replicates used, and how many were left out because their dwells did not
    /// separate Kt from J (no drive-limited dwell drawn).
    pub bootstrap_replicates: usize,
    pub bootstrap_unidentified: usize,
    /// Whether the drive voltage was used (the electrical equation `u = R i + L di/dt + Kt w`).
    pub drive_voltage: String,
    /// RMS of the relative complex response errors before and after.
    pub residual_rms_before: f64,
    pub residual_rms_after: f64,
    pub residual_unit: String,
    pub dwells_used: Vec<f64>,
    pub segment_s: [f64; 2],
    pub evaluations: usize,
    pub termination: String,
    pub method: String,
    pub frf: Vec<FrfCompare>,
    pub wall_time_s: f64,
}

const VISCOUS: [&str; 3] = [
    "gear.viscous_nms_rad",
    "screw.viscous_ns_m",
    "swash.viscous_nms_rad",
];

/// Motor-side equivalent viscous damping of a parameter set at swash angle `alpha`, N m s/rad.
pub fn equivalent_damping(mp: &ModelParams, alpha: f64) -> Result<f64, CalibError> {
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    let k_lin = g("screw.lead_m")? / (2.0 * PI * g("gear.ratio")?);
    let t = alpha.tan();
    let k_a = k_lin / (g("swash.lever_arm_m")? * (1.0 + t * t));
    Ok(g("gear.viscous_nms_rad")?
        + g("screw.viscous_ns_m")? * k_lin * k_lin
        + g("swash.viscous_nms_rad")? * k_a * k_a)
}

/// Parameter set with Kt, J and the viscous factor applied.
pub fn with_servo(
    mp: &ModelParams,
    kt: f64,
    j: f64,
    b_factor: f64,
) -> Result<ModelParams, CalibError> {
    let mut p = mp.clone();
    let bad = |e: twin::params::ParamError| CalibError::BadInput {
        what: "parameters".into(),
        message: e.to_string(),
    };
    p.set("motor.kt", kt, "calibrate: fitted").map_err(bad)?;
    p.set("motor.inertia_kgm2", j, "calibrate: fitted")
        .map_err(bad)?;
    for n in VISCOUS {
        let v = mp.get(n).map_err(bad)?;
        p.set(n, v * b_factor, "calibrate: fitted (common viscous factor)")
            .map_err(bad)?;
    }
    Ok(p)
}

/// One matched feature: dwell, signal (0 angle, 1 motor speed, 2 current), harmonic (1 or 3).
#[derive(Debug, Clone, Copy)]
struct Feature {
    dwell: usize,
    signal: usize,
    harmonic: usize,
    measured: Complex64,
    scale: f64,
    /// Standard error of each component of the relative residual from the measured response's
    /// own sine-fit residual (pure error of the lack-of-fit test).
    se: f64,
}

fn response(t: &[f64], x: &[f64], y: &[f64], d: &Dwell, ns: usize) -> Option<Complex64> {
    response3(t, x, y, d, ns).map(|r| r.0)
}

/// [`response3`] and the standard error of each component of the harmonics' complex amplitude
/// referred to `|x1|`: `resid_rms sqrt(2/n) / |x1|` (the sine fit's residual as white noise).
fn response3_se(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    d: &Dwell,
    ns: usize,
) -> Option<(Complex64, Complex64, f64)> {
    let (t0, t1) = (d.crossings_s[ns], d.crossings_s[d.periods()]);
    let (i0, i1) = (index_at(t, t0), index_at(t, t1));
    if i1 <= i0 + 16 {
        return None;
    }
    let fx = fit_sine(&t[i0..i1], &x[i0..i1], d.freq_hz, 1)?;
    let fy = fit_sine(&t[i0..i1], &y[i0..i1], d.freq_hz, 3)?;
    let (a, b) = response3(t, x, y, d, ns)?;
    Some((
        a,
        b,
        fy.resid_rms * (2.0 / fy.n.max(1) as f64).sqrt() / fx.c.norm(),
    ))
}

/// First-harmonic response y1/x1 and third harmonic y3 referred to the phase of x1
/// (y3 conj(x1/|x1|)^3 / |x1|).
fn response3(
    t: &[f64],
    x: &[f64],
    y: &[f64],
    d: &Dwell,
    ns: usize,
) -> Option<(Complex64, Complex64)> {
    let (t0, t1) = (d.crossings_s[ns], d.crossings_s[d.periods()]);
    let (i0, i1) = (index_at(t, t0), index_at(t, t1));
    if i1 <= i0 + 16 {
        return None;
    }
    let fx = fit_sine(&t[i0..i1], &x[i0..i1], d.freq_hz, 1)?;
    let fy = fit_sine(&t[i0..i1], &y[i0..i1], d.freq_hz, 3)?;
    let ux = fx.c / fx.c.norm();
    Some((
        fy.harmonics[0] / fx.c,
        fy.harmonics[2] * ux.conj().powu(3) / fx.c.norm(),
    ))
}

/// Fit Kt, J and the viscous damping to a frequency-sweep recording.
pub fn fit_motor(
    d: &RigData,
    mp: &ModelParams,
    opts: &MotorFitOptions,
) -> Result<MotorFit, CalibError> {
    const WHAT: &str = "motor.kt, motor.inertia_kgm2 and drivetrain damping";
    let wall = std::time::Instant::now();
    let fix_sweep = "record a frequency sweep (seed Step 4.2.5: stepped or swept sine at 2.5 deg up to about 20 Hz, e.g. `evdp rig emulate --protocol frequency-sweep`)";
    for s in [Signal::AngleCmd, Signal::Angle, Signal::MotorSpeed] {
        if !d.has(s) {
            return Err(CalibError::MissingData { fit: WHAT.into(), missing: format!("{}: RigSample.{} is not recorded (NaN)", d.name, s.field()), fix: "the fit needs the angle command, the measured swash angle and the servo motor speed".into() });
        }
    }
    let t = &d.t_s;
    let cmd = d.column(Signal::AngleCmd);
    let ang = d.column(Signal::Angle);
    let spd = d.column(Signal::MotorSpeed);
    let all = detect_dwells(t, &cmd);
    let fmax = all.iter().map(|w| w.freq_hz).fold(0.0, f64::max);
    let used: Vec<Dwell> = all
        .into_iter()
        .filter(|w| w.freq_hz >= opts.min_freq_fraction * fmax && w.periods() >= 3)
        .collect();
    if used.len() < opts.min_dwells {
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: format!("{}: {} sinusoidal dwells with at least 3 whole periods in the upper part of the sweep (at least {} are needed; highest frequency found {:.2} Hz)", d.name, used.len(), opts.min_dwells, fmax),
            fix: fix_sweep.into(),
        });
    }
    let so = SteppedSineOptions::default();
    let cur = d.column(Signal::Current);
    let has_current = d.has(Signal::Current);
    let i_lim = mp
        .get("controller.current_limit_a")
        .unwrap_or(f64::INFINITY);
    // the settling periods of each dwell come with the FRF (same signals and options)
    let (meas_frf, settle) = stepped_sine_frf_settled(t, &cmd, &ang, &used, &so);
    let mut dwells: Vec<(Dwell, usize)> = Vec::new();
    let mut feats: Vec<Feature> = Vec::new();
    for (w, &ns) in used.iter().zip(&settle) {
        let (Some(ra), Some(rs)) = (
            response3_se(t, &cmd, &ang, w, ns),
            response3_se(t, &cmd, &spd, w, ns),
        ) else {
            continue;
        };
        let k = dwells.len();
        // the sampled current carries the drive-limit information only where the drive is in
        // its current limit; in the linear range it is dominated by the controller's sampling
        // ripple, which a replay cannot reproduce sample for sample
        let (j0, j1) = (index_at(t, w.crossings_s[ns]), index_at(t, w.t_end_s()));
        let saturated = has_current
            && j1 > j0
            && cur[j0..j1].iter().fold(0.0f64, |m, v| m.max(v.abs())) >= 0.9 * i_lim;
        for (sig, r) in [(0usize, ra), (1, rs)] {
            feats.push(Feature {
                dwell: k,
                signal: sig,
                harmonic: 1,
                measured: r.0,
                scale: r.0.norm(),
                se: r.2 / r.0.norm(),
            });
            feats.push(Feature {
                dwell: k,
                signal: sig,
                harmonic: 3,
                measured: r.1,
                scale: r.0.norm(),
                se: r.2 / r.0.norm(),
            });
        }
        if saturated {
            if let Some(rc) = response3_se(t, &cmd, &cur, w, ns) {
                feats.push(Feature {
                    dwell: k,
                    signal: 2,
                    harmonic: 1,
                    measured: rc.0,
                    scale: rc.0.norm(),
                    se: rc.2 / rc.0.norm(),
                });
                feats.push(Feature {
                    dwell: k,
                    signal: 2,
                    harmonic: 3,
                    measured: rc.1,
                    scale: rc.0.norm(),
                    se: rc.2 / rc.0.norm(),
                });
            }
        }
        dwells.push((w.clone(), ns));
    }
    let target_frf = meas_frf;
    // Kt and J are told apart only by the drive's limits: without a dwell that reaches the
    // current limit the data determine Kt/J alone, and a fit would return one arbitrary pair
    if !feats.iter().any(|f| f.signal == 2) {
        let peak = if has_current {
            cur.iter().fold(
                0.0f64,
                |m, v| if v.is_finite() { m.max(v.abs()) } else { m },
            )
        } else {
            f64::NAN
        };
        return Err(CalibError::MissingData {
            fit: WHAT.into(),
            missing: if has_current {
                format!("{}: no dwell of the sweep (highest {:.2} Hz) drives the servo into its current limit (largest measured current {:.1} A, limit {:.1} A), so only Kt/J is determined", d.name, fmax, peak, i_lim)
            } else {
                format!("{}: RigSample.servo_current is not recorded, so the drive-limited dwells that separate Kt from J cannot be found", d.name)
            },
            fix: format!("{fix_sweep}, with the servo current recorded; the upper dwells must reach the drive's current limit"),
        });
    }
    let first = dwells.first().map(|x| x.0.t_start_s()).unwrap_or(0.0);
    let last = dwells.last().map(|x| x.0.t_end_s()).unwrap_or(0.0);
    let i0 = index_at(t, first - opts.lead_s);
    let i1 = (index_at(t, last) + 2).min(d.len());
    let seg = &d.samples[i0..i1];
    let t_seg: Vec<f64> = t[i0..i1].to_vec();
    let cmd_seg = &cmd[i0..i1];
    let g = |n: &str| {
        mp.get(n).map_err(|e| CalibError::BadInput {
            what: "parameters".into(),
            message: e.to_string(),
        })
    };
    let (kt0, j0) = (g("motor.kt")?, g("motor.inertia_kgm2")?);
    // the segment starts with the thermal state a replay of the recording up to it has: the
    // rig measures only the case temperature, and a segment started with every node at it
    // would put the winding (whose resistance shapes the drive's voltage limit) some 20 K too
    // hot late in the prototype sweep, which the fit absorbs as a ~1 % lower Kt and J
    let warm = if i0 > 0 {
        thermal_state_after(
            mp,
            &d.samples[..i0],
            opts.replay_rate_hz,
            "motor fit (lead-up)",
            opts.follow,
        )?
    } else {
        None
    };
    let runner_opts = RunnerOptions {
        thermal_start: warm,
        follow: opts.follow,
        ..RunnerOptions::default()
    };
    // simulated features, plus the angle's first-harmonic response per dwell
    let simulate = |th: &[f64]| -> Option<(Vec<Complex64>, Vec<Complex64>)> {
        let p = with_servo(mp, kt0 * th[0].exp(), j0 * th[1].exp(), th[2].exp()).ok()?;
        let pred =
            replay_resampled_opts(&p, seg, opts.replay_rate_hz, "motor fit", runner_opts).ok()?;
        let sigs = [&pred.swash_angle, &pred.servo_speed, &pred.servo_current];
        let mut cache: Vec<[Option<(Complex64, Complex64)>; 3]> = vec![[None; 3]; dwells.len()];
        let mut out = Vec::with_capacity(feats.len());
        for f in &feats {
            let (w, ns) = &dwells[f.dwell];
            let r = match cache[f.dwell][f.signal] {
                Some(r) => r,
                None => {
                    let r = response3(&t_seg, cmd_seg, sigs[f.signal], w, *ns)?;
                    cache[f.dwell][f.signal] = Some(r);
                    r
                }
            };
            out.push(if f.harmonic == 1 { r.0 } else { r.1 });
        }
        let angle: Vec<Complex64> = dwells
            .iter()
            .map(|(w, ns)| response(&t_seg, cmd_seg, &pred.swash_angle, w, *ns))
            .collect::<Option<_>>()?;
        Some((out, angle))
    };
    let resid_of = |hs: &[Complex64]| -> Vec<f64> {
        let mut r = Vec::with_capacity(hs.len() * 2);
        for (f, hp) in feats.iter().zip(hs) {
            let e = (hp - f.measured) / f.scale;
            r.push(e.re);
            r.push(e.im);
        }
        r
    };
    let resid = |th: &[f64]| -> Option<Vec<f64>> { simulate(th).map(|(hs, _)| resid_of(&hs)) };
    // Start. The response is narrow in r = Kt/J and broad in s = Kt along a valley of nearly
    // constant r, and the drive limits make it jump between two branches at some frequencies,
    // so a local method alone can start on the wrong branch or stall in the valley. Search:
    // (1) scan r (3 % steps, 0.5x to 2x the generated ratio) at the generated Kt; (2) walk the
    // valley: for s from 0.7 to 1.4 in 5 % steps, the best r on a local grid (+-6 %, 1.5 %
    // steps) around the previous one; (3) the best point starts Levenberg-Marquardt, and a
    // pattern search along the valley's own axes polishes it (kinks stop finite differences).
    let cost =
        |th: &[f64; 3]| resid(th).map_or(f64::INFINITY, |r| r.iter().map(|v| v * v).sum::<f64>());
    let best = |cands: Vec<[f64; 3]>| -> ([f64; 3], f64, usize) {
        let n = cands.len();
        let c: Vec<(f64, [f64; 3])> = cands.into_par_iter().map(|th| (cost(&th), th)).collect();
        let b = c
            .iter()
            .filter(|x| x.0.is_finite())
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|x| (x.1, x.0))
            .unwrap_or(([0.0; 3], f64::INFINITY));
        (b.0, b.1, n)
    };
    // theta = (ln s, ln s - ln r, 0) for Kt factor s and ratio factor r
    let at = |ln_r: f64, ln_s: f64| [ln_s, ln_s - ln_r, 0.0];
    let nr = 48;
    let (b1, _, n1) = best(
        (0..nr)
            .map(|k| {
                at(
                    (0.5f64).ln() + (4.0f64).ln() * k as f64 / (nr - 1) as f64,
                    0.0,
                )
            })
            .collect(),
    );
    let mut ln_r = b1[0] - b1[1];
    let mut valley: Vec<(f64, f64, f64)> = Vec::new(); // (ln s, ln r, cost)
    let mut n2 = 0;
    let s_grid: Vec<f64> = (0..15).map(|k| (0.7f64).ln() + 0.05 * k as f64).collect();
    // walk up and down from s = 1 so each step starts near the previous valley point
    let k1 = s_grid.iter().position(|&v| v >= -1e-9).unwrap_or(0);
    let ln_r_at_1 = ln_r;
    for order in [
        (k1..s_grid.len()).collect::<Vec<_>>(),
        (0..k1).rev().collect::<Vec<_>>(),
    ] {
        ln_r = ln_r_at_1;
        for k in order {
            let ls = s_grid[k];
            let (bp, c, n) = best((-4..=4).map(|j| at(ln_r + 0.015 * j as f64, ls)).collect());
            n2 += n;
            ln_r = bp[0] - bp[1];
            valley.push((ls, ln_r, c));
        }
    }
    let (start, _) = valley
        .iter()
        .filter(|v| v.2.is_finite())
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .map(|v| (at(v.1, v.0), v.2))
        .unwrap_or((b1, f64::INFINITY));
    // valley slope d ln r / d ln s near the best point (for the polish's axes)
    let near: Vec<&(f64, f64, f64)> = valley
        .iter()
        .filter(|v| (v.0 - start[0]).abs() <= 0.101 && v.2.is_finite())
        .collect();
    let slope = if near.len() >= 2 {
        let m = near.len() as f64;
        let (mx, my) = (
            near.iter().map(|v| v.0).sum::<f64>() / m,
            near.iter().map(|v| v.1).sum::<f64>() / m,
        );
        let sxx: f64 = near.iter().map(|v| (v.0 - mx).powi(2)).sum();
        if sxx > 0.0 {
            near.iter().map(|v| (v.0 - mx) * (v.1 - my)).sum::<f64>() / sxx
        } else {
            0.0
        }
    } else {
        0.0
    };
    // the generated parameters' run gives both the "before" residuals and FRF
    let sim_before = simulate(&[0.0, 0.0, 0.0]);
    let before = sim_before
        .as_ref()
        .map(|x| resid_of(&x.0))
        .ok_or_else(|| CalibError::Twin {
            what: "motor fit".into(),
            message: "the twin with the generated parameters cannot be run on the sweep segment"
                .into(),
        })?;
    let lsq = LsqOptions {
        fd_step: 0.01,
        patience: 40,
        tol: 1e-8,
        stepbound: 1.0,
    };
    let out = least_squares(&resid, None, &start, &lsq).map_err(|reason| CalibError::NotConverged {
        fit: WHAT.into(),
        reason,
        fix: format!("{fix_sweep}; the drive must reach its current or voltage limit in the upper dwells for Kt and J to be told apart"),
    })?;
    // polish along the valley's own axes: phi = (ln r - slope ln s, ln s, ln b)
    let to_theta = |phi: &[f64]| {
        let ln_r = phi[0] + slope * phi[1];
        [phi[1], phi[1] - ln_r, phi[2]]
    };
    let phi0 = [
        (out.theta[0] - out.theta[1]) - slope * out.theta[0],
        out.theta[0],
        out.theta[2],
    ];
    let (phi, _, n3) =
        crate::fit::pattern_search(&|phi: &[f64]| cost(&to_theta(phi)), &phi0, 0.02, 0.001, 150);
    let theta_p = to_theta(&phi);
    let twin_err = |message: &str| CalibError::Twin {
        what: "motor fit".into(),
        message: message.into(),
    };
    // the polished point's run gives the full model's residuals; its Jacobian linearises the
    // fit for the candidates and the bootstrap (crate::motor_uq)
    let sim_full = simulate(&theta_p)
        .ok_or_else(|| twin_err("the twin cannot be run at the polished parameters"))?;
    let r_full = resid_of(&sim_full.0);
    let jm_full = crate::fit::numeric_jacobian(&resid, &theta_p, &r_full, 0.01)
        .ok_or_else(|| twin_err("the Jacobian cannot be evaluated at the solution"))?;
    // block of each residual (two per feature: real and imaginary part) = its dwell
    let block: Vec<usize> = feats.iter().flat_map(|f| [f.dwell, f.dwell]).collect();
    let pure_se: Vec<f64> = feats.iter().flat_map(|f| [f.se, f.se]).collect();
    let freq: Vec<f64> = feats
        .iter()
        .flat_map(|f| [dwells[f.dwell].0.freq_hz; 2])
        .collect();
    let seed = feats.iter().fold(0xC0FF_EE00_u64, |h, f| {
        (h ^ f.measured.re.to_bits()).rotate_left(13) ^ f.measured.im.to_bits()
    });
    const NAMES: [&str; 3] = [
        "motor.kt",
        "motor.inertia_kgm2",
        "drivetrain.viscous_equivalent_nms_rad",
    ];
    let lin_full = Linearised {
        names: &NAMES,
        required: &[true, true, false],
        theta: &theta_p,
        r: &r_full,
        jm: &jm_full,
        block: &block,
        seed,
    };
    // candidates: the full model is the polished point itself; the one with the damping held
    // at its generated value is proposed by the linearisation and evaluated by the twin
    type Sim = (Vec<Complex64>, Vec<Complex64>);
    let reduced: std::cell::RefCell<Option<([f64; 3], Sim)>> = std::cell::RefCell::new(None);
    let rss_full: f64 = r_full.iter().map(|v| v * v).sum();
    let (model_selection, solved) = lin_full.model_selection(&|set, st| {
        if set.len() == 3 {
            return Some(rss_full);
        }
        let th = [
            theta_p[0] + st.delta[0],
            theta_p[1] + st.delta[1],
            theta_p[2] + st.delta[2],
        ];
        let sim = simulate(&th)?;
        let rss = resid_of(&sim.0).iter().map(|v| v * v).sum();
        *reduced.borrow_mut() = Some((th, sim));
        Some(rss)
    });
    let full_chosen = model_selection.chosen.len() != 2;
    let (theta_hat, sim_after, r_hat, jm_hat) = match (full_chosen, reduced.into_inner()) {
        (false, Some((th, sim))) => {
            let r = resid_of(&sim.0);
            let jm = crate::fit::numeric_jacobian(&resid, &th, &r, 0.01)
                .ok_or_else(|| twin_err("the Jacobian cannot be evaluated at the chosen model"))?;
            (th.to_vec(), sim, r, jm)
        }
        _ => (theta_p.to_vec(), sim_full, r_full.clone(), jm_full.clone()),
    };
    let chosen: Vec<usize> = if full_chosen {
        vec![0, 1, 2]
    } else {
        vec![0, 1]
    };
    let lin = Linearised {
        theta: &theta_hat,
        r: &r_hat,
        jm: &jm_hat,
        ..lin_full
    };
    let (se_j, correlation) =
        lin.jacobian_errors(&chosen)
            .ok_or_else(|| CalibError::NotConverged {
                fit: WHAT.into(),
                reason:
                    "J^T J is singular: the parameters are not separately determined by this sweep"
                        .into(),
                fix: fix_sweep.into(),
            })?;
    if !(se_j[0] < 0.05 && se_j[1] < 0.05) {
        return Err(CalibError::NotConverged {
            fit: WHAT.into(),
            reason: format!("Kt and J are not separately determined by this sweep (standard errors {:.1} % and {:.1} %)", 100.0 * se_j[0], 100.0 * se_j[1]),
            fix: format!("{fix_sweep}; the upper dwells must drive the servo into its current or voltage limit"),
        });
    }
    let th = &theta_hat;
    let (kt, j, bf) = (kt0 * th[0].exp(), j0 * th[1].exp(), th[2].exp());
    // a result far outside the generated values means the data did not determine it
    for (name, x) in [
        ("motor.kt", kt / kt0),
        ("motor.inertia_kgm2", j / j0),
        ("drivetrain damping", bf),
    ] {
        if !(0.5..=2.0).contains(&x) {
            return Err(CalibError::NotConverged {
                fit: WHAT.into(),
                reason: format!("the best fit puts {name} at {x:.2} times its generated value, outside the plausible 0.5-2 range: the sweep does not determine it"),
                fix: format!("{fix_sweep}; check that the recording's params.toml is the twin the rig was built from"),
            });
        }
    }
    let (reps, unidentified) = lin.bootstrap();
    let alpha_mean = dwells.first().map(|x| x.0.mean).unwrap_or(0.0);
    let b0 = equivalent_damping(mp, alpha_mean)?;
    let fitted = with_servo(mp, kt, j, bf)?;
    let b1 = equivalent_damping(&fitted, alpha_mean)?;
    let held_reason = if full_chosen {
        None
    } else {
        let d = solved
            .iter()
            .find(|s| s.0.len() == 3)
            .map_or(f64::NAN, |s| s.2)
            - solved
                .iter()
                .find(|s| s.0.len() == 2)
                .map_or(f64::NAN, |s| s.2);
        Some(if d.is_finite() {
            format!("not chosen: freeing the drivetrain damping scores AICc {d:+.2} against the chosen model")
        } else {
            "not identified by this sweep".to_string()
        })
    };
    // parameter k (log-parameter theta_k, generated value base): value, interval, errors
    let sp = |k: usize, name: &str, unit: &str, base: f64| -> ServoParam {
        let value = base * theta_hat[k].exp();
        let mut col: Vec<f64> = reps.iter().map(|v| v[k]).collect();
        col.sort_by(|a, b| a.total_cmp(b));
        let (ci95, std_error, se_jac, method, held) = match chosen.iter().position(|&c| c == k) {
            Some(c) => {
                let m = col.iter().sum::<f64>() / col.len().max(1) as f64;
                let sd = (col.iter().map(|x| (x - m).powi(2)).sum::<f64>()
                    / (col.len().max(2) - 1) as f64)
                    .sqrt();
                // the replicates that miss the drive-limited dwell move far along the Kt/J
                // valley, so the percentile interval is lopsided (in the coverage test the
                // truth fell on its short side in 14 of 56 cases): the interval is the union
                // of the percentile interval and the normal one, estimate +- 1.96 times the
                // larger of the bootstrap's and the Jacobian's standard deviation
                let sd = if sd.is_finite() { sd } else { 0.0 };
                let half = 1.96 * sd.max(se_j[c]);
                let lo = percentile(&col, 0.025).min(theta_hat[k] - half);
                let hi = percentile(&col, 0.975).max(theta_hat[k] + half);
                let ci = if col.is_empty() {
                    [
                        base * (theta_hat[k] - 1.96 * se_j[c]).exp(),
                        base * (theta_hat[k] + 1.96 * se_j[c]).exp(),
                    ]
                } else {
                    [base * lo.exp(), base * hi.exp()]
                };
                (
                    ci,
                    value * sd.max(se_j[c]),
                    value * se_j[c],
                    "bootstrap-blocks",
                    None,
                )
            }
            None => {
                let chose: Vec<f64> = col.iter().copied().filter(|x| *x != 0.0).collect();
                let ci = if chose.is_empty() {
                    [value, value]
                } else {
                    [
                        (base * percentile(&chose, 0.025).exp()).min(value),
                        (base * percentile(&chose, 0.975).exp()).max(value),
                    ]
                };
                (ci, 0.0, 0.0, "held", held_reason.clone())
            }
        };
        ServoParam {
            parameter: name.into(),
            unit: unit.into(),
            value,
            std_error,
            ci95,
            ci_method: method.into(),
            std_error_jacobian: se_jac,
            before: base,
            after: value,
            relative_change: value / base - 1.0,
            held,
        }
    };
    let lof = lack_of_fit(
        &r_hat,
        chosen.len(),
        &pure_se,
        LOF_SE_FLOOR,
        &[("frequency".to_string(), freq)],
    );
    // before/after frequency responses of the angle at the dwells
    let h_before = sim_before.map(|x| x.1).unwrap_or_default();
    let h_after = sim_after.1;
    let frf = target_frf
        .iter()
        .enumerate()
        .filter_map(|(k, m)| {
            let (hb, ha) = (*h_before.get(k)?, *h_after.get(k)?);
            let unwrap = |x: f64| crate::frf::unwrap_near(x, m.phase_deg);
            Some(FrfCompare {
                freq_hz: m.freq_hz,
                measured: *m,
                before_gain_db: 20.0 * hb.norm().log10(),
                before_phase_deg: unwrap(hb.arg().to_degrees()),
                after_gain_db: 20.0 * ha.norm().log10(),
                after_phase_deg: unwrap(ha.arg().to_degrees()),
            })
        })
        .collect();
    let damping = sp(2, "drivetrain.viscous_equivalent_nms_rad", "N m s/rad", b0);
    debug_assert!((damping.value - b1).abs() <= 1e-9 * b1.abs().max(1e-300));
    Ok(MotorFit {
        kt: sp(0, "motor.kt", "N m/A", kt0),
        inertia: sp(1, "motor.inertia_kgm2", "kg m^2", j0),
        damping_factor: bf,
        damping_factor_std_error: bf * damping.std_error / damping.value.max(1e-300),
        damping,
        model_selection,
        correlation,
        lack_of_fit: lof,
        bootstrap_replicates: reps.len(),
        bootstrap_unidentified: unidentified,
        drive_voltage: "not used: RigSample has no drive-voltage field (CONTRACT.md section 2), so R and Kt cannot be fitted from the electrical equation u = R i + L di/dt + Kt w; Kt and J are told apart by the drive's current and voltage limits instead".into(),
        residual_rms_before: rms(&before),
        residual_rms_after: rms(&r_hat),
        residual_unit: "relative complex error of the angle and motor-speed responses (harmonics 1 and 3; and of the current where the drive is in its current limit) (-)".into(),
        dwells_used: dwells.iter().map(|x| x.0.freq_hz).collect(),
        segment_s: [t[i0], t[i1 - 1]],
        evaluations: out.evaluations + n1 + n2 + n3 + 8,
        termination: out.termination,
        method: "output-error (grey-box) fit of the stepped-sine responses (harmonics 1 and 3 of angle and motor speed, and of the current where it is limited) of a short replayed segment: scan of Kt/J, grid of Kt along it, Levenberg-Marquardt on log-parameters with forward differences, pattern-search polish; candidates (drivetrain damping free or held) by AICc; 95 % intervals by a block bootstrap over the dwells on the fit linearised at the solution".into(),
        frf,
        wall_time_s: wall.elapsed().as_secs_f64(),
    })
}

/// Floor of the pure error of a relative response residual (the replay's resampling and the
/// twin's step make responses differ by about 0.1 % even between identical models).
pub const LOF_SE_FLOOR: f64 = 1e-3;
