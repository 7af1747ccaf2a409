//! Case runs: the metrics of one case (static capabilities, duty runs) and their aggregate.

use super::{capability, deviation, stats, Deviation, Stats, StudyError};
use crate::duty::DutyCycle;
use crate::model::{Evdp, Outputs};
use crate::params::ModelParams;
use crate::sim::{self, RunOptions, SimError, Summary};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// What one case runs.
#[derive(Debug, Clone, Copy)]
pub struct CaseRuns<'a> {
    /// Stepped-sine duty (`sweep-8-20hz`): worst gain/phase over its frequencies, bandwidth probe beyond.
    pub sweep: &'a DutyCycle,
    /// Reference duty (`evdp37kw-reference`): efficiency, losses and tracking over `reference_time_s`.
    pub reference: &'a DutyCycle,
    /// Simulated time of the reference duty, s (one 10 s cycle).
    pub reference_time_s: f64,
    /// Probe beyond the sweep's frequencies for the -3 dB / -90 deg bandwidth.
    pub probe_bandwidth: bool,
}

/// Fraction of the drive current limit above which a step counts as current-limited.
pub const CURRENT_LIMITED_FRACTION: f64 = 0.98;

/// Figures of one case (SI units; None when the run does not define the figure).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CaseMetrics {
    pub gear_ratio: Option<f64>,
    pub motor_torque_nominal_nm: Option<f64>,
    pub motor_kt_nm_a: Option<f64>,
    pub motor_inertia_kgm2: Option<f64>,
    pub inertia_total_kgm2: Option<f64>,
    pub moment_peak_nm: Option<f64>,
    pub accel_peak_rad_s2: Option<f64>,
    pub mass_total_kg: Option<f64>,
    pub mass_motor_kg: Option<f64>,
    pub mass_gear_kg: Option<f64>,
    pub mass_motor_gear_kg: Option<f64>,
    /// Max |angle error| over the reference cycle's settled windows, rad.
    pub tracking_max_rad: Option<f64>,
    /// RMS angle error over the settled windows, rad.
    pub tracking_rms_rad: Option<f64>,
    /// RMS angle error over the whole reference cycle (includes the 5 Hz square-wave steps), rad.
    pub tracking_rms_cycle_rad: Option<f64>,
    pub sweep_worst_gain_db: Option<f64>,
    pub sweep_worst_phase_deg: Option<f64>,
    pub bandwidth_hz: Option<f64>,
    /// Fraction of the sweep's steps with |current| >= 0.98 x current limit.
    pub sweep_current_limited_fraction: Option<f64>,
    pub efficiency_full_load: Option<f64>,
    pub efficiency_part_load: Option<f64>,
    pub losses_full_load_w: Option<f64>,
    pub losses_part_load_w: Option<f64>,
}

/// Description of one metric for tables and plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricDef {
    pub key: &'static str,
    pub label: &'static str,
    pub unit_si: &'static str,
    /// Engineering unit of tables and plots.
    pub unit: &'static str,
    /// Engineering value = SI value x scale.
    pub scale: f64,
    pub decimals: usize,
}

const RAD2DEG: f64 = 180.0 / PI;

/// Every metric of [`CaseMetrics`], in table order.
pub const METRICS: [MetricDef; 22] = [
    MetricDef {
        key: "gear_ratio",
        label: "gear ratio",
        unit_si: "-",
        unit: "-",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "motor_torque_nominal_nm",
        label: "motor nominal torque T_mn",
        unit_si: "N m",
        unit: "N m",
        scale: 1.0,
        decimals: 4,
    },
    MetricDef {
        key: "motor_kt_nm_a",
        label: "motor Kt",
        unit_si: "N m/A",
        unit: "mN m/A",
        scale: 1e3,
        decimals: 2,
    },
    MetricDef {
        key: "motor_inertia_kgm2",
        label: "motor rotor inertia",
        unit_si: "kg m^2",
        unit: "g cm^2",
        scale: 1e7,
        decimals: 1,
    },
    MetricDef {
        key: "inertia_total_kgm2",
        label: "inertia at motor (total)",
        unit_si: "kg m^2",
        unit: "g cm^2",
        scale: 1e7,
        decimals: 1,
    },
    MetricDef {
        key: "moment_peak_nm",
        label: "peak actuator moment at swash",
        unit_si: "N m",
        unit: "N m",
        scale: 1.0,
        decimals: 2,
    },
    MetricDef {
        key: "accel_peak_rad_s2",
        label: "peak swash acceleration (nominal load)",
        unit_si: "rad/s^2",
        unit: "rad/s^2",
        scale: 1.0,
        decimals: 0,
    },
    MetricDef {
        key: "mass_total_kg",
        label: "EVDP mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_motor_kg",
        label: "motor mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_gear_kg",
        label: "gearhead mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "mass_motor_gear_kg",
        label: "motor + gearhead mass",
        unit_si: "kg",
        unit: "kg",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "tracking_max_rad",
        label: "accuracy: max error, settled (ref. cycle)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "tracking_rms_rad",
        label: "accuracy: rms error, settled (ref. cycle)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "tracking_rms_cycle_rad",
        label: "rms error, whole ref. cycle (incl. steps)",
        unit_si: "rad",
        unit: "deg",
        scale: RAD2DEG,
        decimals: 4,
    },
    MetricDef {
        key: "sweep_worst_gain_db",
        label: "worst gain 8-20 Hz",
        unit_si: "dB",
        unit: "dB",
        scale: 1.0,
        decimals: 3,
    },
    MetricDef {
        key: "sweep_worst_phase_deg",
        label: "worst phase 8-20 Hz",
        unit_si: "deg",
        unit: "deg",
        scale: 1.0,
        decimals: 2,
    },
    MetricDef {
        key: "bandwidth_hz",
        label: "bandwidth (-3 dB or -90 deg)",
        unit_si: "Hz",
        unit: "Hz",
        scale: 1.0,
        decimals: 1,
    },
    MetricDef {
        key: "sweep_current_limited_fraction",
        label: "sweep time at current limit",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "efficiency_full_load",
        label: "total efficiency, full load",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "efficiency_part_load",
        label: "total efficiency, part load",
        unit_si: "-",
        unit: "%",
        scale: 100.0,
        decimals: 2,
    },
    MetricDef {
        key: "losses_full_load_w",
        label: "losses, full load",
        unit_si: "W",
        unit: "kW",
        scale: 1e-3,
        decimals: 3,
    },
    MetricDef {
        key: "losses_part_load_w",
        label: "losses, part load",
        unit_si: "W",
        unit: "kW",
        scale: 1e-3,
        decimals: 3,
    },
];

impl CaseMetrics {
    /// Value by [`MetricDef::key`].
    pub fn get(&self, key: &str) -> Option<f64> {
        match key {
            "gear_ratio" => self.gear_ratio,
            "motor_torque_nominal_nm" => self.motor_torque_nominal_nm,
            "motor_kt_nm_a" => self.motor_kt_nm_a,
            "motor_inertia_kgm2" => self.motor_inertia_kgm2,
            "inertia_total_kgm2" => self.inertia_total_kgm2,
            "moment_peak_nm" => self.moment_peak_nm,
            "accel_peak_rad_s2" => self.accel_peak_rad_s2,
            "mass_total_kg" => self.mass_total_kg,
            "mass_motor_kg" => self.mass_motor_kg,
            "mass_gear_kg" => self.mass_gear_kg,
            "mass_motor_gear_kg" => self.mass_motor_gear_kg,
            "tracking_max_rad" => self.tracking_max_rad,
            "tracking_rms_rad" => self.tracking_rms_rad,
            "tracking_rms_cycle_rad" => self.tracking_rms_cycle_rad,
            "sweep_worst_gain_db" => self.sweep_worst_gain_db,
            "sweep_worst_phase_deg" => self.sweep_worst_phase_deg,
            "bandwidth_hz" => self.bandwidth_hz,
            "sweep_current_limited_fraction" => self.sweep_current_limited_fraction,
            "efficiency_full_load" => self.efficiency_full_load,
            "efficiency_part_load" => self.efficiency_part_load,
            "losses_full_load_w" => self.losses_full_load_w,
            "losses_part_load_w" => self.losses_part_load_w,
            _ => None,
        }
    }

    /// The static part (parameters and capability), without running anything.
    pub fn static_part(mp: &ModelParams, load_moment_nm: f64) -> Result<CaseMetrics, StudyError> {
        let cap = capability(mp, load_moment_nm)?;
        let g = |n: &str| mp.get(n).ok();
        let (mm, mg) = (g("mass.motor_kg"), g("mass.gear_kg"));
        Ok(CaseMetrics {
            gear_ratio: g("gear.ratio"),
            motor_torque_nominal_nm: g("motor.torque_nominal_nm"),
            motor_kt_nm_a: g("motor.kt"),
            motor_inertia_kgm2: g("motor.inertia_kgm2"),
            inertia_total_kgm2: Some(cap.inertia_total_kgm2),
            moment_peak_nm: Some(cap.moment_peak_nm),
            accel_peak_rad_s2: Some(cap.accel_peak_rad_s2),
            mass_total_kg: g("mass.total_kg"),
            mass_motor_kg: mm,
            mass_gear_kg: mg,
            mass_motor_gear_kg: mm.zip(mg).map(|(a, b)| a + b),
            ..Default::default()
        })
    }

    /// Fill the run figures from the two summaries.
    pub fn add_runs(
        &mut self,
        sweep: &Summary,
        reference: &Summary,
        rms_cycle_rad: f64,
        limited_fraction: f64,
    ) {
        let frf = sweep.frf.as_ref();
        self.tracking_max_rad = reference.tracking.max_abs_error_rad;
        self.tracking_rms_rad = reference.tracking.rms_error_rad;
        self.tracking_rms_cycle_rad = Some(rms_cycle_rad);
        self.sweep_worst_gain_db = frf.map(|f| f.worst_gain_db);
        self.sweep_worst_phase_deg = frf.map(|f| f.worst_phase_deg);
        self.bandwidth_hz = frf.and_then(|f| f.bandwidth_hz);
        self.sweep_current_limited_fraction = Some(limited_fraction);
        self.efficiency_full_load = reference.efficiency_total.full_load;
        self.efficiency_part_load = reference.efficiency_total.part_load;
        self.losses_full_load_w = reference.losses_w.full_load;
        self.losses_part_load_w = reference.losses_w.part_load;
    }
}

/// Check that a parameter set can run the case (model builds, duties fit the swash range).
pub fn check_case(mp: &ModelParams, runs: &CaseRuns) -> Result<(), StudyError> {
    Evdp::new(mp)?;
    let a = mp.get("pump.swash_angle_max_rad")?;
    runs.sweep.validate_against(a).map_err(SimError::from)?;
    runs.reference.validate_against(a).map_err(SimError::from)?;
    Ok(())
}

/// Run one case: the sweep (temperatures held, bandwidth probe) and `reference_time_s` of the
/// reference duty, both from their own initial states; no life evaluation.
pub fn run_case(
    mp: &ModelParams,
    runs: &CaseRuns,
    load_moment_nm: f64,
) -> Result<CaseMetrics, StudyError> {
    let mut m = CaseMetrics::static_part(mp, load_moment_nm)?;
    let model = Evdp::new(mp)?;
    let i_lim = mp.get("controller.current_limit_a")?;
    let (mut n_lim, mut n_sw) = (0u64, 0u64);
    let mut rec_sweep = |o: &Outputs| {
        n_sw += 1;
        if o.current_a.abs() >= CURRENT_LIMITED_FRACTION * i_lim {
            n_lim += 1;
        }
    };
    let opts_sweep = RunOptions {
        record_every: 1,
        progress_every: 0,
        probe_bandwidth: runs.probe_bandwidth,
        life: false,
        max_time_s: None,
    };
    let s_sweep = sim::simulate(
        &model,
        mp,
        runs.sweep,
        opts_sweep,
        &mut rec_sweep,
        &mut |_, _| true,
    )?;
    let (mut sq, mut n) = (0.0f64, 0u64);
    let mut rec_ref = |o: &Outputs| {
        let e = o.angle_cmd_rad - o.angle_rad;
        sq += e * e;
        n += 1;
    };
    let opts_ref = RunOptions {
        record_every: 1,
        progress_every: 0,
        probe_bandwidth: false,
        life: false,
        max_time_s: Some(runs.reference_time_s),
    };
    let s_ref = sim::simulate(
        &model,
        mp,
        runs.reference,
        opts_ref,
        &mut rec_ref,
        &mut |_, _| true,
    )?;
    let rms = if n > 0 {
        (sq / n as f64).sqrt()
    } else {
        f64::NAN
    };
    let frac = if n_sw > 0 {
        n_lim as f64 / n_sw as f64
    } else {
        f64::NAN
    };
    m.add_runs(&s_sweep, &s_ref, rms, frac);
    Ok(m)
}

/// Peak swash angular acceleration a stepped sine demands, amplitude x (2 pi f_max)^2, rad/s^2.
pub fn sweep_accel_demand_rad_s2(duty: &DutyCycle) -> Option<f64> {
    let s = duty.stepped_sine()?;
    let f = s.frequencies.iter().map(|f| f.freq_hz).fold(0.0, f64::max);
    Some(s.amplitude_rad * (2.0 * PI * f).powi(2))
}

/// Aggregates of a list of cases: per metric, the statistics of `cases` and the deviation
/// from `reference` (the baseline / nominal case).
pub fn aggregate(
    reference: Option<&CaseMetrics>,
    cases: &[&CaseMetrics],
) -> BTreeMap<String, (Option<Stats>, Option<Deviation>)> {
    let mut out = BTreeMap::new();
    for d in METRICS.iter() {
        let vals: Vec<f64> = cases.iter().filter_map(|c| c.get(d.key)).collect();
        let st = stats(&vals);
        let dev = reference
            .and_then(|r| r.get(d.key))
            .and_then(|r| deviation(r, &vals));
        out.insert(d.key.to_string(), (st, dev));
    }
    out
}
