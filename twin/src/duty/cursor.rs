//! Cursor: the same lookups as [`DutyCycle::sample`], remembered between calls.

use super::track::{Piece, Shape, Track};
use super::{DutyCycle, DutySample};

/// Whether `xs` is sorted (non-decreasing) and free of NaN, so that a remembered partition
/// point can be proven right by comparing against its two neighbours only.
pub(super) fn sorted_no_nan(mut xs: impl Iterator<Item = f64>) -> bool {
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
pub(super) struct PieceEval<'a> {
    pub(super) shaped: Option<&'a Piece>,
    pub(super) fixed: f64,
}

impl<'a> PieceEval<'a> {
    const ZERO: PieceEval<'static> = PieceEval {
        shaped: None,
        fixed: 0.0,
    };

    pub(super) fn of(piece: Option<&'a Piece>) -> PieceEval<'a> {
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
    pub(super) fn value(&self, tc: f64) -> f64 {
        match self.shaped {
            None => self.fixed,
            Some(p) => Self::shaped(p, tc),
        }
    }

    #[inline(never)]
    pub(super) fn shaped(p: &Piece, tc: f64) -> f64 {
        p.value(tc)
    }
}

/// One channel's remembered piece: [`Track::piece_index`] gives the piece of `eval` for
/// every cycle time in `[lo, hi)` (an empty interval when the track's starts are not sorted,
/// so that the cursor always searches).
#[derive(Debug, Clone, Copy)]
pub(super) struct TrackPos<'a> {
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) eval: PieceEval<'a>,
}

impl<'a> TrackPos<'a> {
    const UNSET: TrackPos<'static> = TrackPos {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
        eval: PieceEval::ZERO,
    };

    /// The reference search, and the interval over which its answer holds.
    pub(super) fn seek(track: &'a Track, sorted: bool, tc: f64) -> TrackPos<'a> {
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
pub(super) struct WindowPos {
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) end: f64,
}

impl WindowPos {
    const UNSET: WindowPos = WindowPos {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
        end: f64::NEG_INFINITY,
    };

    /// The reference search and its answer, with the interval over which they hold.
    pub(super) fn seek(intervals: &[(f64, f64)], sorted: bool, tc: f64) -> (WindowPos, bool) {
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
    pub(super) fn cycle_time_slow(&mut self, t_s: f64) -> f64 {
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
    pub(super) fn seek_tracks(&mut self, tc: f64) {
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
    pub(super) fn seek_window(&mut self, id: usize, tc: f64) -> bool {
        let intervals = &self.duty.window_index[id].1;
        let (pos, inside) = WindowPos::seek(intervals, self.windows_sorted[id], tc);
        self.windows[id] = pos;
        inside
    }
}
