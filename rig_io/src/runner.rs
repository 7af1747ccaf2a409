//! The runner: one loop shared by `replay`, `live` and the emulator's checks. Each incoming
//! [`RigSample`] advances the twin to the sample's time with the measured boundary conditions
//! (angle command, shaft speed, port pressures) and yields the twin's [`TwinPrediction`] and the
//! [`Residual`] (measured minus predicted) with alarm flags (thresholds with hysteresis).
//!
//! Boundary conditions from a sample [assumption, documented]: the load valve's set pressure is
//! the higher measured port pressure and the boost pressure the lower one; the ambient
//! temperature is a runner option (default: the first sample's case temperature).
//!
//! Which measured quantities the twin follows and which it predicts open-loop is
//! [`RunnerOptions::follow`] ([`crate::follow`]): by default it follows the shaft speed, the port
//! pressures and, through a Kalman correction of its thermal network, the case temperature (the
//! case-temperature residual is then the observer's innovation).

use crate::follow::{FollowError, FollowOptions, ThermalObserver};
use recordings::msgs::{Header, Residual, RigSample, TwinPrediction};
use serde::{Deserialize, Serialize};
use twin::model::{Evdp, Inputs, ModelError, Outputs, State};
use twin::params::ModelParams;

/// Errors of the runner.
/// The one rule for the stamps of recorded rig samples (`replay`, `calibrate`, `report`, `demo`):
/// every stamp is > 0 ns and later than the previous one (no duplicates, nothing out of order,
/// nothing sorted silently). `prev` is the previous sample's stamp; the error text says the
/// rule, the stamp and the previous one.
pub fn check_recorded_stamp(prev: Option<u64>, stamp_ns: u64) -> Result<(), String> {
    if stamp_ns == 0 {
        return Err(
            "stamp 0 ns: recorded rig samples need stamps > 0 ns, each later than the previous one"
                .to_string(),
        );
    }
    match prev {
        Some(p) if stamp_ns <= p => Err(format!(
            "stamp {stamp_ns} ns is {} the previous sample's {p} ns: recorded rig samples need stamps > 0 ns, each later than the previous one",
            if stamp_ns == p { "equal to" } else { "before" }
        )),
        _ => Ok(()),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunnerError {
    #[error("sample at t = {t_s:.6} s (stamp {stamp_ns} ns): field `{field}` is {value}, but the twin needs it ({expected})")]
    BadSample {
        field: &'static str,
        value: f64,
        t_s: f64,
        stamp_ns: u64,
        expected: &'static str,
    },
    #[error("sample stamp {stamp_ns} ns is {back_s:.6} s before the previous one; samples must be in time order")]
    TimeWentBack { stamp_ns: u64, back_s: f64 },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Follow(#[from] FollowError),
    #[error("internal: runner state not initialised")]
    NotInitialised,
}

/// One alarm threshold with hysteresis: raised when |residual| > `raise` for `debounce`
/// consecutive samples, cleared when it falls below `clear`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Threshold {
    pub raise: f64,
    pub clear: f64,
}

/// Residual alarm configuration (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AlarmConfig {
    /// Swash angle, rad (default 0.5 deg / 0.3 deg).
    pub swash_angle: Threshold,
    /// Flow at either port, m^3/s (default 2 / 1.5 L/min).
    pub flow: Threshold,
    /// Pressure at either port, Pa (0 = not checked: pressures are inputs in replay).
    pub pressure: Threshold,
    /// Servo current, A.
    pub current: Threshold,
    /// Case temperature, K.
    pub temperature: Threshold,
    /// Consecutive samples above `raise` before an alarm is raised.
    pub debounce: u32,
}

impl Default for AlarmConfig {
    fn default() -> Self {
        AlarmConfig {
            swash_angle: Threshold {
                raise: 0.5f64.to_radians(),
                clear: 0.3f64.to_radians(),
            },
            flow: Threshold {
                raise: 2.0 / 60_000.0,
                clear: 1.5 / 60_000.0,
            },
            pressure: Threshold {
                raise: 0.0,
                clear: 0.0,
            },
            current: Threshold {
                raise: 3.0,
                clear: 2.0,
            },
            temperature: Threshold {
                raise: 5.0,
                clear: 3.0,
            },
            debounce: 20,
        }
    }
}

/// Runner options.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunnerOptions {
    pub alarms: AlarmConfig,
    /// The thermal state to start from (each node's temperature and the ambient), e.g.
    /// [`Runner::thermal_state`] of a run over the samples before the first one. None: every
    /// node and the ambient at the first sample's case temperature.
    pub thermal_start: Option<ThermalState>,
    /// Which measured signals the twin follows (the `[follow]` table).
    pub follow: FollowOptions,
}

/// Node temperatures and ambient of a run (K), to start another run from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThermalState {
    /// Fluid nodes, in the order of `twin::model::FLUID_NODES`.
    pub fluid_k: [f64; 6],
    /// Solid nodes, in the order of `twin::model::SOLID_NODES`.
    pub solid_k: [f64; 3],
    pub ambient_k: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct AlarmState {
    on: bool,
    above: u32,
}

impl AlarmState {
    fn update(&mut self, r: f64, th: Threshold, debounce: u32, count: &mut u32) -> bool {
        if th.raise <= 0.0 || !r.is_finite() {
            return self.on;
        }
        let a = r.abs();
        if self.on {
            if a < th.clear {
                self.on = false;
                self.above = 0;
            }
        } else if a > th.raise {
            self.above += 1;
            if self.above >= debounce.max(1) {
                self.on = true;
                *count += 1;
            }
        } else {
            self.above = 0;
        }
        self.on
    }
}

/// One twin step; only the last one before a sample computes the outputs.
#[inline]
fn step_one(
    model: &Evdp,
    u: &Inputs,
    st: &mut State,
    last: &mut Outputs,
    target: u64,
) -> Result<(), ModelError> {
    if st.step + 1 >= target {
        model.step_into(u, st, last)
    } else {
        model.advance(u, st)
    }
}

/// Longest interval between two samples over which the runner interpolates the inputs, s.
pub const MAX_INTERPOLATION_S: f64 = 0.02;

/// Inputs a fraction `f` (0..=1) of the way from `a` to `b` (the measured boundary conditions;
/// ambient and the thermal hold flag are `b`'s).
#[inline]
fn lerp_inputs(a: &Inputs, b: &Inputs, f: f64) -> Inputs {
    let l = |x: f64, y: f64| x + (y - x) * f;
    Inputs {
        angle_cmd_rad: l(a.angle_cmd_rad, b.angle_cmd_rad),
        shaft_speed_rad_s: l(a.shaft_speed_rad_s, b.shaft_speed_rad_s),
        load_pressure_pa: l(a.load_pressure_pa, b.load_pressure_pa),
        boost_pressure_pa: l(a.boost_pressure_pa, b.boost_pressure_pa),
        ambient_k: b.ambient_k,
        hold_temperatures: b.hold_temperatures,
    }
}

/// Counters of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RunnerStats {
    pub samples: u64,
    pub steps: u64,
    pub alarms_raised: u32,
}

/// The twin beside the rig.
pub struct Runner {
    model: Evdp,
    opts: RunnerOptions,
    state: Option<State>,
    t0_ns: u64,
    last_ns: u64,
    ambient_k: f64,
    alarms: [AlarmState; 5],
    stats: RunnerStats,
    last: Outputs,
    prev_inputs: Option<Inputs>,
    observer: ThermalObserver,
    /// The first sample's shaft speed, boost and load pressure (the values of a `predict`ed one).
    held: Option<[f64; 3]>,
    /// The fault detector, fed once per answered sample (None: no fault detection).
    detector: Option<Box<crate::faults::FaultDetector>>,
}

impl Runner {
    /// A runner on the twin built from `params`.
    pub fn new(params: &ModelParams, opts: RunnerOptions) -> Result<Self, RunnerError> {
        opts.follow.validate()?;
        Ok(Runner {
            model: Evdp::new(params)?,
            opts,
            state: None,
            t0_ns: 0,
            last_ns: 0,
            ambient_k: 313.15,
            alarms: [AlarmState::default(); 5],
            stats: RunnerStats::default(),
            last: Outputs::default(),
            prev_inputs: None,
            observer: ThermalObserver::new(&opts.follow),
            held: None,
            detector: None,
        })
    }

    /// Run `detector` beside the twin: it sees every answered sample with the twin's state and
    /// residual ([`crate::faults::detector`]).
    pub fn set_fault_detector(&mut self, detector: crate::faults::FaultDetector) {
        self.detector = Some(Box::new(detector));
    }

    /// The fault detector, if one runs.
    pub fn fault_detector(&self) -> Option<&crate::faults::FaultDetector> {
        self.detector.as_deref()
    }

    /// The fault detector, if one runs (to take its new decisions).
    pub fn fault_detector_mut(&mut self) -> Option<&mut crate::faults::FaultDetector> {
        self.detector.as_deref_mut()
    }

    /// Counters so far.
    pub fn stats(&self) -> RunnerStats {
        self.stats
    }

    /// The twin's current state (after the last sample).
    pub fn state(&self) -> Option<&State> {
        self.state.as_ref()
    }

    /// The twin's thermal state after the last sample (None before the first).
    pub fn thermal_state(&self) -> Option<ThermalState> {
        self.state.as_ref().map(|st| ThermalState {
            fluid_k: st.t_fluid_k,
            solid_k: st.t_solid_k,
            ambient_k: self.ambient_k,
        })
    }

    /// Step size of the twin, s.
    pub fn dt(&self) -> f64 {
        self.model.dt
    }

    fn inputs(&self, s: &RigSample, t_s: f64, stamp_ns: u64) -> Result<Inputs, RunnerError> {
        let need = |field: &'static str, v: f64, expected: &'static str| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(RunnerError::BadSample {
                    field,
                    value: v,
                    t_s,
                    stamp_ns,
                    expected,
                })
            }
        };
        let cmd = need(
            "swash_angle_cmd",
            s.swash_angle_cmd,
            "the commanded angle drives the twin's controller",
        )?;
        let w = need(
            "shaft_speed",
            s.shaft_speed,
            "the shaft speed drives the pump",
        )?;
        let pa = need("pressure_a", s.pressure_a, "port pressures set the load")?;
        let pb = need("pressure_b", s.pressure_b, "port pressures set the load")?;
        let f = &self.opts.follow;
        let [w0, boost0, load0] = self.held.unwrap_or([w, pa.min(pb), pa.max(pb)]);
        Ok(Inputs {
            angle_cmd_rad: cmd,
            shaft_speed_rad_s: if f.shaft_speed.follows() { w } else { w0 },
            load_pressure_pa: if f.load_pressure.follows() {
                pa.max(pb)
            } else {
                load0
            },
            boost_pressure_pa: if f.boost_pressure.follows() {
                pa.min(pb)
            } else {
                boost0
            },
            ambient_k: self.ambient_k,
            hold_temperatures: false,
        })
    }

    /// The observer's correction of the thermal network from the sample's case temperature
    /// (after the twin has been advanced to the sample; the prediction stays the prior one, so
    /// the residual is the innovation).
    fn correct(&mut self, s: &RigSample) {
        if !self.opts.follow.case_temperature.follows() {
            return;
        }
        let Some(st) = self.state.as_mut() else {
            return;
        };
        let t_s = (self.last_ns - self.t0_ns) as f64 * 1e-9;
        if let Some(c) = self
            .observer
            .correction(t_s, s.case_temperature, self.last.t_fluid_k[2])
        {
            for t in st.t_fluid_k.iter_mut() {
                *t += c;
            }
            st.t_solid_k[2] += c;
        }
    }

    /// Feed one sample; returns the prediction at the sample's time and the residual.
    pub fn on_sample(&mut self, s: &RigSample) -> Result<(TwinPrediction, Residual), RunnerError> {
        let (mut pred, mut res) = (TwinPrediction::default(), Residual::default());
        self.on_sample_into(s, &mut pred, &mut res)?;
        Ok((pred, res))
    }

    /// [`Runner::on_sample`] writing into `pred` and `res` (for loops that reuse the two
    /// messages: no allocation per sample). On error both are left as they were.
    pub fn on_sample_into(
        &mut self,
        s: &RigSample,
        pred: &mut TwinPrediction,
        res: &mut Residual,
    ) -> Result<(), RunnerError> {
        self.advance(s)?;
        self.stats.samples += 1;
        self.answer_into(s, pred, res);
        if let (Some(d), Some(st)) = (self.detector.as_mut(), self.state.as_ref()) {
            d.observe(&self.model, st, &self.last, s, res);
        }
        self.correct(s);
        Ok(())
    }

    /// Advance the twin to the sample's time with its boundary conditions, without a
    /// prediction, a residual or an alarm update (for samples interpolated between recorded
    /// ones, see [`Resampler`]).
    pub fn advance(&mut self, s: &RigSample) -> Result<(), RunnerError> {
        let stamp_ns = s.header.stamp.to_nanos();
        if self.state.is_none() {
            // the twin starts before the first sample, so every sample (the first included) is
            // answered by a stepped state, and on a whole multiple of its loop schedule period
            // in Unix time, so that its controller samples at the same instants as a rig
            // controller clocked from a round epoch (the emulator's is); for another rig the
            // phase is unknown and this choice is as good as any
            let dt_ns = (self.model.dt * 1e9).round().max(1.0) as u64;
            let period_ns = dt_ns.saturating_mul(self.model.schedule_period_steps());
            let t0 = stamp_ns.saturating_sub(dt_ns);
            self.t0_ns = t0 - t0 % period_ns.max(1);
            self.last_ns = stamp_ns;
            let t_case = if s.case_temperature.is_finite() {
                s.case_temperature
            } else {
                313.15
            };
            let start = self.opts.thermal_start.unwrap_or(ThermalState {
                fluid_k: [t_case; 6],
                solid_k: [t_case; 3],
                ambient_k: t_case,
            });
            self.ambient_k = start.ambient_k;
            let inp = self.inputs(s, 0.0, stamp_ns)?;
            self.held = Some([
                inp.shaft_speed_rad_s,
                inp.boost_pressure_pa,
                inp.load_pressure_pa,
            ]);
            let st = self
                .model
                .initial_state_with_temperatures(&inp, start.fluid_k, start.solid_k);
            self.state = Some(st);
        }
        if stamp_ns < self.last_ns {
            return Err(RunnerError::TimeWentBack {
                stamp_ns,
                back_s: (self.last_ns - stamp_ns) as f64 * 1e-9,
            });
        }
        self.last_ns = stamp_ns;
        let t_s = (stamp_ns - self.t0_ns) as f64 * 1e-9;
        let inp = self.inputs(s, t_s, stamp_ns)?;
        let dt = self.model.dt;
        let Some(st) = self.state.as_mut() else {
            return Err(RunnerError::NotInitialised);
        };
        // advance until the twin's time reaches the sample's. Between two samples the inputs
        // are interpolated linearly (first-order hold from the previous sample's values to this
        // one's, each step taking the values at its end), so a 250 Hz recording of a 12.5 Hz
        // sweep drives the twin as smoothly as the rig's own command did. Across a gap longer
        // than `MAX_INTERPOLATION_S` (dropouts, a link down) nothing is known of the path:
        // the previous values hold over the first half and this sample's over the second.
        let target = (t_s / dt).round() as u64;
        let start = st.step;
        let n = target.saturating_sub(start);
        let prev = self.prev_inputs.unwrap_or(inp);
        if n as f64 * dt <= MAX_INTERPOLATION_S {
            let inv_n = 1.0 / n.max(1) as f64;
            while st.step < target {
                let f = (st.step + 1 - start) as f64 * inv_n;
                let u = lerp_inputs(&prev, &inp, f);
                step_one(&self.model, &u, st, &mut self.last, target)?;
                self.stats.steps += 1;
            }
        } else {
            let mid = start + n / 2;
            while st.step < target {
                let u = if st.step < mid { &prev } else { &inp };
                step_one(&self.model, u, st, &mut self.last, target)?;
                self.stats.steps += 1;
            }
        }
        self.prev_inputs = Some(inp);
        Ok(())
    }

    /// Prediction and residual (with alarms) at the twin's current state for sample `s`,
    /// written into `pred` and `res` (their `frame_id` strings are reused, so a loop that keeps
    /// the two messages allocates nothing per sample).
    fn answer_into(&mut self, s: &RigSample, pred: &mut TwinPrediction, res: &mut Residual) {
        let o = self.last;
        let header = |old: &mut Header| {
            let mut frame_id = std::mem::take(&mut old.frame_id);
            if frame_id != TWIN_FRAME_ID {
                frame_id.clear();
                frame_id.push_str(TWIN_FRAME_ID);
            }
            Header {
                stamp: s.header.stamp,
                frame_id,
            }
        };
        let h = header(&mut pred.header);
        *pred = prediction_from(&o, h, s.swash_angle_cmd);
        let h = header(&mut res.header);
        *res = Residual {
            header: h,
            swash_angle: s.swash_angle - pred.swash_angle,
            flow_a: s.flow_a - pred.flow_a,
            flow_b: s.flow_b - pred.flow_b,
            pressure_a: s.pressure_a - pred.pressure_a,
            pressure_b: s.pressure_b - pred.pressure_b,
            shaft_torque: s.shaft_torque - pred.shaft_torque,
            servo_current: s.servo_current - pred.servo_current,
            case_temperature: s.case_temperature - pred.case_temperature,
            ..Default::default()
        };
        let a = self.opts.alarms;
        let c = &mut self.stats.alarms_raised;
        res.alarm_swash_angle =
            self.alarms[0].update(res.swash_angle, a.swash_angle, a.debounce, c);
        let worst_flow = if res.flow_a.abs() >= res.flow_b.abs() || !res.flow_b.is_finite() {
            res.flow_a
        } else {
            res.flow_b
        };
        res.alarm_flow = self.alarms[1].update(worst_flow, a.flow, a.debounce, c);
        let worst_p = if res.pressure_a.abs() >= res.pressure_b.abs() {
            res.pressure_a
        } else {
            res.pressure_b
        };
        res.alarm_pressure = self.alarms[2].update(worst_p, a.pressure, a.debounce, c);
        res.alarm_current = self.alarms[3].update(res.servo_current, a.current, a.debounce, c);
        res.alarm_temperature =
            self.alarms[4].update(res.case_temperature, a.temperature, a.debounce, c);
        res.alarm_count = *c;
    }
}

/// `frame_id` of the twin's predictions and residuals.
pub const TWIN_FRAME_ID: &str = "evdp_twin";

/// The rig sample a fraction `u` (0..1) of the way from `a` to `b`: the angle command by
/// Catmull-Rom interpolation through the commands `p0` (before `a`), `a`, `b` and `p3` (after
/// `b`), every other field linearly. A recorded command is a sampled smooth signal; between
/// slow samples (250 Hz, say) a linear path cuts the peaks of a 20 Hz sine by 2 % and a held
/// one is a staircase, while the cubic follows it within 0.1 %.
pub fn interpolate_sample(p0: f64, a: &RigSample, b: &RigSample, p3: f64, u: f64) -> RigSample {
    let lin = |x: f64, y: f64| x + (y - x) * u;
    let (p1, p2) = (a.swash_angle_cmd, b.swash_angle_cmd);
    let (u2, u3) = (u * u, u * u * u);
    let c = 0.5
        * (2.0 * p1
            + (-p0 + p2) * u
            + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u2
            + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * u3);
    let (ta, tb) = (a.header.stamp.to_nanos(), b.header.stamp.to_nanos());
    let stamp = ta + (tb.saturating_sub(ta) as f64 * u).round() as u64;
    RigSample {
        // an interpolated sample is never recorded or published: no frame_id (no allocation)
        header: Header::new(stamp, String::new()),
        swash_angle_cmd: if c.is_finite() { c } else { lin(p1, p2) },
        swash_angle: lin(a.swash_angle, b.swash_angle),
        shaft_speed: lin(a.shaft_speed, b.shaft_speed),
        shaft_torque: lin(a.shaft_torque, b.shaft_torque),
        pressure_a: lin(a.pressure_a, b.pressure_a),
        pressure_b: lin(a.pressure_b, b.pressure_b),
        flow_a: lin(a.flow_a, b.flow_a),
        flow_b: lin(a.flow_b, b.flow_b),
        servo_current: lin(a.servo_current, b.servo_current),
        servo_speed: lin(a.servo_speed, b.servo_speed),
        case_temperature: lin(a.case_temperature, b.case_temperature),
    }
}

/// Relative tolerance on the interval before [`Resampler`] adds samples.
const RATE_TOLERANCE: f64 = 0.05;

/// Replay-side resampling of slow recordings (needs one sample of look-ahead, so it is for
/// replay, not live): recorded samples go in in order with a tag each (the recorded message,
/// say); out come, in order, the samples interpolated between recorded ones (tag `None`, to be
/// fed to [`Runner::advance`]) and the recorded ones (tag `Some`, for [`Runner::on_sample`]).
/// Intervals are split into steps of at most `1 / min_rate_hz` (5 % tolerance); intervals longer than
/// [`MAX_INTERPOLATION_S`] (gaps) are not filled. At `min_rate_hz` or faster nothing is added.
pub struct Resampler<T> {
    min_rate_hz: f64,
    /// the last three recorded samples: k-2, k-1 (already emitted) and k (pending)
    win: std::collections::VecDeque<(RigSample, Option<T>)>,
}

impl<T> Resampler<T> {
    pub fn new(min_rate_hz: f64) -> Self {
        Resampler {
            min_rate_hz,
            win: std::collections::VecDeque::with_capacity(4),
        }
    }

    /// Feed the next recorded sample; `out` receives what can be emitted now.
    pub fn push(&mut self, s: RigSample, tag: T, out: &mut Vec<(RigSample, Option<T>)>) {
        let next_cmd = s.swash_angle_cmd;
        self.win.push_back((s, Some(tag)));
        if self.win.len() >= 2 {
            self.emit_pending(Some(next_cmd), out);
        }
    }

    /// No more samples: emit the pending one.
    pub fn finish(&mut self, out: &mut Vec<(RigSample, Option<T>)>) {
        if !self.win.is_empty() {
            // the newest sample is the pending one: pretend a copy follows it
            let last_cmd = self.win.back().map(|x| x.0.swash_angle_cmd);
            self.win.push_back((
                self.win.back().map(|x| x.0.clone()).unwrap_or_default(),
                None,
            ));
            self.emit_pending(last_cmd, out);
            self.win.clear();
        }
    }

    /// Emit the interpolated samples up to the pending recorded sample (second newest in the
    /// window, whose successor's command is `p3`) and then that sample.
    fn emit_pending(&mut self, p3: Option<f64>, out: &mut Vec<(RigSample, Option<T>)>) {
        let n = self.win.len();
        let k = n - 2; // the pending sample
        if k >= 1 {
            let (a, b) = (&self.win[k - 1].0, &self.win[k].0);
            let dt_s = b
                .header
                .stamp
                .to_nanos()
                .saturating_sub(a.header.stamp.to_nanos()) as f64
                * 1e-9;
            // 5 % of tolerance, so a jittery 1 kHz rig (1.02 ms now and then) passes unchanged
            let factor = (dt_s * self.min_rate_hz / (1.0 + RATE_TOLERANCE)).ceil();
            if factor > 1.0 && dt_s <= MAX_INTERPOLATION_S {
                let p0 = if k >= 2 {
                    self.win[k - 2].0.swash_angle_cmd
                } else {
                    a.swash_angle_cmd
                };
                let p3 = p3.unwrap_or(b.swash_angle_cmd);
                let m = factor as usize;
                for j in 1..m {
                    out.push((interpolate_sample(p0, a, b, p3, j as f64 / m as f64), None));
                }
            }
        }
        // hand out the pending sample and its tag; keep its values (without the frame_id, which
        // interpolation does not use: no allocation per sample) for the next interval
        let tag = self.win[k].1.take();
        let kept = self.win[k].0.without_frame_id();
        out.push((std::mem::replace(&mut self.win[k].0, kept), tag));
        while self.win.len() > 3 {
            self.win.pop_front();
        }
    }
}

/// The twin's prediction message from one step's outputs (every state, flow, loss and
/// temperature; SI).
pub fn prediction_from(o: &Outputs, header: Header, angle_cmd_rad: f64) -> TwinPrediction {
    let pin = o.power_shaft_w + o.power_electric_w;
    TwinPrediction {
        header,
        swash_angle_cmd: angle_cmd_rad,
        swash_angle: o.angle_rad,
        shaft_speed: o.shaft_speed_rad_s,
        shaft_torque: o.shaft_torque_nm,
        pressure_a: o.p_a_pa,
        pressure_b: o.p_b_pa,
        flow_a: o.flow_a_m3_s,
        flow_b: o.flow_b_m3_s,
        servo_current: o.current_a,
        servo_speed: o.motor_speed_rad_s,
        case_temperature: o.t_fluid_k[2],
        servo_voltage: o.voltage_v,
        pressure_drain: o.p_drain_pa,
        pressure_transmission: o.p_transmission_pa,
        pressure_motor_volume: o.p_motor_volume_pa,
        flow_ideal: o.flow_ideal_m3_s,
        flow_leak: o.flow_leak_m3_s,
        temperature_port_a: o.t_fluid_k[0],
        temperature_port_b: o.t_fluid_k[1],
        temperature_drain: o.t_fluid_k[2],
        temperature_transmission: o.t_fluid_k[3],
        temperature_motor_volume: o.t_fluid_k[4],
        temperature_heat_sink: o.t_fluid_k[5],
        temperature_winding: o.t_solid_k[0],
        temperature_motor_shell: o.t_solid_k[1],
        temperature_pump_housing: o.t_solid_k[2],
        power_shaft: o.power_shaft_w,
        power_electric: o.power_electric_w,
        power_hydraulic: o.power_hydraulic_w,
        loss_copper: o.loss_copper_w,
        loss_rotor: o.loss_rotor_w,
        loss_volumetric: o.loss_volumetric_w,
        loss_mechanical: o.loss_mechanical_w,
        loss_gear: o.loss_gear_w,
        loss_screw: o.loss_screw_w,
        loss_swash: o.loss_swash_w,
        efficiency_total: if pin.abs() > 1e-9 {
            o.power_hydraulic_w / pin
        } else {
            f64::NAN
        },
        screw_force: o.screw_force_n,
        load_moment: o.load_moment_nm,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::{protocol_duties, Emulator, SensorModels, Truth, DEFAULT_EPOCH_NS};
    use twin::params::{estimate, Config};

    #[test]
    fn nominal_truth_gives_residuals_at_the_noise_level() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let truth = Truth::nominal().apply(&p, "t").expect("t");
        let sensors = SensorModels::default();
        let mut em = Emulator::new(
            &truth,
            protocol_duties("flow-angle").expect("d"),
            sensors,
            DEFAULT_EPOCH_NS,
        )
        .expect("em");
        let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
        let (mut n, mut sa, mut sf) = (0.0, 0.0, 0.0);
        let (mut last_cmd, mut since) = (f64::NAN, 0u32);
        while let Some(e) = em.next_sample().expect("s") {
            let (_, res) = r.on_sample(&e.sample).expect("runner");
            // steady state: 0.4 s after the last set-point change (transients differ by the
            // rig's 1 ms sampling of the command, not by the model)
            since = if e.sample.swash_angle_cmd == last_cmd {
                since + 1
            } else {
                0
            };
            last_cmd = e.sample.swash_angle_cmd;
            if since > 400 {
                n += 1.0;
                sa += res.swash_angle * res.swash_angle;
                sf += res.flow_a * res.flow_a;
            }
        }
        assert!(n > 5000.0);
        let (rms_a, rms_f) = ((sa / n).sqrt(), (sf / n).sqrt());
        // noise: angle 0.005 deg + quantisation; flow 0.05 L/min (the pressure noise fed back as
        // load adds a little flow through the leakage and compressibility)
        assert!(
            rms_a < 2.5 * sensors.swash_angle.noise_sd,
            "angle residual rms {} deg",
            rms_a.to_degrees()
        );
        assert!(
            rms_f < 3.0 * sensors.flow.noise_sd,
            "flow residual rms {} L/min",
            rms_f * 60_000.0
        );
        assert_eq!(r.stats().alarms_raised, 0);
    }

    /// Angle residual RMS after the first second of a 9 +- 2.5 deg sine at `freq_hz`, rig
    /// sampled at `rate_hz`, true parameters = nominal, ideal sensors.
    fn sine_angle_residual_rms_deg(freq_hz: f64, rate_hz: f64) -> f64 {
        sine_angle_residual_rms_deg_with(freq_hz, rate_hz, None)
    }

    fn sine_angle_residual_rms_deg_with(
        freq_hz: f64,
        rate_hz: f64,
        resample_hz: Option<f64>,
    ) -> f64 {
        // The drive's voltage limit is reached on this sine at 20.5 Hz: saturation with
        // conditional-integration anti-windup is discontinuous, so there the residual measures
        // how a tiny input difference is amplified (it moved from 0.013 to 0.024 deg when the
        // twin's start moved by one ms), not the input path. These tests measure the input path,
        // so the limits are lifted out of the way (on plant and twin alike).
        let mut p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        for name in ["controller.current_limit_a", "controller.voltage_limit_v"] {
            let v = p.get(name).expect("limit");
            p.set(name, 100.0 * v, "test: out of the way").expect("set");
        }
        let duty = twin::duty::DutyCycle::from_toml_str(
            &format!(
                "name = \"sine\"\nlabel = \"test\"\ndescription = \"test\"\n\
                 initial_temperature_degc = 40.0\nhold_temperatures = true\n\
                 load_pressure_mpa = 3.5\nshaft_speed_rpm = 7000.0\nboost_pressure_mpa = 0.5\n\
                 ambient_temperature_degc = 40.0\nangle = [{{ kind = \"stepped_sine\", \
                 mean_deg = 9.0, amplitude_deg = 2.5, freq_hz = [{freq_hz}], \
                 settle_periods = 0, estimate_periods = {} }}]\n",
                (2.0 * freq_hz).ceil()
            ),
            "test",
        )
        .expect("duty");
        let truth = Truth::nominal().apply(&p, "t").expect("t");
        let sensors = SensorModels {
            rate_hz,
            latency_s: 0.0,
            ..SensorModels::default()
        }
        .ideal();
        let mut em = Emulator::new(&truth, vec![duty], sensors, DEFAULT_EPOCH_NS).expect("em");
        let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
        let (mut n, mut s2) = (0.0, 0.0);
        let mut rs = Resampler::new(resample_hz.unwrap_or(0.0));
        let mut out = Vec::new();
        let mut done = false;
        while !done {
            out.clear();
            match em.next_sample().expect("s") {
                Some(e) => rs.push(e.sample, (), &mut out),
                None => {
                    rs.finish(&mut out);
                    done = true;
                }
            }
            for (smp, tag) in out.drain(..) {
                if tag.is_none() {
                    r.advance(&smp).expect("advance");
                    continue;
                }
                let (_, res) = r.on_sample(&smp).expect("runner");
                if smp.header.stamp.to_nanos() > DEFAULT_EPOCH_NS + 1_000_000_000 {
                    n += 1.0;
                    s2 += res.swash_angle * res.swash_angle;
                }
            }
        }
        assert!(n > 10.0, "only {n} samples after 1 s");
        (s2 / n).sqrt().to_degrees()
    }

    #[test]
    fn slow_sample_rates_are_interpolated_not_held() {
        // A command held between samples (even with the hold centred) is a staircase: at
        // 250 Hz a 12.5 Hz, 2.5 deg sine moves up to 0.8 deg between two samples. The linear
        // interpolation follows the rig's own (10 kHz) command closely.
        // Measured (drive limits lifted, see the helper): 12.5 Hz 0.0009 / 0.016 deg RMS at
        // 1 kHz / 250 Hz (held, before the interpolation: 0.061 / 0.26); 20.5 Hz 0.0021 / 0.038.
        let (a, b) = (
            sine_angle_residual_rms_deg(12.5, 1000.0),
            sine_angle_residual_rms_deg(12.5, 250.0),
        );
        assert!(
            a < 0.005 && b < 0.03,
            "12.5 Hz: {a} / {b} deg RMS at 1 kHz / 250 Hz"
        );
        let (a, b) = (
            sine_angle_residual_rms_deg(20.5, 1000.0),
            sine_angle_residual_rms_deg(20.5, 250.0),
        );
        assert!(
            a < 0.005 && b < 0.05,
            "20.5 Hz: {a} / {b} deg RMS at 1 kHz / 250 Hz"
        );
    }

    #[test]
    fn resampled_250_hz_replay_comes_within_twice_of_1_khz() {
        // the cubic command between 250 Hz samples (replay only: one sample of look-ahead).
        // Measured: 12.5 Hz 0.0016, 20.5 Hz 0.0041 deg RMS (against 0.0009 / 0.0021 at 1 kHz
        // and 0.016 / 0.038 linear at 250 Hz)
        for (f, limit) in [(12.5, 0.005), (20.5, 0.008)] {
            let rms = sine_angle_residual_rms_deg_with(f, 250.0, Some(1000.0));
            assert!(rms < limit, "{f} Hz at 250 Hz resampled: {rms} deg RMS");
            let at_1khz = sine_angle_residual_rms_deg(f, 1000.0);
            assert!(
                rms < 2.2 * at_1khz,
                "{f} Hz: {rms} deg RMS resampled from 250 Hz, {at_1khz} at 1 kHz"
            );
        }
    }

    fn sample_at(t_ns: u64, cmd: f64) -> RigSample {
        RigSample {
            header: Header::new(t_ns, "rig"),
            swash_angle_cmd: cmd,
            swash_angle: cmd,
            shaft_speed: 700.0 + (t_ns % 1000) as f64,
            ..Default::default()
        }
    }

    #[test]
    fn resampler_streams_what_a_batch_interpolation_gives() {
        // against the same interpolation done over the whole list at once (clamped ends)
        let samples: Vec<RigSample> = (0..9u64)
            .map(|k| sample_at(k * 4_000_000, (k as f64 * 0.7).sin()))
            .collect();
        let n = samples.len() as isize;
        let cmd = |i: isize| samples[i.clamp(0, n - 1) as usize].swash_angle_cmd;
        let mut want = vec![(samples[0].clone(), Some(0usize))];
        for k in 1..samples.len() {
            let (a, b) = (&samples[k - 1], &samples[k]);
            for j in 1..4 {
                let (p0, p3) = (cmd(k as isize - 2), cmd(k as isize + 1));
                want.push((interpolate_sample(p0, a, b, p3, j as f64 / 4.0), None));
            }
            want.push((samples[k].clone(), Some(k)));
        }
        let mut rs = Resampler::new(1000.0);
        let mut got = Vec::new();
        for (k, s) in samples.iter().enumerate() {
            rs.push(s.clone(), k, &mut got);
        }
        rs.finish(&mut got);
        assert_eq!(got, want);
        // stamps strictly increase; the first interpolated sample is a quarter interval on
        assert!(got
            .windows(2)
            .all(|w| w[0].0.header.stamp.to_nanos() < w[1].0.header.stamp.to_nanos()));
        assert_eq!(got[2].0.header.stamp.to_nanos(), 2_000_000);
    }

    #[test]
    fn resampler_passes_fast_recordings_and_gaps_through() {
        let mut rs = Resampler::new(1000.0);
        let mut got = Vec::new();
        // 1 kHz with jitter, then a 50 ms gap (longer than MAX_INTERPOLATION_S), then 1 kHz
        let t = [0u64, 1_000_000, 2_040_000, 52_040_000, 53_030_000];
        for (k, &ns) in t.iter().enumerate() {
            rs.push(sample_at(ns, 0.1), k, &mut got);
        }
        rs.finish(&mut got);
        let tags: Vec<Option<usize>> = got.iter().map(|x| x.1).collect();
        assert_eq!(tags, vec![Some(0), Some(1), Some(2), Some(3), Some(4)]);
    }

    #[test]
    fn controller_clock_is_aligned_to_unix_time() {
        // the twin's loops sample on whole multiples of their schedule period (2 ms at the
        // default 10/5/2 kHz loops, 5 kHz mechanical and 500 Hz thermal clocks) in Unix time,
        // wherever the first sample falls
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        for first_ns in [
            DEFAULT_EPOCH_NS,
            DEFAULT_EPOCH_NS + 4_000_000,
            1_000_000_123_456_789,
        ] {
            let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
            let s = RigSample {
                header: Header::new(first_ns, "rig"),
                swash_angle_cmd: 0.1,
                swash_angle: 0.1,
                shaft_speed: 733.0,
                pressure_a: 3.5e6,
                pressure_b: 0.5e6,
                case_temperature: 313.0,
                ..Default::default()
            };
            r.on_sample(&s).expect("sample");
            let st = r.state().expect("state");
            // the sample's time is rounded to whole steps from the start
            // (lcm of 1, 2 and 5 steps for the loops, 2 for the mechanics, 20 for the thermal
            // network = 20 steps of 100 us)
            let off = (first_ns - st.step * 100_000) % 2_000_000;
            assert!(
                off <= 50_000 || off >= 1_950_000,
                "first sample {first_ns}: twin started {off} ns after a whole 2 ms"
            );
            assert!(st.step >= 1 && st.step <= 20, "{} steps", st.step);
        }
    }

    #[test]
    fn perturbed_truth_raises_the_flow_residual() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let truth = Truth::default().apply(&p, "t").expect("t");
        let mut em = Emulator::new(
            &truth,
            protocol_duties("flow-pressure").expect("d"),
            SensorModels::default(),
            0,
        )
        .expect("em");
        let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
        let mut worst: f64 = 0.0;
        while let Some(e) = em.next_sample().expect("s") {
            let (_, res) = r.on_sample(&e.sample).expect("runner");
            worst = worst.max(res.flow_a.abs());
        }
        // +30 % leakage at 21 MPa: about 0.3 x 5 % of full flow = 0.75 L/min at least
        assert!(
            worst * 60_000.0 > 0.5,
            "worst flow residual {} L/min",
            worst * 60_000.0
        );
    }

    /// Replay of 40 s of the flow-angle protocol emulated with the `bench` variant (the bench
    /// holds the oil at 40 degC; nominal parameters): (RMS and max |case temperature residual|
    /// after 5 s in K, flow residual RMS in m^3/s, the twin's last predicted case temperature).
    fn bench_replay(follow: crate::follow::FollowOptions) -> (f64, f64, f64, f64) {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let truth = Truth {
            variant: crate::variant::Variant::named("bench").expect("bench"),
            ..Truth::nominal()
        };
        let tp = truth.apply(&p, "t").expect("t");
        let mut em = Emulator::for_truth(
            &truth,
            &tp,
            protocol_duties("flow-angle").expect("d"),
            DEFAULT_EPOCH_NS,
        )
        .expect("em");
        let opts = RunnerOptions {
            follow,
            ..RunnerOptions::default()
        };
        let mut r = Runner::new(&p, opts).expect("runner");
        let (mut n, mut st2, mut worst, mut sf2, mut last) = (0.0, 0.0, 0.0f64, 0.0, 0.0);
        while let Some(e) = em.next_sample().expect("s") {
            let t = em.time_s();
            if t > 40.0 {
                break;
            }
            let (pred, res) = r.on_sample(&e.sample).expect("runner");
            last = pred.case_temperature;
            if t > 5.0 {
                n += 1.0;
                st2 += res.case_temperature * res.case_temperature;
                worst = worst.max(res.case_temperature.abs());
                sf2 += res.flow_a * res.flow_a;
            }
        }
        ((st2 / n).sqrt(), worst, (sf2 / n).sqrt(), last)
    }

    #[test]
    fn followed_case_temperature_stays_with_a_bench_held_oil() {
        use crate::follow::{FollowMode, FollowOptions};
        let (rms_f, worst_f, flow_f, last_f) = bench_replay(FollowOptions::default());
        let (rms_p, worst_p, flow_p, last_p) = bench_replay(FollowOptions {
            case_temperature: FollowMode::Predict,
            ..FollowOptions::default()
        });
        eprintln!(
            "follow: case residual rms {rms_f:.4} K max {worst_f:.4} K, flow rms {:.4} L/min,              last {:.2} degC; predict: rms {rms_p:.3} K max {worst_p:.3} K, flow rms {:.4}              L/min, last {:.2} degC",
            flow_f * 60_000.0,
            last_f - 273.15,
            flow_p * 60_000.0,
            last_p - 273.15
        );
        // followed: the innovation is the sensor noise (0.05 K sd)
        assert!(
            rms_f < 2.0 * 0.05 && worst_f < 8.0 * 0.05,
            "{rms_f} / {worst_f} K"
        );
        assert!(
            (last_f - 313.15).abs() < 1.0,
            "followed: {} degC",
            last_f - 273.15
        );
        // open loop: the twin's oil climbs away from the bench's 40 degC
        assert!(worst_p > 5.0, "predicted: max {worst_p} K");
        assert!(
            flow_f < flow_p,
            "flow rms {flow_f} (follow) vs {flow_p} (predict)"
        );
    }

    #[test]
    fn nan_required_field_is_a_named_error() {
        let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
        let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
        let s = RigSample {
            swash_angle_cmd: 0.1,
            shaft_speed: 733.0,
            pressure_a: f64::NAN,
            pressure_b: 0.5e6,
            case_temperature: 313.0,
            ..Default::default()
        };
        let e = r.on_sample(&s).expect_err("nan").to_string();
        assert!(e.contains("pressure_a") && e.contains("NaN"), "{e}");
    }

    #[test]
    fn alarm_hysteresis() {
        let mut a = AlarmState::default();
        let th = Threshold {
            raise: 1.0,
            clear: 0.5,
        };
        let mut c = 0;
        assert!(!a.update(2.0, th, 2, &mut c));
        assert!(a.update(2.0, th, 2, &mut c));
        assert!(
            a.update(0.8, th, 2, &mut c),
            "stays on between clear and raise"
        );
        assert!(!a.update(0.4, th, 2, &mut c));
        assert_eq!(c, 1);
    }
}
