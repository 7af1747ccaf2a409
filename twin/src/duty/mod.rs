//! Duty cycles: what the pump is asked to do over time.
//!
//! A duty cycle gives five input channels as functions of time: the swashplate angle
//! command, the load (outlet) pressure, the boost (inlet) pressure, the drive-shaft speed
//! and the ambient temperature. It also gives the initial temperature of every thermal
//! node, a switch that freezes the thermal states (for frequency-response runs), and named
//! time windows (`full_load`, `part_load`, `settled`, ...) over which the simulator averages
//! its figures.
//!
//! Duty cycles are written in TOML. The built-in ones ([`DutyCycle::builtin_names`]) are
//! TOML files under `twin/data/duty/`, embedded in the binary; a user's file of the same
//! form loads with [`DutyCycle::load`] or [`DutyCycle::from_toml_str`].
//!
//! # Units
//!
//! Inside the Rust API every value is SI: rad, Pa (absolute), rad/s, K, s. The TOML file
//! uses engineering units, and each key's name says which one: `_deg` (degrees), `_mpa`
//! (MPa, **absolute**), `_rpm` (rev/min), `_degc` (degrees Celsius), `_s` (seconds), `_hz`
//! (hertz). Values are converted when the file is loaded.
//!
//! # File format
//!
//! Every table refuses keys it does not know (`deny_unknown_fields`), so a misspelt key is
//! an error, never silently ignored. Integers are accepted wherever a number is expected.
//!
//! Top-level keys:
//!
//! | key | type | required | meaning |
//! |---|---|---|---|
//! | `name` | string | yes | short name (a built-in's name equals its file stem) |
//! | `label` | string | yes | provenance, e.g. `"reconstruction from seed clues"`, `"seed protocol"` |
//! | `description` | string | no | free text |
//! | `assumptions` | array of strings | no | modelling choices the source does not pin down |
//! | `repeat_until_s` | number | no | repeat the cycle until this total time (>= one cycle); without it the duty is one cycle |
//! | `initial_temperature_degc` | number | yes | initial temperature of every fluid and solid node |
//! | `hold_temperatures` | bool | no (false) | freeze all thermal states at the initial temperature (FRF runs) |
//! | `angle` | array of segments | yes | swashplate angle command; **its length defines the cycle** |
//! | `load_pressure` / `load_pressure_mpa` | segments / number | one of the two | load (outlet) pressure, absolute |
//! | `boost_pressure` / `boost_pressure_mpa` | segments / number | one of the two | boost (inlet) pressure, absolute |
//! | `shaft_speed` / `shaft_speed_rpm` | segments / number | one of the two | drive-shaft speed |
//! | `ambient_temperature` / `ambient_temperature_degc` | segments / number | one of the two | ambient temperature |
//! | `windows` | array of `{ name, t0_s, t1_s }` | no | named windows within one cycle |
//! | `set_point_windows` | `{ name, discard_fraction }` | no | one window per set point (see below) |
//!
//! ## Channels and their length
//!
//! A channel is either a single number (the key with the unit suffix, e.g.
//! `shaft_speed_rpm = 7000`: constant over the whole cycle) or an array of segments (the key
//! without suffix), played one after another. **Every channel given as segments must cover
//! exactly the cycle**, i.e. add up to the angle channel's length within
//! [`LENGTH_TOLERANCE_S`]; a channel that is shorter or longer is an error (no silent
//! "hold the last value"). The angle channel is the master because a stepped sine's length
//! is derived from its frequencies, and a constant channel then needs no arithmetic.
//!
//! Each segment is a table with a `kind` and, except where its length is derived, a
//! `duration_s` (> 0). Segment kinds per channel:
//!
//! | channel | `kind` | keys (besides `kind`) | value |
//! |---|---|---|---|
//! | angle | `constant` | `duration_s`, `angle_deg` | `angle_deg` |
//! | angle | `ramp` | `duration_s`, `from_deg`, `to_deg` | linear from `from_deg` to `to_deg` |
//! | angle | `sine` | `duration_s`, `mean_deg`, `amplitude_deg`, `freq_hz`, `phase_deg` (0) | `mean + amp·sin(2π f τ + phase)` |
//! | angle | `square` | `duration_s`, `mean_deg`, `amplitude_deg`, `freq_hz`, `phase_deg` (0) | `mean + amp` for the first half of each period, `mean − amp` for the second (the sign of the sine above; phase shifts it) |
//! | angle | `swept_sine` | `duration_s`, `mean_deg`, `amplitude_deg`, `f0_hz`, `f1_hz`, `law` (`"linear"`\|`"log"`), `phase_deg` (0) | phase-continuous chirp, instantaneous frequency `f0 → f1` linearly or geometrically in time |
//! | angle | `steps` | `levels_deg` (array), `dwell_s` (number: each level, or array: one per level) | each level held for its dwell; length derived |
//! | angle | `stepped_sine` | `mean_deg`, `amplitude_deg`, `freq_hz` (array), `settle_periods`, `estimate_periods` | one sine per frequency, each starting at phase 0 (at the mean) and lasting `settle + estimate` whole periods; length derived |
//! | load / boost pressure | `constant` | `duration_s`, `pressure_mpa` | |
//! | load / boost pressure | `ramp` | `duration_s`, `from_mpa`, `to_mpa` | |
//! | load / boost pressure | `steps` | `levels_mpa`, `dwell_s` | |
//! | shaft speed | `constant` | `duration_s`, `speed_rpm` | |
//! | shaft speed | `ramp` | `duration_s`, `from_rpm`, `to_rpm` | |
//! | ambient temperature | `constant` | `duration_s`, `temperature_degc` | |
//! | ambient temperature | `ramp` | `duration_s`, `from_degc`, `to_degc` | |
//!
//! `τ` is the time since the segment's start. The arrays may be written inline (as below) or
//! as arrays of tables (`[[angle]]`).
//!
//! Ranges checked at load time (each violation is an error naming the file, the field path
//! such as `angle[2].duration_s`, its value and the allowed range): durations and dwells
//! `> 0 s` and at most [`MAX_CYCLE_S`] (one hour), the cycle (and each stepped-sine
//! frequency's periods) at most [`MAX_CYCLE_S`], `repeat_until_s` at most [`MAX_DURATION_S`]
//! (one day), so that a run's time and memory are bounded; angle values, and `|mean| + amplitude`, within ±[`MAX_COMMAND_DEG`] (89°);
//! amplitudes `>= 0`; frequencies `> 0` and `<= `[`MAX_FREQ_HZ`]; pressures
//! `0 ..= `[`MAX_PRESSURE_MPA`] MPa absolute; speeds `0 ..= `[`MAX_SPEED_RPM`] rpm;
//! temperatures within [`TEMPERATURE_RANGE_DEGC`]; `estimate_periods >= 1`; all numbers
//! finite. A command beyond a given pump's own maximum angle is caught by
//! [`DutyCycle::validate_against`].
//!
//! ## Time
//!
//! One cycle runs from 0 to [`DutyCycle::cycle_s`]; the whole duty from 0 to
//! [`DutyCycle::duration_s`] (`repeat_until_s`, or one cycle). [`DutyCycle::sample`] maps a
//! time into the cycle (`t mod cycle`); times before 0 give the value at 0, times at or
//! after the end give the final value of the last (possibly partial) cycle. A segment
//! boundary belongs to the segment that starts there.
//!
//! ## Windows and set points
//!
//! `windows` are half-open intervals `[t0_s, t1_s)` within one cycle
//! (`0 <= t0_s < t1_s <= cycle`); several windows may share a name (e.g. two `settled`
//! windows). [`DutyCycle::in_window`] maps the time into the cycle, so a window applies to
//! every cycle.
//!
//! A *set point* ([`DutyCycle::set_points`]) is a maximal interval of the cycle over which
//! the angle command, the load pressure and the shaft speed are all constant (constant
//! segments, step levels, ramps with equal ends, zero-amplitude waves). With
//! `set_point_windows = { name = "settled", discard_fraction = 0.4 }` the loader adds, for
//! each set point, a window of that name over its last 60 %.
//!
//! ## Example
//!
//! (This block is parsed by the module's tests.)
//!
//! ```toml
//! name = "example"
//! label = "documentation example"
//! description = "Shows every segment kind once."
//! assumptions = ["boost pressure 0.5 MPa"]
//! repeat_until_s = 60.0
//! initial_temperature_degc = 40.0
//! hold_temperatures = false
//!
//! # constant channels: one number each, constant over the whole cycle
//! shaft_speed_rpm = 7000
//! boost_pressure_mpa = 0.5
//!
//! # the angle channel defines the cycle: 1 + 1 + 2 + 1 + 4 + 3 + (13/10 + 13/20) = 13.95 s
//! angle = [
//!   { kind = "constant", duration_s = 1.0, angle_deg = 9.0 },
//!   { kind = "ramp", duration_s = 1.0, from_deg = 9.0, to_deg = 18.0 },
//!   { kind = "sine", duration_s = 2.0, mean_deg = 9.0, amplitude_deg = 2.5, freq_hz = 2.0, phase_deg = 0.0 },
//!   { kind = "square", duration_s = 1.0, mean_deg = 14.0, amplitude_deg = 4.0, freq_hz = 5.0 },
//!   { kind = "swept_sine", duration_s = 4.0, mean_deg = 9.0, amplitude_deg = 2.5, f0_hz = 1.0, f1_hz = 20.0, law = "log" },
//!   { kind = "steps", levels_deg = [2.5, 5.0, 8.0], dwell_s = 1.0 },
//!   { kind = "stepped_sine", mean_deg = 9.0, amplitude_deg = 2.5, freq_hz = [10.0, 20.0], settle_periods = 3, estimate_periods = 10 },
//! ]
//!
//! # every channel given as segments must add up to the cycle: 8.95 + 1 + 2 + 2 = 13.95 s
//! load_pressure = [
//!   { kind = "constant", duration_s = 8.95, pressure_mpa = 28.0 },
//!   { kind = "ramp", duration_s = 1.0, from_mpa = 28.0, to_mpa = 10.0 },
//!   { kind = "steps", levels_mpa = [10.0, 15.0], dwell_s = [2.0, 2.0] },
//! ]
//!
//! ambient_temperature = [
//!   { kind = "ramp", duration_s = 13.95, from_degc = 40.0, to_degc = 45.0 },
//! ]
//!
//! windows = [
//!   { name = "full_load", t0_s = 0.5, t1_s = 1.0 },
//!   { name = "part_load", t0_s = 12.0, t1_s = 13.95 },
//! ]
//! set_point_windows = { name = "settled", discard_fraction = 0.4 }
//! ```
//!
//! # Built-in duty cycles
//!
//! * `evdp37kw-reference` — MODEL.md §5 item 2, a reconstruction from the seed's clues:
//!   10 s cycle repeated until 1800 s (full load, a fast-control square wave, part load).
//! * `sweep-8-20hz` — MODEL.md §5 item 2: stepped sine 9° ± 2.5° at 8…20 Hz, 28 MPa,
//!   temperatures held at 70 °C, after a 0.3 s lead-in.
//! * `flow-angle`, `flow-pressure`, `frequency-sweep` — the prototype test protocols of
//!   MODEL.md §0.1 / §4 (seed Step 4.2.3–4.2.5), at 40 °C.
//!
//! Each file states its own assumptions in its `assumptions` key.
mod compile;
mod cursor;
mod raw;
#[cfg(test)]
mod tests;
mod track;

pub use cursor::DutyCursor;

use compile::{
    channel, compile_track, find_set_points, find_stepped_sine, index_windows, parse_table, Ctx,
    Lim, PRESSURE, SPEED, TEMPERATURE,
};
use raw::{
    AngleSeg, PressureSeg, RawDuty, RawSetPointWindows, RawWindow, SpeedSeg, TemperatureSeg,
};
use track::Track;

use serde::Serialize;
use std::f64::consts::PI;

/// Largest angle command any duty may contain, in degrees (the tangent law breaks at 90°).
pub const MAX_COMMAND_DEG: f64 = 89.0;
/// Largest pressure a duty may contain, MPa absolute.
pub const MAX_PRESSURE_MPA: f64 = 100.0;
/// Largest shaft speed a duty may contain, rpm.
pub const MAX_SPEED_RPM: f64 = 100_000.0;
/// Largest frequency of any wave segment, Hz (the Nyquist frequency of a 50 µs step).
pub const MAX_FREQ_HZ: f64 = 10_000.0;
/// Allowed range of ambient and initial temperatures, °C.
pub const TEMPERATURE_RANGE_DEGC: (f64, f64) = (-100.0, 300.0);
/// Longest duty cycle (one cycle of the angle channel, and any one segment, dwell or stepped-sine
/// frequency), s: the life evaluation keeps one cycle of mechanical-step histories in memory
/// (32 bytes a step: 576 MB at 5 kHz for this bound).
pub const MAX_CYCLE_S: f64 = 3600.0;
/// Longest whole duty (`repeat_until_s`), s: one day.
pub const MAX_DURATION_S: f64 = 86_400.0;
/// Channels given as segments must add up to the cycle length within this, s.
pub const LENGTH_TOLERANCE_S: f64 = 1e-6;

const DEG: f64 = PI / 180.0;
const MPA: f64 = 1e6;
const RPM: f64 = 2.0 * PI / 60.0;
const ZERO_CELSIUS_K: f64 = 273.15;

const BUILTIN_NAMES: &[&str] = &[
    "evdp37kw-reference",
    "sweep-8-20hz",
    "flow-angle",
    "flow-pressure",
    "frequency-sweep",
];

fn builtin_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "evdp37kw-reference" => include_str!("../../data/duty/evdp37kw-reference.toml"),
        "sweep-8-20hz" => include_str!("../../data/duty/sweep-8-20hz.toml"),
        "flow-angle" => include_str!("../../data/duty/flow-angle.toml"),
        "flow-pressure" => include_str!("../../data/duty/flow-pressure.toml"),
        "frequency-sweep" => include_str!("../../data/duty/frequency-sweep.toml"),
        _ => return None,
    })
}

// ---------------------------------------------------------------------------------------
// Public types
// ---------------------------------------------------------------------------------------

/// The duty's inputs at one instant (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DutySample {
    /// Swashplate angle command, rad.
    pub angle_cmd_rad: f64,
    /// Load (outlet) pressure, Pa absolute.
    pub load_pressure_pa: f64,
    /// Boost (inlet) pressure, Pa absolute.
    pub boost_pressure_pa: f64,
    /// Drive-shaft speed, rad/s.
    pub shaft_speed_rad_s: f64,
    /// Ambient temperature, K.
    pub ambient_k: f64,
}

/// A named half-open interval `[t0_s, t1_s)` within one cycle.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Window {
    pub name: String,
    pub t0_s: f64,
    pub t1_s: f64,
}

/// A steady dwell: angle command, load pressure and shaft speed all constant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SetPoint {
    /// Start within the first cycle, s.
    pub t_start_s: f64,
    /// End within the first cycle, s.
    pub t_end_s: f64,
    pub angle_cmd_rad: f64,
    pub load_pressure_pa: f64,
    pub shaft_speed_rad_s: f64,
}

/// One frequency of a stepped sine; times are absolute within the first cycle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrequencyStep {
    pub freq_hz: f64,
    /// Start of the first (settling) period, s.
    pub t_start_s: f64,
    /// End of the settling periods = start of the estimation periods, s.
    pub settle_end_s: f64,
    /// End of the estimation periods, s.
    pub t_end_s: f64,
    pub settle_periods: u32,
    pub estimate_periods: u32,
    pub mean_rad: f64,
    pub amplitude_rad: f64,
}

/// The stepped-sine content of a duty's angle channel, for FRF post-processing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SteppedSineInfo {
    /// Mean angle of the first stepped-sine segment, rad (each step carries its own too).
    pub mean_rad: f64,
    /// Amplitude of the first stepped-sine segment, rad (each step carries its own too).
    pub amplitude_rad: f64,
    /// Every frequency of every `stepped_sine` segment of the angle channel, in time order.
    pub frequencies: Vec<FrequencyStep>,
}

/// A serialisable description of a duty, for run summaries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DutySummary {
    pub name: String,
    pub label: String,
    pub description: String,
    pub origin: String,
    pub assumptions: Vec<String>,
    pub cycle_s: f64,
    pub duration_s: f64,
    pub initial_temperature_k: f64,
    pub hold_temperatures: bool,
    pub max_abs_angle_rad: f64,
    pub windows: Vec<Window>,
}

/// Errors from loading or checking a duty cycle. Every message names the origin (file name
/// or built-in), and where it concerns one value, the field path, the value and the range.
#[derive(Debug, thiserror::Error)]
pub enum DutyError {
    /// A name that is not a built-in, given to [`DutyCycle::builtin`].
    #[error("unknown built-in duty cycle `{name}`: valid names are {valid}")]
    UnknownBuiltin { name: String, valid: String },
    /// Neither a built-in name nor a readable file.
    #[error(
        "duty cycle `{path}` is not a built-in ({builtins}) and the file cannot be read: {source}"
    )]
    Io {
        path: String,
        builtins: String,
        #[source]
        source: std::io::Error,
    },
    /// TOML syntax, or a top-level key unknown, missing or of the wrong type (the TOML
    /// library's message, with line, column and the key).
    #[error("{origin}: {message}")]
    Toml { origin: String, message: String },
    /// A table or list that is malformed (unknown or missing key inside a segment or window,
    /// an empty channel, a channel given twice or not at all, lists of unequal length).
    #[error("{origin}: {path}{}: {message}", at_line(.line))]
    Structure {
        origin: String,
        path: String,
        line: Option<usize>,
        message: String,
    },
    /// A number out of its range.
    #[error("{origin}: {path} = {value} {unit}: must be {expected}{}", at_line(.line))]
    Value {
        origin: String,
        path: String,
        line: Option<usize>,
        value: f64,
        unit: String,
        expected: String,
    },
    /// A channel whose segments do not add up to the cycle length.
    #[error("{origin}: {channel}: segments add up to {length_s} s but the cycle (the angle channel) is {cycle_s} s: every channel given as segments must cover the whole cycle (within {LENGTH_TOLERANCE_S:e} s)")]
    Length {
        origin: String,
        channel: String,
        length_s: f64,
        cycle_s: f64,
    },
    /// An angle command beyond the pump's maximum swashplate angle.
    #[error("{origin}: {path} ({kind}){}: commands up to {value_deg} deg, beyond the pump's maximum swashplate angle of +-{max_deg} deg", at_line(.line))]
    AngleLimit {
        origin: String,
        path: String,
        kind: String,
        line: Option<usize>,
        value_deg: f64,
        max_deg: f64,
    },
}

/// Round to 9 decimals for messages (so that 15 deg reads "15", not "14.999999999999998").
fn round9(x: f64) -> f64 {
    let r = (x * 1e9).round() / 1e9;
    if r.is_finite() {
        r
    } else {
        x
    }
}

fn at_line(line: &Option<usize>) -> String {
    match line {
        Some(l) => format!(" (line {l})"),
        None => String::new(),
    }
}

/// A loaded, validated duty cycle. Cheap to query: [`DutyCycle::sample`] does a binary
/// search per channel and allocates nothing; for a time stepping forward,
/// [`DutyCycle::cursor`] gives the same values in O(1) amortised.
#[derive(Debug, Clone)]
pub struct DutyCycle {
    name: String,
    label: String,
    description: String,
    assumptions: Vec<String>,
    origin: String,
    source: String,
    cycle_s: f64,
    duration_s: f64,
    initial_temperature_k: f64,
    hold_temperatures: bool,
    angle: Track,
    load: Track,
    boost: Track,
    speed: Track,
    ambient: Track,
    windows: Vec<Window>,
    /// Windows grouped by name: sorted, merged `[t0, t1)` intervals.
    window_index: Vec<(String, Vec<(f64, f64)>)>,
    set_points: Vec<SetPoint>,
    stepped_sine: Option<SteppedSineInfo>,
}

// ---------------------------------------------------------------------------------------
// Public API
// ---------------------------------------------------------------------------------------

impl DutyCycle {
    /// Names of the built-in duty cycles (each a TOML file `twin/data/duty/NAME.toml`).
    pub fn builtin_names() -> &'static [&'static str] {
        BUILTIN_NAMES
    }

    /// The TOML text of a built-in duty cycle.
    pub fn builtin_toml(name: &str) -> Option<&'static str> {
        builtin_text(name)
    }

    /// Load a built-in duty cycle by name; the error lists the valid names.
    pub fn builtin(name: &str) -> Result<Self, DutyError> {
        match builtin_text(name) {
            Some(text) => {
                Self::from_toml_str(text, &format!("built-in duty `{name}` ({name}.toml)"))
            }
            None => Err(DutyError::UnknownBuiltin {
                name: name.to_string(),
                valid: BUILTIN_NAMES.join(", "),
            }),
        }
    }

    /// Load a built-in by name, or else a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, DutyError> {
        if builtin_text(name_or_path).is_some() {
            return Self::builtin(name_or_path);
        }
        match std::fs::read_to_string(name_or_path) {
            Ok(text) => Self::from_toml_str(&text, name_or_path),
            Err(source) => Err(DutyError::Io {
                path: name_or_path.to_string(),
                builtins: BUILTIN_NAMES.join(", "),
                source,
            }),
        }
    }

    /// Parse and validate a duty cycle from TOML text. `origin` (a file name) starts every
    /// error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, DutyError> {
        let ctx = Ctx { origin, text };
        let raw: RawDuty = toml::from_str(text).map_err(|e| DutyError::Toml {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;

        for (key, s) in [("name", &raw.name), ("label", &raw.label)] {
            if s.get_ref().trim().is_empty() {
                return Err(ctx.structure(key, ctx.line(s.span().start), "must not be empty"));
            }
        }

        let angle = compile_track::<AngleSeg>(&ctx, "angle", &raw.angle)?;
        let cycle = angle.end();
        if !(cycle.is_finite() && cycle > 0.0) {
            return Err(ctx.value_err("angle", None, cycle, "s", "a finite cycle length > 0 s"));
        }
        if cycle > MAX_CYCLE_S + LENGTH_TOLERANCE_S {
            return Err(ctx.value_err(
                "angle",
                None,
                cycle,
                "s",
                format!(
                    "a cycle length of at most {MAX_CYCLE_S} s (the sum of the angle segments)"
                ),
            ));
        }
        let load = channel::<PressureSeg>(
            &ctx,
            "load_pressure",
            "load_pressure_mpa",
            raw.load_pressure,
            raw.load_pressure_mpa,
            &PRESSURE,
            cycle,
        )?;
        let boost = channel::<PressureSeg>(
            &ctx,
            "boost_pressure",
            "boost_pressure_mpa",
            raw.boost_pressure,
            raw.boost_pressure_mpa,
            &PRESSURE,
            cycle,
        )?;
        let speed = channel::<SpeedSeg>(
            &ctx,
            "shaft_speed",
            "shaft_speed_rpm",
            raw.shaft_speed,
            raw.shaft_speed_rpm,
            &SPEED,
            cycle,
        )?;
        let ambient = channel::<TemperatureSeg>(
            &ctx,
            "ambient_temperature",
            "ambient_temperature_degc",
            raw.ambient_temperature,
            raw.ambient_temperature_degc,
            &TEMPERATURE,
            cycle,
        )?;

        let t_init = &raw.initial_temperature_degc;
        let initial_temperature_k = ctx.qty(
            "initial_temperature_degc",
            ctx.line(t_init.span().start),
            *t_init.get_ref(),
            &TEMPERATURE,
        )?;

        let duration_s = match &raw.repeat_until_s {
            None => cycle,
            Some(r) => {
                let line = ctx.line(r.span().start);
                let v = ctx.num(
                    "repeat_until_s",
                    line,
                    *r.get_ref(),
                    "s",
                    Lim::Excl(0.0),
                    Lim::Incl(MAX_DURATION_S),
                )?;
                if v < cycle - LENGTH_TOLERANCE_S {
                    return Err(ctx.value_err(
                        "repeat_until_s",
                        line,
                        v,
                        "s",
                        format!(">= one cycle ({cycle} s, the length of the angle channel)"),
                    ));
                }
                v.max(cycle)
            }
        };

        let mut windows = Vec::new();
        for (i, item) in raw.windows.iter().enumerate() {
            let path = format!("windows[{i}]");
            let (w, line): (RawWindow, _) = parse_table(&ctx, &path, item)?;
            if w.name.trim().is_empty() {
                return Err(ctx.structure(&format!("{path}.name"), line, "must not be empty"));
            }
            let t0 = ctx.num(
                &format!("{path}.t0_s"),
                line,
                w.t0_s,
                "s",
                Lim::Incl(0.0),
                Lim::Excl(cycle),
            )?;
            let t1 = ctx.num(
                &format!("{path}.t1_s"),
                line,
                w.t1_s,
                "s",
                Lim::Excl(t0),
                Lim::Incl(cycle + LENGTH_TOLERANCE_S),
            )?;
            windows.push(Window {
                name: w.name,
                t0_s: t0,
                t1_s: t1.min(cycle),
            });
        }

        let set_points = find_set_points(&angle, &load, &speed, cycle);

        if let Some(item) = &raw.set_point_windows {
            let path = "set_point_windows";
            let (s, line): (RawSetPointWindows, _) = parse_table(&ctx, path, item)?;
            if s.name.trim().is_empty() {
                return Err(ctx.structure(&format!("{path}.name"), line, "must not be empty"));
            }
            let f = ctx.num(
                &format!("{path}.discard_fraction"),
                line,
                s.discard_fraction,
                "",
                Lim::Incl(0.0),
                Lim::Excl(1.0),
            )?;
            for sp in &set_points {
                windows.push(Window {
                    name: s.name.clone(),
                    t0_s: sp.t_start_s + f * (sp.t_end_s - sp.t_start_s),
                    t1_s: sp.t_end_s,
                });
            }
        }

        let window_index = index_windows(&windows);
        let stepped_sine = find_stepped_sine(&angle);

        Ok(DutyCycle {
            name: raw.name.into_inner(),
            label: raw.label.into_inner(),
            description: raw.description,
            assumptions: raw.assumptions,
            origin: origin.to_string(),
            source: text.to_string(),
            cycle_s: cycle,
            duration_s,
            initial_temperature_k,
            hold_temperatures: raw.hold_temperatures,
            angle,
            load,
            boost,
            speed,
            ambient,
            windows,
            window_index,
            set_points,
            stepped_sine,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Provenance, e.g. "reconstruction from seed clues" or "seed protocol".
    pub fn label(&self) -> &str {
        &self.label
    }

    pub fn description(&self) -> &str {
        &self.description
    }

    /// Modelling choices stated in the file.
    pub fn assumptions(&self) -> &[String] {
        &self.assumptions
    }

    /// Where the duty came from (file path or built-in name), as used in messages.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// The TOML text the duty was loaded from (e.g. to attach it to a recording).
    pub fn source_toml(&self) -> &str {
        &self.source
    }

    /// Length of one cycle, s.
    pub fn cycle_s(&self) -> f64 {
        self.cycle_s
    }

    /// Total length of the duty (all repetitions), s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Number of cycles in the duty (may end with a fraction).
    pub fn cycles(&self) -> f64 {
        self.duration_s / self.cycle_s
    }

    /// Initial temperature of every thermal node, K.
    pub fn initial_temperature_k(&self) -> f64 {
        self.initial_temperature_k
    }

    /// Thermal states frozen at the initial temperature (FRF runs).
    pub fn hold_temperatures(&self) -> bool {
        self.hold_temperatures
    }

    /// Map a time of the run into the cycle, in `[0, cycle_s]`. Times `<= 0` (and NaN) map
    /// to 0; times `>= duration_s` to the end of the last (possibly partial) cycle.
    #[inline]
    pub fn cycle_time(&self, t_s: f64) -> f64 {
        let c = self.cycle_s;
        if t_s.is_nan() || t_s <= 0.0 {
            return 0.0;
        }
        if t_s >= self.duration_s {
            let last = ((self.duration_s / c).ceil() - 1.0).max(0.0);
            return (self.duration_s - last * c).clamp(0.0, c);
        }
        if t_s < c {
            return t_s;
        }
        (t_s - (t_s / c).floor() * c).clamp(0.0, c)
    }

    /// The five channels in [`DutySample`] order: angle, load, boost, speed, ambient.
    fn tracks(&self) -> [&Track; 5] {
        [
            &self.angle,
            &self.load,
            &self.boost,
            &self.speed,
            &self.ambient,
        ]
    }

    /// A [`DutyCursor`] on this duty: the same answers as [`DutyCycle::sample`] and
    /// [`DutyCycle::in_window_id`], O(1) amortised for times that mostly move forward.
    pub fn cursor(&self) -> DutyCursor<'_> {
        DutyCursor::new(self)
    }

    /// The inputs at time `t_s` of the run. Pure, allocation-free, O(log n) per channel.
    #[inline]
    pub fn sample(&self, t_s: f64) -> DutySample {
        let tc = self.cycle_time(t_s);
        DutySample {
            angle_cmd_rad: self.angle.value(tc),
            load_pressure_pa: self.load.value(tc),
            boost_pressure_pa: self.boost.value(tc),
            shaft_speed_rad_s: self.speed.value(tc),
            ambient_k: self.ambient.value(tc),
        }
    }

    /// All windows (those given in `windows`, then those made by `set_point_windows`),
    /// within one cycle.
    pub fn windows(&self) -> &[Window] {
        &self.windows
    }

    /// The distinct window names, in order of first appearance.
    pub fn window_names(&self) -> impl Iterator<Item = &str> {
        self.window_index.iter().map(|(n, _)| n.as_str())
    }

    /// A handle for [`DutyCycle::in_window_id`] (avoids the name comparison in hot loops).
    pub fn window_id(&self, name: &str) -> Option<usize> {
        self.window_index.iter().position(|(n, _)| n == name)
    }

    /// Whether `t_s` (mapped into the cycle) lies in a window of this name. Times outside
    /// `[0, duration_s]` lie in no window.
    pub fn in_window(&self, name: &str, t_s: f64) -> bool {
        self.window_id(name)
            .is_some_and(|id| self.in_window_id(id, t_s))
    }

    /// [`DutyCycle::in_window`] by handle from [`DutyCycle::window_id`]; O(log n).
    #[inline]
    pub fn in_window_id(&self, id: usize, t_s: f64) -> bool {
        if !(t_s >= 0.0 && t_s <= self.duration_s) {
            return false;
        }
        let Some((_, intervals)) = self.window_index.get(id) else {
            return false;
        };
        let tc = self.cycle_time(t_s);
        let k = intervals.partition_point(|iv| iv.0 <= tc);
        k > 0 && intervals.get(k - 1).is_some_and(|iv| tc < iv.1)
    }

    /// The stepped-sine frequencies of the angle channel, if it has any.
    pub fn stepped_sine(&self) -> Option<SteppedSineInfo> {
        self.stepped_sine.clone()
    }

    /// The steady dwells of the first cycle (see the module doc).
    pub fn set_points(&self) -> Vec<SetPoint> {
        self.set_points.clone()
    }

    /// Largest |angle command| anywhere in the duty, rad.
    pub fn max_abs_angle_rad(&self) -> f64 {
        self.angle
            .pieces
            .iter()
            .map(|p| p.shape.max_abs())
            .fold(0.0, f64::max)
    }

    /// Check every angle command against the pump's maximum swashplate angle (rad).
    pub fn validate_against(&self, max_angle_rad: f64) -> Result<(), DutyError> {
        if !(max_angle_rad.is_finite() && max_angle_rad > 0.0) {
            return Err(DutyError::Value {
                origin: self.origin.clone(),
                path: "max_angle_rad (pump parameter)".to_string(),
                line: None,
                value: max_angle_rad,
                unit: "rad".to_string(),
                expected: "a finite number > 0 rad".to_string(),
            });
        }
        let tol = 1e-9 * max_angle_rad.max(1.0);
        for p in &self.angle.pieces {
            let m = p.shape.max_abs();
            if m > max_angle_rad + tol {
                return Err(DutyError::AngleLimit {
                    origin: self.origin.clone(),
                    path: p.path.clone(),
                    kind: p.kind.to_string(),
                    line: p.line,
                    value_deg: round9(m / DEG),
                    max_deg: round9(max_angle_rad / DEG),
                });
            }
        }
        Ok(())
    }

    /// A serialisable description for run summaries.
    pub fn summary(&self) -> DutySummary {
        DutySummary {
            name: self.name.clone(),
            label: self.label.clone(),
            description: self.description.clone(),
            origin: self.origin.clone(),
            assumptions: self.assumptions.clone(),
            cycle_s: self.cycle_s,
            duration_s: self.duration_s,
            initial_temperature_k: self.initial_temperature_k,
            hold_temperatures: self.hold_temperatures,
            max_abs_angle_rad: self.max_abs_angle_rad(),
            windows: self.windows.clone(),
        }
    }
}
