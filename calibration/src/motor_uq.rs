//! Model selection, block-bootstrap intervals and lack of fit of the motor fit (issue 13
//! item 5: "the motor fit gets the same treatment"), on the fit linearised at its solution.
//!
//! The motor fit is output-error: each residual evaluation replays a segment of the sweep
//! through the twin (~10 ms), so neither the candidates nor the bootstrap replicates are
//! refitted from scratch. Around the solution `theta` (residuals `r`, Jacobian `J` by forward
//! differences), the residuals of a nearby parameter set are `r + J delta`:
//!
//! * **Model selection.** Candidates are column sets of `J` (the required ones always in).
//!   A candidate's `delta` minimises `|r + J delta|^2` with the left-out parameters pinned at
//!   their generated value (`theta_j + delta_j = 0`); its score is AICc on the residual count.
//!   The caller re-evaluates the chosen candidate's residuals with the twin (the linearisation
//!   only proposes the point).
//! * **Intervals that hold.** A block bootstrap over the sweep's dwells (the blocks: every
//!   residual of a dwell, angle and motor speed, harmonics 1 and 3, and the current where the
//!   drive is limited, moves together; a model-form error shows as a dwell-to-dwell pattern,
//!   which a white-noise formula ignores): each replicate draws as many dwells as there are,
//!   with replacement, repeats the selection on its rows and takes one Gauss-Newton step from
//!   the solution (exact for the linearised model). A replicate whose rows do not separate the
//!   parameters (reciprocal condition below [`crate::forms::RCOND_MIN`]: no drive-limited dwell
//!   drawn) is counted and left out. 499 replicates in parallel (rayon), one seeded `StdRng`
//!   each. The interval (in [`crate::motor`]) is the union of the 2.5-97.5 % percentile
//!   interval of `theta` and the estimate plus/minus 1.96 times the larger of the bootstrap's
//!   and the Jacobian's standard deviation (replicates that miss the drive-limited dwell move
//!   far along the Kt/J valley, which makes the percentile interval lopsided); `std_error`
//!   the larger of the two standard deviations. Conservative: over 20 seeds and the four
//!   variants the fit is within 0.5 % of the truth while the intervals are +-1-9 %.
//! * **Lack of fit.** [`crate::forms::lack_of_fit`] on the residuals: pure error from each
//!   response's own sine-fit residual (`resid_rms sqrt(2/n) / |x1|`, relative like the
//!   residual), patterns against the dwell frequency.

use crate::forms::{Candidate, Correlation, ModelSelection, BOOTSTRAP_REPLICATES, RCOND_MIN};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// The fit linearised at a solution.
pub struct Linearised<'a> {
    /// Parameter names (columns of `jm`).
    pub names: &'a [&'a str],
    /// Always in the model.
    pub required: &'a [bool],
    /// The solution (log-parameters relative to the generated values: 0 = generated).
    pub theta: &'a [f64],
    /// Residuals at `theta`.
    pub r: &'a [f64],
    /// `d r / d theta` at `theta` (rows = residuals).
    pub jm: &'a DMatrix<f64>,
    /// Block (dwell) of each residual.
    pub block: &'a [usize],
    pub seed: u64,
}

/// A solved candidate: the parameter change from `theta`, the linearised RSS and the
/// reciprocal condition of its (scaled) normal matrix.
#[derive(Debug, Clone)]
pub struct Step {
    pub delta: Vec<f64>,
    pub rss: f64,
    pub rcond: f64,
}

/// AICc `n ln(RSS/n) + 2k + 2k(k+1)/(n-k-1)`.
pub fn aicc(n: usize, k: usize, rss: f64) -> f64 {
    let (nf, kf) = (n as f64, k as f64);
    let rss = rss.max(1e-300 * nf);
    nf * (rss / nf).ln() + 2.0 * kf + 2.0 * kf * (kf + 1.0) / (nf - kf - 1.0).max(1e-9)
}

/// One candidate of the model selection: its free columns, its step and its score.
type ScoredCandidate = (Vec<usize>, Option<Step>, f64);

impl Linearised<'_> {
    /// Candidate column sets: the required columns plus every subset of the optional ones.
    pub fn candidate_sets(&self) -> Vec<Vec<usize>> {
        let n = self.names.len();
        let req: Vec<usize> = (0..n).filter(|&j| self.required[j]).collect();
        let opt: Vec<usize> = (0..n).filter(|&j| !self.required[j]).collect();
        (0..(1usize << opt.len()))
            .map(|mask| {
                let mut s = req.clone();
                s.extend(
                    opt.iter()
                        .enumerate()
                        .filter(|(b, _)| mask & (1 << b) != 0)
                        .map(|(_, &j)| j),
                );
                s.sort_unstable();
                s
            })
            .filter(|s| !s.is_empty())
            .collect()
    }

    /// Minimise `|r + J delta|^2` over the rows `rows` (repeats allowed) with the columns of
    /// `set` free and the others pinned at the generated value (`theta_j + delta_j = 0`).
    pub fn step(&self, rows: &[usize], set: &[usize]) -> Option<Step> {
        let n = self.names.len();
        let k = set.len();
        if rows.len() <= k {
            return None;
        }
        let mut pinned = vec![0.0; n];
        for j in (0..n).filter(|j| !set.contains(j)) {
            pinned[j] = -self.theta[j];
        }
        // residual after the pinned moves
        let r0: Vec<f64> = rows
            .iter()
            .map(|&i| self.r[i] + (0..n).map(|j| self.jm[(i, j)] * pinned[j]).sum::<f64>())
            .collect();
        let a = DMatrix::from_fn(rows.len(), k, |i, c| self.jm[(rows[i], set[c])]);
        let ata = a.transpose() * &a;
        let d: Vec<f64> = (0..k).map(|c| ata[(c, c)].sqrt()).collect();
        if d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return None;
        }
        let scaled = DMatrix::from_fn(k, k, |i, j| ata[(i, j)] / (d[i] * d[j]));
        let ev = scaled.clone().symmetric_eigen().eigenvalues;
        let (emin, emax) = ev
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(x, y), &v| (x.min(v), y.max(v)));
        let rcond = if emax > 0.0 { emin / emax } else { 0.0 };
        let rhs = a.transpose() * DVector::from_column_slice(&r0);
        let rhs_s = DVector::from_fn(k, |i, _| -rhs[i] / d[i]);
        let sol = scaled.cholesky()?.solve(&rhs_s);
        let mut delta = pinned;
        for c in 0..k {
            delta[set[c]] = sol[c] / d[c];
        }
        let rss: f64 = rows
            .iter()
            .map(|&i| {
                let v = self.r[i] + (0..n).map(|j| self.jm[(i, j)] * delta[j]).sum::<f64>();
                v * v
            })
            .sum();
        Some(Step { delta, rss, rcond })
    }

    /// The best candidate on `rows` by AICc: (set index, step, score).
    fn select(&self, sets: &[Vec<usize>], rows: &[usize]) -> Option<(usize, Step, f64)> {
        let mut best: Option<(usize, Step, f64)> = None;
        for (k, s) in sets.iter().enumerate() {
            let Some(st) = self.step(rows, s) else {
                continue;
            };
            if !(st.rcond > RCOND_MIN) || rows.len() <= s.len() + 1 {
                continue;
            }
            let score = aicc(rows.len(), s.len(), st.rss);
            if best.as_ref().is_none_or(|b| score < b.2) {
                best = Some((k, st, score));
            }
        }
        best
    }

    /// Model selection on all rows, with `rss_of(set, step)` giving the candidate's RSS as the
    /// twin evaluates it (None: the linearised one).
    pub fn model_selection(
        &self,
        rss_of: &dyn Fn(&[usize], &Step) -> Option<f64>,
    ) -> (ModelSelection, Vec<ScoredCandidate>) {
        let m = self.r.len();
        let rows: Vec<usize> = (0..m).collect();
        let sets = self.candidate_sets();
        let mut solved = Vec::new();
        let mut candidates = Vec::new();
        for s in &sets {
            let names: Vec<String> = s.iter().map(|&j| self.names[j].to_string()).collect();
            match self.step(&rows, s) {
                Some(st) if st.rcond > RCOND_MIN && m > s.len() + 1 => {
                    let rss = rss_of(s, &st).unwrap_or(st.rss);
                    let score = aicc(m, s.len(), rss);
                    candidates.push(Candidate {
                        parameters: names,
                        score,
                        valid: true,
                        invalid_because: None,
                        residual_rms: (rss / m as f64).sqrt(),
                    });
                    solved.push((s.clone(), Some(st), score));
                }
                other => {
                    candidates.push(Candidate {
                        parameters: names,
                        score: f64::NAN,
                        valid: false,
                        invalid_because: Some(match other {
                            Some(st) => format!("not identified: the parameters are collinear in the responses (reciprocal condition {:.1e})", st.rcond),
                            None => "not identified: a parameter has no effect on the responses".into(),
                        }),
                        residual_rms: f64::NAN,
                    });
                    solved.push((s.clone(), None, f64::NAN));
                }
            }
        }
        let chosen = solved
            .iter()
            .filter(|x| x.2.is_finite())
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|x| x.0.iter().map(|&j| self.names[j].to_string()).collect())
            .unwrap_or_default();
        (
            ModelSelection {
                chosen,
                candidates,
                criterion: "AICc (candidates linearised at the full model's solution, their residuals evaluated by the twin)".into(),
            },
            solved,
        )
    }

    /// Block bootstrap over the dwells with the selection repeated in each replicate: the
    /// replicates' `theta` (parameters not chosen in a replicate at 0, the generated value)
    /// and how many replicates did not separate the parameters.
    pub fn bootstrap(&self) -> (Vec<Vec<f64>>, usize) {
        let nb = self.block.iter().copied().max().map_or(0, |b| b + 1);
        let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for (i, &b) in self.block.iter().enumerate() {
            rows_of[b].push(i);
        }
        let sets = self.candidate_sets();
        let reps: Vec<Option<Vec<f64>>> = (0..BOOTSTRAP_REPLICATES)
            .into_par_iter()
            .map(|b| {
                let mut rng = StdRng::seed_from_u64(
                    self.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(b as u64 + 1)),
                );
                let rows: Vec<usize> = (0..nb)
                    .flat_map(|_| rows_of[rng.gen_range(0..nb)].iter().copied())
                    .collect();
                let (_, st, _) = self.select(&sets, &rows)?;
                Some(
                    self.theta
                        .iter()
                        .zip(&st.delta)
                        .map(|(t, d)| t + d)
                        .collect(),
                )
            })
            .collect();
        let bad = reps.iter().filter(|r| r.is_none()).count();
        (reps.into_iter().flatten().collect(), bad)
    }

    /// Jacobian standard errors (`s^2 (J^T J)^-1` over the columns `set`) and the correlation
    /// matrix of those columns.
    pub fn jacobian_errors(&self, set: &[usize]) -> Option<(Vec<f64>, Correlation)> {
        let (m, k) = (self.r.len(), set.len());
        if m <= k {
            return None;
        }
        let a = DMatrix::from_fn(m, k, |i, c| self.jm[(i, set[c])]);
        let inv = (a.transpose() * &a).try_inverse()?;
        let s2 = self.r.iter().map(|v| v * v).sum::<f64>() / (m - k) as f64;
        let se = (0..k).map(|c| (s2 * inv[(c, c)]).sqrt()).collect();
        let matrix = (0..k)
            .map(|i| {
                (0..k)
                    .map(|j| inv[(i, j)] / (inv[(i, i)] * inv[(j, j)]).sqrt())
                    .collect()
            })
            .collect();
        Some((
            se,
            Correlation {
                names: set.iter().map(|&j| self.names[j].to_string()).collect(),
                matrix,
            },
        ))
    }
}

/// Percentile `q` of sorted values (linear interpolation).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q * (sorted.len() - 1) as f64;
    let (i, f) = (h.floor() as usize, h - h.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] * (1.0 - f) + sorted[j] * f
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear model y = a + b x with a dwell-wise systematic error: the block bootstrap's
    /// spread of b must exceed the white-noise standard error, and the collinear column is
    /// rejected by the selection as not identified.
    #[test]
    fn blocks_widen_the_interval_and_selection_drops_a_useless_column() {
        let blocks = 8;
        let per = 6;
        let mut r = Vec::new();
        let mut rows = Vec::new();
        let mut block = Vec::new();
        for g in 0..blocks {
            let bias = if g % 2 == 0 { 0.05 } else { -0.04 } * (g as f64 + 1.0) / 4.0;
            for k in 0..per {
                let x = g as f64 + 0.1 * k as f64;
                // residual at theta = 0 of y = 1 + 0.5 x, the model being a + b x + c (tiny)
                r.push(bias + 0.001 * ((k * 7 + g * 3) % 5) as f64 - 0.002);
                rows.push([1.0, x, 1.0 + 1e-7 * x]);
                block.push(g);
            }
        }
        let m = r.len();
        let jm = DMatrix::from_fn(m, 3, |i, j| rows[i][j]);
        let theta = [0.0, 0.0, 0.0];
        let names = ["a", "b", "c"];
        let lin = Linearised {
            names: &names,
            required: &[true, true, false],
            theta: &theta,
            r: &r,
            jm: &jm,
            block: &block,
            seed: 7,
        };
        let (sel, _) = lin.model_selection(&|_, _| None);
        assert_eq!(sel.candidates.len(), 2);
        assert_eq!(sel.chosen, vec!["a".to_string(), "b".to_string()]);
        assert!(
            !sel.candidates[1].valid
                && sel.candidates[1]
                    .invalid_because
                    .as_deref()
                    .is_some_and(|w| w.contains("not identified")),
            "{:?}",
            sel.candidates
        );
        let (reps, bad) = lin.bootstrap();
        assert_eq!(bad, 0);
        assert!(reps.len() == BOOTSTRAP_REPLICATES);
        let (se, corr) = lin.jacobian_errors(&[0, 1]).expect("se");
        let b: Vec<f64> = reps.iter().map(|v| v[1]).collect();
        let mean = b.iter().sum::<f64>() / b.len() as f64;
        let sd = (b.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (b.len() - 1) as f64).sqrt();
        assert!(
            sd > 1.5 * se[1],
            "bootstrap sd {sd} vs Jacobian se {}",
            se[1]
        );
        assert!((corr.matrix[0][1] - corr.matrix[1][0]).abs() < 1e-12);
        assert!(
            corr.matrix[0][1] < -0.5,
            "intercept and slope correlate: {:?}",
            corr.matrix
        );
    }
}
