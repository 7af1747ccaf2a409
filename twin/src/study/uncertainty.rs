//! Uncertainty cases: parameter names, corner and Monte Carlo perturbations.

use super::StudyError;
use crate::model::{Evdp, ModelError};
use crate::params::{suggest, ModelParams, ParamError};
use serde::{Deserialize, Serialize};

/// Short aliases accepted for generated-parameter names.
pub const PARAM_ALIASES: [(&str, &str); 3] = [
    ("motor.inertia", "motor.inertia_kgm2"),
    ("motor.j", "motor.inertia_kgm2"),
    ("motor.resistance", "motor.resistance_ohm"),
];

/// Resolve a generated-parameter name: exact, an alias of [`PARAM_ALIASES`], or the unique
/// name that extends it with a unit suffix (`name_...`). The error lists close names.
pub fn resolve_param_name(mp: &ModelParams, name: &str) -> Result<String, StudyError> {
    let name = name.trim();
    if mp.entry(name).is_some() {
        return Ok(name.to_string());
    }
    if let Some((_, full)) = PARAM_ALIASES.iter().find(|(a, _)| *a == name) {
        if mp.entry(full).is_some() {
            return Ok(full.to_string());
        }
    }
    let pre = format!("{name}_");
    let ext: Vec<&str> = mp.names().filter(|n| n.starts_with(&pre)).collect();
    if ext.len() == 1 {
        return Ok(ext[0].to_string());
    }
    let hint = if ext.len() > 1 {
        format!(" (ambiguous: {})", ext.join(", "))
    } else {
        suggest(name, mp.names())
    };
    Err(StudyError::Input(format!(
        "unknown parameter `{name}`{hint}"
    )))
}

/// All names of a parameter set grouped by their component prefix, one line per group:
/// `motor: kt, inertia_kgm2, ...`.
pub fn names_compact(mp: &ModelParams) -> String {
    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
    for n in mp.names() {
        let (g, rest) = n.split_once('.').unwrap_or(("", n));
        match groups.iter_mut().find(|(k, _)| k == g) {
            Some((_, v)) => v.push(rest.to_string()),
            None => groups.push((g.to_string(), vec![rest.to_string()])),
        }
    }
    groups
        .iter()
        .map(|(g, v)| format!("  {g}.{{{}}}", v.join(", ")))
        .collect::<Vec<_>>()
        .join("\n")
}

/// One perturbed plant: a factor per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Perturbation {
    /// `nominal`, `one_at_a_time`, `combination` or `sample`.
    pub kind: String,
    /// Multiplicative factor per parameter (same order as the study's names).
    pub factors: Vec<f64>,
}

/// Corner cases for `k` parameters at spread `s`: the nominal, then each parameter at `1 - s`
/// and `1 + s` alone (parameter order, low first), then for `k >= 2` all `2^k` combinations
/// (binary order, parameter 0 the most significant, low = 0). Count: `1 + 2k + (k >= 2) 2^k`.
pub fn corner_cases(k: usize, spread: f64) -> Vec<Perturbation> {
    let mut v = vec![Perturbation {
        kind: "nominal".into(),
        factors: vec![1.0; k],
    }];
    for j in 0..k {
        for f in [1.0 - spread, 1.0 + spread] {
            let mut factors = vec![1.0; k];
            factors[j] = f;
            v.push(Perturbation {
                kind: "one_at_a_time".into(),
                factors,
            });
        }
    }
    if k >= 2 {
        for m in 0..(1usize << k) {
            let factors = (0..k)
                .map(|j| {
                    if (m >> (k - 1 - j)) & 1 == 1 {
                        1.0 + spread
                    } else {
                        1.0 - spread
                    }
                })
                .collect();
            v.push(Perturbation {
                kind: "combination".into(),
                factors,
            });
        }
    }
    v
}

/// Monte Carlo cases: the nominal first, then `n` samples with each factor independently
/// uniform in `[1 - s, 1 + s]`, drawn in sample-major order (sample 0 parameters 0..k, then
/// sample 1, ...) from `uniform01` (values in [0, 1)). The first `m` samples are the same for
/// any `n >= m`.
pub fn monte_carlo_cases(
    k: usize,
    spread: f64,
    n: usize,
    uniform01: &mut dyn FnMut() -> f64,
) -> Vec<Perturbation> {
    let mut v = Vec::with_capacity(n + 1);
    v.push(Perturbation {
        kind: "nominal".into(),
        factors: vec![1.0; k],
    });
    for _ in 0..n {
        let factors = (0..k)
            .map(|_| 1.0 - spread + 2.0 * spread * uniform01())
            .collect();
        v.push(Perturbation {
            kind: "sample".into(),
            factors,
        });
    }
    v
}

/// Short column header of a perturbation: `nom`, `P1-`, `P2+`, `P1-P2+`, or `#7` for a sample.
pub fn perturbation_header(p: &Perturbation, index: usize) -> String {
    match p.kind.as_str() {
        "nominal" => "nom".into(),
        "sample" => format!("#{index}"),
        _ => p
            .factors
            .iter()
            .enumerate()
            .filter(|(_, f)| **f != 1.0)
            .map(|(j, f)| format!("P{}{}", j + 1, if *f < 1.0 { '-' } else { '+' }))
            .collect::<String>(),
    }
}

/// Human label of a perturbation: `motor.kt x0.800, motor.inertia_kgm2 x1.200`.
pub fn perturbation_label(p: &Perturbation, names: &[String]) -> String {
    if p.kind == "nominal" {
        return "nominal".into();
    }
    names
        .iter()
        .zip(&p.factors)
        .filter(|(_, f)| p.kind == "sample" || **f != 1.0)
        .map(|(n, f)| format!("{n} x{f:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The nominal parameter set with each named value multiplied by its factor (nothing
/// downstream is re-derived: the controller stays tuned to the nominal).
pub fn perturb(
    nominal: &ModelParams,
    names: &[String],
    factors: &[f64],
) -> Result<ModelParams, ParamError> {
    let mut mp = nominal.clone();
    for (n, f) in names.iter().zip(factors) {
        let v = nominal.get(n)?;
        mp.set(
            n,
            v * f,
            &format!("uncertainty study: nominal {v:.6e} x {f:.6}"),
        )?;
    }
    Ok(mp)
}

/// True when the model built from `mp` differs from the one built from `nominal`, i.e. the
/// perturbed names are read by the model (some names only feed parameter generation).
pub fn perturbation_reaches_model(
    nominal: &ModelParams,
    mp: &ModelParams,
) -> Result<bool, ModelError> {
    Ok(Evdp::new(nominal)? != Evdp::new(mp)?)
}
