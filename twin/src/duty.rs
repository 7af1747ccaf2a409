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

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use toml::Spanned;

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
        "evdp37kw-reference" => include_str!("../data/duty/evdp37kw-reference.toml"),
        "sweep-8-20hz" => include_str!("../data/duty/sweep-8-20hz.toml"),
        "flow-angle" => include_str!("../data/duty/flow-angle.toml"),
        "flow-pressure" => include_str!("../data/duty/flow-pressure.toml"),
        "frequency-sweep" => include_str!("../data/duty/frequency-sweep.toml"),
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

// ---------------------------------------------------------------------------------------
// Internal representation
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
enum Shape {
    Const(f64),
    Ramp {
        from: f64,
        to: f64,
    },
    Sine {
        mean: f64,
        amp: f64,
        freq: f64,
        phase_rad: f64,
    },
    Square {
        mean: f64,
        amp: f64,
        freq: f64,
        phase_cycles: f64,
    },
    Chirp {
        mean: f64,
        amp: f64,
        f0: f64,
        f1: f64,
        log: bool,
        phase_rad: f64,
    },
}

impl Shape {
    /// Value at `tau` seconds into a piece of length `dur` (> 0); `tau` already clamped.
    #[inline]
    fn eval(&self, tau: f64, dur: f64) -> f64 {
        match *self {
            Shape::Const(v) => v,
            Shape::Ramp { from, to } => from + (to - from) * (tau / dur),
            Shape::Sine {
                mean,
                amp,
                freq,
                phase_rad,
            } => mean + amp * (2.0 * PI * freq * tau + phase_rad).sin(),
            Shape::Square {
                mean,
                amp,
                freq,
                phase_cycles,
            } => {
                let u = (freq * tau + phase_cycles).rem_euclid(1.0);
                if u < 0.5 {
                    mean + amp
                } else {
                    mean - amp
                }
            }
            Shape::Chirp {
                mean,
                amp,
                f0,
                f1,
                log,
                phase_rad,
            } => mean + amp * (chirp_phase(f0, f1, log, tau, dur) + phase_rad).sin(),
        }
    }

    fn max_abs(&self) -> f64 {
        match *self {
            Shape::Const(v) => v.abs(),
            Shape::Ramp { from, to } => from.abs().max(to.abs()),
            Shape::Sine { mean, amp, .. }
            | Shape::Square { mean, amp, .. }
            | Shape::Chirp { mean, amp, .. } => mean.abs() + amp,
        }
    }

    /// The value if the piece is constant over its whole length.
    fn steady_value(&self) -> Option<f64> {
        match *self {
            Shape::Const(v) => Some(v),
            Shape::Ramp { from, to } if from == to => Some(from),
            Shape::Sine { mean, amp, .. }
            | Shape::Square { mean, amp, .. }
            | Shape::Chirp { mean, amp, .. }
                if amp == 0.0 =>
            {
                Some(mean)
            }
            _ => None,
        }
    }
}

/// Phase (rad) of a chirp at `tau` into a segment of length `dur`.
#[inline]
fn chirp_phase(f0: f64, f1: f64, log: bool, tau: f64, dur: f64) -> f64 {
    if log {
        let ln_k = (f1 / f0).ln();
        if ln_k.abs() < 1e-12 {
            2.0 * PI * f0 * tau
        } else {
            2.0 * PI * f0 * dur * ((ln_k * tau / dur).exp() - 1.0) / ln_k
        }
    } else {
        2.0 * PI * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * dur))
    }
}

#[derive(Debug, Clone)]
struct Piece {
    t0: f64,
    t1: f64,
    dur: f64,
    shape: Shape,
    kind: &'static str,
    /// Field path of the segment (or its step) in the TOML, for messages.
    path: String,
    line: Option<usize>,
    /// `(settle, estimate)` periods for a stepped-sine piece.
    periods: Option<(u32, u32)>,
}

impl Piece {
    #[inline]
    fn value(&self, tc: f64) -> f64 {
        let tau = (tc - self.t0).clamp(0.0, self.dur);
        self.shape.eval(tau, self.dur)
    }
}

#[derive(Debug, Clone)]
struct Track {
    starts: Vec<f64>,
    pieces: Vec<Piece>,
}

impl Track {
    fn new(pieces: Vec<Piece>) -> Track {
        Track {
            starts: pieces.iter().map(|p| p.t0).collect(),
            pieces,
        }
    }

    #[inline]
    fn piece_index(&self, tc: f64) -> usize {
        self.starts.partition_point(|&s| s <= tc).saturating_sub(1)
    }

    #[inline]
    fn value(&self, tc: f64) -> f64 {
        match self.pieces.get(self.piece_index(tc)) {
            Some(p) => p.value(tc),
            None => 0.0,
        }
    }

    fn steady_at(&self, tc: f64) -> Option<f64> {
        self.pieces
            .get(self.piece_index(tc))
            .and_then(|p| p.shape.steady_value())
    }

    fn end(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.t1)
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
// Raw (serde) form
// ---------------------------------------------------------------------------------------

type RawSegs = Vec<Spanned<toml::Value>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDuty {
    name: Spanned<String>,
    label: Spanned<String>,
    #[serde(default)]
    description: String,
    #[serde(default)]
    assumptions: Vec<String>,
    repeat_until_s: Option<Spanned<f64>>,
    initial_temperature_degc: Spanned<f64>,
    #[serde(default)]
    hold_temperatures: bool,
    angle: Spanned<RawSegs>,
    load_pressure: Option<Spanned<RawSegs>>,
    load_pressure_mpa: Option<Spanned<f64>>,
    boost_pressure: Option<Spanned<RawSegs>>,
    boost_pressure_mpa: Option<Spanned<f64>>,
    shaft_speed: Option<Spanned<RawSegs>>,
    shaft_speed_rpm: Option<Spanned<f64>>,
    ambient_temperature: Option<Spanned<RawSegs>>,
    ambient_temperature_degc: Option<Spanned<f64>>,
    #[serde(default)]
    windows: RawSegs,
    set_point_windows: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWindow {
    name: String,
    t0_s: f64,
    t1_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSetPointWindows {
    name: String,
    discard_fraction: f64,
}

/// `dwell_s`: one number for every level, or one per level.
#[derive(Debug, Clone)]
enum Dwell {
    Each(f64),
    List(Vec<f64>),
}

impl<'de> Deserialize<'de> for Dwell {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Dwell;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a number of seconds, or an array of numbers of seconds (one per level)",
                )
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Dwell, E> {
                Ok(Dwell::Each(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Dwell, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(Dwell::List(v))
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum SweepLaw {
    Linear,
    Log,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum AngleSeg {
    Constant {
        duration_s: f64,
        angle_deg: f64,
    },
    Ramp {
        duration_s: f64,
        from_deg: f64,
        to_deg: f64,
    },
    Sine {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    Square {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_deg: f64,
    },
    SweptSine {
        duration_s: f64,
        mean_deg: f64,
        amplitude_deg: f64,
        f0_hz: f64,
        f1_hz: f64,
        law: SweepLaw,
        #[serde(default)]
        phase_deg: f64,
    },
    Steps {
        levels_deg: Vec<f64>,
        dwell_s: Dwell,
    },
    SteppedSine {
        mean_deg: f64,
        amplitude_deg: f64,
        freq_hz: Vec<f64>,
        settle_periods: u32,
        estimate_periods: u32,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum PressureSeg {
    Constant {
        duration_s: f64,
        pressure_mpa: f64,
    },
    Ramp {
        duration_s: f64,
        from_mpa: f64,
        to_mpa: f64,
    },
    Steps {
        levels_mpa: Vec<f64>,
        dwell_s: Dwell,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum SpeedSeg {
    Constant {
        duration_s: f64,
        speed_rpm: f64,
    },
    Ramp {
        duration_s: f64,
        from_rpm: f64,
        to_rpm: f64,
    },
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum TemperatureSeg {
    Constant {
        duration_s: f64,
        temperature_degc: f64,
    },
    Ramp {
        duration_s: f64,
        from_degc: f64,
        to_degc: f64,
    },
}

// ---------------------------------------------------------------------------------------
// Validation helpers
// ---------------------------------------------------------------------------------------

#[derive(Clone, Copy)]
enum Lim {
    Open,
    Incl(f64),
    Excl(f64),
}

/// A physical quantity as written in the TOML file.
struct Qty {
    unit: &'static str,
    lo: f64,
    hi: f64,
    scale: f64,
    offset: f64,
}

const ANGLE: Qty = Qty {
    unit: "deg",
    lo: -MAX_COMMAND_DEG,
    hi: MAX_COMMAND_DEG,
    scale: DEG,
    offset: 0.0,
};
const PRESSURE: Qty = Qty {
    unit: "MPa",
    lo: 0.0,
    hi: MAX_PRESSURE_MPA,
    scale: MPA,
    offset: 0.0,
};
const SPEED: Qty = Qty {
    unit: "rpm",
    lo: 0.0,
    hi: MAX_SPEED_RPM,
    scale: RPM,
    offset: 0.0,
};
const TEMPERATURE: Qty = Qty {
    unit: "degC",
    lo: TEMPERATURE_RANGE_DEGC.0,
    hi: TEMPERATURE_RANGE_DEGC.1,
    scale: 1.0,
    offset: ZERO_CELSIUS_K,
};

fn bound_text(lo: Lim, hi: Lim, unit: &str) -> String {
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

struct Ctx<'a> {
    origin: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn line(&self, offset: usize) -> Option<usize> {
        let bytes = self.text.as_bytes();
        let end = offset.min(bytes.len());
        Some(bytes[..end].iter().filter(|&&b| b == b'\n').count() + 1)
    }

    fn structure(&self, path: &str, line: Option<usize>, message: impl Into<String>) -> DutyError {
        DutyError::Structure {
            origin: self.origin.to_string(),
            path: path.to_string(),
            line,
            message: message.into(),
        }
    }

    fn value_err(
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
    fn num(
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
    fn qty(&self, path: &str, line: Option<usize>, value: f64, q: &Qty) -> Result<f64, DutyError> {
        let v = self.num(path, line, value, q.unit, Lim::Incl(q.lo), Lim::Incl(q.hi))?;
        Ok(v * q.scale + q.offset)
    }

    fn duration(&self, path: &str, line: Option<usize>, value: f64) -> Result<f64, DutyError> {
        self.num(
            path,
            line,
            value,
            "s",
            Lim::Excl(0.0),
            Lim::Incl(MAX_CYCLE_S),
        )
    }

    fn freq(&self, path: &str, line: Option<usize>, value: f64) -> Result<f64, DutyError> {
        self.num(
            path,
            line,
            value,
            "Hz",
            Lim::Excl(0.0),
            Lim::Incl(MAX_FREQ_HZ),
        )
    }

    fn phase_rad(&self, path: &str, line: Option<usize>, value: f64) -> Result<f64, DutyError> {
        Ok(self.num(path, line, value, "deg", Lim::Open, Lim::Open)? * DEG)
    }

    /// Mean and amplitude of a wave (deg in the file), returned in rad.
    fn wave(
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
    fn finite_phase(&self, path: &str, line: Option<usize>, phase: f64) -> Result<(), DutyError> {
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

    fn dwells(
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
struct Spec {
    dur: f64,
    shape: Shape,
    kind: &'static str,
    path: String,
    periods: Option<(u32, u32)>,
}

fn spec(dur: f64, shape: Shape, kind: &'static str, path: &str) -> Spec {
    Spec {
        dur,
        shape,
        kind,
        path: path.to_string(),
        periods: None,
    }
}

fn steps(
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
trait SegKind: for<'de> Deserialize<'de> {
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
fn parse_table<T: for<'de> Deserialize<'de>>(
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

fn compile_track<S: SegKind>(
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

fn constant_track(value: f64, cycle: f64, path: &str, line: Option<usize>) -> Track {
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
fn channel<S: SegKind>(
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
fn index_windows(windows: &[Window]) -> Vec<(String, Vec<(f64, f64)>)> {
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

fn find_set_points(angle: &Track, load: &Track, speed: &Track, cycle: f64) -> Vec<SetPoint> {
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

fn find_stepped_sine(angle: &Track) -> Option<SteppedSineInfo> {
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

// ---------------------------------------------------------------------------------------
// Cursor: the same lookups, remembered between calls
// ---------------------------------------------------------------------------------------

/// Whether `xs` is sorted (non-decreasing) and free of NaN, so that a remembered partition
/// point can be proven right by comparing against its two neighbours only.
fn sorted_no_nan(mut xs: impl Iterator<Item = f64>) -> bool {
    let Some(mut prev) = xs.next() else {
        return true;
    };
    if prev.is_nan() {
        return false;
    }
    for x in xs {
        if x.is_nan() || x < prev {
            return false;
        }
        prev = x;
    }
    true
}

/// How a cursor evaluates one channel's current piece: a shaped piece through
/// [`Piece::value`], otherwise a fixed value (the value of a `Shape::Const` piece whatever
/// the time, or 0 for an empty track, as [`Track::value`]).
#[derive(Debug, Clone, Copy)]
struct PieceEval<'a> {
    shaped: Option<&'a Piece>,
    fixed: f64,
}

impl<'a> PieceEval<'a> {
    const ZERO: PieceEval<'static> = PieceEval {
        shaped: None,
        fixed: 0.0,
    };

    fn of(piece: Option<&'a Piece>) -> PieceEval<'a> {
        match piece {
            None => PieceEval::ZERO,
            Some(p) => match p.shape {
                Shape::Const(v) => PieceEval {
                    shaped: None,
                    fixed: v,
                },
                _ => PieceEval {
                    shaped: Some(p),
                    fixed: 0.0,
                },
            },
        }
    }

    /// [`Track::value`] of the remembered piece. The fixed case inlines; a shaped piece is
    /// evaluated out of line (its trigonometry dwarfs the call).
    #[inline(always)]
    fn value(&self, tc: f64) -> f64 {
        match self.shaped {
            None => self.fixed,
            Some(p) => Self::shaped(p, tc),
        }
    }

    #[inline(never)]
    fn shaped(p: &Piece, tc: f64) -> f64 {
        p.value(tc)
    }
}

/// One channel's remembered piece: [`Track::piece_index`] gives the piece of `eval` for
/// every cycle time in `[lo, hi)` (an empty interval when the track's starts are not sorted,
/// so that the cursor always searches).
#[derive(Debug, Clone, Copy)]
struct TrackPos<'a> {
    lo: f64,
    hi: f64,
    eval: PieceEval<'a>,
}

impl<'a> TrackPos<'a> {
    const UNSET: TrackPos<'static> = TrackPos {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
        eval: PieceEval::ZERO,
    };

    /// The reference search, and the interval over which its answer holds.
    fn seek(track: &'a Track, sorted: bool, tc: f64) -> TrackPos<'a> {
        let i = track.piece_index(tc);
        let eval = PieceEval::of(track.pieces.get(i));
        if !sorted || track.pieces.is_empty() {
            return TrackPos {
                eval,
                ..TrackPos::UNSET
            };
        }
        // piece_index = partition_point(s <= tc) - 1, saturating: index 0 for every tc below
        // starts[1], index i > 0 for starts[i] <= tc < starts[i + 1] (the last one open above)
        let lo = if i == 0 {
            f64::NEG_INFINITY
        } else {
            track.starts[i]
        };
        let hi = track.starts.get(i + 1).copied().unwrap_or(f64::INFINITY);
        TrackPos { lo, hi, eval }
    }
}

/// One window name's remembered partition point `k` of its merged intervals (`iv.0 <= tc`
/// for the first `k`): valid for every cycle time in `[lo, hi)`; `end` is the end of
/// interval `k - 1` (-inf for `k = 0`).
#[derive(Debug, Clone, Copy)]
struct WindowPos {
    lo: f64,
    hi: f64,
    end: f64,
}

impl WindowPos {
    const UNSET: WindowPos = WindowPos {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
        end: f64::NEG_INFINITY,
    };

    /// The reference search and its answer, with the interval over which they hold.
    fn seek(intervals: &[(f64, f64)], sorted: bool, tc: f64) -> (WindowPos, bool) {
        let k = intervals.partition_point(|iv| iv.0 <= tc);
        let inside = k > 0 && intervals.get(k - 1).is_some_and(|iv| tc < iv.1);
        if !sorted {
            return (WindowPos::UNSET, inside);
        }
        let (lo, end) = match k {
            0 => (f64::NEG_INFINITY, f64::NEG_INFINITY),
            _ => intervals[k - 1],
        };
        let hi = intervals.get(k).map_or(f64::INFINITY, |iv| iv.0);
        (WindowPos { lo, hi, end }, inside)
    }
}

/// A position in a [`DutyCycle`] for a caller whose time mostly moves forward in small
/// steps (the simulator): [`DutyCursor::sample`] and [`DutyCursor::in_window_id`] return
/// exactly (bit for bit) what [`DutyCycle::sample`] and [`DutyCycle::in_window_id`] return
/// for the same time, but remember the cycle, the piece of every channel and the interval of
/// every window they found last. A remembered answer is used only where it is proven to hold
/// (the time lies between the two neighbouring boundaries); otherwise, after a boundary, a
/// backward step or a jump, the cursor runs the reference search again. So each lookup is
/// O(1) amortised for a monotone time, and never different from the reference.
#[derive(Debug, Clone)]
pub struct DutyCursor<'a> {
    duty: &'a DutyCycle,
    /// Copies of the duty's cycle length and duration, s.
    cycle_s: f64,
    duration_s: f64,
    /// The last time asked for (bits) and its cycle time.
    t_bits: u64,
    tc: f64,
    /// For `t_s` in `[wrap_lo, wrap_hi)` the cycle time is `(t_s - wrap_nc).clamp(0, cycle)`
    /// with `wrap_nc = floor(t_s / cycle) * cycle` of the reference (see `cycle_time_slow`).
    wrap_lo: f64,
    wrap_hi: f64,
    wrap_nc: f64,
    /// Whether the cycle length allows the division-free form (finite, far from underflow).
    wrap_ok: bool,
    /// angle, load, boost, speed, ambient.
    tracks: [TrackPos<'a>; 5],
    tracks_sorted: [bool; 5],
    /// Intersection of the five tracks' intervals: all five pieces hold in `[lo, hi)`.
    lo: f64,
    hi: f64,
    windows: Vec<WindowPos>,
    windows_sorted: Vec<bool>,
}

impl<'a> DutyCursor<'a> {
    /// A cursor at no position yet (the first lookup searches).
    pub fn new(duty: &'a DutyCycle) -> Self {
        let tracks_sorted = duty
            .tracks()
            .map(|t| sorted_no_nan(t.starts.iter().copied()));
        let windows_sorted = duty
            .window_index
            .iter()
            .map(|(_, v)| sorted_no_nan(v.iter().map(|iv| iv.0)))
            .collect();
        DutyCursor {
            duty,
            cycle_s: duty.cycle_s,
            duration_s: duty.duration_s,
            t_bits: 0.0f64.to_bits(),
            tc: duty.cycle_time(0.0),
            wrap_lo: f64::INFINITY,
            wrap_hi: f64::NEG_INFINITY,
            wrap_nc: 0.0,
            wrap_ok: duty.cycle_s.is_finite() && duty.cycle_s > 1e-300,
            tracks: [TrackPos::UNSET; 5],
            tracks_sorted,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            windows: vec![WindowPos::UNSET; duty.window_index.len()],
            windows_sorted,
        }
    }

    /// The duty cycle this cursor walks.
    pub fn duty(&self) -> &'a DutyCycle {
        self.duty
    }

    /// [`DutyCycle::cycle_time`], bit for bit.
    #[inline(always)]
    pub fn cycle_time(&mut self, t_s: f64) -> f64 {
        let bits = t_s.to_bits();
        if bits != self.t_bits {
            self.t_bits = bits;
            self.tc = if self.wrap_lo <= t_s && t_s < self.wrap_hi {
                // same operations as the general branch of DutyCycle::cycle_time, with the
                // same floor(t_s / cycle) (proven in cycle_time_slow)
                (t_s - self.wrap_nc).clamp(0.0, self.cycle_s)
            } else {
                self.cycle_time_slow(t_s)
            };
        }
        self.tc
    }

    /// The reference [`DutyCycle::cycle_time`], and the range of times over which the cycle
    /// it found holds.
    ///
    /// In the first cycle (`0 < t < cycle`, `t < duration`) the reference returns `t`, which
    /// is `(t - 0).clamp(0, cycle)`. Later (`cycle <= t < duration`) it returns
    /// `(t - n * cycle).clamp(0, cycle)` with `n = floor(t / cycle)`. Correctly rounded
    /// division is monotone, so every `t' >= t` has `floor(t' / cycle) >= n`; and every
    /// `t' < h = fl(fl((n + 1) cycle) (1 - 1e-9))` has an exact quotient below
    /// `(n + 1)(1 - 0.99e-9)`, which is more than one ulp below `n + 1` (for `n < 2^52`), so
    /// it rounds below `n + 1` and its floor is at most `n`. Over `[t, min(h, duration))`
    /// the reference therefore takes the same branch with the same `n`.
    #[cold]
    #[inline(never)]
    fn cycle_time_slow(&mut self, t_s: f64) -> f64 {
        let d = self.duty;
        let c = d.cycle_s;
        self.wrap_lo = f64::INFINITY;
        self.wrap_hi = f64::NEG_INFINITY;
        if self.wrap_ok && t_s > 0.0 && t_s < d.duration_s {
            if t_s < c {
                self.wrap_lo = f64::from_bits(1); // smallest positive: excludes +-0
                self.wrap_hi = c;
                self.wrap_nc = 0.0;
            } else {
                let n = (t_s / c).floor();
                let h = ((n + 1.0) * c) * (1.0 - 1e-9);
                if n < 4.0e15 && h.is_finite() {
                    self.wrap_lo = t_s;
                    self.wrap_hi = h.min(d.duration_s);
                    self.wrap_nc = n * c;
                }
            }
        }
        d.cycle_time(t_s)
    }

    /// [`DutyCycle::sample`], bit for bit.
    #[inline(always)]
    pub fn sample(&mut self, t_s: f64) -> DutySample {
        let tc = self.cycle_time(t_s);
        if !(self.lo <= tc && tc < self.hi) {
            self.seek_tracks(tc);
        }
        let [a, l, b, s, m] = &self.tracks;
        DutySample {
            angle_cmd_rad: a.eval.value(tc),
            load_pressure_pa: l.eval.value(tc),
            boost_pressure_pa: b.eval.value(tc),
            shaft_speed_rad_s: s.eval.value(tc),
            ambient_k: m.eval.value(tc),
        }
    }

    #[cold]
    #[inline(never)]
    fn seek_tracks(&mut self, tc: f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for ((pos, track), &sorted) in self
            .tracks
            .iter_mut()
            .zip(self.duty.tracks())
            .zip(&self.tracks_sorted)
        {
            if !(pos.lo <= tc && tc < pos.hi) {
                *pos = TrackPos::seek(track, sorted, tc);
            }
            lo = lo.max(pos.lo);
            hi = hi.min(pos.hi);
        }
        self.lo = lo;
        self.hi = hi;
    }

    /// [`DutyCycle::in_window_id`], bit for bit.
    #[inline(always)]
    pub fn in_window_id(&mut self, id: usize, t_s: f64) -> bool {
        if !(t_s >= 0.0 && t_s <= self.duration_s) {
            return false;
        }
        let tc = self.cycle_time(t_s);
        let Some(pos) = self.windows.get(id) else {
            return false;
        };
        if pos.lo <= tc && tc < pos.hi {
            return tc < pos.end;
        }
        self.seek_window(id, tc)
    }

    #[cold]
    #[inline(never)]
    fn seek_window(&mut self, id: usize, tc: f64) -> bool {
        let intervals = &self.duty.window_index[id].1;
        let (pos, inside) = WindowPos::seek(intervals, self.windows_sorted[id], tc);
        self.windows[id] = pos;
        inside
    }
}

// ---------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
        assert!(close(a, b, tol), "{what}: {a} != {b} (tol {tol})");
    }

    /// The ```toml block of the module doc comment.
    fn doc_example() -> String {
        let src = include_str!("duty.rs");
        let mut out = String::new();
        let mut inside = false;
        for line in src.lines() {
            let Some(rest) = line.strip_prefix("//!") else {
                continue;
            };
            let rest = rest.strip_prefix(' ').unwrap_or(rest);
            if !inside && rest.trim() == "```toml" {
                inside = true;
                continue;
            }
            if inside && rest.trim() == "```" {
                break;
            }
            if inside {
                out.push_str(rest);
                out.push('\n');
            }
        }
        out
    }

    /// A small valid duty to mutate in the error tests.
    const BASE: &str = r#"
name = "t"
label = "test"
initial_temperature_degc = 40
shaft_speed_rpm = 7000
boost_pressure_mpa = 0.5
ambient_temperature_degc = 40
load_pressure = [
  { kind = "constant", duration_s = 2, pressure_mpa = 28 },
  { kind = "constant", duration_s = 2, pressure_mpa = 10 },
]
angle = [
  { kind = "constant", duration_s = 1, angle_deg = 18 },
  { kind = "constant", duration_s = 1, angle_deg = 18 },
  { kind = "ramp", duration_s = 1, from_deg = 18, to_deg = 5 },
  { kind = "sine", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 },
]
"#;

    fn err(text: &str) -> String {
        match DutyCycle::from_toml_str(text, "case.toml") {
            Ok(_) => panic!("expected an error for:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    fn has(msg: &str, parts: &[&str]) {
        for p in parts {
            assert!(msg.contains(p), "message lacks `{p}`:\n{msg}");
        }
    }

    #[test]
    fn base_case_is_valid() {
        let d = DutyCycle::from_toml_str(BASE, "case.toml").unwrap();
        assert_close(d.cycle_s(), 4.0, 1e-12, "cycle");
        assert_close(d.duration_s(), 4.0, 1e-12, "duration");
    }

    #[test]
    fn every_builtin_loads_and_validates() {
        for &name in DutyCycle::builtin_names() {
            let d = DutyCycle::builtin(name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(d.name(), name, "name key must equal the file stem");
            assert!(!d.label().is_empty());
            assert!(!d.description().is_empty(), "{name}: description");
            assert!(d.cycle_s() > 0.0 && d.duration_s() >= d.cycle_s());
            // Every built-in stays within the prototype's and the 37 kW design's 18 deg.
            d.validate_against(18.0 * DEG)
                .unwrap_or_else(|e| panic!("{e}"));
            assert!(d.validate_against(10.0 * DEG).is_err(), "{name}");
            assert!(DutyCycle::load(name).is_ok());
            // The name -> text table and the name list agree.
            assert!(DutyCycle::builtin_toml(name).is_some());
            // Windows lie within the cycle.
            for w in d.windows() {
                assert!(
                    0.0 <= w.t0_s && w.t0_s < w.t1_s && w.t1_s <= d.cycle_s(),
                    "{w:?}"
                );
            }
        }
    }

    #[test]
    fn unknown_builtin_lists_valid_names() {
        let e = DutyCycle::builtin("nope").unwrap_err().to_string();
        has(
            &e,
            &["nope", "evdp37kw-reference", "sweep-8-20hz", "flow-angle"],
        );
        let e = DutyCycle::load("/nonexistent/dir/x.toml")
            .unwrap_err()
            .to_string();
        has(&e, &["/nonexistent/dir/x.toml", "evdp37kw-reference"]);
    }

    #[test]
    fn load_reads_a_file() {
        let dir = std::env::temp_dir().join(format!("duty_test_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("mine.toml");
        std::fs::write(&path, BASE).unwrap();
        let p = path.to_string_lossy().to_string();
        let d = DutyCycle::load(&p).unwrap();
        assert_eq!(d.origin(), p);
        std::fs::write(&path, BASE.replace("angle_deg = 18 }", "angle_deg = 95 }")).unwrap();
        let e = DutyCycle::load(&p).unwrap_err().to_string();
        has(&e, &[&p, "angle[0].angle_deg", "95"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn reference_samples() {
        let d = DutyCycle::builtin("evdp37kw-reference").unwrap();
        assert_eq!(d.label(), "reconstruction from seed clues");
        assert_close(d.cycle_s(), 10.0, 1e-12, "cycle");
        assert_close(d.duration_s(), 1800.0, 1e-12, "duration");
        assert_close(d.initial_temperature_k(), 343.15, 1e-9, "T0");
        assert!(!d.hold_temperatures());
        let w = 7000.0 * 2.0 * PI / 60.0;
        let check = |t: f64, ang_deg: f64, p_mpa: f64| {
            let s = d.sample(t);
            assert_close(
                s.angle_cmd_rad,
                ang_deg * DEG,
                1e-12,
                &format!("angle at {t}"),
            );
            assert_close(
                s.load_pressure_pa,
                p_mpa * 1e6,
                1e-3,
                &format!("load at {t}"),
            );
            assert_close(s.boost_pressure_pa, 0.5e6, 1e-6, "boost");
            assert_close(s.shaft_speed_rad_s, w, 1e-9, "speed");
            assert_close(s.ambient_k, 343.15, 1e-9, "ambient");
        };
        check(0.0, 18.0, 28.0);
        check(1.0, 18.0, 28.0);
        // square 0 +- 4 at 5 Hz from 2 s (MODEL.md 5, revised), unloaded at 1 MPa: high (4) for
        // 2.0-2.1, low (-4) for 2.1-2.2 ...
        check(2.05, 4.0, 1.0);
        check(2.15, -4.0, 1.0);
        check(2.5, -4.0, 1.0); // 2.5 s is an edge: it belongs to the low half that starts there
        check(2.55, -4.0, 1.0);
        check(2.65, 4.0, 1.0);
        check(5.0, 5.4, 10.0);
        check(9.999, 5.4, 10.0);
        // cycle wrap: 1001 s = cycle 100 + 1 s
        check(1001.0, 18.0, 28.0);
        check(1002.15, -4.0, 1.0);
        check(1795.0, 5.4, 10.0);
        // end of the run: the last value of the last cycle; beyond it: held
        check(1800.0, 5.4, 10.0);
        check(5000.0, 5.4, 10.0);
        check(-1.0, 18.0, 28.0);
        check(f64::NAN, 18.0, 28.0);
        assert_close(d.max_abs_angle_rad(), 18.0 * DEG, 1e-15, "max angle");
    }

    #[test]
    fn reference_windows() {
        let d = DutyCycle::builtin("evdp37kw-reference").unwrap();
        let names: Vec<&str> = d.window_names().collect();
        assert_eq!(names, ["full_load", "part_load", "settled"]);
        assert!(d.in_window("full_load", 1.0));
        assert!(d.in_window("full_load", 0.5));
        assert!(!d.in_window("full_load", 2.0));
        assert!(!d.in_window("full_load", 0.4));
        assert!(d.in_window("part_load", 4.0));
        assert!(!d.in_window("part_load", 3.99));
        assert!(d.in_window("settled", 1.0) && d.in_window("settled", 7.0));
        assert!(!d.in_window("settled", 2.5) && !d.in_window("settled", 3.5));
        // every cycle
        assert!(d.in_window("full_load", 1791.0) && d.in_window("part_load", 1009.0));
        assert!(!d.in_window("full_load", 1802.0) && !d.in_window("full_load", -9.0));
        assert!(!d.in_window("no_such", 1.0));
        let sp = d.set_points();
        assert_eq!(sp.len(), 2, "{sp:?}");
        assert_close(sp[0].t_end_s, 2.0, 1e-12, "sp0 end");
        assert_close(sp[1].t_start_s, 3.0, 1e-12, "sp1 start");
        assert_close(sp[1].load_pressure_pa, 10e6, 1e-6, "sp1 p");
        assert!(d.stepped_sine().is_none());
    }

    #[test]
    fn sweep_frequency_table() {
        let d = DutyCycle::builtin("sweep-8-20hz").unwrap();
        assert!(d.hold_temperatures());
        let info = d.stepped_sine().unwrap();
        assert_close(info.mean_rad, 9.0 * DEG, 1e-15, "mean");
        assert_close(info.amplitude_rad, 2.5 * DEG, 1e-15, "amp");
        let f: Vec<f64> = info.frequencies.iter().map(|s| s.freq_hz).collect();
        assert_eq!(f, [8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]);
        let mut t = 0.3; // lead-in
        for s in &info.frequencies {
            assert_close(s.t_start_s, t, 1e-12, "start");
            assert_close(s.settle_end_s, t + 3.0 / s.freq_hz, 1e-12, "settle end");
            assert_close(s.t_end_s, t + 13.0 / s.freq_hz, 1e-12, "end");
            assert_eq!((s.settle_periods, s.estimate_periods), (3, 10));
            // starts at the mean, quarter period later at mean + amplitude
            assert_close(
                d.sample(s.t_start_s).angle_cmd_rad,
                9.0 * DEG,
                1e-12,
                "at start",
            );
            let q = s.t_start_s + 0.25 / s.freq_hz;
            assert_close(d.sample(q).angle_cmd_rad, 11.5 * DEG, 1e-9, "quarter");
            t = s.t_end_s;
        }
        let expect: f64 = 0.3
            + [8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]
                .iter()
                .map(|f| 13.0 / f)
                .sum::<f64>();
        assert_close(d.cycle_s(), expect, 1e-12, "cycle");
        assert_close(d.duration_s(), expect, 1e-12, "duration");
        let s = d.sample(0.1);
        assert_close(s.angle_cmd_rad, 9.0 * DEG, 1e-15, "lead-in");
        assert_close(s.load_pressure_pa, 28e6, 1e-6, "load");
        assert_close(s.ambient_k, 343.15, 1e-9, "ambient");
        assert_close(d.initial_temperature_k(), 343.15, 1e-9, "T0");
    }

    #[test]
    fn flow_angle_protocol() {
        let d = DutyCycle::builtin("flow-angle").unwrap();
        let sp = d.set_points();
        let angles: Vec<f64> = sp
            .iter()
            .map(|s| (s.angle_cmd_rad / DEG * 10.0).round() / 10.0)
            .collect();
        assert_eq!(
            angles,
            [-18.0, -15.0, -12.0, -10.0, -8.0, -5.0, -2.5, 2.5, 5.0, 8.0, 10.0, 12.0, 15.0, 18.0]
        );
        for s in &sp {
            assert_close(s.load_pressure_pa, 3.5e6, 1e-6, "p");
            assert_close(s.t_end_s - s.t_start_s, 1.5, 1e-9, "dwell");
        }
        assert_close(d.cycle_s(), 21.0, 1e-9, "cycle");
        assert_close(d.initial_temperature_k(), 313.15, 1e-9, "T0");
        assert_close(d.sample(0.0).ambient_k, 313.15, 1e-9, "ambient");
        // settled = last 60 % of each dwell
        let settled: Vec<&Window> = d.windows().iter().filter(|w| w.name == "settled").collect();
        assert_eq!(settled.len(), 14);
        assert_close(settled[0].t0_s, 0.6, 1e-12, "w0");
        assert_close(settled[0].t1_s, 1.5, 1e-12, "w0");
        assert!(!d.in_window("settled", 0.5) && d.in_window("settled", 0.7));
        assert!(!d.in_window("settled", 1.6) && d.in_window("settled", 2.2));
    }

    #[test]
    fn flow_pressure_protocol() {
        let d = DutyCycle::builtin("flow-pressure").unwrap();
        let sp = d.set_points();
        assert_eq!(sp.len(), 44);
        let pressures = [
            3.3, 5.0, 8.0, 10.0, 13.0, 15.0, 17.0, 18.0, 19.0, 20.0, 21.0,
        ];
        for (i, s) in sp.iter().enumerate() {
            let a = [2.5, 5.0, 8.0, 18.0][i / 11];
            assert_close(s.angle_cmd_rad, a * DEG, 1e-12, "angle");
            assert_close(s.load_pressure_pa, pressures[i % 11] * 1e6, 1e-6, "p");
            assert_close(s.t_start_s, i as f64, 1e-9, "start");
            assert_close(s.t_end_s, i as f64 + 1.0, 1e-9, "end");
        }
        assert_close(d.cycle_s(), 44.0, 1e-9, "cycle");
        assert_eq!(
            d.windows().iter().filter(|w| w.name == "settled").count(),
            44
        );
    }

    #[test]
    fn frequency_sweep_protocol() {
        let d = DutyCycle::builtin("frequency-sweep").unwrap();
        let info = d.stepped_sine().unwrap();
        let f: Vec<f64> = info.frequencies.iter().map(|s| s.freq_hz).collect();
        assert_eq!(f.len(), 15);
        assert_eq!(f[0], 0.02);
        assert_eq!(f[14], 20.5);
        for w in f.windows(2) {
            let r = w[1] / w[0];
            assert!(r > 1.55 && r < 1.75, "not log-spaced: {w:?}");
        }
        for s in &info.frequencies {
            let (settle, est) = (s.settle_periods, s.estimate_periods);
            if s.freq_hz >= 1.0 {
                assert_eq!((settle, est), (3, 10));
            } else if s.freq_hz >= 0.1 {
                assert_eq!((settle, est), (1, 2));
            } else {
                assert_eq!((settle, est), (0, 1));
            }
            assert_close(
                s.t_end_s - s.t_start_s,
                f64::from(settle + est) / s.freq_hz,
                1e-9,
                "len",
            );
            assert_close(s.amplitude_rad, 2.5 * DEG, 1e-15, "amp");
            assert_close(s.mean_rad, 9.0 * DEG, 1e-15, "mean");
        }
        assert!(d.duration_s() < 250.0, "{}", d.duration_s());
        assert_close(d.sample(1.0).load_pressure_pa, 3.5e6, 1e-6, "p");
        // contiguous
        for w in info.frequencies.windows(2) {
            assert_close(w[0].t_end_s, w[1].t_start_s, 1e-12, "contiguous");
        }
    }

    #[test]
    fn doc_example_parses() {
        let text = doc_example();
        assert!(text.contains("stepped_sine"), "example not found");
        let d = DutyCycle::from_toml_str(&text, "doc example").unwrap_or_else(|e| panic!("{e}"));
        assert_close(d.cycle_s(), 13.95, 1e-9, "cycle");
        assert_close(d.duration_s(), 60.0, 1e-12, "duration");
        // ramp 9 -> 18 over 1..2 s
        assert_close(d.sample(1.5).angle_cmd_rad, 13.5 * DEG, 1e-12, "ramp");
        // sine 9 +- 2.5 at 2 Hz from 2 s: quarter period at 2.125 s
        assert_close(d.sample(2.125).angle_cmd_rad, 11.5 * DEG, 1e-9, "sine");
        // square from 4 s: high
        assert_close(d.sample(4.01).angle_cmd_rad, 18.0 * DEG, 1e-12, "square");
        // swept sine starts at the mean
        assert_close(d.sample(5.0).angle_cmd_rad, 9.0 * DEG, 1e-12, "chirp");
        // steps 2.5, 5, 8 from 9 s
        assert_close(d.sample(10.5).angle_cmd_rad, 5.0 * DEG, 1e-12, "steps");
        // load: ramp 28 -> 10 over 8.95..9.95, steps 10 | 15
        assert_close(d.sample(9.45).load_pressure_pa, 19e6, 1e-3, "load ramp");
        assert_close(d.sample(12.5).load_pressure_pa, 15e6, 1e-6, "load steps");
        // ambient ramp 40 -> 45 over the cycle
        assert_close(d.sample(13.95 / 2.0).ambient_k, 315.65, 1e-9, "ambient");
        // cycle wrap into the second cycle
        assert_close(
            d.sample(13.95 + 1.5).angle_cmd_rad,
            13.5 * DEG,
            1e-9,
            "wrap",
        );
        assert_eq!(d.assumptions(), ["boost pressure 0.5 MPa"]);
        let info = d.stepped_sine().unwrap();
        assert_eq!(info.frequencies.len(), 2);
        assert_close(info.frequencies[0].t_start_s, 12.0, 1e-9, "ss start");
        // set points: [0,1) 9 deg @28, steps [9,10) [10,11) [11,12) @ 28 / 28 / 10 MPa
        let sp = d.set_points();
        assert_eq!(sp.len(), 5, "{sp:?}");
        assert!(d.in_window("full_load", 0.7));
        assert!(d.in_window("settled", 0.7) && !d.in_window("settled", 0.3));
        // the summary serialises
        let json = serde_json::to_string(&d.summary()).unwrap();
        assert!(json.contains("\"cycle_s\""));
        let json = serde_json::to_string(&d.sample(1.0)).unwrap();
        assert!(json.contains("angle_cmd_rad"));
        // array-of-tables syntax is the same format
        let alt = text.replace(
            "ambient_temperature = [\n  { kind = \"ramp\", duration_s = 13.95, from_degc = 40.0, to_degc = 45.0 },\n]",
            "[[ambient_temperature]]\nkind = \"ramp\"\nduration_s = 13.95\nfrom_degc = 40.0\nto_degc = 45.0",
        );
        assert_ne!(alt, text);
        // [[...]] tables must come after the top-level keys: move that block to the end
        let (head, tail) = alt.split_once("[[ambient_temperature]]").unwrap();
        let (block, rest) = tail.split_once("\nwindows").unwrap();
        let moved = format!("{head}windows{rest}\n[[ambient_temperature]]{block}\n");
        let d2 = DutyCycle::from_toml_str(&moved, "alt").unwrap_or_else(|e| panic!("{e}\n{moved}"));
        assert_eq!(d2.sample(3.3), d.sample(3.3));
    }

    // ----- bad input -----

    #[test]
    fn unknown_key() {
        let e = err(&BASE.replace(
            "angle_deg = 18 },\n  { kind = \"ramp\"",
            "angle_deg = 18, speed = 3 },\n  { kind = \"ramp\"",
        ));
        has(
            &e,
            &["case.toml", "angle[1]", "unknown field `speed`", "line"],
        );
        let e = err(&format!("bogus_key = 1\n{BASE}"));
        has(&e, &["case.toml", "unknown field `bogus_key`", "line 1"]);
        let e = err(&format!(
            "{BASE}windows = [{{ name = \"a\", t0_s = 0, t1_s = 1, t2_s = 3 }}]\n"
        ));
        has(&e, &["windows[0]", "unknown field `t2_s`"]);
        let e = err(&BASE.replace("kind = \"ramp\"", "kind = \"rampe\""));
        has(&e, &["angle[2]", "unknown variant `rampe`"]);
    }

    #[test]
    fn missing_key() {
        let e = err(&BASE.replace("label = \"test\"\n", ""));
        has(&e, &["case.toml", "missing field `label`"]);
        let e = err(&BASE.replace(
            "{ kind = \"ramp\", duration_s = 1, from_deg = 18",
            "{ kind = \"ramp\", duration_s = 1",
        ));
        has(&e, &["case.toml", "angle[2]", "missing field `from_deg`"]);
        let e = err(&BASE.replace("shaft_speed_rpm = 7000\n", ""));
        has(
            &e,
            &[
                "case.toml",
                "shaft_speed",
                "missing channel",
                "shaft_speed_rpm",
            ],
        );
        let e = err(&BASE.replace(
            "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"ramp\"",
            "{ angle_deg = 18 },\n  { kind = \"ramp\"",
        ));
        has(&e, &["angle[1]", "missing field `kind`"]);
    }

    #[test]
    fn bad_durations() {
        let ramp = "{ kind = \"ramp\", duration_s = 1,";
        for (bad, shown) in [
            ("-1", "-1"),
            ("0", "0"),
            ("nan", "NaN"),
            ("inf", "inf"),
            ("-inf", "-inf"),
        ] {
            let e = err(&BASE.replace(ramp, &format!("{{ kind = \"ramp\", duration_s = {bad},")));
            has(
                &e,
                &[
                    "case.toml",
                    &format!("angle[2].duration_s = {shown} s: must be"),
                    "> 0 s",
                ],
            );
        }
        let e = err(&BASE.replace(ramp, "{ kind = \"ramp\", duration_s = -1,"));
        has(
            &e,
            &["case.toml: angle[2].duration_s = -1 s: must be > 0 s and <= 3600 s (line 15)"],
        );
        let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = 10, duration_s = 3 }"));
        has(&e, &["case.toml", "duplicate key", "line"]);
        // dwell
        let steps = BASE.replace(
            "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"constant\", duration_s = 1, angle_deg = 18 },",
            "{ kind = \"steps\", levels_deg = [1, 2], dwell_s = [1, -1] },",
        );
        has(&err(&steps), &["angle[0].dwell_s[1] = -1 s", "> 0 s"]);
        let steps2 = steps.replace("dwell_s = [1, -1]", "dwell_s = [1, 1, 1]");
        has(
            &err(&steps2),
            &["angle[0].dwell_s", "3 entries", "2 levels"],
        );
        let steps3 = steps.replace("dwell_s = [1, -1]", "dwell_s = 1");
        assert!(DutyCycle::from_toml_str(&steps3, "x").is_ok());
        let steps4 = steps.replace("dwell_s = [1, -1]", "dwell_s = \"1\"");
        has(&err(&steps4), &["angle[0]", "invalid type"]);
        let e = err(&format!("repeat_until_s = 2\n{BASE}"));
        has(&e, &["repeat_until_s = 2 s", ">= one cycle (4 s"]);
        let e = err(&format!("repeat_until_s = -2\n{BASE}"));
        has(&e, &["repeat_until_s = -2 s", "> 0 s"]);
    }

    #[test]
    fn bad_pressure_speed_temperature() {
        let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = -3 }"));
        has(
            &e,
            &[
                "case.toml",
                "load_pressure[1].pressure_mpa = -3 MPa",
                ">= 0 MPa",
            ],
        );
        let e = err(&BASE.replace("boost_pressure_mpa = 0.5", "boost_pressure_mpa = -0.5"));
        has(&e, &["boost_pressure_mpa = -0.5 MPa", ">= 0 MPa"]);
        let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = 280 }"));
        has(
            &e,
            &["load_pressure[1].pressure_mpa = 280 MPa", "<= 100 MPa"],
        );
        let e = err(&BASE.replace("shaft_speed_rpm = 7000", "shaft_speed_rpm = -7000"));
        has(&e, &["shaft_speed_rpm = -7000 rpm", ">= 0 rpm"]);
        let e = err(&BASE.replace(
            "ambient_temperature_degc = 40",
            "ambient_temperature_degc = 343",
        ));
        has(&e, &["ambient_temperature_degc = 343 degC", "<= 300 degC"]);
        let e = err(&BASE.replace(
            "initial_temperature_degc = 40",
            "initial_temperature_degc = nan",
        ));
        has(&e, &["initial_temperature_degc = NaN degC", "finite"]);
        let e = err(&BASE.replace("shaft_speed_rpm = 7000", "shaft_speed_rpm = 7000\nshaft_speed = [{ kind = \"constant\", duration_s = 4, speed_rpm = 7000 }]"));
        has(&e, &["shaft_speed", "given twice"]);
    }

    #[test]
    fn bad_frequency() {
        for bad in ["0", "-5", "nan", "20000"] {
            let e = err(&BASE.replace("freq_hz = 5", &format!("freq_hz = {bad}")));
            has(
                &e,
                &["case.toml", "angle[3].freq_hz = ", " Hz: must be", "> 0 Hz"],
            );
        }
        let e = err(&BASE.replace("freq_hz = 5", "freq_hz = -5"));
        has(&e, &["angle[3].freq_hz = -5 Hz"]);
        let ss = BASE.replace(
            "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
            "{ kind = \"stepped_sine\", mean_deg = 9, amplitude_deg = 2.5, freq_hz = [5, 0], settle_periods = 1, estimate_periods = 4 }",
        );
        has(&err(&ss), &["angle[3].freq_hz[1] = 0 Hz", "> 0 Hz"]);
        let ss0 = ss.replace("freq_hz = [5, 0]", "freq_hz = []");
        has(&err(&ss0), &["angle[3].freq_hz", "empty"]);
        let ss1 = ss
            .replace("freq_hz = [5, 0]", "freq_hz = [5]")
            .replace("estimate_periods = 4", "estimate_periods = 0");
        has(&err(&ss1), &["angle[3].estimate_periods = 0", ">= 1"]);
        let ss2 = ss.replace("settle_periods = 1", "settle_periods = -1");
        has(&err(&ss2), &["angle[3]", "-1", "u32"]);
        // stepped sine 1 + 4 periods at 5 Hz = 1 s: the base case's length again
        let ok = ss.replace("freq_hz = [5, 0]", "freq_hz = [5]");
        assert!(DutyCycle::from_toml_str(&ok, "x").is_ok());
        let chirp = BASE.replace(
            "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
            "{ kind = \"swept_sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, f0_hz = 0, f1_hz = 5, law = \"log\" }",
        );
        has(&err(&chirp), &["angle[3].f0_hz = 0 Hz", "> 0 Hz"]);
        has(
            &err(&chirp.replace("\"log\"", "\"cubic\"")),
            &["angle[3]", "unknown variant `cubic`"],
        );
    }

    #[test]
    fn bad_angle() {
        let e = err(&BASE.replace("from_deg = 18", "from_deg = 95"));
        has(
            &e,
            &[
                "case.toml",
                "angle[2].from_deg = 95 deg",
                ">= -89 deg and <= 89 deg",
            ],
        );
        let e = err(&BASE.replace("from_deg = 18", "from_deg = -90"));
        has(&e, &["angle[2].from_deg = -90 deg"]);
        let e = err(&BASE.replace(
            "mean_deg = 9, amplitude_deg = 2.5",
            "mean_deg = 88, amplitude_deg = 2.5",
        ));
        has(
            &e,
            &[
                "angle[3].amplitude_deg = 2.5 deg",
                "|mean_deg| + amplitude_deg <= 89 deg",
            ],
        );
        let e = err(&BASE.replace("amplitude_deg = 2.5", "amplitude_deg = -2.5"));
        has(&e, &["angle[3].amplitude_deg = -2.5 deg", ">= 0 deg"]);
        // against a pump's own limit
        let d = DutyCycle::from_toml_str(BASE, "case.toml").unwrap();
        d.validate_against(18.0 * DEG).unwrap();
        let e = d.validate_against(15.0 * DEG).unwrap_err().to_string();
        has(
            &e,
            &[
                "case.toml",
                "angle[0]",
                "constant",
                "18 deg",
                "15",
                "line 13",
            ],
        );
        let e = d.validate_against(f64::NAN).unwrap_err().to_string();
        has(&e, &["max_angle_rad", "NaN"]);
        let steps = BASE.replace(
            "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"constant\", duration_s = 1, angle_deg = 18 },",
            "{ kind = \"steps\", levels_deg = [1, 17], dwell_s = 1 },",
        );
        let d = DutyCycle::from_toml_str(&steps, "s.toml").unwrap();
        let e = d.validate_against(16.0 * DEG).unwrap_err().to_string();
        has(&e, &["angle[0].levels_deg[1]", "steps"]);
    }

    #[test]
    fn unequal_and_empty_channels() {
        let e = err(&BASE.replace(
            "duration_s = 2, pressure_mpa = 10",
            "duration_s = 3, pressure_mpa = 10",
        ));
        has(
            &e,
            &[
                "case.toml",
                "load_pressure",
                "5 s",
                "4 s",
                "whole cycle",
                "1e-6 s",
            ],
        );
        let e = err(&BASE.replace(
            "duration_s = 2, pressure_mpa = 10",
            "duration_s = 1.5, pressure_mpa = 10",
        ));
        has(&e, &["load_pressure", "3.5 s"]);
        let (head, _) = BASE.split_once("angle = [").unwrap();
        let e = err(&format!("{head}angle = []\n"));
        has(&e, &["case.toml", "angle = []", "empty"]);
        let e = err(&BASE.replace(
            "load_pressure = [\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 10 },\n]",
            "load_pressure = []",
        ));
        has(&e, &["load_pressure = []", "empty"]);
        let e = err(&BASE.replace(
            "load_pressure = [\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },",
            "load_pressure = [\n  { kind = \"steps\", levels_mpa = [], dwell_s = 1 },\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },",
        ));
        has(&e, &["load_pressure[0].levels_mpa", "empty"]);
        let e = err(&BASE.replace("load_pressure = [\n", "load_pressure = [\n  3,\n"));
        has(&e, &["load_pressure[0]", "must be a table"]);
    }

    #[test]
    fn bad_windows() {
        let w = |s: &str| err(&format!("{BASE}windows = [{s}]\n"));
        has(
            &w("{ name = \"a\", t0_s = 1, t1_s = 0.5 }"),
            &["windows[0].t1_s = 0.5 s", "> 1 s"],
        );
        has(
            &w("{ name = \"a\", t0_s = -1, t1_s = 0.5 }"),
            &["windows[0].t0_s = -1 s", ">= 0 s"],
        );
        has(
            &w("{ name = \"a\", t0_s = 1, t1_s = 9 }"),
            &["windows[0].t1_s = 9 s", "<= 4"],
        );
        has(
            &w("{ name = \"\", t0_s = 1, t1_s = 2 }"),
            &["windows[0].name", "empty"],
        );
        has(
            &w("{ t0_s = 1, t1_s = 2 }"),
            &["windows[0]", "missing field `name`"],
        );
        let e = err(&format!(
            "{BASE}set_point_windows = {{ name = \"settled\", discard_fraction = 1.5 }}\n"
        ));
        has(&e, &["set_point_windows.discard_fraction = 1.5", "< 1"]);
        let d = DutyCycle::from_toml_str(
            &format!(
                "{BASE}set_point_windows = {{ name = \"settled\", discard_fraction = 0.5 }}\n"
            ),
            "x",
        )
        .unwrap();
        // two equal constant segments merge into one set point 0..2 s
        let sp = d.set_points();
        assert_eq!(sp.len(), 1, "{sp:?}");
        assert_close(sp[0].t_end_s, 2.0, 1e-12, "merged");
        assert!(d.in_window("settled", 1.5) && !d.in_window("settled", 0.9));
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        for text in [
            "",
            "=",
            "name = 3",
            "[[angle]]\n[[angle]]",
            "angle = 5",
            "\u{0}",
            "name = \"x\"\nlabel = \"y\"\n",
        ] {
            assert!(DutyCycle::from_toml_str(text, "g").is_err(), "{text:?}");
        }
    }

    #[test]
    fn square_and_chirp_shapes() {
        // linear chirp 1 -> 3 Hz over 1 s: phase(1 s) = 2 pi (1 + 1) = 4 pi -> back at the mean
        let text = BASE.replace(
            "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
            "{ kind = \"swept_sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, f0_hz = 1, f1_hz = 3, law = \"linear\" }",
        );
        let d = DutyCycle::from_toml_str(&text, "c").unwrap();
        assert_close(d.sample(3.0).angle_cmd_rad, 9.0 * DEG, 1e-12, "chirp start");
        assert_close(d.sample(4.0).angle_cmd_rad, 9.0 * DEG, 1e-9, "chirp end");
        // at tau = 0.5: phase = 2 pi (0.5 + 0.25) = 1.5 pi -> mean - amp
        assert_close(d.sample(3.5).angle_cmd_rad, 6.5 * DEG, 1e-9, "chirp mid");
        // log chirp 1 -> e Hz over 1 s: phase(tau) = 2 pi (e^tau - 1)
        let text = text.replace(
            "f1_hz = 3, law = \"linear\"",
            &format!("f1_hz = {}, law = \"log\"", std::f64::consts::E),
        );
        let d = DutyCycle::from_toml_str(&text, "c").unwrap();
        let tau: f64 = 0.3;
        let expect = 9.0 * DEG + 2.5 * DEG * (2.0 * PI * (tau.exp() - 1.0)).sin();
        assert_close(d.sample(3.0 + tau).angle_cmd_rad, expect, 1e-9, "log chirp");
        // a log chirp with f0 == f1 is a sine
        let text = text.replace(&format!("f1_hz = {}", std::f64::consts::E), "f1_hz = 1");
        let d = DutyCycle::from_toml_str(&text, "c").unwrap();
        let expect = 9.0 * DEG + 2.5 * DEG * (2.0 * PI * tau).sin();
        assert_close(
            d.sample(3.0 + tau).angle_cmd_rad,
            expect,
            1e-12,
            "flat log chirp",
        );
        // square with a 180 deg phase starts low
        let text = BASE.replace(
            "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
            "{ kind = \"square\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5, phase_deg = 180 }",
        );
        let d = DutyCycle::from_toml_str(&text, "c").unwrap();
        assert_close(d.sample(3.01).angle_cmd_rad, 6.5 * DEG, 1e-12, "square low");
        assert_close(
            d.sample(3.11).angle_cmd_rad,
            11.5 * DEG,
            1e-12,
            "square high",
        );
    }

    #[test]
    fn sample_is_fast() {
        // A rough guard against an accidental O(n) or allocating lookup: 1e6 samples of the
        // 44-segment protocol must take well under a second even in a debug build.
        let d = DutyCycle::builtin("flow-pressure").unwrap();
        let n = 1_000_000;
        let dt = d.duration_s() / n as f64;
        let start = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            acc += d.sample(i as f64 * dt).load_pressure_pa;
        }
        assert!(acc.is_finite());
        assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
    }

    // -----------------------------------------------------------------------------------
    // DutyCursor: bit-identical to the reference lookups
    // -----------------------------------------------------------------------------------

    /// Every duty the cursor tests walk: the built-ins, the doc example and the base case.
    fn cursor_duties() -> Vec<DutyCycle> {
        let mut v: Vec<DutyCycle> = BUILTIN_NAMES
            .iter()
            .map(|n| DutyCycle::builtin(n).unwrap())
            .collect();
        v.push(DutyCycle::from_toml_str(&doc_example(), "doc").unwrap());
        // a 13.95 s cycle repeated often: just below some (n + 1) * cycle, t / cycle
        // rounds up to n + 1 (the first such n is 8)
        let long = doc_example().replace("repeat_until_s = 60.0", "repeat_until_s = 2000.0");
        assert_ne!(long, doc_example());
        v.push(DutyCycle::from_toml_str(&long, "doc-long").unwrap());
        v.push(DutyCycle::from_toml_str(BASE, "base").unwrap());
        v
    }

    /// `x` moved by `n` ulps (up for n > 0).
    fn ulps(mut x: f64, n: i32) -> f64 {
        for _ in 0..n.unsigned_abs() {
            x = if n > 0 { x.next_up() } else { x.next_down() };
        }
        x
    }

    /// Cycle times where some answer changes: every piece start and end of every channel,
    /// every window edge, 0 and the cycle length.
    fn cycle_boundaries(d: &DutyCycle) -> Vec<f64> {
        let mut b = vec![0.0, d.cycle_s()];
        for tr in d.tracks() {
            for p in &tr.pieces {
                b.extend([p.t0, p.t1]);
            }
        }
        for (_, ivs) in &d.window_index {
            for iv in ivs {
                b.extend([iv.0, iv.1]);
            }
        }
        b.sort_by(f64::total_cmp);
        b.dedup_by(|a, b| a.to_bits() == b.to_bits());
        b
    }

    /// Run times near every boundary, in the first cycles, the middle and the last ones, as
    /// `m * cycle + b` and as the simulator's `k * dt` with `dt` of both presets, each
    /// +- 0..=2 ulps; plus the ends of the duty. Sorted (total order), with repeats.
    fn boundary_times(d: &DutyCycle) -> Vec<f64> {
        let c = d.cycle_s();
        let n_cycles = (d.duration_s() / c).ceil();
        let mut cycles = vec![0.0, 1.0, 2.0, (n_cycles / 2.0).floor(), n_cycles - 1.0];
        cycles.retain(|&m| m >= 0.0 && m < n_cycles);
        let mut out = Vec::new();
        for b in cycle_boundaries(d) {
            for &m in &cycles {
                let t = m * c + b;
                let mut base = vec![t, (t / c).floor() * c + b];
                for dt in [5e-5, 1e-4] {
                    let k = (t / dt).round();
                    base.extend([(k - 1.0) * dt, k * dt, (k + 1.0) * dt]);
                }
                for x in base {
                    for j in -2..=2 {
                        out.push(ulps(x, j));
                    }
                }
            }
        }
        // every cycle start, computed both ways, +- 3 ulps (where floor(t / cycle) changes)
        for m in 0..=(n_cycles as u32).min(2000) {
            let m = f64::from(m);
            for x in [m * c, (m - 1.0) * c + c] {
                for j in -3..=3 {
                    out.push(ulps(x, j));
                }
            }
        }
        let dur = d.duration_s();
        for j in -3..=3 {
            out.push(ulps(dur, j));
            out.push(ulps(0.0, j));
        }
        out.extend([-0.0, -1.0, dur + 1.0, 2.0 * dur]);
        out.sort_by(f64::total_cmp);
        out
    }

    /// Compare the cursor with the reference at `t`; `order` varies which lookups are made
    /// and in which order (so that the cached cycle time is exercised every way).
    fn same_at(d: &DutyCycle, cur: &mut DutyCursor, t: f64, order: u32) -> Result<(), String> {
        let n_ids = d.window_index.len() + 1; // one past the end: no such window
        let check_sample = |cur: &mut DutyCursor| {
            let (a, b) = (cur.sample(t), d.sample(t));
            let fa = [
                a.angle_cmd_rad,
                a.load_pressure_pa,
                a.boost_pressure_pa,
                a.shaft_speed_rad_s,
                a.ambient_k,
            ];
            let fb = [
                b.angle_cmd_rad,
                b.load_pressure_pa,
                b.boost_pressure_pa,
                b.shaft_speed_rad_s,
                b.ambient_k,
            ];
            for (j, (x, y)) in fa.iter().zip(&fb).enumerate() {
                if x.to_bits() != y.to_bits() {
                    return Err(format!(
                        "{}: channel {j} at t = {t:e} ({:#x}): cursor {x:e}, reference {y:e}",
                        d.name(),
                        t.to_bits()
                    ));
                }
            }
            Ok(())
        };
        let check_windows = |cur: &mut DutyCursor| {
            for id in 0..n_ids {
                let (x, y) = (cur.in_window_id(id, t), d.in_window_id(id, t));
                if x != y {
                    return Err(format!(
                        "{}: window {id} at t = {t:e} ({:#x}): cursor {x}, reference {y}",
                        d.name(),
                        t.to_bits()
                    ));
                }
            }
            Ok(())
        };
        match order % 4 {
            0 => {
                check_sample(cur)?;
                check_windows(cur)?;
            }
            1 => {
                check_windows(cur)?;
                check_sample(cur)?;
            }
            2 => check_sample(cur)?,
            _ => check_windows(cur)?,
        }
        if order.is_multiple_of(5) {
            let (x, y) = (cur.cycle_time(t), d.cycle_time(t));
            if x.to_bits() != y.to_bits() {
                return Err(format!(
                    "{}: cycle time at t = {t:e}: cursor {x:e}, reference {y:e}",
                    d.name()
                ));
            }
        }
        Ok(())
    }

    fn walk(d: &DutyCycle, cur: &mut DutyCursor, times: impl IntoIterator<Item = f64>) {
        for (i, t) in times.into_iter().enumerate() {
            same_at(d, cur, t, i as u32).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn cursor_matches_reference_at_boundaries() {
        for d in cursor_duties() {
            let times = boundary_times(&d);
            // monotone (with the repeats the list has), then backwards, then interleaved
            // forward and backward jumps, each with a fresh and with a used cursor
            let mut cur = d.cursor();
            walk(&d, &mut cur, times.iter().copied());
            walk(&d, &mut cur, times.iter().rev().copied());
            let mut cur = d.cursor();
            walk(&d, &mut cur, times.iter().rev().copied());
            let n = times.len();
            let mut cur = d.cursor();
            walk(
                &d,
                &mut cur,
                (0..n).map(|i| times[if i % 7 == 3 { (i * 31) % n } else { i }]),
            );
            // every time twice in a row, both orders of lookups
            let mut cur = d.cursor();
            walk(&d, &mut cur, times.iter().flat_map(|&t| [t, t, t]));
            // special values, from a cursor somewhere in the run
            walk(
                &d,
                &mut cur,
                [
                    f64::NAN,
                    d.duration_s() * 0.5,
                    f64::INFINITY,
                    d.duration_s() * 0.5,
                    f64::NEG_INFINITY,
                    -0.0,
                    0.0,
                    f64::MIN_POSITIVE,
                    f64::from_bits(1),
                    f64::MAX,
                    -f64::NAN,
                    d.cycle_s(),
                ],
            );
        }
    }

    #[test]
    fn cursor_matches_reference_stepping_like_the_simulator() {
        for d in cursor_duties() {
            let dur = d.duration_s();
            let c = d.cycle_s();
            for dt in [5e-5, 1e-4] {
                let n = (dur / dt).round() as u64;
                // the first two cycles and the last two, at the simulator's step
                let head = ((2.0 * c / dt).ceil() as u64 + 10).min(n + 10);
                let tail = (n.saturating_sub((2.0 * c / dt).ceil() as u64)).max(head);
                let mut cur = d.cursor();
                walk(
                    &d,
                    &mut cur,
                    (0..head).chain(tail..n + 10).map(|k| k as f64 * dt),
                );
            }
            // the whole duty at a coarser step
            let dt = dur / 400_000.0;
            let mut cur = d.cursor();
            walk(&d, &mut cur, (0..=400_010u64).map(|k| k as f64 * dt));
        }
    }

    mod cursor_props {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

            /// Random walks mixing small forward steps, repeats, ulp nudges, snaps to piece
            /// and window boundaries (+- ulps) of random cycles, backward steps and jumps.
            #[test]
            fn cursor_matches_reference_on_random_walks(
                idx in 0usize..8,
                u0 in 0.0f64..1.0,
                ops in proptest::collection::vec((0u32..8, 0.0f64..1.0, -3i32..=3), 1..400),
            ) {
                let duties = cursor_duties();
                let d = &duties[idx % duties.len()];
                let (dur, c) = (d.duration_s(), d.cycle_s());
                let bounds = cycle_boundaries(d);
                let n_cycles = (dur / c).ceil();
                let mut cur = d.cursor();
                let mut t = u0 * dur;
                for (i, &(kind, u, j)) in ops.iter().enumerate() {
                    t = match kind {
                        0 => t + 5e-5,
                        1 => t + 1e-4 * (1.0 + (u * 20.0).floor()),
                        2 => t,
                        3 => ulps(t, j),
                        4 | 5 => {
                            let b = bounds[((u * bounds.len() as f64) as usize).min(bounds.len() - 1)];
                            let m = ((u * 7919.0).fract() * n_cycles).floor();
                            ulps(m * c + b, j)
                        }
                        6 => t - u * c,
                        _ => u * dur * 1.1 - 0.05 * dur,
                    };
                    if let Err(e) = same_at(d, &mut cur, t, i as u32 + kind) {
                        return Err(TestCaseError::fail(e));
                    }
                }
            }
        }
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

            #[test]
            fn builtin_samples_are_finite(idx in 0usize..BUILTIN_NAMES.len(), u in 0.0f64..=1.0) {
                let d = DutyCycle::builtin(BUILTIN_NAMES[idx]).unwrap();
                let t = u * d.duration_s();
                let s = d.sample(t);
                prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite()
                    && s.boost_pressure_pa.is_finite() && s.shaft_speed_rad_s.is_finite()
                    && s.ambient_k.is_finite(), "{:?} at {}", s, t);
                prop_assert!(s.angle_cmd_rad.abs() <= d.max_abs_angle_rad() + 1e-12);
                prop_assert!(s.load_pressure_pa >= 0.0 && s.ambient_k > 0.0);
                let tc = d.cycle_time(t);
                prop_assert!((0.0..=d.cycle_s()).contains(&tc));
            }

            #[test]
            fn any_time_is_finite(idx in 0usize..BUILTIN_NAMES.len(), t in proptest::num::f64::ANY) {
                let d = DutyCycle::builtin(BUILTIN_NAMES[idx]).unwrap();
                let s = d.sample(t);
                prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite());
                let _ = d.in_window("settled", t);
            }

            #[test]
            fn arbitrary_text_never_panics(s in "\\PC*") {
                let _ = DutyCycle::from_toml_str(&s, "fuzz");
            }

            #[test]
            fn mutated_example_never_panics(pos in 0usize..4000, cut in 0usize..40, ins in "[-0-9a-z_.=\\[\\]{}\",\n ]{0,12}") {
                let text = doc_example();
                let b = text.as_bytes();
                let p = pos.min(b.len());
                let q = (p + cut).min(b.len());
                let mut m = b[..p].to_vec();
                m.extend_from_slice(ins.as_bytes());
                m.extend_from_slice(&b[q..]);
                let m = String::from_utf8_lossy(&m);
                if let Ok(d) = DutyCycle::from_toml_str(&m, "fuzz") {
                    for k in 0..=20 {
                        let s = d.sample(d.duration_s() * f64::from(k) / 20.0);
                        prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite()
                            && s.boost_pressure_pa.is_finite() && s.shaft_speed_rad_s.is_finite()
                            && s.ambient_k.is_finite());
                    }
                }
            }

            #[test]
            fn arbitrary_numbers_never_panic(
                dur in prop_oneof![proptest::num::f64::ANY, 1e-9f64..1e6],
                a in prop_oneof![proptest::num::f64::ANY, -100.0f64..100.0],
                f in prop_oneof![proptest::num::f64::ANY, 1e-300f64..1e5],
                f1 in prop_oneof![proptest::num::f64::ANY, 1e-300f64..1e5],
                law in prop_oneof![Just("linear"), Just("log")],
                p in prop_oneof![proptest::num::f64::ANY, -10.0f64..200.0],
                n in 0u32..5,
            ) {
                let fmt = |x: f64| if x.is_nan() { "nan".to_string() } else if x.is_infinite() {
                    if x > 0.0 { "inf".into() } else { "-inf".into() } } else { format!("{x:?}") };
                let text = format!(r#"
name = "p"
label = "prop"
initial_temperature_degc = 40
shaft_speed_rpm = 7000
boost_pressure_mpa = {p}
ambient_temperature_degc = 40
load_pressure_mpa = {p}
angle = [
  {{ kind = "swept_sine", duration_s = {d}, mean_deg = {a}, amplitude_deg = 1, f0_hz = {f}, f1_hz = {f1}, law = "{law}" }},
  {{ kind = "sine", duration_s = {d}, mean_deg = 0, amplitude_deg = {a}, freq_hz = {f} }},
  {{ kind = "square", duration_s = {d}, mean_deg = 0, amplitude_deg = 1, freq_hz = {f1} }},
  {{ kind = "ramp", duration_s = {d}, from_deg = {a}, to_deg = 0 }},
  {{ kind = "stepped_sine", mean_deg = 0, amplitude_deg = 1, freq_hz = [{f}, {f1}], settle_periods = {n}, estimate_periods = {n} }},
]
windows = [{{ name = "w", t0_s = 0, t1_s = {d} }}]
"#, d = fmt(dur), a = fmt(a), f = fmt(f), f1 = fmt(f1), p = fmt(p));
                if let Ok(d) = DutyCycle::from_toml_str(&text, "prop") {
                    for k in 0..=50 {
                        let t = d.duration_s() * f64::from(k) / 50.0;
                        let s = d.sample(t);
                        prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite(), "{:?}", s);
                        prop_assert!(s.angle_cmd_rad.abs() <= MAX_COMMAND_DEG * DEG + 1e-9);
                        let _ = d.in_window("w", t);
                    }
                    let _ = d.set_points();
                    let _ = d.stepped_sine();
                    let _ = d.validate_against(0.3);
                }
            }
        }
    }
}
