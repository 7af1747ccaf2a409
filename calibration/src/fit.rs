//! Least squares on top of the `levenberg-marquardt` crate (MINPACK's LMDER on nalgebra).
//!
//! Positivity by reparametrisation: every fitted coefficient is `x = x_ref exp(theta)`, LM
//! works on `theta` (also a good scaling: theta = 0.01 is 1 %). Standard errors from the
//! Jacobian at the solution: `cov(theta) = s^2 (J^T J)^-1`, `s^2 = RSS / (m - n)`, and
//! `se(x) = x se(theta)` (delta method). The Jacobian is analytic where the caller gives one,
//! else forward differences in theta, evaluated in parallel (rayon) for expensive models.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use rayon::prelude::*;
use serde::Serialize;

/// Residual function of the parameters theta; None when the model cannot be evaluated there.
pub type ResidualFn<'a> = dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync + 'a;
/// Jacobian function d r / d theta (m x n, row-major rows), optional.
pub type JacobianFn<'a> = dyn Fn(&[f64]) -> Option<DMatrix<f64>> + Sync + 'a;

/// Options of a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LsqOptions {
    /// Forward-difference step in theta for numerical Jacobians.
    pub fd_step: f64,
    /// Maximum residual evaluations (LM patience x (n + 1)).
    pub patience: usize,
    /// Tolerance (ftol = xtol = tol, gtol = 0).
    pub tol: f64,
    /// Largest LM step bound (relative, MINPACK `factor`).
    pub stepbound: f64,
}

impl Default for LsqOptions {
    fn default() -> Self {
        LsqOptions {
            fd_step: 1e-6,
            patience: 100,
            tol: 1e-10,
            stepbound: 100.0,
        }
    }
}

/// Outcome of a least-squares fit (in theta).
#[derive(Debug, Clone, Serialize)]
pub struct LsqOutcome {
    pub theta: Vec<f64>,
    pub se_theta: Vec<f64>,
    /// Correlation matrix of theta (row-major n x n).
    pub correlation: Vec<f64>,
    pub residuals: Vec<f64>,
    pub rss: f64,
    pub dof: usize,
    pub evaluations: usize,
    pub termination: String,
    /// Reciprocal condition number of J^T J (scaled), a measure of identifiability.
    pub rcond: f64,
}

struct Problem<'a> {
    f: &'a ResidualFn<'a>,
    jac: Option<&'a JacobianFn<'a>>,
    theta: DVector<f64>,
    r: Option<Vec<f64>>,
    fd_step: f64,
    evals: std::cell::Cell<usize>,
}

impl Problem<'_> {
    fn numeric_jacobian(&self) -> Option<DMatrix<f64>> {
        let r0 = self.r.as_ref()?;
        let jm = numeric_jacobian(
            self.f,
            &self.theta.iter().copied().collect::<Vec<_>>(),
            r0,
            self.fd_step,
        )?;
        self.evals.set(self.evals.get() + self.theta.len());
        Some(jm)
    }
}

/// Forward-difference Jacobian of `f` at `theta` (residuals `r0` there), columns in parallel.
pub fn numeric_jacobian(
    f: &ResidualFn<'_>,
    theta: &[f64],
    r0: &[f64],
    step: f64,
) -> Option<DMatrix<f64>> {
    let n = theta.len();
    let m = r0.len();
    let cols: Vec<Option<Vec<f64>>> = (0..n)
        .into_par_iter()
        .map(|j| {
            let mut th = theta.to_vec();
            th[j] += step;
            let r1 = f(&th)?;
            (r1.len() == m && r1.iter().all(|v| v.is_finite()))
                .then(|| r1.iter().zip(r0).map(|(a, b)| (a - b) / step).collect())
        })
        .collect();
    let mut jm = DMatrix::zeros(m, n);
    for (j, c) in cols.into_iter().enumerate() {
        let c = c?;
        for i in 0..m {
            jm[(i, j)] = c[i];
        }
    }
    Some(jm)
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.theta.copy_from(x);
        let th: Vec<f64> = x.iter().copied().collect();
        self.evals.set(self.evals.get() + 1);
        self.r = (self.f)(&th).filter(|r| r.iter().all(|v| v.is_finite()));
    }
    fn params(&self) -> DVector<f64> {
        self.theta.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        self.r.as_ref().map(|r| DVector::from_vec(r.clone()))
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        match self.jac {
            Some(j) => {
                let th: Vec<f64> = self.theta.iter().copied().collect();
                j(&th)
            }
            None => self.numeric_jacobian(),
        }
    }
}

/// Minimise `sum r_i(theta)^2` from `theta0`. Errors (as text) when the model cannot be
/// evaluated at the start, LM does not report convergence, or `J^T J` is singular.
pub fn least_squares(
    f: &ResidualFn<'_>,
    jac: Option<&JacobianFn<'_>>,
    theta0: &[f64],
    opts: &LsqOptions,
) -> Result<LsqOutcome, String> {
    let n = theta0.len();
    let r0 = f(theta0).ok_or("the model cannot be evaluated at the starting values")?;
    if r0.len() <= n {
        return Err(format!(
            "{} residuals for {} parameters: more data points than parameters are needed",
            r0.len(),
            n
        ));
    }
    let mut p = Problem {
        f,
        jac,
        theta: DVector::from_column_slice(theta0),
        r: None,
        fd_step: opts.fd_step,
        evals: std::cell::Cell::new(0),
    };
    p.set_params(&DVector::from_column_slice(theta0));
    let lm = LevenbergMarquardt::new()
        .with_tol(opts.tol)
        .with_patience(opts.patience)
        .with_stepbound(opts.stepbound);
    let (p, report) = lm.minimize(p);
    let ok = report.termination.was_successful();
    let termination = format!("{:?}", report.termination);
    if !ok {
        return Err(format!(
            "Levenberg-Marquardt stopped without convergence ({termination}) after {} evaluations",
            p.evals.get()
        ));
    }
    let theta: Vec<f64> = p.theta.iter().copied().collect();
    let r = f(&theta).ok_or("the model cannot be evaluated at the solution")?;
    let jm = match jac {
        Some(j) => j(&theta).ok_or("the Jacobian cannot be evaluated at the solution")?,
        None => numeric_jacobian(f, &theta, &r, opts.fd_step)
            .ok_or("the Jacobian cannot be evaluated at the solution")?,
    };
    outcome_from_jacobian(theta, r, &jm, p.evals.get(), termination)
}

/// Standard errors and correlation from the residuals and Jacobian at a solution.
pub fn outcome_from_jacobian(
    theta: Vec<f64>,
    r: Vec<f64>,
    jm: &DMatrix<f64>,
    evaluations: usize,
    termination: String,
) -> Result<LsqOutcome, String> {
    let n = theta.len();
    let m = r.len();
    if m <= n {
        return Err(format!("{m} residuals for {n} parameters"));
    }
    let rss: f64 = r.iter().map(|v| v * v).sum();
    let dof = m - n;
    let jtj = jm.transpose() * jm;
    // scaled condition: correlation form
    let d: Vec<f64> = (0..n).map(|i| jtj[(i, i)].sqrt()).collect();
    if d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err("a parameter has no effect on the residuals (zero Jacobian column): it is not determined by these data".into());
    }
    let mut scaled = jtj.clone();
    for i in 0..n {
        for j in 0..n {
            scaled[(i, j)] /= d[i] * d[j];
        }
    }
    let ev = scaled.clone().symmetric_eigen().eigenvalues;
    let (emin, emax) = ev
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &v| (a.min(v), b.max(v)));
    let rcond = if emax > 0.0 { emin / emax } else { 0.0 };
    let inv = scaled
        .try_inverse()
        .ok_or("J^T J is singular: the parameters are not separately determined by these data")?;
    let s2 = if dof > 0 { rss / dof as f64 } else { f64::NAN };
    let se_theta: Vec<f64> = (0..n).map(|i| (s2 * inv[(i, i)]).sqrt() / d[i]).collect();
    let mut correlation = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            correlation[i * n + j] = inv[(i, j)] / (inv[(i, i)] * inv[(j, j)]).sqrt();
        }
    }
    Ok(LsqOutcome {
        theta,
        se_theta,
        correlation,
        residuals: r,
        rss,
        dof,
        evaluations,
        termination,
        rcond,
    })
}

/// RMS of a slice.
pub fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Derivative-free polish: compass (pattern) search on `cost` from `x0` with initial step
/// `step` (halved whenever no poll point improves, until below `min_step`); the 2n poll points
/// of each iteration are evaluated in parallel. Used after Levenberg-Marquardt where the cost
/// has kinks (a drive-limited response switching branch) that finite differences step over.
pub fn pattern_search(
    cost: &(dyn Fn(&[f64]) -> f64 + Sync),
    x0: &[f64],
    step: f64,
    min_step: f64,
    max_evals: usize,
) -> (Vec<f64>, f64, usize) {
    let n = x0.len();
    let mut x = x0.to_vec();
    let mut fx = cost(&x);
    let mut evals = 1;
    let mut h = step;
    while h >= min_step && evals < max_evals {
        let polls: Vec<Vec<f64>> = (0..2 * n)
            .map(|k| {
                let mut y = x.clone();
                y[k / 2] += if k % 2 == 0 { h } else { -h };
                y
            })
            .collect();
        let vals: Vec<f64> = polls.par_iter().map(|y| cost(y)).collect();
        evals += polls.len();
        let (kbest, fbest) =
            vals.iter().enumerate().fold(
                (usize::MAX, fx),
                |(kb, fb), (k, &v)| if v < fb { (k, v) } else { (kb, fb) },
            );
        if kbest == usize::MAX {
            h *= 0.5;
        } else {
            x = polls[kbest].clone();
            fx = fbest;
        }
    }
    (x, fx, evals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exponential_decay_is_fitted_with_standard_errors() {
        // y = A exp(-t / tau), A = 2, tau = 0.3, with a small deterministic "noise"
        let t: Vec<f64> = (0..60).map(|i| i as f64 * 0.02).collect();
        let y: Vec<f64> = t
            .iter()
            .enumerate()
            .map(|(i, &t)| 2.0 * (-t / 0.3).exp() + 1e-3 * ((i * 7919) % 13) as f64 / 13.0 - 5e-4)
            .collect();
        let f = |th: &[f64]| -> Option<Vec<f64>> {
            Some(
                t.iter()
                    .zip(&y)
                    .map(|(&t, &y)| y - th[0].exp() * (-t / th[1].exp()).exp())
                    .collect(),
            )
        };
        let out = least_squares(&f, None, &[0.0, 0.0], &LsqOptions::default()).expect("fit");
        assert!(
            (out.theta[0].exp() - 2.0).abs() < 5e-3 && (out.theta[1].exp() - 0.3).abs() < 2e-3,
            "{:?}",
            out.theta
        );
        assert!(
            out.se_theta.iter().all(|s| *s > 0.0 && *s < 0.01),
            "{:?}",
            out.se_theta
        );
        assert!(out.rcond > 0.0 && out.rcond <= 1.0);
        // a parameter without effect is reported, not returned
        let g = |th: &[f64]| -> Option<Vec<f64>> {
            Some(
                t.iter()
                    .zip(&y)
                    .map(|(&t, &y)| y - th[0].exp() * (-t / 0.3).exp() + 0.0 * th[1])
                    .collect(),
            )
        };
        let e =
            least_squares(&g, None, &[0.0, 0.0], &LsqOptions::default()).expect_err("undetermined");
        assert!(
            e.contains("not determined") || e.contains("singular"),
            "{e}"
        );
    }

    #[test]
    fn pattern_search_finds_a_kinked_minimum() {
        let c = |x: &[f64]| (x[0] - 0.3).abs() + 2.0 * (x[1] + 0.1).abs();
        let (x, fx, _) = pattern_search(&c, &[0.0, 0.0], 0.1, 1e-4, 500);
        assert!(
            fx < 1e-3 && (x[0] - 0.3).abs() < 1e-3 && (x[1] + 0.1).abs() < 1e-3,
            "{x:?}"
        );
    }
}
