//! Component catalogue shipped with the crate (`data/reference-components.toml`, a verbatim
//! copy of the design folder's reference data). Every row keeps its `source` and `status`.

use serde::Deserialize;
use std::sync::OnceLock;

/// The catalogue text, embedded at build time.
pub const REFERENCE_COMPONENTS_TOML: &str = include_str!("../data/reference-components.toml");

/// A maxon motor row (MGDB transcription).
#[derive(Debug, Clone, Deserialize)]
pub struct MotorRow {
    pub part_number: String,
    #[serde(rename = "nominal_voltage_V")]
    pub nominal_voltage_v: f64,
    #[serde(rename = "torque_constant_Nm_per_A")]
    pub kt_nm_a: f64,
    pub terminal_resistance_ohm: f64,
    #[serde(rename = "terminal_inductance_H")]
    pub terminal_inductance_h: f64,
    pub rotor_inertia_kgm2: f64,
    pub mass_kg: f64,
    #[serde(rename = "no_load_current_A")]
    pub no_load_current_a: f64,
    #[serde(rename = "nominal_current_A")]
    pub nominal_current_a: f64,
    pub max_permissible_speed_rpm: f64,
    #[serde(rename = "thermal_resistance_winding_housing_K_per_W")]
    pub rth_wh_k_w: f64,
    #[serde(rename = "thermal_resistance_housing_ambient_K_per_W")]
    pub rth_ha_k_w: f64,
    #[serde(rename = "nominal_torque_Nm")]
    pub nominal_torque_nm: f64,
    pub status: String,
    pub source: String,
}

/// A maxon GP planetary gearhead row.
#[derive(Debug, Clone, Deserialize)]
pub struct GearheadRow {
    pub family: String,
    pub part_number: String,
    pub stages: u32,
    pub ratio: f64,
    #[serde(rename = "max_continuous_torque_Nm")]
    pub max_continuous_torque_nm: f64,
    pub max_efficiency: f64,
    pub mass_kg: f64,
    pub inertia_input_kgm2: f64,
    pub max_input_speed_rpm: f64,
    pub max_input_speed_status: String,
    pub status: String,
    pub source: String,
}

/// A ball-screw row (HIWIN FSCDIN transcription).
#[derive(Debug, Clone, Deserialize)]
pub struct BallscrewRow {
    pub manufacturer: String,
    pub article: String,
    pub diameter_m: f64,
    pub lead_m: f64,
    #[serde(rename = "dynamic_load_rating_Ca_N")]
    pub ca_n: f64,
    #[serde(rename = "static_load_rating_C0a_N")]
    pub c0a_n: f64,
    pub nut_mass_kg: f64,
    pub shaft_mass_per_length_kg_per_m: f64,
    pub shaft_inertia_per_length_kgm2_per_m: f64,
    pub shaft_mass_inertia_status: String,
    pub status: String,
    pub source: String,
}

/// A Rexroth A10V(S)O pump row (reference for pump scaling).
#[derive(Debug, Clone, Deserialize)]
pub struct PumpRow {
    pub series: String,
    pub size: u32,
    pub displacement_m3_per_rev: f64,
    pub max_speed_rpm: f64,
    #[serde(rename = "max_torque_Nm")]
    pub max_torque_nm: f64,
    pub mass_kg: f64,
    pub moment_of_inertia_kgm2: f64,
    pub moment_of_inertia_status: String,
    pub status: String,
    pub source: String,
}

/// The parsed catalogue.
#[derive(Debug, Clone, Deserialize)]
pub struct Catalogue {
    pub motor: Vec<MotorRow>,
    pub gearhead: Vec<GearheadRow>,
    pub ballscrew: Vec<BallscrewRow>,
    pub pump: Vec<PumpRow>,
}

/// Errors reading the embedded catalogue (only possible if the shipped file is edited badly).
#[derive(Debug, thiserror::Error)]
pub enum CatalogueError {
    #[error("embedded catalogue data/reference-components.toml does not parse: {0}")]
    Parse(String),
    #[error("embedded catalogue has no {what}")]
    Missing { what: String },
}

static CATALOGUE: OnceLock<Result<Catalogue, String>> = OnceLock::new();

impl Catalogue {
    /// The embedded catalogue (parsed once).
    pub fn embedded() -> Result<&'static Catalogue, CatalogueError> {
        let r = CATALOGUE.get_or_init(|| {
            toml::from_str::<Catalogue>(REFERENCE_COMPONENTS_TOML).map_err(|e| e.to_string())
        });
        r.as_ref().map_err(|e| CatalogueError::Parse(e.clone()))
    }

    /// Motor row by part number.
    pub fn motor(&self, part: &str) -> Result<&MotorRow, CatalogueError> {
        self.motor
            .iter()
            .find(|m| m.part_number == part)
            .ok_or_else(|| CatalogueError::Missing {
                what: format!("motor {part}"),
            })
    }

    /// Pump row by size.
    pub fn pump(&self, size: u32) -> Result<&PumpRow, CatalogueError> {
        self.pump
            .iter()
            .find(|m| m.size == size)
            .ok_or_else(|| CatalogueError::Missing {
                what: format!("pump size {size}"),
            })
    }

    /// Gearhead selection (MODEL.md 2.2, step 1): candidates with the ratio nearest to the
    /// requested one (exact first), then the smallest frame (lowest mass) whose continuous output
    /// torque covers `torque_out_nm`; if none covers it, the strongest candidate. Returns the row
    /// and whether the rating covers the request.
    pub fn select_gearhead(&self, ratio: f64, torque_out_nm: f64) -> Option<(&GearheadRow, bool)> {
        let best_dr = self
            .gearhead
            .iter()
            .map(|g| (g.ratio - ratio).abs())
            .fold(f64::INFINITY, f64::min);
        let tol = 1e-6 + 1e-3 * ratio;
        let mut cands: Vec<&GearheadRow> = self
            .gearhead
            .iter()
            .filter(|g| ((g.ratio - ratio).abs() - best_dr).abs() <= tol)
            .collect();
        cands.sort_by(|a, b| a.mass_kg.total_cmp(&b.mass_kg));
        if let Some(g) = cands
            .iter()
            .find(|g| g.max_continuous_torque_nm >= torque_out_nm)
        {
            return Some((g, true));
        }
        cands
            .into_iter()
            .max_by(|a, b| {
                a.max_continuous_torque_nm
                    .total_cmp(&b.max_continuous_torque_nm)
            })
            .map(|g| (g, false))
    }

    /// Ball-screw selection (MODEL.md 2.2, step 2): rows with the requested lead (or the nearest
    /// lead when none matches), then the smallest diameter with Ca >= `force_n`; if none, the
    /// largest. Returns the row, whether the lead matched exactly, and whether Ca covers the force.
    pub fn select_ballscrew(
        &self,
        lead_m: f64,
        force_n: f64,
    ) -> Option<(&BallscrewRow, bool, bool)> {
        let best_dl = self
            .ballscrew
            .iter()
            .map(|b| (b.lead_m - lead_m).abs())
            .fold(f64::INFINITY, f64::min);
        let exact = best_dl <= 1e-9;
        let mut cands: Vec<&BallscrewRow> = self
            .ballscrew
            .iter()
            .filter(|b| ((b.lead_m - lead_m).abs() - best_dl).abs() <= 1e-9)
            .collect();
        cands.sort_by(|a, b| a.diameter_m.total_cmp(&b.diameter_m));
        if let Some(b) = cands.iter().find(|b| b.ca_n >= force_n) {
            return Some((b, exact, true));
        }
        cands
            .into_iter()
            .max_by(|a, b| a.ca_n.total_cmp(&b.ca_n))
            .map(|b| (b, exact, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_catalogue_parses_with_sources() {
        let c = Catalogue::embedded().expect("catalogue");
        assert!(
            c.motor.len() >= 10
                && c.gearhead.len() >= 20
                && c.ballscrew.len() >= 15
                && c.pump.len() == 6
        );
        assert!(c
            .motor
            .iter()
            .all(|m| !m.source.is_empty() && !m.status.is_empty()));
        let m = c.motor("393023").expect("ref motor");
        assert!((m.kt_nm_a - 0.0232).abs() < 1e-12);
    }

    #[test]
    fn ballscrew_selection_matches_seed_design() {
        // seed: lead 5 mm, nominal force 5460 N -> R12-05K4 (Ca 5500 N) is the HIWIN equivalent
        let c = Catalogue::embedded().expect("catalogue");
        let (b, exact, ok) = c.select_ballscrew(0.005, 5460.0).expect("row");
        assert_eq!(b.article, "R12-05K4-FSCDIN");
        assert!(exact && ok);
        let (b, exact, _) = c.select_ballscrew(1.59e-3, 1000.0).expect("row");
        assert!(!exact);
        assert!((b.lead_m - 0.005).abs() < 1e-12);
    }

    #[test]
    fn gearhead_selection_takes_nearest_ratio_then_smallest_frame() {
        let c = Catalogue::embedded().expect("catalogue");
        let (g, ok) = c.select_gearhead(2.47, 0.4).expect("row");
        assert!((g.ratio - 3.5).abs() < 1e-9 && ok);
        assert_eq!(g.part_number, "203113");
        let (g, ok) = c.select_gearhead(3.5, 3.5).expect("row");
        assert_eq!(g.part_number, "223080");
        assert!(ok);
    }
}
