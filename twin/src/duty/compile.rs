//! Validation of the raw form (ranges, units, channel lengths) and its compilation into
//! tracks, windows, set points and the stepped-sine table.

use super::raw::{AngleSeg, Dwell, PressureSeg, RawSegs, SpeedSeg, SweepLaw, TemperatureSeg};
use super::track::{chirp_phase, Piece, Shape, Track};
use super::{
    DutyError, FrequencyStep, SetPoint, SteppedSineInfo, Window, DEG, LENGTH_TOLERANCE_S,
    MAX_COMMAND_DEG, MAX_CYCLE_S, MAX_FREQ_HZ, MAX_PRESSURE_MPA, MAX_SPEED_RPM, MPA, RPM,
    TEMPERATURE_RANGE_DEGC, ZERO_CELSIUS_K,
};
use serde::Deserialize;
use std::f64::consts::PI;
use toml::Spanned;

#[derive(Clone, Copy)]
pub(super) enum Lim {
    Open,
    Incl(f64),
    Excl(f64),
}

/// A physical quantity as written in the TOML file.
pub(super) struct Qty {
    pub(super) unit: &'static str,
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) scale: f64,
    pub(super) offset: f64,
}

pub(super) const ANGLE: Qty = Qty {
    unit: "deg",
    lo: -MAX_COMMAND_DEG,
    hi: MAX_COMMAND_DEG,
    scale: DEG,
    offset: 0.0,
};
pub(super) const PRESSURE: Qty = Qty {
    unit: "MPa",
    lo: 0.0,
    hi: MAX_PRESSURE_MPA,
    scale: MPA,
    offset: 0.0,
};
pub(super) const SPEED: Qty = Qty {
    unit: "rpm",
    lo: 0.0,
    hi: MAX_SPEED_RPM,
    scale: RPM,
    offset: 0.0,
};
pub(super) const TEMPERATURE: Qty = Qty {
    unit: "degC",
    lo: TEMPERATURE_RANGE_DEGC.0,
    hi: TEMPERATURE_RANGE_DEGC.1,
    scale: 1.0,
    offset: ZERO_CELSIUS_K,
};

pub(super) fn bound_text(lo: Lim, hi: Lim, unit: &str) -> String {
    let lo_s = match lo {
        Lim::Open => None,
        Lim::Incl(v) => Some(format!(">= {v} {unit}")),
        Lim::Excl(v) => Some(format!("> {v} {unit}")),
    };
    let hi_s = match hi {
        Lim::Open => None,
        Lim::Incl(v) => Some(format!("<= {v} {unit}")),
        Lim::Excl(v) => Some(format!("< {v} {unit}")),
    };
    match (lo_s, hi_s) {
        (Some(a), Some(b)) => format!("{a} and {b}"),
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => String::new(),
    }
}

pub(super) struct Ctx<'a> {
    pub(super) origin: &'a str,
    pub(super) text: &'a str,
}

impl Ctx<'_> {
    pub(super) fn line(&self, offset: usize) -> Option<usize> {
        let bytes = self.text.as_bytes();
        let end = offset.min(bytes.len());
        Some(bytes[..end].iter().filter(|&&b| b == b'\n').count() + 1)
    }

    pub(super) fn structure(
        &self,
        path: &str,
        line: Option<usize>,
        message: impl Into<String>,
    ) -> DutyError {
        DutyError::Structure {
            origin: self.origin.to_string(),
            path: path.to_string(),
            line,
            message: message.into(),
        }
    }

    pub(super) fn value_err(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
        unit: &str,
        expected: impl Into<String>,
    ) -> DutyError {
        DutyError::Value {
            origin: self.origin.to_string(),
            path: path.to_string(),
            line,
            value,
            unit: unit.to_string(),
            expected: expected.into(),
        }
    }

    /// Check `value` against the limits; return it unchanged.
    pub(super) fn num(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
        unit: &str,
        lo: Lim,
        hi: Lim,
    ) -> Result<f64, DutyError> {
        let bounds = bound_text(lo, hi, unit);
        if !value.is_finite() {
            let expected = if bounds.is_empty() {
                format!("a finite number of {unit}")
            } else {
                format!("a finite number {bounds}")
            };
            return Err(self.value_err(path, line, value, unit, expected));
        }
        let lo_ok = match lo {
            Lim::Open => true,
            Lim::Incl(v) => value >= v,
            Lim::Excl(v) => value > v,
        };
        let hi_ok = match hi {
            Lim::Open => true,
            Lim::Incl(v) => value <= v,
            Lim::Excl(v) => value < v,
        };
        if lo_ok && hi_ok {
            Ok(value)
        } else {
            Err(self.value_err(path, line, value, unit, bounds))
        }
    }

    /// Check a quantity in file units and return it in SI.
    pub(super) fn qty(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
        q: &Qty,
    ) -> Result<f64, DutyError> {
        let v = self.num(path, line, value, q.unit, Lim::Incl(q.lo), Lim::Incl(q.hi))?;
        Ok(v * q.scale + q.offset)
    }

    pub(super) fn duration(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
    ) -> Result<f64, DutyError> {
        self.num(
            path,
            line,
            value,
            "s",
            Lim::Excl(0.0),
            Lim::Incl(MAX_CYCLE_S),
        )
    }

    pub(super) fn freq(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
    ) -> Result<f64, DutyError> {
        self.num(
            path,
            line,
            value,
            "Hz",
            Lim::Excl(0.0),
            Lim::Incl(MAX_FREQ_HZ),
        )
    }

    pub(super) fn phase_rad(
        &self,
        path: &str,
        line: Option<usize>,
        value: f64,
    ) -> Result<f64, DutyError> {
        Ok(self.num(path, line, value, "deg", Lim::Open, Lim::Open)? * DEG)
    }

    /// Mean and amplitude of a wave (deg in the file), returned in rad.
    pub(super) fn wave(
        &self,
        path: &str,
        line: Option<usize>,
        mean_deg: f64,
        amplitude_deg: f64,
    ) -> Result<(f64, f64), DutyError> {
        let mean = self.qty(&format!("{path}.mean_deg"), line, mean_deg, &ANGLE)?;
        let amp_path = format!("{path}.amplitude_deg");
        let amp = self.num(
            &amp_path,
            line,
            amplitude_deg,
            "deg",
            Lim::Incl(0.0),
            Lim::Open,
        )?;
        let room = MAX_COMMAND_DEG - mean_deg.abs();
        if amp > room {
            return Err(self.value_err(
                &amp_path,
                line,
                amplitude_deg,
                "deg",
                format!(
                    "<= {room} deg so that |mean_deg| + amplitude_deg <= {MAX_COMMAND_DEG} deg"
                ),
            ));
        }
        Ok((mean, amp * DEG))
    }

    /// Check that a wave's phase stays finite over the segment (huge durations × frequency).
    pub(super) fn finite_phase(
        &self,
        path: &str,
        line: Option<usize>,
        phase: f64,
    ) -> Result<(), DutyError> {
        if phase.is_finite() {
            Ok(())
        } else {
            Err(self.structure(
                path,
                line,
                "the wave's phase overflows over this duration: shorten duration_s or lower the frequency",
            ))
        }
    }

    pub(super) fn dwells(
        &self,
        path: &str,
        line: Option<usize>,
        n: usize,
        dwell: &Dwell,
    ) -> Result<Vec<f64>, DutyError> {
        match dwell {
            Dwell::Each(d) => {
                let d = self.duration(&format!("{path}.dwell_s"), line, *d)?;
                Ok(vec![d; n])
            }
            Dwell::List(list) => {
                if list.len() != n {
                    return Err(self.structure(
                        &format!("{path}.dwell_s"),
                        line,
                        format!(
                            "has {} entries but there are {n} levels: give one dwell per level, or a single number",
                            list.len()
                        ),
                    ));
                }
                list.iter()
                    .enumerate()
                    .map(|(k, &d)| self.duration(&format!("{path}.dwell_s[{k}]"), line, d))
                    .collect()
            }
        }
    }
}

/// One piece before its start time is known.
pub(super) struct Spec {
    pub(super) dur: f64,
    pub(super) shape: Shape,
    pub(super) kind: &'static str,
    pub(super) path: String,
    pub(super) periods: Option<(u32, u32)>,
}

pub(super) fn spec(dur: f64, shape: Shape, kind: &'static str, path: &str) -> Spec {
    Spec {
        dur,
        shape,
        kind,
        path: path.to_string(),
        periods: None,
    }
}

pub(super) fn steps(
    ctx: &Ctx,
    path: &str,
    line: Option<usize>,
    levels_key: &str,
    levels: &[f64],
    dwell: &Dwell,
    q: &Qty,
) -> Result<Vec<Spec>, DutyError> {
    if levels.is_empty() {
        return Err(ctx.structure(
            &format!("{path}.{levels_key}"),
            line,
            "is empty: give at least one level",
        ));
    }
    let dwells = ctx.dwells(path, line, levels.len(), dwell)?;
    levels
        .iter()
        .zip(dwells)
        .enumerate()
        .map(|(k, (&v, d))| {
            let p = format!("{path}.{levels_key}[{k}]");
            let v = ctx.qty(&p, line, v, q)?;
            Ok(spec(d, Shape::Const(v), "steps", &p))
        })
        .collect()
}

/// A channel's segments, turned into pieces.
pub(super) trait SegKind: for<'de> Deserialize<'de> {
    fn expand(self, ctx: &Ctx, path: &str, line: Option<usize>) -> Result<Vec<Spec>, DutyError>;
}

impl SegKind for AngleSeg {
    fn expand(self, ctx: &Ctx, path: &str, line: Option<usize>) -> Result<Vec<Spec>, DutyError> {
        let dur = |d: f64| ctx.duration(&format!("{path}.duration_s"), line, d);
        Ok(match self {
            AngleSeg::Constant {
                duration_s,
                angle_deg,
            } => {
                let d = dur(duration_s)?;
                let v = ctx.qty(&format!("{path}.angle_deg"), line, angle_deg, &ANGLE)?;
                vec![spec(d, Shape::Const(v), "constant", path)]
            }
            AngleSeg::Ramp {
                duration_s,
                from_deg,
                to_deg,
            } => {
                let d = dur(duration_s)?;
                let from = ctx.qty(&format!("{path}.from_deg"), line, from_deg, &ANGLE)?;
                let to = ctx.qty(&format!("{path}.to_deg"), line, to_deg, &ANGLE)?;
                vec![spec(d, Shape::Ramp { from, to }, "ramp", path)]
            }
            AngleSeg::Sine {
                duration_s,
                mean_deg,
                amplitude_deg,
                freq_hz,
                phase_deg,
            } => {
                let d = dur(duration_s)?;
                let (mean, amp) = ctx.wave(path, line, mean_deg, amplitude_deg)?;
                let freq = ctx.freq(&format!("{path}.freq_hz"), line, freq_hz)?;
                let phase_rad = ctx.phase_rad(&format!("{path}.phase_deg"), line, phase_deg)?;
                ctx.finite_phase(path, line, 2.0 * PI * freq * d + phase_rad)?;
                let shape = Shape::Sine {
                    mean,
                    amp,
                    freq,
                    phase_rad,
                };
                vec![spec(d, shape, "sine", path)]
            }
            AngleSeg::Square {
                duration_s,
                mean_deg,
                amplitude_deg,
                freq_hz,
                phase_deg,
            } => {
                let d = dur(duration_s)?;
                let (mean, amp) = ctx.wave(path, line, mean_deg, amplitude_deg)?;
                let freq = ctx.freq(&format!("{path}.freq_hz"), line, freq_hz)?;
                let phase_rad = ctx.phase_rad(&format!("{path}.phase_deg"), line, phase_deg)?;
                let phase_cycles = phase_rad / (2.0 * PI);
                ctx.finite_phase(path, line, freq * d + phase_cycles)?;
                let shape = Shape::Square {
                    mean,
                    amp,
                    freq,
                    phase_cycles,
                };
                vec![spec(d, shape, "square", path)]
            }
            AngleSeg::SweptSine {
                duration_s,
                mean_deg,
                amplitude_deg,
                f0_hz,
                f1_hz,
                law,
                phase_deg,
            } => {
                let d = dur(duration_s)?;
                let (mean, amp) = ctx.wave(path, line, mean_deg, amplitude_deg)?;
                let f0 = ctx.freq(&format!("{path}.f0_hz"), line, f0_hz)?;
                let f1 = ctx.freq(&format!("{path}.f1_hz"), line, f1_hz)?;
                let phase_rad = ctx.phase_rad(&format!("{path}.phase_deg"), line, phase_deg)?;
                let log = matches!(law, SweepLaw::Log);
                ctx.finite_phase(path, line, chirp_phase(f0, f1, log, d, d) + phase_rad)?;
                let shape = Shape::Chirp {
                    mean,
                    amp,
                    f0,
                    f1,
                    log,
                    phase_rad,
                };
                vec![spec(d, shape, "swept_sine", path)]
            }
            AngleSeg::Steps {
                levels_deg,
                dwell_s,
            } => steps(ctx, path, line, "levels_deg", &levels_deg, &dwell_s, &ANGLE)?,
            AngleSeg::SteppedSine {
                mean_deg,
                amplitude_deg,
                freq_hz,
                settle_periods,
                estimate_periods,
            } => {
                let (mean, amp) = ctx.wave(path, line, mean_deg, amplitude_deg)?;
                if freq_hz.is_empty() {
                    return Err(ctx.structure(
                        &format!("{path}.freq_hz"),
                        line,
                        "is empty: give at least one frequency",
                    ));
                }
                if estimate_periods == 0 {
                    return Err(ctx.value_err(
                        &format!("{path}.estimate_periods"),
                        line,
                        0.0,
                        "periods",
                        ">= 1",
                    ));
                }
                let periods = f64::from(settle_periods) + f64::from(estimate_periods);
                let mut out = Vec::with_capacity(freq_hz.len());
                for (k, &f) in freq_hz.iter().enumerate() {
                    let p = format!("{path}.freq_hz[{k}]");
                    let freq = ctx.freq(&p, line, f)?;
                    let d = periods / freq;
                    if !(d.is_finite() && d > 0.0) {
                        return Err(ctx.structure(
                            &p,
                            line,
                            format!("{f} Hz with {periods} periods gives a non-finite duration"),
                        ));
                    }
                    if d > MAX_CYCLE_S {
                        return Err(ctx.value_err(
                            &p,
                            line,
                            f,
                            "Hz",
                            format!(
                                "a frequency whose {periods} periods last at most {MAX_CYCLE_S} s (>= {} Hz; {f} Hz lasts {d} s)",
                                periods / MAX_CYCLE_S
                            ),
                        ));
                    }
                    ctx.finite_phase(&p, line, 2.0 * PI * freq * d)?;
                    let shape = Shape::Sine {
                        mean,
                        amp,
                        freq,
                        phase_rad: 0.0,
                    };
                    let mut s = spec(d, shape, "stepped_sine", &p);
                    s.periods = Some((settle_periods, estimate_periods));
                    out.push(s);
                }
                out
            }
        })
    }
}

impl SegKind for PressureSeg {
    fn expand(self, ctx: &Ctx, path: &str, line: Option<usize>) -> Result<Vec<Spec>, DutyError> {
        let dur = |d: f64| ctx.duration(&format!("{path}.duration_s"), line, d);
        Ok(match self {
            PressureSeg::Constant {
                duration_s,
                pressure_mpa,
            } => {
                let d = dur(duration_s)?;
                let v = ctx.qty(
                    &format!("{path}.pressure_mpa"),
                    line,
                    pressure_mpa,
                    &PRESSURE,
                )?;
                vec![spec(d, Shape::Const(v), "constant", path)]
            }
            PressureSeg::Ramp {
                duration_s,
                from_mpa,
                to_mpa,
            } => {
                let d = dur(duration_s)?;
                let from = ctx.qty(&format!("{path}.from_mpa"), line, from_mpa, &PRESSURE)?;
                let to = ctx.qty(&format!("{path}.to_mpa"), line, to_mpa, &PRESSURE)?;
                vec![spec(d, Shape::Ramp { from, to }, "ramp", path)]
            }
            PressureSeg::Steps {
                levels_mpa,
                dwell_s,
            } => steps(
                ctx,
                path,
                line,
                "levels_mpa",
                &levels_mpa,
                &dwell_s,
                &PRESSURE,
            )?,
        })
    }
}

impl SegKind for SpeedSeg {
    fn expand(self, ctx: &Ctx, path: &str, line: Option<usize>) -> Result<Vec<Spec>, DutyError> {
        let dur = |d: f64| ctx.duration(&format!("{path}.duration_s"), line, d);
        Ok(match self {
            SpeedSeg::Constant {
                duration_s,
                speed_rpm,
            } => {
                let d = dur(duration_s)?;
                let v = ctx.qty(&format!("{path}.speed_rpm"), line, speed_rpm, &SPEED)?;
                vec![spec(d, Shape::Const(v), "constant", path)]
            }
            SpeedSeg::Ramp {
                duration_s,
                from_rpm,
                to_rpm,
            } => {
                let d = dur(duration_s)?;
                let from = ctx.qty(&format!("{path}.from_rpm"), line, from_rpm, &SPEED)?;
                let to = ctx.qty(&format!("{path}.to_rpm"), line, to_rpm, &SPEED)?;
                vec![spec(d, Shape::Ramp { from, to }, "ramp", path)]
            }
        })
    }
}

impl SegKind for TemperatureSeg {
    fn expand(self, ctx: &Ctx, path: &str, line: Option<usize>) -> Result<Vec<Spec>, DutyError> {
        let dur = |d: f64| ctx.duration(&format!("{path}.duration_s"), line, d);
        Ok(match self {
            TemperatureSeg::Constant {
                duration_s,
                temperature_degc,
            } => {
                let d = dur(duration_s)?;
                let p = format!("{path}.temperature_degc");
                let v = ctx.qty(&p, line, temperature_degc, &TEMPERATURE)?;
                vec![spec(d, Shape::Const(v), "constant", path)]
            }
            TemperatureSeg::Ramp {
                duration_s,
                from_degc,
                to_degc,
            } => {
                let d = dur(duration_s)?;
                let from = ctx.qty(&format!("{path}.from_degc"), line, from_degc, &TEMPERATURE)?;
                let to = ctx.qty(&format!("{path}.to_degc"), line, to_degc, &TEMPERATURE)?;
                vec![spec(d, Shape::Ramp { from, to }, "ramp", path)]
            }
        })
    }
}

/// Deserialize one table of the file (already split off with its span) into `T`.
pub(super) fn parse_table<T: for<'de> Deserialize<'de>>(
    ctx: &Ctx,
    path: &str,
    item: &Spanned<toml::Value>,
) -> Result<(T, Option<usize>), DutyError> {
    let line = ctx.line(item.span().start);
    let value = item.get_ref().clone();
    if !value.is_table() {
        return Err(ctx.structure(
            path,
            line,
            format!(
                "must be a table (e.g. {{ kind = \"constant\", ... }}), found a {}",
                value.type_str()
            ),
        ));
    }
    match T::deserialize(value) {
        Ok(t) => Ok((t, line)),
        Err(e) => Err(ctx.structure(
            path,
            line,
            e.message().replace('\n', " ").trim().to_string(),
        )),
    }
}

pub(super) fn compile_track<S: SegKind>(
    ctx: &Ctx,
    channel: &str,
    segs: &Spanned<RawSegs>,
) -> Result<Track, DutyError> {
    if segs.get_ref().is_empty() {
        return Err(ctx.structure(
            &format!("{channel} = []"),
            ctx.line(segs.span().start),
            "the channel is empty: give at least one segment",
        ));
    }
    let mut pieces = Vec::new();
    let mut t = 0.0_f64;
    for (i, item) in segs.get_ref().iter().enumerate() {
        let path = format!("{channel}[{i}]");
        let (seg, line): (S, _) = parse_table(ctx, &path, item)?;
        for s in seg.expand(ctx, &path, line)? {
            let t1 = t + s.dur;
            pieces.push(Piece {
                t0: t,
                t1,
                dur: s.dur,
                shape: s.shape,
                kind: s.kind,
                path: s.path,
                line,
                periods: s.periods,
            });
            t = t1;
        }
    }
    if !t.is_finite() {
        return Err(ctx.value_err(
            channel,
            ctx.line(segs.span().start),
            t,
            "s",
            "a finite total length",
        ));
    }
    Ok(Track::new(pieces))
}

pub(super) fn constant_track(value: f64, cycle: f64, path: &str, line: Option<usize>) -> Track {
    Track::new(vec![Piece {
        t0: 0.0,
        t1: cycle,
        dur: cycle,
        shape: Shape::Const(value),
        kind: "constant",
        path: path.to_string(),
        line,
        periods: None,
    }])
}

/// A channel given either as segments (`key`) or as one number (`key_unit`).
pub(super) fn channel<S: SegKind>(
    ctx: &Ctx,
    key: &str,
    scalar_key: &str,
    segs: Option<Spanned<RawSegs>>,
    scalar: Option<Spanned<f64>>,
    q: &Qty,
    cycle: f64,
) -> Result<Track, DutyError> {
    match (segs, scalar) {
        (Some(_), Some(v)) => Err(ctx.structure(
            key,
            ctx.line(v.span().start),
            format!("given twice, as `{key}` (segments) and as `{scalar_key}` (a constant): keep one"),
        )),
        (None, None) => Err(ctx.structure(
            key,
            None,
            format!(
                "missing channel: give `{scalar_key} = <number>` (constant over the cycle) or `{key} = [segments]`"
            ),
        )),
        (None, Some(v)) => {
            let line = ctx.line(v.span().start);
            let si = ctx.qty(scalar_key, line, *v.get_ref(), q)?;
            Ok(constant_track(si, cycle, scalar_key, line))
        }
        (Some(s), None) => {
            let track = compile_track::<S>(ctx, key, &s)?;
            let length = track.end();
            if (length - cycle).abs() > LENGTH_TOLERANCE_S {
                return Err(DutyError::Length {
                    origin: ctx.origin.to_string(),
                    channel: key.to_string(),
                    length_s: length,
                    cycle_s: cycle,
                });
            }
            Ok(track)
        }
    }
}

/// Sorted, merged intervals per window name.
pub(super) fn index_windows(windows: &[Window]) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut index: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for w in windows {
        match index.iter_mut().find(|(n, _)| *n == w.name) {
            Some((_, v)) => v.push((w.t0_s, w.t1_s)),
            None => index.push((w.name.clone(), vec![(w.t0_s, w.t1_s)])),
        }
    }
    for (_, v) in &mut index {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut merged: Vec<(f64, f64)> = Vec::with_capacity(v.len());
        for &(a, b) in v.iter() {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        *v = merged;
    }
    index
}

pub(super) fn find_set_points(
    angle: &Track,
    load: &Track,
    speed: &Track,
    cycle: f64,
) -> Vec<SetPoint> {
    let mut cuts: Vec<f64> = angle
        .starts
        .iter()
        .chain(&load.starts)
        .chain(&speed.starts)
        .copied()
        .filter(|&t| t < cycle)
        .collect();
    cuts.push(cycle);
    cuts.sort_by(f64::total_cmp);
    cuts.dedup_by(|a, b| (*a - *b).abs() <= 1e-12);
    let mut out: Vec<SetPoint> = Vec::new();
    for pair in cuts.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if b - a <= 1e-12 {
            continue;
        }
        let mid = 0.5 * (a + b);
        let (Some(ang), Some(p), Some(w)) = (
            angle.steady_at(mid),
            load.steady_at(mid),
            speed.steady_at(mid),
        ) else {
            continue;
        };
        if let Some(last) = out.last_mut() {
            if (last.t_end_s - a).abs() <= 1e-12
                && last.angle_cmd_rad == ang
                && last.load_pressure_pa == p
                && last.shaft_speed_rad_s == w
            {
                last.t_end_s = b;
                continue;
            }
        }
        out.push(SetPoint {
            t_start_s: a,
            t_end_s: b,
            angle_cmd_rad: ang,
            load_pressure_pa: p,
            shaft_speed_rad_s: w,
        });
    }
    out
}

pub(super) fn find_stepped_sine(angle: &Track) -> Option<SteppedSineInfo> {
    let frequencies: Vec<FrequencyStep> = angle
        .pieces
        .iter()
        .filter_map(|p| {
            let (settle, estimate) = p.periods?;
            let Shape::Sine {
                mean, amp, freq, ..
            } = p.shape
            else {
                return None;
            };
            Some(FrequencyStep {
                freq_hz: freq,
                t_start_s: p.t0,
                settle_end_s: p.t0 + f64::from(settle) / freq,
                t_end_s: p.t1,
                settle_periods: settle,
                estimate_periods: estimate,
                mean_rad: mean,
                amplitude_rad: amp,
            })
        })
        .collect();
    let first = frequencies.first()?;
    Some(SteppedSineInfo {
        mean_rad: first.mean_rad,
        amplitude_rad: first.amplitude_rad,
        frequencies,
    })
}
