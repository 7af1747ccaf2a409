//! The loss forms real pumps have, fitted jointly around the twin (issue 13 items 3-5).
//!
//! Each fit is an equation-error model that is linear in its parameters around the generated
//! values: at settled point `i`, `y_i - base_i = sum_j X_ij (p_j - p_j,0)`, with `base_i` the
//! twin's prediction (corrected to the rig's measured conditions) and `X_ij = d y_i / d p_j`
//! (the caller builds the columns: [`crate::pump`]). On top of that:
//!
//! * **Model selection.** Every subset of the optional terms (the required ones always in) is
//!   fitted by linear least squares (normal equations on norm-scaled columns) and scored by AICc
//!   `n ln(RSS/n) + 2k + 2k(k+1)/(n-k-1)`. A candidate is invalid when its scaled design is
//!   numerically singular (reciprocal condition of `X^T X` below [`RCOND_MIN`]: the data do not
//!   tell its terms apart) or a fitted value leaves its plausible range. The lowest valid score
//!   is chosen; every other term is held at its generated value and reported with the reason
//!   (not identified, implausible, or not chosen by AICc with its score).
//! * **Intervals that hold.** A block bootstrap over set points (the settled points are the
//!   blocks; each replicate draws as many as there are, with replacement), with the model
//!   selection repeated inside every replicate (each replicate's candidates are solved from
//!   its `X^T X`, `X^T z`, `z^T z` by Cholesky on norm-scaled columns), run in parallel (rayon, one seeded `StdRng` per
//!   replicate so the result does not depend on the thread count). The 95 % interval is the
//!   2.5-97.5 % percentile interval of the replicates, widened (never narrowed) to contain
//!   the estimate plus/minus 1.96 times the Jacobian standard error (so it is never narrower than
//!   the white-noise interval); `std_error` is the larger of the bootstrap's standard deviation
//!   and the Jacobian standard error. Pairs resampling keeps the systematic part of the residuals
//!   in the spread, which the `s^2 (J^T J)^-1` formula treats as white noise.
//! * **Lack of fit.** (a) pure error: `sum (r_i / se_i)^2` against chi-square with `n - k`
//!   degrees of freedom, `se_i` the standard error of point `i`'s measured mean from its own
//!   window (the within-window noise), with a floor given by the caller (sensor resolution);
//!   (b) pattern: for each covariate (angle, pressure, temperature, frequency) an F test of
//!   the residuals regressed on `[1, v, v^2]` against no regression. The p-values are
//!   Bonferroni-adjusted over the tests; flagged when the smallest adjusted p is below 0.01;
//!   `pattern` names the covariate whose test flagged (the smallest p), `"none"` otherwise.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor};

/// Candidates whose scaled normal matrix has a reciprocal condition below this are invalid.
pub const RCOND_MIN: f64 = 1e-9;
/// Bootstrap replicates.
pub const BOOTSTRAP_REPLICATES: usize = 499;
/// Significance level of the lack-of-fit flag (CONTRACT.md section 5).
pub const LACK_OF_FIT_ALPHA: f64 = 0.01;

/// One term of a linear fit: a parameter and its column `d y / d p` at every point.
#[derive(Debug, Clone)]
pub struct Term {
    pub parameter: String,
    pub unit: String,
    /// Value before the fit (the generated parameter), the linearisation point.
    pub before: f64,
    pub column: Vec<f64>,
    /// Always in the model (never held).
    pub required: bool,
    /// Plausible range of the fitted value; outside it the candidate is invalid.
    pub plausible: (f64, f64),
    /// The twin has a parameter of this name (the fitted value goes into the overlay).
    pub in_twin: bool,
}

/// A linear fit problem.
#[derive(Debug, Clone)]
pub struct LinearProblem {
    /// Name of the fit ("flow", "torque", ...).
    pub fit: String,
    /// `y_i - base_i` (measured minus the twin at the generated values).
    pub z: Vec<f64>,
    pub terms: Vec<Term>,
    /// Standard error of each point's measured mean (within-window noise).
    pub pure_se: Vec<f64>,
    /// Covariates for the pattern tests: (name, value per point).
    pub covariates: Vec<(String, Vec<f64>)>,
    /// Seed of the bootstrap.
    pub seed: u64,
}

/// A candidate model and its score.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    pub parameters: Vec<String>,
    /// AICc (lower is better); NaN when invalid.
    pub score: f64,
    pub valid: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub invalid_because: Option<String>,
    pub residual_rms: f64,
}

/// CONTRACT.md `model_selection`.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSelection {
    pub chosen: Vec<String>,
    pub candidates: Vec<Candidate>,
    pub criterion: String,
}

/// CONTRACT.md `correlation`.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Correlation {
    pub names: Vec<String>,
    pub matrix: Vec<Vec<f64>>,
}

/// One lack-of-fit test.
#[derive(Debug, Clone, Serialize)]
pub struct LackOfFitTest {
    /// "pure-error" or the covariate.
    pub against: String,
    pub statistic: f64,
    pub dof: [usize; 2],
    pub p_value: f64,
    pub p_value_adjusted: f64,
}

/// CONTRACT.md `lack_of_fit`.
#[derive(Debug, Clone, Serialize)]
pub struct LackOfFit {
    pub flagged: bool,
    pub p_value: f64,
    pub pattern: String,
    pub message: String,
    pub tests: Vec<LackOfFitTest>,
}

impl LackOfFit {
    /// Not tested (too few points).
    pub fn untested(why: &str) -> Self {
        LackOfFit {
            flagged: false,
            p_value: f64::NAN,
            pattern: "none".into(),
            message: format!("not tested: {why}"),
            tests: vec![],
        }
    }
}

/// A parameter of the fit that was held at its generated value.
#[derive(Debug, Clone, Serialize)]
pub struct Held {
    pub parameter: String,
    pub value: f64,
    pub reason: String,
    /// 2.5-97.5 % of the bootstrap replicates, where the term is chosen in some (the
    /// selection's own uncertainty; the generated value where it never is).
    pub ci95: [f64; 2],
    pub chosen_in_replicates: f64,
}

/// A fitted parameter (CONTRACT.md section 5 keys).
#[derive(Debug, Clone, Serialize)]
pub struct Fitted {
    pub parameter: String,
    pub unit: String,
    pub value: f64,
    pub std_error: f64,
    pub ci95: [f64; 2],
    pub ci_method: String,
    pub before: f64,
    pub after: f64,
    /// Standard error from `s^2 (J^T J)^-1` (white-noise assumption), for comparison.
    pub std_error_jacobian: f64,
    pub in_twin: bool,
}

/// Outcome of a linear fit with selection, bootstrap and lack of fit.
#[derive(Debug, Clone, Serialize)]
pub struct LinearFit {
    pub fit: String,
    pub fitted: Vec<Fitted>,
    pub held: Vec<Held>,
    pub model_selection: ModelSelection,
    pub correlation: Correlation,
    pub lack_of_fit: LackOfFit,
    pub points: usize,
    pub bootstrap_replicates: usize,
    /// Residuals (z - X dp) at the chosen model, per point.
    #[serde(skip)]
    pub residuals: Vec<f64>,
    /// Residuals before the fit (= z).
    #[serde(skip)]
    pub residuals_before: Vec<f64>,
}

impl LinearFit {
    /// The fitted value of `name`, or its held value.
    pub fn value(&self, name: &str) -> Option<f64> {
        self.fitted
            .iter()
            .find(|f| f.parameter == name)
            .map(|f| f.value)
            .or_else(|| {
                self.held
                    .iter()
                    .find(|h| h.parameter == name)
                    .map(|h| h.value)
            })
    }
    pub fn get(&self, name: &str) -> Option<&Fitted> {
        self.fitted.iter().find(|f| f.parameter == name)
    }
}

struct Solved {
    delta: Vec<f64>,
    rss: f64,
    /// (X^T X)^-1 in the parameters' own units.
    cov_unscaled: Vec<Vec<f64>>,
}

/// Sufficient statistics of rows (repeats allowed): `X^T X`, `X^T z`, `z^T z` over all terms.
struct Gram {
    g: nalgebra::DMatrix<f64>,
    b: Vec<f64>,
    zz: f64,
    m: usize,
}

fn gram(p: &LinearProblem, rows: &[usize]) -> Gram {
    let nt = p.terms.len();
    let mut g = nalgebra::DMatrix::<f64>::zeros(nt, nt);
    let mut b = vec![0.0; nt];
    let mut zz = 0.0;
    let mut x = vec![0.0; nt];
    for &i in rows {
        for (t, xt) in x.iter_mut().enumerate() {
            *xt = p.terms[t].column[i];
        }
        for a in 0..nt {
            b[a] += x[a] * p.z[i];
            for c in a..nt {
                g[(a, c)] += x[a] * x[c];
            }
        }
        zz += p.z[i] * p.z[i];
    }
    for a in 0..nt {
        for c in 0..a {
            g[(a, c)] = g[(c, a)];
        }
    }
    Gram {
        g,
        b,
        zz,
        m: rows.len(),
    }
}

/// Least squares of the terms `set` from the sufficient statistics (normal equations on
/// norm-scaled columns; the condition is checked on the scaled matrix).
fn solve(p: &LinearProblem, gm: &Gram, set: &[usize]) -> Result<Solved, String> {
    let (m, k) = (gm.m, set.len());
    if m <= k {
        return Err(format!("{m} points for {k} parameters"));
    }
    let mut scale = vec![0.0; k];
    for (c, &t) in set.iter().enumerate() {
        let s = gm.g[(t, t)].sqrt();
        if !(s > 0.0 && s.is_finite()) {
            return Err(format!(
                "{} has no effect at these points",
                p.terms[t].parameter
            ));
        }
        scale[c] = s;
    }
    let a = nalgebra::DMatrix::from_fn(k, k, |i, j| gm.g[(set[i], set[j])] / (scale[i] * scale[j]));
    let rhs = nalgebra::DVector::from_fn(k, |i, _| gm.b[set[i]] / scale[i]);
    let ev = a.clone().symmetric_eigen().eigenvalues;
    let (emin, emax) = ev
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(x, y), &v| (x.min(v), y.max(v)));
    let rcond = emin / emax;
    if !(rcond > RCOND_MIN) {
        return Err(format!(
            "not identified: the terms are collinear at these points (reciprocal condition {rcond:.1e})"
        ));
    }
    let ch = a.cholesky().ok_or("singular normal matrix")?;
    let sol = ch.solve(&rhs);
    let inv = ch.inverse();
    let rss = (gm.zz - sol.dot(&rhs)).max(0.0);
    let delta: Vec<f64> = (0..k).map(|c| sol[c] / scale[c]).collect();
    let cov_unscaled = (0..k)
        .map(|a| {
            (0..k)
                .map(|b| inv[(a, b)] / (scale[a] * scale[b]))
                .collect()
        })
        .collect();
    Ok(Solved {
        delta,
        rss,
        cov_unscaled,
    })
}

fn aicc(n: usize, k: usize, rss: f64) -> f64 {
    let (nf, kf) = (n as f64, k as f64);
    let rss = rss.max(1e-300 * nf);
    nf * (rss / nf).ln() + 2.0 * kf + 2.0 * kf * (kf + 1.0) / (nf - kf - 1.0).max(1e-9)
}

/// Term-index sets of all candidates: required terms plus every subset of the optional ones.
fn candidate_sets(p: &LinearProblem) -> Vec<Vec<usize>> {
    let req: Vec<usize> = (0..p.terms.len())
        .filter(|&t| p.terms[t].required)
        .collect();
    let opt: Vec<usize> = (0..p.terms.len())
        .filter(|&t| !p.terms[t].required)
        .collect();
    (0..(1usize << opt.len()))
        .map(|mask| {
            let mut s = req.clone();
            s.extend(
                opt.iter()
                    .enumerate()
                    .filter(|(b, _)| mask & (1 << b) != 0)
                    .map(|(_, &t)| t),
            );
            s.sort_unstable();
            s
        })
        .filter(|s| !s.is_empty())
        .collect()
}

/// Fit a candidate: Ok((solved, score)) or Err(why invalid).
fn fit_candidate(p: &LinearProblem, set: &[usize], gm: &Gram) -> Result<(Solved, f64), String> {
    let s = solve(p, gm, set)?;
    for (c, &t) in set.iter().enumerate() {
        let v = p.terms[t].before + s.delta[c];
        let (lo, hi) = p.terms[t].plausible;
        if !(v >= lo && v <= hi) {
            return Err(format!(
                "{} would be {v:.4e} {}, outside its plausible range {lo:.3e}..{hi:.3e}",
                p.terms[t].parameter, p.terms[t].unit
            ));
        }
    }
    if gm.m <= set.len() + 1 {
        return Err("too few points for AICc".into());
    }
    let score = aicc(gm.m, set.len(), s.rss);
    Ok((s, score))
}

/// Choose the best valid candidate on `rows`: (set, solved, score).
fn select(p: &LinearProblem, sets: &[Vec<usize>], rows: &[usize]) -> Option<(usize, Solved, f64)> {
    let gm = gram(p, rows);
    let mut best: Option<(usize, Solved, f64)> = None;
    for (k, s) in sets.iter().enumerate() {
        if let Ok((sol, score)) = fit_candidate(p, s, &gm) {
            if best.as_ref().is_none_or(|b| score < b.2) {
                best = Some((k, sol, score));
            }
        }
    }
    best
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q * (sorted.len() - 1) as f64;
    let (i, f) = (h.floor() as usize, h - h.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] * (1.0 - f) + sorted[j] * f
}

/// Run the fit: selection, bootstrap intervals, lack of fit.
pub fn fit(p: &LinearProblem, pure_floor: f64) -> Result<LinearFit, String> {
    let n = p.z.len();
    if p.terms.iter().any(|t| t.column.len() != n) || p.pure_se.len() != n {
        return Err("internal: columns of unequal length".into());
    }
    let rows: Vec<usize> = (0..n).collect();
    let sets = candidate_sets(p);
    let mut candidates = Vec::with_capacity(sets.len());
    let gm = gram(p, &rows);
    let mut best: Option<(usize, Solved, f64)> = None;
    for (k, s) in sets.iter().enumerate() {
        let names = s.iter().map(|&t| p.terms[t].parameter.clone()).collect();
        match fit_candidate(p, s, &gm) {
            Ok((sol, score)) => {
                candidates.push(Candidate {
                    parameters: names,
                    score,
                    valid: true,
                    invalid_because: None,
                    residual_rms: (sol.rss / n as f64).sqrt(),
                });
                if best.as_ref().is_none_or(|b| score < b.2) {
                    best = Some((k, sol, score));
                }
            }
            Err(why) => candidates.push(Candidate {
                parameters: names,
                score: f64::NAN,
                valid: false,
                invalid_because: Some(why),
                residual_rms: f64::NAN,
            }),
        }
    }
    let (kbest, sol, best_score) = best.ok_or_else(|| {
        let why: Vec<String> = candidates
            .iter()
            .filter_map(|c| c.invalid_because.clone())
            .collect();
        format!("no candidate model can be fitted: {}", why.join("; "))
    })?;
    let chosen = &sets[kbest];
    let k = chosen.len();
    let residuals: Vec<f64> = (0..n)
        .map(|i| {
            p.z[i]
                - chosen
                    .iter()
                    .enumerate()
                    .map(|(c, &t)| p.terms[t].column[i] * sol.delta[c])
                    .sum::<f64>()
        })
        .collect();
    let dof = n - k;
    let s2 = sol.rss / dof as f64;
    // held terms and why
    let mut held = Vec::new();
    for t in (0..p.terms.len()).filter(|t| !chosen.contains(t)) {
        let mut with: Vec<usize> = chosen.clone();
        with.push(t);
        with.sort_unstable();
        let reason = match sets.iter().position(|s| *s == with) {
            Some(j) => match &candidates[j].invalid_because {
                Some(w) => w.clone(),
                None => format!(
                    "not chosen: adding it scores AICc {:+.2} against the chosen model",
                    candidates[j].score - best_score
                ),
            },
            None => "not a candidate".into(),
        };
        held.push((
            t,
            Held {
                parameter: p.terms[t].parameter.clone(),
                value: p.terms[t].before,
                reason,
                ci95: [p.terms[t].before; 2],
                chosen_in_replicates: 0.0,
            },
        ));
    }
    // bootstrap over set points, selection inside each replicate
    let reps: Vec<Vec<f64>> = (0..BOOTSTRAP_REPLICATES)
        .into_par_iter()
        .filter_map(|b| {
            let mut rng = StdRng::seed_from_u64(
                p.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(b as u64 + 1)),
            );
            let rows: Vec<usize> = (0..n).map(|_| rng.gen_range(0..n)).collect();
            let (kb, s, _) = select(p, &sets, &rows)?;
            let mut v: Vec<f64> = p.terms.iter().map(|t| t.before).collect();
            for (c, &t) in sets[kb].iter().enumerate() {
                v[t] += s.delta[c];
            }
            Some(v)
        })
        .collect();
    let held: Vec<Held> = held
        .into_iter()
        .map(|(t, mut h)| {
            let mut col: Vec<f64> = reps.iter().map(|v| v[t]).collect();
            h.chosen_in_replicates =
                col.iter().filter(|x| **x != h.value).count() as f64 / col.len().max(1) as f64;
            col.sort_by(|a, b| a.total_cmp(b));
            h.ci95 = [
                percentile(&col, 0.025).min(h.value),
                percentile(&col, 0.975).max(h.value),
            ];
            h
        })
        .collect();
    let mut fitted = Vec::with_capacity(k);
    for (c, &t) in chosen.iter().enumerate() {
        let term = &p.terms[t];
        let value = term.before + sol.delta[c];
        let se_j = (s2 * sol.cov_unscaled[c][c]).sqrt();
        let mut col: Vec<f64> = reps.iter().map(|v| v[t]).collect();
        col.sort_by(|a, b| a.total_cmp(b));
        let mean = col.iter().sum::<f64>() / col.len().max(1) as f64;
        let sd = (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
            / (col.len().max(2) - 1) as f64)
            .sqrt();
        let (lo, hi) = (percentile(&col, 0.025), percentile(&col, 0.975));
        let lo = lo.min(value - 1.96 * se_j);
        let hi = hi.max(value + 1.96 * se_j);
        fitted.push(Fitted {
            parameter: term.parameter.clone(),
            unit: term.unit.clone(),
            value,
            std_error: sd.max(se_j),
            ci95: [lo, hi],
            ci_method: "bootstrap-blocks".into(),
            before: term.before,
            after: value,
            std_error_jacobian: se_j,
            in_twin: term.in_twin,
        });
    }
    let names: Vec<String> = chosen
        .iter()
        .map(|&t| p.terms[t].parameter.clone())
        .collect();
    let matrix = (0..k)
        .map(|a| {
            (0..k)
                .map(|b| {
                    sol.cov_unscaled[a][b]
                        / (sol.cov_unscaled[a][a] * sol.cov_unscaled[b][b]).sqrt()
                })
                .collect()
        })
        .collect();
    let lack_of_fit = lack_of_fit(&residuals, k, &p.pure_se, pure_floor, &p.covariates);
    Ok(LinearFit {
        fit: p.fit.clone(),
        fitted,
        held,
        model_selection: ModelSelection {
            chosen: names.clone(),
            candidates,
            criterion: "AICc".into(),
        },
        correlation: Correlation { names, matrix },
        lack_of_fit,
        points: n,
        bootstrap_replicates: reps.len(),
        residuals,
        residuals_before: p.z.clone(),
    })
}

/// Residual `r` (after a fit with `k` parameters) tested against the pure error `se` (with a
/// floor) and for patterns in the covariates.
pub fn lack_of_fit(
    r: &[f64],
    k: usize,
    se: &[f64],
    se_floor: f64,
    covariates: &[(String, Vec<f64>)],
) -> LackOfFit {
    let n = r.len();
    if n < k + 3 {
        return LackOfFit::untested(&format!("{n} points for {k} parameters"));
    }
    let mut tests = Vec::new();
    // (a) pure error
    let chi2: f64 = r
        .iter()
        .zip(se)
        .map(|(r, s)| {
            let s = if s.is_finite() {
                s.max(se_floor)
            } else {
                se_floor
            };
            (r / s).powi(2)
        })
        .sum();
    if chi2.is_finite() {
        let dof = n - k;
        let p = ChiSquared::new(dof as f64).map_or(f64::NAN, |d| d.sf(chi2));
        tests.push(LackOfFitTest {
            against: "pure-error".into(),
            statistic: chi2 / dof as f64,
            dof: [dof, 0],
            p_value: p,
            p_value_adjusted: f64::NAN,
        });
    }
    // (b) patterns: r ~ [1, v, v^2] against r ~ 0
    let rss0: f64 = r.iter().map(|x| x * x).sum();
    for (name, v) in covariates {
        if v.len() != n || v.iter().any(|x| !x.is_finite()) {
            continue;
        }
        let (vmin, vmax) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let mut levels: Vec<f64> = v.clone();
        levels.sort_by(|a, b| a.total_cmp(b));
        levels.dedup_by(|a, b| (*a - *b).abs() <= 1e-6 * (vmax - vmin).abs().max(1e-300));
        let q = if levels.len() >= 3 {
            3
        } else if levels.len() == 2 {
            2
        } else {
            continue;
        };
        if n <= q + 1 || !(vmax > vmin) {
            continue;
        }
        let c = 0.5 * (vmin + vmax);
        let h = 0.5 * (vmax - vmin);
        let x = nalgebra::DMatrix::from_fn(n, q, |i, j| ((v[i] - c) / h).powi(j as i32));
        let y = nalgebra::DVector::from_column_slice(r);
        let Ok(sol) = x.clone().svd(true, true).solve(&y, 1e-12) else {
            continue;
        };
        let rss1 = (&y - &x * sol).norm_squared();
        let d2 = n - q;
        let f = ((rss0 - rss1) / q as f64) / (rss1 / d2 as f64).max(1e-300);
        let p = FisherSnedecor::new(q as f64, d2 as f64).map_or(f64::NAN, |d| d.sf(f.max(0.0)));
        tests.push(LackOfFitTest {
            against: name.clone(),
            statistic: f,
            dof: [q, d2],
            p_value: p,
            p_value_adjusted: f64::NAN,
        });
    }
    let m = tests.len().max(1) as f64;
    for t in &mut tests {
        t.p_value_adjusted = (t.p_value * m).min(1.0);
    }
    let best = tests
        .iter()
        .filter(|t| t.p_value_adjusted.is_finite())
        .min_by(|a, b| a.p_value_adjusted.total_cmp(&b.p_value_adjusted));
    let Some(best) = best else {
        return LackOfFit::untested("no test could be evaluated");
    };
    let p_value = best.p_value_adjusted;
    let flagged = p_value < LACK_OF_FIT_ALPHA;
    let pattern_test = tests
        .iter()
        .filter(|t| t.against != "pure-error" && t.p_value_adjusted < LACK_OF_FIT_ALPHA)
        .min_by(|a, b| a.p_value_adjusted.total_cmp(&b.p_value_adjusted));
    let pattern = pattern_test.map_or("none".to_string(), |t| t.against.clone());
    let message = if !flagged {
        format!("the residuals are consistent with the within-window noise and follow none of the tested variables (smallest adjusted p = {p_value:.3})")
    } else if let Some(t) = pattern_test {
        format!(
            "lack of fit: the residuals follow {} (F = {:.1}, adjusted p = {:.1e}); the model's form misses a dependence on {}",
            t.against, t.statistic, t.p_value_adjusted, t.against
        )
    } else {
        format!("lack of fit: the residuals are larger than the within-window noise ({:.1} times its variance, adjusted p = {p_value:.1e}) but follow none of the tested variables", tests[0].statistic)
    };
    LackOfFit {
        flagged,
        p_value,
        pattern,
        message,
        tests,
    }
}

/// Join several fits' lack-of-fit blocks into one (a fit block with sub-fits): flagged when
/// any is; the p-value and pattern of the most significant one; messages joined.
pub fn join_lack_of_fit(parts: &[(&str, &LackOfFit)]) -> LackOfFit {
    let best = parts
        .iter()
        .filter(|(_, l)| l.p_value.is_finite())
        .min_by(|a, b| a.1.p_value.total_cmp(&b.1.p_value));
    let Some((_, b)) = best else {
        return LackOfFit::untested("no fit was tested");
    };
    LackOfFit {
        flagged: parts.iter().any(|(_, l)| l.flagged),
        p_value: b.p_value,
        pattern: b.pattern.clone(),
        message: parts
            .iter()
            .map(|(n, l)| format!("{n}: {}", l.message))
            .collect::<Vec<_>>()
            .join("; "),
        tests: parts
            .iter()
            .flat_map(|(n, l)| {
                l.tests.iter().map(move |t| LackOfFitTest {
                    against: format!("{n}:{}", t.against),
                    ..t.clone()
                })
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(quadratic: f64, seed: u64) -> LinearProblem {
        // y = 2 + 3 x (+ quadratic x^2) + noise; terms: a (required), b, c (optional, not in truth)
        let mut rng = StdRng::seed_from_u64(seed);
        let x: Vec<f64> = (0..40).map(|i| i as f64 / 39.0).collect();
        let z: Vec<f64> = x
            .iter()
            .map(|&x| 2.0 + 3.0 * x + quadratic * x * x + 0.01 * (rng.gen::<f64>() - 0.5) * 3.46)
            .collect();
        let term = |n: &str, col: Vec<f64>, req: bool| Term {
            parameter: n.into(),
            unit: "-".into(),
            before: 0.0,
            column: col,
            required: req,
            plausible: (-100.0, 100.0),
            in_twin: true,
        };
        LinearProblem {
            fit: "test".into(),
            terms: vec![
                term("a", vec![1.0; 40], true),
                term("b", x.clone(), false),
                term("c", x.iter().map(|x| (7.0 * x).sin()).collect(), false),
            ],
            z,
            pure_se: vec![0.01; 40],
            covariates: vec![("x".into(), x)],
            seed,
        }
    }

    #[test]
    fn selection_intervals_and_lack_of_fit() {
        let mut cover = 0;
        for seed in 0..20 {
            let f = fit(&problem(0.0, seed), 0.0).expect("fit");
            assert!(
                f.model_selection.chosen.contains(&"b".to_string()),
                "{:?}",
                f.model_selection
            );
            let b = f.get("b").expect("b");
            if b.ci95[0] <= 3.0 && 3.0 <= b.ci95[1] {
                cover += 1;
            }
            assert_eq!(f.model_selection.candidates.len(), 4);
        }
        assert!(cover >= 18, "coverage {cover}/20");
        // a quadratic the model lacks: flagged, pattern x
        let f = fit(&problem(0.5, 1), 0.0).expect("fit");
        assert!(f.lack_of_fit.flagged, "{:?}", f.lack_of_fit);
        assert_eq!(f.lack_of_fit.pattern, "x");
        let f = fit(&problem(0.0, 1), 0.0).expect("fit");
        assert!(!f.lack_of_fit.flagged, "{:?}", f.lack_of_fit);
    }

    #[test]
    fn collinear_terms_are_held_as_not_identified() {
        let mut p = problem(0.0, 3);
        let dup = p.terms[1].column.iter().map(|v| 2.0 * v).collect();
        p.terms.push(Term {
            parameter: "b2".into(),
            column: dup,
            ..p.terms[1].clone()
        });
        let f = fit(&p, 0.0).expect("fit");
        let h: Vec<&Held> = f.held.iter().collect();
        assert!(
            h.iter().any(|h| h.reason.contains("not identified")),
            "{h:?}"
        );
    }
}
