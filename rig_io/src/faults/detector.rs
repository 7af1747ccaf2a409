//! The online fault detector: estimates of the parameters faults move, sequential decisions
//! with a stated false-alarm rate, and isolation through a fault-signature matrix.
//!
//! **Residual model.** Each sample's residuals (measured minus the twin's prediction) of five
//! channels c = swash angle, flow A, flow B, shaft torque, servo current are linear in eight
//! fault parameters theta (the calibration's regressors, evaluated on the twin's own state):
//!
//! | parameter | angle | flow A | flow B | torque | current |
//! |---|---|---|---|---|---|
//! | angle bias b_alpha, rad | 1 | | | | |
//! | flow A bias, m^3/s | | 1 | | | |
//! | flow B bias, m^3/s | | | 1 | | |
//! | leakage, relative dE_pv/E_pv | | -q_leak,A | -q_leak,B | | |
//! | friction, relative dE_pm/E_pm | | | | sgn(w) E_pm mu w g_m(x) | |
//! | Kt, Kt_twin/Kt_rig - 1 | | | | | i_twin |
//! | pressure A bias, Pa | | G_leak | | -dT/dp_A | |
//! | pressure B bias, Pa | | | G_leak | -dT/dp_B | |
//!
//! (q_leak the twin's laminar leakage out of each port, E_pv dp/mu g_v(x); G_leak its
//! conductance; dT/dp the shaft torque's sensitivity to a port pressure, d/2pi plus the
//! pressure-dependent friction; the twin follows the measured pressures, so a pressure bias
//! shows in the torque and the leakage it predicts.) This table is the fault-signature matrix:
//! a sensor drift has its bias's column times (t - t_change), a stuck sensor its own test.
//!
//! **Blocks.** Residuals and regressors are averaged over blocks of `block_s` (1 s): the cost
//! per sample is the two pump-point evaluations and a few sums, everything else runs once a
//! block. The first `warmup_s` of healthy operation fix the baseline theta_0 (least squares over
//! the warm-up blocks) and the noise sigma_c of each channel's block mean (RMS of the warm-up
//! innovations): the thresholds come from these healthy statistics.
//!
//! **Estimates.** Recursive least squares with forgetting `forgetting` (per block) on the
//! whitened block means tracks theta; its covariance gives the intervals.
//!
//! **Decisions.** For each of the eight parameters, a two-sided CUSUM of the log-likelihood
//! ratio of a shift of `shift_in_noise_floors` noise floors along its signature (the noise
//! floor of a parameter: the standard deviation of its one-block estimate in healthy
//! operation). By Lorden's bound a CUSUM with threshold h has an in-control average run length
//! of at least e^h blocks, so h = ln(n_tests x blocks per hour / false alarms per hour) gives
//! at most the configured false-alarm rate for the 16 tests together. After a CUSUM crosses,
//! the change time is where it last left zero; after `isolation_blocks` blocks from there (8), the
//! fault is isolated as the signature (13 hypotheses: the 8 parameters and the 5 drifts) with
//! the largest generalised likelihood ratio over those blocks (a leakage hypothesis only with a
//! growing leakage: wear opens the gaps; a drift must explain 1.25 times its bias's GLR).
//!
//! **Stuck sensors.** A reading repeated exactly for N samples: the healthy probability p that
//! a reading equals the previous one is counted in the warm-up, and N = 2 ln(alpha) / ln(p)
//! (alpha the per-sample share of the false-alarm rate; the factor 2 allows for the dependence
//! of consecutive pairs). A sensor with p > 0.9 in the warm-up (ideal or coarse) is not tested.

// The estimator's kernels are small dense matrices indexed by parameter and channel: index
// loops read as the equations they implement.
#![allow(clippy::needless_range_loop)]

use crate::faults::spec::{FaultKind, SensorField};
use recordings::msgs::{Residual, RigSample};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use twin::model::{Evdp, Outputs, State};

/// Configuration of the detector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Configured false-alarm rate of all tests together, per hour of operation (default 0.01:
    /// one false alarm in 100 h).
    pub false_alarm_per_hour: f64,
    /// Healthy warm-up at the start of the run, s (default 90: two cycles of the flow-pressure
    /// protocol, so that the healthy statistics cover its operating points).
    pub warmup_s: f64,
    /// Block length, s (default 1).
    pub block_s: f64,
    /// RLS forgetting factor per block (default 0.98: a memory of about 50 blocks).
    pub forgetting: f64,
    /// Design shift of the CUSUMs, in noise floors (default 2).
    pub shift_in_noise_floors: f64,
    /// Blocks from the change time before the fault is isolated (default 8).
    pub isolation_blocks: u32,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            false_alarm_per_hour: 0.01,
            warmup_s: 90.0,
            block_s: 1.0,
            forgetting: 0.98,
            shift_in_noise_floors: 2.0,
            isolation_blocks: 8,
        }
    }
}

impl DetectorConfig {
    /// Check the values (the error names the field, the value and its unit).
    pub fn validate(&self) -> Result<(), String> {
        let bad = |n: &str, v: f64, e: &str| Err(format!("fault detector: {n} = {v}: {e}"));
        if !(self.false_alarm_per_hour.is_finite()
            && self.false_alarm_per_hour > 0.0
            && self.false_alarm_per_hour <= 3600.0)
        {
            return bad(
                "false_alarm_per_hour",
                self.false_alarm_per_hour,
                "expected > 0 and at most 3600 per hour",
            );
        }
        if !(self.block_s.is_finite() && self.block_s >= 0.01 && self.block_s <= 60.0) {
            return bad("block_s", self.block_s, "expected 0.01 to 60 s");
        }
        if !(self.warmup_s.is_finite()
            && self.warmup_s >= 10.0 * self.block_s
            && self.warmup_s <= 86_400.0)
        {
            return bad(
                "warmup_s",
                self.warmup_s,
                "expected at least 10 blocks and at most 86400 s",
            );
        }
        if !(self.forgetting > 0.5 && self.forgetting <= 1.0) {
            return bad("forgetting", self.forgetting, "expected in (0.5, 1]");
        }
        if !(self.shift_in_noise_floors.is_finite()
            && self.shift_in_noise_floors > 0.0
            && self.shift_in_noise_floors <= 100.0)
        {
            return bad(
                "shift_in_noise_floors",
                self.shift_in_noise_floors,
                "expected > 0 and at most 100",
            );
        }
        if self.isolation_blocks == 0 || self.isolation_blocks > 1000 {
            return bad(
                "isolation_blocks",
                self.isolation_blocks as f64,
                "expected 1 to 1000 blocks",
            );
        }
        Ok(())
    }
}

const NC: usize = 5; // residual channels
const NP: usize = 8; // parameters
const CHANNELS: [&str; NC] = [
    "swash_angle",
    "flow_a",
    "flow_b",
    "shaft_torque",
    "servo_current",
];
/// Parameters in the order of the signature matrix, with their hypothesis (fault kind).
const PARAMS: [FaultKind; NP] = [
    FaultKind::Bias(SensorField::SwashAngle),
    FaultKind::Bias(SensorField::FlowA),
    FaultKind::Bias(SensorField::FlowB),
    FaultKind::Leakage,
    FaultKind::Friction,
    FaultKind::Kt,
    FaultKind::Bias(SensorField::PressureA),
    FaultKind::Bias(SensorField::PressureB),
];
/// Drift hypotheses: (parameter index of the bias, kind).
const DRIFTS: [(usize, FaultKind); 5] = [
    (0, FaultKind::Drift(SensorField::SwashAngle)),
    (1, FaultKind::Drift(SensorField::FlowA)),
    (2, FaultKind::Drift(SensorField::FlowB)),
    (6, FaultKind::Drift(SensorField::PressureA)),
    (7, FaultKind::Drift(SensorField::PressureB)),
];
/// Blocks per batch of the long-run variance.
const BATCH: usize = 6;
/// A drift must explain this factor more than its bias (one more assumption: the change time).
const DRIFT_PENALTY: f64 = 1.25;
const NTESTS: f64 = 2.0 * NP as f64 + SensorField::ALL.len() as f64;

/// One block: the mean residual of each channel (NaN: not measured) and the mean regressors.
#[derive(Debug, Clone, Copy)]
struct Block {
    t_s: f64,
    r: [f64; NC],
    /// phi[c][p]: mean regressor of parameter p in channel c.
    phi: [[f64; NP]; NC],
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    n: [u32; NC],
    r: [f64; NC],
    phi: [[f64; NP]; NC],
    t0_s: f64,
}

/// A decision of the detector (one per isolated fault).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultDecision {
    /// The test that crossed its threshold first (a fault kind name).
    pub kind: String,
    /// Recording time of the crossing, s after the first sample.
    pub detected_at_s: f64,
    /// Stamp of the sample of the crossing, ns.
    pub detected_stamp_ns: u64,
    /// The isolated fault (a fault kind name).
    pub isolated_as: String,
    /// Recording time of the isolation, s.
    pub isolated_at_s: f64,
    /// Estimated change time, s.
    pub change_at_s: f64,
    /// The fault's estimated magnitude in `unit` (% for a relative change, SI for a bias,
    /// SI/s for a drift).
    pub estimate: f64,
    pub unit: String,
    /// The CUSUM statistic at the crossing (log-likelihood ratio).
    pub statistic: f64,
    /// Its threshold.
    pub threshold: f64,
    /// Generalised likelihood ratio of the isolated hypothesis and of the runner-up.
    pub glr: f64,
    pub glr_runner_up: f64,
}

/// One parameter tracked online: baseline after the warm-up, the estimate at the end.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackedEstimate {
    pub initial: f64,
    #[serde(rename = "final")]
    pub final_: f64,
    pub unit: String,
    /// Half-width of the 95 % interval of `final`.
    pub ci95_half: f64,
    /// The noise floor (standard deviation of a one-block estimate in healthy operation).
    pub noise_floor: f64,
    /// (t_s, estimate, 95 % half-width) every `trajectory_every_blocks` blocks.
    pub trajectory: Vec<[f64; 3]>,
}

/// What the detector reports at the end of a run (`faults` and `estimates` of the summaries).
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct FaultSummary {
    pub faults: Vec<FaultDecision>,
    pub estimates: BTreeMap<String, TrackedEstimate>,
    /// How the decisions were made.
    pub detector: DetectorInfo,
}

/// The detector's configuration and the thresholds it derived.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct DetectorInfo {
    pub false_alarm_per_hour: f64,
    pub warmup_s: f64,
    pub block_s: f64,
    pub cusum_threshold: f64,
    /// Samples a reading must repeat before a sensor is called stuck (absent: not tested).
    pub stuck_run_samples: BTreeMap<String, u64>,
    /// Healthy noise (RMS innovation) of each channel's block mean, SI.
    pub block_noise: BTreeMap<String, f64>,
    /// false until the warm-up has ended.
    pub armed: bool,
    pub blocks: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Pending {
    test: usize,
    detected_at_s: f64,
    stamp_ns: u64,
    statistic: f64,
    change_block: usize,
}

/// The detector (see the module documentation).
#[derive(Debug, Clone)]
pub struct FaultDetector {
    cfg: DetectorConfig,
    t0_ns: Option<u64>,
    acc: Acc,
    warm: Vec<Block>,
    /// Blocks since arming (innovations kept for the isolation window).
    post: Vec<Block>,
    armed: bool,
    theta0: [f64; NP],
    theta0_at_arm: [f64; NP],
    /// Mean sample interval in the warm-up, s.
    sample_dt_s: f64,
    sigma: [f64; NC],
    floor: [f64; NP],
    delta: [f64; NP],
    h: f64,
    cusum: [[f64; 2]; NP],
    /// Index in `post` of the block after the CUSUM last was 0.
    cusum_start: [[usize; 2]; NP],
    theta: [f64; NP],
    p: [[f64; NP]; NP],
    p0: [f64; NP],
    pending: Option<Pending>,
    decisions: Vec<FaultDecision>,
    new_decisions: usize,
    nominal: [f64; 3],
    trajectory: Vec<Vec<[f64; 3]>>,
    // stuck tests
    last_reading: [f64; 5],
    run: [u64; 5],
    repeats: [u64; 5],
    pairs: [u64; 5],
    stuck_n: [Option<u64>; 5],
    stuck_reported: [bool; 5],
    blocks: u64,
}

/// Every how many blocks the estimate trajectories keep a point.
pub const TRAJECTORY_EVERY_BLOCKS: u64 = 5;

impl FaultDetector {
    pub fn new(cfg: DetectorConfig) -> Result<Self, String> {
        cfg.validate()?;
        Ok(FaultDetector {
            cfg,
            t0_ns: None,
            acc: Acc::default(),
            warm: Vec::new(),
            post: Vec::new(),
            armed: false,
            theta0: [0.0; NP],
            theta0_at_arm: [0.0; NP],
            sample_dt_s: 1e-3,
            sigma: [1.0; NC],
            floor: [1.0; NP],
            delta: [0.0; NP],
            h: f64::INFINITY,
            cusum: [[0.0; 2]; NP],
            cusum_start: [[0; 2]; NP],
            theta: [0.0; NP],
            p: [[0.0; NP]; NP],
            p0: [0.0; NP],
            pending: None,
            decisions: Vec::new(),
            new_decisions: 0,
            nominal: [f64::NAN; 3],
            trajectory: vec![Vec::new(); NP],
            last_reading: [f64::NAN; 5],
            run: [0; 5],
            repeats: [0; 5],
            pairs: [0; 5],
            stuck_n: [None; 5],
            stuck_reported: [false; 5],
            blocks: 0,
        })
    }

    /// The CUSUM threshold (ln of the in-control run length each test needs), derived from the
    /// configured false-alarm rate.
    pub fn threshold(&self) -> f64 {
        let blocks_per_hour = 3600.0 / self.cfg.block_s;
        (NTESTS * blocks_per_hour / self.cfg.false_alarm_per_hour).ln()
    }

    /// Decisions made since the last call (for events as they happen).
    pub fn take_new(&mut self) -> &[FaultDecision] {
        let n = self.decisions.len();
        let from = n - self.new_decisions.min(n);
        self.new_decisions = 0;
        &self.decisions[from..]
    }

    /// All decisions so far.
    pub fn decisions(&self) -> &[FaultDecision] {
        &self.decisions
    }

    /// Feed one sample with the twin's state after it (`model`, `state`, `out` of the runner)
    /// and its residual. Cheap: the per-block work runs when a block closes.
    pub fn observe(
        &mut self,
        model: &Evdp,
        state: &State,
        out: &Outputs,
        s: &RigSample,
        res: &Residual,
    ) {
        let stamp = s.header.stamp.to_nanos();
        let t0 = *self.t0_ns.get_or_insert(stamp);
        let t_s = stamp.saturating_sub(t0) as f64 * 1e-9;
        if self.nominal[0].is_nan() {
            self.nominal = [model.e_pv, model.e_pm, model.kt];
        }
        self.stuck_tests(s, t_s, stamp);
        // regressors at the twin's state
        let d = out.displacement_m3_rev;
        let w = out.shaft_speed_rad_s;
        let mu = state.cache.mu_gap;
        let p_case = out.p_drain_pa;
        let g_a = model.pump_point(d, w, 1.0, mu[0]).flow_leak_m3_s;
        let g_b = model.pump_point(d, w, 1.0, mu[1]).flow_leak_m3_s;
        let (pa, pb) = (out.p_a_pa, out.p_b_pa);
        let dp = pa - pb;
        let mu_f = mu[0].min(mu[1]);
        let pp = model.pump_point(d, w, dp.abs(), mu_f);
        let pp0 = model.pump_point(d, w, dp.abs(), 0.0);
        let sgn_w = if w >= 0.0 { 1.0 } else { -1.0 };
        let phi_f = sgn_w * (pp.torque_loss_nm - pp0.torque_loss_nm);
        let step = 1.0e4;
        let pp1 = model.pump_point(d, w, dp.abs() + step, mu_f);
        let dloss = sgn_w * (pp1.torque_loss_nm - pp.torque_loss_nm) / step
            * if dp >= 0.0 { 1.0 } else { -1.0 };
        let dt_dpa = d / (2.0 * PI) + dloss;
        let r = [
            res.swash_angle,
            res.flow_a,
            res.flow_b,
            res.shaft_torque,
            res.servo_current,
        ];
        if self.acc.n.iter().all(|&n| n == 0) {
            self.acc.t0_s = t_s;
        }
        let mut phi = [[0.0; NP]; NC];
        phi[0][0] = 1.0;
        phi[1][1] = 1.0;
        phi[1][3] = -g_a * (pa - p_case);
        phi[1][6] = g_a;
        phi[2][2] = 1.0;
        phi[2][3] = -g_b * (pb - p_case);
        phi[2][7] = g_b;
        phi[3][4] = phi_f;
        phi[3][6] = -dt_dpa;
        phi[3][7] = dt_dpa;
        phi[4][5] = out.current_a;
        // only the non-zero entries of the signature matrix (the same sums, fewer adds)
        const NZ: [(usize, usize); 11] = [
            (0, 0),
            (1, 1),
            (1, 3),
            (1, 6),
            (2, 2),
            (2, 3),
            (2, 7),
            (3, 4),
            (3, 6),
            (3, 7),
            (4, 5),
        ];
        let mut ok = [false; NC];
        for (c, o) in ok.iter_mut().enumerate() {
            *o = r[c].is_finite();
        }
        for &(c, k) in &NZ {
            ok[c] &= phi[c][k].is_finite();
        }
        for c in 0..NC {
            if ok[c] {
                self.acc.n[c] += 1;
                self.acc.r[c] += r[c];
            }
        }
        for &(c, k) in &NZ {
            if ok[c] {
                self.acc.phi[c][k] += phi[c][k];
            }
        }
        if t_s - self.acc.t0_s >= self.cfg.block_s - 1e-9 {
            self.close_block(t_s, stamp);
        }
    }

    fn close_block(&mut self, t_s: f64, stamp: u64) {
        let a = std::mem::take(&mut self.acc);
        let mut b = Block {
            t_s,
            r: [f64::NAN; NC],
            phi: [[0.0; NP]; NC],
        };
        for c in 0..NC {
            if a.n[c] > 0 {
                let inv = 1.0 / a.n[c] as f64;
                b.r[c] = a.r[c] * inv;
                for k in 0..NP {
                    b.phi[c][k] = a.phi[c][k] * inv;
                }
            }
        }
        self.blocks += 1;
        if !self.armed {
            self.warm.push(b);
            if t_s >= self.cfg.warmup_s {
                self.arm();
            }
            return;
        }
        self.post.push(b);
        self.rls(&b);
        if self.blocks.is_multiple_of(TRAJECTORY_EVERY_BLOCKS) {
            for k in 0..NP {
                let (v, hw) = self.value_of(k, self.theta[k], self.p[k][k].max(0.0).sqrt());
                self.trajectory[k].push([t_s, v, hw]);
            }
        }
        self.cusums(&b, t_s, stamp);
    }

    /// Whitened innovation and signatures of a block: (e_c, s_c,p) with e = (r - phi theta0) / sigma.
    fn whiten(&self, b: &Block) -> ([f64; NC], [[f64; NP]; NC]) {
        let mut e = [0.0; NC];
        let mut s = [[0.0; NP]; NC];
        for c in 0..NC {
            if !b.r[c].is_finite() {
                continue;
            }
            let pred: f64 = (0..NP).map(|k| b.phi[c][k] * self.theta0[k]).sum();
            e[c] = (b.r[c] - pred) / self.sigma[c];
            for k in 0..NP {
                s[c][k] = b.phi[c][k] / self.sigma[c];
            }
        }
        (e, s)
    }

    /// End of the warm-up: baseline, noise, noise floors, thresholds.
    fn arm(&mut self) {
        let n = self.warm.len();
        // channel scales for the joint least squares: the spread of each channel's block means
        let mut scale = [1.0; NC];
        for (c, sc) in scale.iter_mut().enumerate() {
            let v: Vec<f64> = self
                .warm
                .iter()
                .map(|b| b.r[c])
                .filter(|x| x.is_finite())
                .collect();
            if v.len() > 1 {
                let m = v.iter().sum::<f64>() / v.len() as f64;
                let sd = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64)
                    .sqrt();
                *sc = if sd > 0.0 { sd } else { 1.0 };
            }
        }
        // theta0 by ridge-regularised least squares over the warm-up blocks
        let mut ata = [[0.0; NP]; NP];
        let mut atb = [0.0; NP];
        for b in &self.warm {
            for c in 0..NC {
                if !b.r[c].is_finite() {
                    continue;
                }
                let w = 1.0 / (scale[c] * scale[c]);
                for i in 0..NP {
                    atb[i] += w * b.phi[c][i] * b.r[c];
                    for j in 0..NP {
                        ata[i][j] += w * b.phi[c][i] * b.phi[c][j];
                    }
                }
            }
        }
        for (i, row) in ata.iter_mut().enumerate() {
            row[i] += 1e-6 * row[i].abs() + 1e-300;
        }
        self.theta0 = solve(ata, atb).unwrap_or([0.0; NP]);
        // per-channel noise of the innovations (small-sample inflation)
        for c in 0..NC {
            let e: Vec<f64> = self
                .warm
                .iter()
                .filter(|b| b.r[c].is_finite())
                .map(|b| b.r[c] - (0..NP).map(|k| b.phi[c][k] * self.theta0[k]).sum::<f64>())
                .collect();
            let m = e.len().max(1) as f64;
            let rms = (e.iter().map(|x| x * x).sum::<f64>() / m).sqrt();
            // the innovations of neighbouring blocks are correlated (the operating point holds
            // for several blocks, the model-form error with it): the long-run variance of
            // batch means of BATCH blocks, when larger, is the noise the CUSUM sees
            let batches: Vec<f64> = e
                .chunks_exact(BATCH)
                .map(|c| c.iter().sum::<f64>() / BATCH as f64)
                .collect();
            let lrv = if batches.len() >= 4 {
                batches.iter().map(|x| x * x).sum::<f64>() / batches.len() as f64 * BATCH as f64
            } else {
                0.0
            };
            let rms = rms.max(lrv.sqrt());
            let p_c = self
                .warm
                .first()
                .map_or(1, |b| b.phi[c].iter().filter(|v| **v != 0.0).count().max(1));
            let infl = (m / (m - p_c as f64).max(1.0)).sqrt();
            let s = rms * infl;
            self.sigma[c] = if s.is_finite() && s > 0.0 {
                s
            } else {
                f64::INFINITY
            };
        }
        // noise floor of each parameter: sd of its one-block estimate, 1/sqrt(mean |s|^2)
        for k in 0..NP {
            let mut ss = 0.0;
            for b in &self.warm {
                let (_, s) = self.whiten(b);
                ss += (0..NC).map(|c| s[c][k] * s[c][k]).sum::<f64>();
            }
            let mean = ss / n.max(1) as f64;
            self.floor[k] = if mean > 0.0 {
                1.0 / mean.sqrt()
            } else {
                f64::INFINITY
            };
            self.delta[k] = self.cfg.shift_in_noise_floors * self.floor[k];
            self.p0[k] = (10.0 * self.floor[k]).powi(2);
        }
        self.theta = self.theta0;
        self.theta0_at_arm = self.theta0;
        self.p = [[0.0; NP]; NP];
        for k in 0..NP {
            self.p[k][k] = if self.p0[k].is_finite() {
                self.p0[k]
            } else {
                0.0
            };
        }
        self.h = self.threshold();
        // stuck tests: healthy repeat probability
        let t_warm = self.warm.last().map_or(1.0, |b| b.t_s.max(1e-9));
        let samples = self.pairs.iter().copied().max().unwrap_or(0) as f64;
        if samples > 0.0 {
            self.sample_dt_s = t_warm / samples;
        }
        for i in 0..5 {
            let pairs = self.pairs[i];
            if pairs < 100 {
                continue;
            }
            let p = (self.repeats[i] as f64 + 1.0) / (pairs as f64 + 2.0);
            if p > 0.9 {
                continue;
            }
            // alpha per sample: the rate per hour shared by the tests, over the samples an hour
            let samples_per_s = pairs as f64 / t_warm;
            let a = self.cfg.false_alarm_per_hour / NTESTS / (3600.0 * samples_per_s);
            let nrun = (2.0 * a.ln() / p.ln()).ceil().max(10.0);
            self.stuck_n[i] = Some(nrun as u64);
        }
        self.armed = true;
        self.warm.clear();
        self.warm.shrink_to_fit();
    }

    fn rls(&mut self, b: &Block) {
        let lam = self.cfg.forgetting;
        for row in self.p.iter_mut() {
            for v in row.iter_mut() {
                *v /= lam;
            }
        }
        for c in 0..NC {
            if !(b.r[c].is_finite() && self.sigma[c].is_finite()) {
                continue;
            }
            let x: [f64; NP] = std::array::from_fn(|k| b.phi[c][k] / self.sigma[c]);
            if x.iter().all(|v| *v == 0.0) {
                continue;
            }
            let y = b.r[c] / self.sigma[c];
            let mut px = [0.0; NP];
            for i in 0..NP {
                px[i] = (0..NP).map(|j| self.p[i][j] * x[j]).sum();
            }
            let denom = 1.0 + (0..NP).map(|i| x[i] * px[i]).sum::<f64>();
            let err = y - (0..NP).map(|i| x[i] * self.theta[i]).sum::<f64>();
            for i in 0..NP {
                self.theta[i] += px[i] / denom * err;
            }
            for i in 0..NP {
                for j in 0..NP {
                    self.p[i][j] -= px[i] * px[j] / denom;
                }
            }
        }
        // no wind-up of unexcited directions beyond the prior
        for k in 0..NP {
            if self.p[k][k] > self.p0[k] && self.p[k][k] > 0.0 {
                let f = (self.p0[k] / self.p[k][k]).sqrt();
                for j in 0..NP {
                    self.p[k][j] *= f;
                    self.p[j][k] *= f;
                }
            }
        }
    }

    fn cusums(&mut self, b: &Block, t_s: f64, stamp: u64) {
        let (e, s) = self.whiten(b);
        let idx = self.post.len() - 1;
        for k in 0..NP {
            if !self.delta[k].is_finite() {
                continue;
            }
            let se: f64 = (0..NC).map(|c| s[c][k] * e[c]).sum();
            let ss: f64 = (0..NC).map(|c| s[c][k] * s[c][k]).sum();
            for (side, sign) in [(0, 1.0), (1, -1.0)] {
                let dl = sign * self.delta[k];
                let llr = dl * se - 0.5 * dl * dl * ss;
                let v = self.cusum[k][side] + llr;
                if v <= 0.0 {
                    self.cusum[k][side] = 0.0;
                    self.cusum_start[k][side] = idx + 1;
                } else {
                    self.cusum[k][side] = v;
                }
                if self.pending.is_none() && self.cusum[k][side] > self.h {
                    let from = self.cusum_start[k][side].min(idx);
                    self.pending = Some(Pending {
                        test: k,
                        detected_at_s: t_s,
                        stamp_ns: stamp,
                        statistic: self.cusum[k][side],
                        change_block: self.change_point(k, from),
                    });
                }
            }
        }
        if let Some(p) = self.pending {
            if idx + 1 >= p.change_block + self.cfg.isolation_blocks as usize {
                self.isolate(p, t_s);
            }
        }
    }

    /// The change time of a step along parameter `k`'s signature: the start (from block `from`
    /// of `post` on) that maximises the GLR of the blocks after it.
    fn change_point(&self, k: usize, from: usize) -> usize {
        let n = self.post.len();
        let (mut se, mut ss) = (vec![0.0; n + 1], vec![0.0; n + 1]);
        for i in (from..n).rev() {
            let (e, s) = self.whiten(&self.post[i]);
            se[i] = se[i + 1] + (0..NC).map(|c| s[c][k] * e[c]).sum::<f64>();
            ss[i] = ss[i + 1] + (0..NC).map(|c| s[c][k] * s[c][k]).sum::<f64>();
        }
        let mut best = (f64::NEG_INFINITY, from);
        for i in from..n {
            if ss[i] > 0.0 {
                let g = se[i] * se[i] / ss[i];
                if g > best.0 {
                    best = (g, i);
                }
            }
        }
        best.1
    }

    fn isolate(&mut self, p: Pending, t_s: f64) {
        let window = &self.post[p.change_block..];
        let t_change = if p.change_block > 0 {
            self.post[p.change_block - 1].t_s
        } else {
            window.first().map_or(t_s, |b| b.t_s - self.cfg.block_s)
        };
        // GLR of each hypothesis over the window: (sum s.e)^2 / sum |s|^2
        let mut scored: Vec<(f64, f64, FaultKind, usize, bool)> = Vec::new();
        let mut sums_se = [0.0; NP];
        let mut sums_ss = [0.0; NP];
        let mut drift_se = [0.0; DRIFTS.len()];
        let mut drift_ss = [0.0; DRIFTS.len()];
        for b in window {
            let (e, s) = self.whiten(b);
            let tau = b.t_s - t_change;
            for k in 0..NP {
                let se: f64 = (0..NC).map(|c| s[c][k] * e[c]).sum();
                let ss: f64 = (0..NC).map(|c| s[c][k] * s[c][k]).sum();
                sums_se[k] += se;
                sums_ss[k] += ss;
            }
            for (j, (k, _)) in DRIFTS.iter().enumerate() {
                let se: f64 = (0..NC).map(|c| s[c][*k] * tau * e[c]).sum();
                let ss: f64 = (0..NC).map(|c| (s[c][*k] * tau).powi(2)).sum();
                drift_se[j] += se;
                drift_ss[j] += ss;
            }
        }
        for k in 0..NP {
            if sums_ss[k] > 0.0 && sums_ss[k].is_finite() {
                let m = sums_se[k] / sums_ss[k];
                // wear opens the leakage gaps: a leakage that falls is not a pump fault (a
                // falling flow reading is a sensor's)
                if PARAMS[k] == FaultKind::Leakage && m < 0.0 {
                    continue;
                }
                scored.push((sums_se[k] * m, m, PARAMS[k], k, false));
            }
        }
        for (j, (k, kind)) in DRIFTS.iter().enumerate() {
            if drift_ss[j] > 0.0 && drift_ss[j].is_finite() {
                let m = drift_se[j] / drift_ss[j];
                scored.push((drift_se[j] * m / DRIFT_PENALTY, m, *kind, *k, true));
            }
        }
        scored.sort_by(|a, b| b.0.total_cmp(&a.0));
        let Some(best) = scored.first().copied() else {
            self.pending = None;
            return;
        };
        let runner_up = scored.iter().find(|x| x.2 != best.2).map_or(0.0, |x| x.0);
        let (estimate, unit) = self.magnitude_of(best.2, best.3, best.1);
        let kind = PARAMS[p.test].name();
        let isolated = best.2.name();
        if !self.decisions.iter().any(|d| d.isolated_as == isolated) {
            self.decisions.push(FaultDecision {
                kind,
                detected_at_s: p.detected_at_s,
                detected_stamp_ns: p.stamp_ns,
                isolated_as: isolated,
                isolated_at_s: t_s,
                change_at_s: t_change,
                estimate,
                unit,
                statistic: p.statistic,
                threshold: self.h,
                glr: best.0,
                glr_runner_up: runner_up,
            });
            self.new_decisions += 1;
        }
        // the fault becomes the new baseline of its parameter: the tests look for what changes next
        if !best.4 {
            self.theta0[best.3] += best.1;
        }
        self.cusum = [[0.0; 2]; NP];
        let next = self.post.len();
        self.cusum_start = [[next; 2]; NP];
        self.pending = None;
    }

    /// A parameter's value in the reported unit, with a 95 % half-width from its sd.
    fn value_of(&self, k: usize, theta: f64, sd: f64) -> (f64, f64) {
        let [e_pv, e_pm, kt] = self.nominal;
        match k {
            3 => (e_pv * (1.0 + theta), e_pv * 1.96 * sd),
            4 => (e_pm * (1.0 + theta), e_pm * 1.96 * sd),
            5 => (kt / (1.0 + theta), kt / (1.0 + theta).powi(2) * 1.96 * sd),
            _ => (theta, 1.96 * sd),
        }
    }

    /// A hypothesis's magnitude in its fault-spec unit (relative kinds in %).
    fn magnitude_of(&self, kind: FaultKind, k: usize, m: f64) -> (f64, String) {
        match kind {
            FaultKind::Leakage | FaultKind::Friction => (100.0 * m, "%".into()),
            FaultKind::Kt => {
                // relative to the baseline: Kt_rig / Kt_twin = 1 / (1 + gamma)
                let g0 = self.theta0[k];
                (100.0 * ((1.0 + g0) / (1.0 + g0 + m) - 1.0), "%".into())
            }
            _ => (m, kind.unit()),
        }
    }

    /// The summary at the end of a run.
    pub fn summary(&self) -> FaultSummary {
        let mut estimates = BTreeMap::new();
        if self.armed {
            for k in 0..NP {
                let name = match k {
                    3 => "pump.leakage_coefficient_m3".to_string(),
                    4 => "pump.friction_coefficient_m3".to_string(),
                    5 => "motor.kt".to_string(),
                    _ => PARAMS[k].name(),
                };
                let unit = match k {
                    3 | 4 => "m^3".to_string(),
                    5 => "N m/A".to_string(),
                    _ => PARAMS[k].unit(),
                };
                let (init, _) = self.value_of(k, self.initial_theta(k), 0.0);
                let (fin, hw) = self.value_of(k, self.theta[k], self.p[k][k].max(0.0).sqrt());
                let (_, floor) = self.value_of(k, 0.0, self.floor[k] / 1.96);
                estimates.insert(
                    name,
                    TrackedEstimate {
                        initial: init,
                        final_: fin,
                        unit,
                        ci95_half: hw,
                        noise_floor: floor,
                        trajectory: self.trajectory[k].clone(),
                    },
                );
            }
        }
        let mut stuck = BTreeMap::new();
        for (i, f) in SensorField::ALL.into_iter().enumerate() {
            if let Some(n) = self.stuck_n[i] {
                stuck.insert(f.name().to_string(), n);
            }
        }
        FaultSummary {
            faults: self.decisions.clone(),
            estimates,
            detector: DetectorInfo {
                false_alarm_per_hour: self.cfg.false_alarm_per_hour,
                warmup_s: self.cfg.warmup_s,
                block_s: self.cfg.block_s,
                cusum_threshold: if self.armed { self.h } else { self.threshold() },
                stuck_run_samples: stuck,
                block_noise: CHANNELS
                    .iter()
                    .zip(self.sigma)
                    .filter(|_| self.armed)
                    .map(|(n, s)| (n.to_string(), s))
                    .collect(),
                armed: self.armed,
                blocks: self.blocks,
            },
        }
    }

    /// The baseline of parameter `k` at arming (before any decision moved it).
    fn initial_theta(&self, k: usize) -> f64 {
        self.theta0_at_arm[k]
    }

    fn stuck_tests(&mut self, s: &RigSample, t_s: f64, stamp: u64) {
        let v = [
            s.swash_angle,
            s.flow_a,
            s.flow_b,
            s.pressure_a,
            s.pressure_b,
        ];
        for i in 0..5 {
            let x = v[i];
            if !x.is_finite() {
                self.run[i] = 0;
                self.last_reading[i] = x;
                continue;
            }
            let same = x == self.last_reading[i];
            if !self.armed && self.last_reading[i].is_finite() {
                self.pairs[i] += 1;
                self.repeats[i] += same as u64;
            }
            self.run[i] = if same { self.run[i] + 1 } else { 0 };
            self.last_reading[i] = x;
            if let Some(n) = self.stuck_n[i] {
                if self.armed && !self.stuck_reported[i] && self.run[i] >= n {
                    self.stuck_reported[i] = true;
                    let kind = FaultKind::Stuck(SensorField::ALL[i]);
                    self.decisions.push(FaultDecision {
                        kind: kind.name(),
                        detected_at_s: t_s,
                        detected_stamp_ns: stamp,
                        isolated_as: kind.name(),
                        isolated_at_s: t_s,
                        change_at_s: t_s - self.run[i] as f64 * self.sample_dt_s,
                        estimate: x,
                        unit: SensorField::ALL[i].unit().into(),
                        statistic: self.run[i] as f64,
                        threshold: n as f64,
                        glr: f64::NAN,
                        glr_runner_up: f64::NAN,
                    });
                    self.new_decisions += 1;
                }
            }
        }
    }
}

/// Solve a x = b by Gaussian elimination with partial pivoting (None if singular).
fn solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let piv = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-300 || !a[piv][col].is_finite() {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..N {
            let f = a[row][col] / a[col][col];
            for k in col..N {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; N];
    for i in (0..N).rev() {
        let s: f64 = (i + 1..N).map(|k| a[i][k] * x[k]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}
