//! Internal representation: a channel is a track of pieces, each a shape over a time span.

use std::f64::consts::PI;

#[derive(Debug, Clone, Copy)]
pub(super) enum Shape {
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
    pub(super) fn eval(&self, tau: f64, dur: f64) -> f64 {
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

    pub(super) fn max_abs(&self) -> f64 {
        match *self {
            Shape::Const(v) => v.abs(),
            Shape::Ramp { from, to } => from.abs().max(to.abs()),
            Shape::Sine { mean, amp, .. }
            | Shape::Square { mean, amp, .. }
            | Shape::Chirp { mean, amp, .. } => mean.abs() + amp,
        }
    }

    /// The value if the piece is constant over its whole length.
    pub(super) fn steady_value(&self) -> Option<f64> {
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
pub(super) fn chirp_phase(f0: f64, f1: f64, log: bool, tau: f64, dur: f64) -> f64 {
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
pub(super) struct Piece {
    pub(super) t0: f64,
    pub(super) t1: f64,
    pub(super) dur: f64,
    pub(super) shape: Shape,
    pub(super) kind: &'static str,
    /// Field path of the segment (or its step) in the TOML, for messages.
    pub(super) path: String,
    pub(super) line: Option<usize>,
    /// `(settle, estimate)` periods for a stepped-sine piece.
    pub(super) periods: Option<(u32, u32)>,
}

impl Piece {
    #[inline]
    pub(super) fn value(&self, tc: f64) -> f64 {
        let tau = (tc - self.t0).clamp(0.0, self.dur);
        self.shape.eval(tau, self.dur)
    }
}

#[derive(Debug, Clone)]
pub(super) struct Track {
    pub(super) starts: Vec<f64>,
    pub(super) pieces: Vec<Piece>,
}

impl Track {
    pub(super) fn new(pieces: Vec<Piece>) -> Track {
        Track {
            starts: pieces.iter().map(|p| p.t0).collect(),
            pieces,
        }
    }

    #[inline]
    pub(super) fn piece_index(&self, tc: f64) -> usize {
        self.starts.partition_point(|&s| s <= tc).saturating_sub(1)
    }

    #[inline]
    pub(super) fn value(&self, tc: f64) -> f64 {
        match self.pieces.get(self.piece_index(tc)) {
            Some(p) => p.value(tc),
            None => 0.0,
        }
    }

    pub(super) fn steady_at(&self, tc: f64) -> Option<f64> {
        self.pieces
            .get(self.piece_index(tc))
            .and_then(|p| p.shape.steady_value())
    }

    pub(super) fn end(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.t1)
    }
}
