//! Fluid properties as functions of pressure and temperature (seed Eq. 11, MODEL.md 3.4).
//!
//! The working fluid is modelled on a MIL-PRF-5606-class aviation mineral oil standing in for
//! GJB1177-1991 15# (no sheet for the latter was found). All inputs and outputs are SI:
//! pressure in Pa absolute, temperature in K.
//!
//! * density, specific heat and conductivity: the Eq. 11 double polynomial in
//!   `dp = p - p0`, `dT = T - T0` with the fitted coefficients of MODEL.md 3.4;
//! * viscosity: by default the ASTM D341 (Walther) fit through the 40 and 100 degC product
//!   points, times a Barus pressure factor `exp(c10 dp)`. The Eq. 11 log-polynomial
//!   (`ln(mu/mu0) = c10 dp + c01 dT + c02 dT^2 + c03 dT^3`) is available as
//!   [`ViscosityModel::Eq11Polynomial`]; it deviates up to 1.3 % from the Walther curve
//!   over 20-200 degC;
//! * bulk modulus: `B = B0 (1 - kB (T - 40 degC)) + 8 (p - p0)` [estimate], optionally reduced
//!   by entrained air (isothermal gas law, as the Simscape Hydraulic Fluid block does).

use serde::{Deserialize, Serialize};

/// Viscosity law selector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ViscosityModel {
    /// ASTM D341 Walther form `log10(log10(nu_cSt + 0.7)) = A - B log10(T_K)` times Barus.
    #[default]
    Walther,
    /// The Eq. 11 logarithmic polynomial in dT (MODEL.md 3.4 coefficients c01..c03).
    Eq11Polynomial,
}

/// Coefficients of the fluid model. Defaults are MODEL.md 3.4 / `[fluid.eq11_coefficients]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FluidCoefficients {
    /// Reference temperature T0, K.
    pub t0_k: f64,
    /// Reference pressure p0, Pa.
    pub p0_pa: f64,
    /// Density at (T0, p0), kg/m^3.
    pub rho0_kg_m3: f64,
    /// Eq. 11 a10, 1/Pa.
    pub a10_per_pa: f64,
    /// Eq. 11 a01, 1/K.
    pub a01_per_k: f64,
    /// Eq. 11 a11, 1/(Pa K).
    pub a11_per_pa_k: f64,
    /// Specific heat at T0, J/(kg K).
    pub cp0_j_kg_k: f64,
    /// Eq. 11 b01, 1/K.
    pub b01_per_k: f64,
    /// Dynamic viscosity at (T0, p0), Pa s.
    pub mu0_pa_s: f64,
    /// Barus pressure-viscosity coefficient c10, 1/Pa [estimate].
    pub c10_per_pa: f64,
    /// Eq. 11 c01, 1/K.
    pub c01_per_k: f64,
    /// Eq. 11 c02, 1/K^2.
    pub c02_per_k2: f64,
    /// Eq. 11 c03, 1/K^3.
    pub c03_per_k3: f64,
    /// Walther constant A (log10 log10 form, cSt, K).
    pub walther_a: f64,
    /// Walther constant B.
    pub walther_b: f64,
    /// Conductivity at T0, W/(m K).
    pub lambda0_w_m_k: f64,
    /// Eq. 11 d01, 1/K.
    pub d01_per_k: f64,
    /// Volumetric thermal expansion coefficient alpha_p, 1/K [estimate].
    pub alpha_p_per_k: f64,
    /// Isothermal tangent bulk modulus at 40 degC and p0, Pa [estimate].
    pub bulk_modulus_40c_pa: f64,
    /// Temperature coefficient of the bulk modulus, 1/K [estimate].
    pub bulk_modulus_temp_coeff_per_k: f64,
    /// Pressure derivative of the bulk modulus, - [estimate].
    pub bulk_modulus_pressure_slope: f64,
    /// Entrained (undissolved) air volume fraction at p0, - [estimate, MODEL.md 3.4: 0.005].
    pub entrained_air_fraction: f64,
    /// Viscosity law.
    pub viscosity_model: ViscosityModel,
}

impl Default for FluidCoefficients {
    fn default() -> Self {
        Self {
            t0_k: 313.15,
            p0_pa: 101_325.0,
            rho0_kg_m3: 854.84,
            a10_per_pa: 7.69e-10,
            a01_per_k: -7.33e-4,
            a11_per_pa_k: 2.9e-12,
            cp0_j_kg_k: 1950.6,
            b01_per_k: 1.863e-3,
            mu0_pa_s: 1.1540e-2,
            c10_per_pa: 1.5e-8,
            c01_per_k: -2.14655e-2,
            c02_per_k2: 8.41954e-5,
            c03_per_k3: -1.81418e-7,
            walther_a: 5.92281,
            walther_b: 2.34849,
            lambda0_w_m_k: 0.13170,
            d01_per_k: -5.52e-4,
            alpha_p_per_k: 7.2e-4,
            bulk_modulus_40c_pa: 1.30e9,
            bulk_modulus_temp_coeff_per_k: 4.5e-3,
            bulk_modulus_pressure_slope: 8.0,
            entrained_air_fraction: 0.005,
            viscosity_model: ViscosityModel::Walther,
        }
    }
}

/// Properties at one (p, T) state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FluidState {
    /// Density, kg/m^3.
    pub rho_kg_m3: f64,
    /// Specific heat, J/(kg K).
    pub cp_j_kg_k: f64,
    /// Dynamic viscosity, Pa s.
    pub mu_pa_s: f64,
    /// Thermal conductivity, W/(m K).
    pub lambda_w_m_k: f64,
    /// Effective bulk modulus (liquid plus entrained air), Pa.
    pub bulk_modulus_pa: f64,
    /// Volumetric expansion coefficient, 1/K.
    pub alpha_p_per_k: f64,
}

impl FluidState {
    /// Kinematic viscosity, m^2/s.
    pub fn nu_m2_s(&self) -> f64 {
        self.mu_pa_s / self.rho_kg_m3
    }
    /// Prandtl number, -.
    pub fn prandtl(&self) -> f64 {
        self.mu_pa_s * self.cp_j_kg_k / self.lambda_w_m_k
    }
}

/// The fluid model (Eq. 11).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Fluid {
    /// Coefficients.
    pub c: FluidCoefficients,
}

/// Pressures below this are treated as this value inside property laws, Pa.
const P_FLOOR_PA: f64 = 1.0e3;

impl Fluid {
    /// Density, kg/m^3 (Eq. 11, `rho/rho0` polynomial).
    pub fn density(&self, p_pa: f64, t_k: f64) -> f64 {
        let c = &self.c;
        let dp = p_pa - c.p0_pa;
        let dt = t_k - c.t0_k;
        c.rho0_kg_m3 * (1.0 + c.a10_per_pa * dp + c.a01_per_k * dt + c.a11_per_pa_k * dp * dt)
    }

    /// Specific heat, J/(kg K) (Eq. 11, `Cp/Cp0` polynomial).
    pub fn specific_heat(&self, t_k: f64) -> f64 {
        self.c.cp0_j_kg_k * (1.0 + self.c.b01_per_k * (t_k - self.c.t0_k))
    }

    /// Specific enthalpy relative to (T0, p0), J/kg: `h = int cp dT + (1 - alpha_p T)(p - p0)/rho`
    /// (MODEL.md 3.6, the state function used by Eq. 14-16).
    pub fn enthalpy(&self, p_pa: f64, t_k: f64, rho_kg_m3: f64) -> f64 {
        let c = &self.c;
        let dt = t_k - c.t0_k;
        c.cp0_j_kg_k * (dt + 0.5 * c.b01_per_k * dt * dt)
            + (1.0 - c.alpha_p_per_k * t_k) * (p_pa - c.p0_pa) / rho_kg_m3
    }

    /// Dynamic viscosity, Pa s.
    pub fn viscosity(&self, p_pa: f64, t_k: f64) -> f64 {
        self.viscosity_at_p0(t_k) * self.viscosity_pressure_factor(p_pa)
    }

    /// Dynamic viscosity at the reference pressure `p0`, Pa s: the temperature part of
    /// [`Fluid::viscosity`], which is `viscosity_at_p0(T) * viscosity_pressure_factor(p)` exactly
    /// (both laws separate), so callers that need several pressures at one temperature compute
    /// the expensive part once.
    pub fn viscosity_at_p0(&self, t_k: f64) -> f64 {
        let c = &self.c;
        match c.viscosity_model {
            ViscosityModel::Walther => {
                // ASTM D341: log10(log10(nu + 0.7)) = A - B log10(T); 10^x as exp(x ln 10)
                let z = c.walther_a - c.walther_b * t_k.max(150.0).log10();
                let ln10 = std::f64::consts::LN_10;
                let nu_cst = (ln10 * (ln10 * z).exp()).exp() - 0.7;
                let rho0 = self.density(c.p0_pa, t_k);
                nu_cst.max(0.05) * 1e-6 * rho0
            }
            ViscosityModel::Eq11Polynomial => {
                let dt = t_k - c.t0_k;
                c.mu0_pa_s
                    * (c.c01_per_k * dt + c.c02_per_k2 * dt * dt + c.c03_per_k3 * dt * dt * dt)
                        .exp()
            }
        }
    }

    /// Pressure factor of the viscosity (Barus, `exp(c10 (p - p0))`), -.
    pub fn viscosity_pressure_factor(&self, p_pa: f64) -> f64 {
        let c = &self.c;
        (c.c10_per_pa * (p_pa.max(P_FLOOR_PA) - c.p0_pa)).exp()
    }

    /// Thermal conductivity, W/(m K) (Eq. 11, `lambda/lambda0` polynomial).
    pub fn conductivity(&self, t_k: f64) -> f64 {
        self.c.lambda0_w_m_k * (1.0 + self.c.d01_per_k * (t_k - self.c.t0_k))
    }

    /// Isothermal tangent bulk modulus of the liquid, Pa [estimate].
    pub fn bulk_modulus_liquid(&self, p_pa: f64, t_k: f64) -> f64 {
        let c = &self.c;
        let b = c.bulk_modulus_40c_pa * (1.0 - c.bulk_modulus_temp_coeff_per_k * (t_k - 313.15))
            + c.bulk_modulus_pressure_slope * (p_pa - c.p0_pa);
        b.max(1.0e8)
    }

    /// Effective bulk modulus with entrained air (isothermal), Pa:
    /// `B_eff = B (1 + a p0/p) / (1 + a (p0/p) B/p)`, a = air fraction at p0.
    pub fn bulk_modulus(&self, p_pa: f64, t_k: f64) -> f64 {
        let b = self.bulk_modulus_liquid(p_pa, t_k);
        let a = self.c.entrained_air_fraction;
        if a <= 0.0 {
            return b;
        }
        let p = p_pa.max(P_FLOOR_PA * 10.0);
        let r = a * self.c.p0_pa / p;
        b * (1.0 + r) / (1.0 + r * b / p)
    }

    /// All properties at one state.
    pub fn state(&self, p_pa: f64, t_k: f64) -> FluidState {
        FluidState {
            rho_kg_m3: self.density(p_pa, t_k),
            cp_j_kg_k: self.specific_heat(t_k),
            mu_pa_s: self.viscosity(p_pa, t_k),
            lambda_w_m_k: self.conductivity(t_k),
            bulk_modulus_pa: self.bulk_modulus(p_pa, t_k),
            alpha_p_per_k: self.c.alpha_p_per_k,
        }
    }
}

impl FluidCoefficients {
    /// Checks the coefficients as the active parameters are checked: every value finite;
    /// reference temperature, pressure, density, specific heat, viscosity, conductivity and
    /// bulk modulus > 0; the Barus coefficient >= 0; the entrained air fraction in [0, 0.5).
    /// The error is `(field, value, unit, expected)`.
    pub fn validate(&self) -> Result<(), (&'static str, f64, &'static str, &'static str)> {
        let c = self;
        let all = [
            ("t0_k", c.t0_k, "K"),
            ("p0_pa", c.p0_pa, "Pa"),
            ("rho0_kg_m3", c.rho0_kg_m3, "kg/m^3"),
            ("a10_per_pa", c.a10_per_pa, "1/Pa"),
            ("a01_per_k", c.a01_per_k, "1/K"),
            ("a11_per_pa_k", c.a11_per_pa_k, "1/(Pa K)"),
            ("cp0_j_kg_k", c.cp0_j_kg_k, "J/(kg K)"),
            ("b01_per_k", c.b01_per_k, "1/K"),
            ("mu0_pa_s", c.mu0_pa_s, "Pa s"),
            ("c10_per_pa", c.c10_per_pa, "1/Pa"),
            ("c01_per_k", c.c01_per_k, "1/K"),
            ("c02_per_k2", c.c02_per_k2, "1/K^2"),
            ("c03_per_k3", c.c03_per_k3, "1/K^3"),
            ("walther_a", c.walther_a, "-"),
            ("walther_b", c.walther_b, "-"),
            ("lambda0_w_m_k", c.lambda0_w_m_k, "W/(m K)"),
            ("d01_per_k", c.d01_per_k, "1/K"),
            ("alpha_p_per_k", c.alpha_p_per_k, "1/K"),
            ("bulk_modulus_40c_pa", c.bulk_modulus_40c_pa, "Pa"),
            (
                "bulk_modulus_temp_coeff_per_k",
                c.bulk_modulus_temp_coeff_per_k,
                "1/K",
            ),
            (
                "bulk_modulus_pressure_slope",
                c.bulk_modulus_pressure_slope,
                "-",
            ),
            ("entrained_air_fraction", c.entrained_air_fraction, "-"),
        ];
        for (n, v, u) in all {
            if !v.is_finite() {
                return Err((n, v, u, "a finite number"));
            }
        }
        for (n, v, u) in [
            ("t0_k", c.t0_k, "K"),
            ("p0_pa", c.p0_pa, "Pa"),
            ("rho0_kg_m3", c.rho0_kg_m3, "kg/m^3"),
            ("cp0_j_kg_k", c.cp0_j_kg_k, "J/(kg K)"),
            ("mu0_pa_s", c.mu0_pa_s, "Pa s"),
            ("lambda0_w_m_k", c.lambda0_w_m_k, "W/(m K)"),
            ("bulk_modulus_40c_pa", c.bulk_modulus_40c_pa, "Pa"),
        ] {
            if v <= 0.0 {
                return Err((n, v, u, "> 0 (a physical property must be positive)"));
            }
        }
        if c.c10_per_pa < 0.0 {
            return Err(("c10_per_pa", c.c10_per_pa, "1/Pa", ">= 0 1/Pa"));
        }
        if !(0.0..0.5).contains(&c.entrained_air_fraction) {
            return Err((
                "entrained_air_fraction",
                c.entrained_air_fraction,
                "-",
                ">= 0 and < 0.5",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MODEL.md 3.4 property table (atmospheric pressure): T degC, nu cSt, rho, mu, cp, lambda, Pr.
    const TABLE: [[f64; 7]; 7] = [
        [20.0, 21.46, 867.4, 1.861e-2, 1878.0, 0.1331, 263.0],
        [40.0, 13.50, 854.8, 1.154e-2, 1951.0, 0.1317, 171.0],
        [70.0, 7.80, 836.0, 6.523e-3, 2060.0, 0.1295, 104.0],
        [100.0, 5.10, 817.3, 4.168e-3, 2169.0, 0.1273, 71.0],
        [140.0, 3.29, 792.2, 2.607e-3, 2314.0, 0.1244, 49.0],
        [175.0, 2.44, 770.3, 1.877e-3, 2441.0, 0.1218, 38.0],
        [200.0, 2.04, 754.6, 1.536e-3, 2532.0, 0.1200, 32.0],
    ];

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn reproduces_model_md_property_table_within_1_percent() {
        let f = Fluid::default();
        for row in TABLE {
            let t = row[0] + 273.15;
            let s = f.state(101_325.0, t);
            assert!(
                rel(s.nu_m2_s() * 1e6, row[1]) < 0.01,
                "nu at {} degC: {}",
                row[0],
                s.nu_m2_s() * 1e6
            );
            assert!(rel(s.rho_kg_m3, row[2]) < 0.01, "rho at {}", row[0]);
            assert!(
                rel(s.mu_pa_s, row[3]) < 0.01,
                "mu at {}: {}",
                row[0],
                s.mu_pa_s
            );
            assert!(rel(s.cp_j_kg_k, row[4]) < 0.01, "cp at {}", row[0]);
            assert!(rel(s.lambda_w_m_k, row[5]) < 0.01, "lambda at {}", row[0]);
            // Pr is given to 2-3 significant figures only
            assert!(
                rel(s.prandtl(), row[6]) < 0.015,
                "Pr at {}: {}",
                row[0],
                s.prandtl()
            );
        }
    }

    #[test]
    fn eq11_polynomial_viscosity_within_its_stated_fit_error() {
        let f = Fluid {
            c: FluidCoefficients {
                viscosity_model: ViscosityModel::Eq11Polynomial,
                ..Default::default()
            },
        };
        for row in TABLE {
            let mu = f.viscosity(101_325.0, row[0] + 273.15);
            assert!(rel(mu, row[3]) < 0.0135, "poly mu at {}: {mu}", row[0]);
        }
    }

    #[test]
    fn walther_viscosity_matches_the_astm_d341_formula() {
        // the textbook form with powf, against the exp(x ln 10) form used in the model
        let f = Fluid::default();
        let c = f.c;
        for t in [253.15, 293.15, 313.15, 343.15, 373.15, 423.15] {
            for p in [1e5, 5e6, 28e6] {
                let z = c.walther_a - c.walther_b * f64::log10(t);
                let nu = 10f64.powf(10f64.powf(z)) - 0.7;
                let mu = nu.max(0.05)
                    * 1e-6
                    * f.density(c.p0_pa, t)
                    * (c.c10_per_pa * (p - c.p0_pa)).exp();
                assert!(rel(f.viscosity(p, t), mu) < 1e-13, "T {t} p {p}");
            }
        }
    }

    #[test]
    fn pressure_raises_viscosity_and_density() {
        let f = Fluid::default();
        let t = 343.15;
        let ratio = f.viscosity(28e6, t) / f.viscosity(101_325.0, t);
        assert!(rel(ratio, (1.5e-8f64 * (28e6 - 101_325.0)).exp()) < 1e-12);
        assert!(f.density(28e6, t) > f.density(1e5, t));
    }

    #[test]
    fn throttling_temperature_rise_matches_eq15_estimate() {
        // Eq. 15: dT = (1 - alpha T) dp / (rho cp), about 12 K for 28 MPa at 70 degC (MODEL.md 3.6)
        let f = Fluid::default();
        let t = 343.15;
        let s = f.state(1e5, t);
        let dt = (1.0 - s.alpha_p_per_k * t) * 28e6 / (s.rho_kg_m3 * s.cp_j_kg_k);
        assert!((dt - 12.3).abs() < 0.6, "{dt}");
    }

    #[test]
    fn entrained_air_softens_low_pressure_only() {
        let f = Fluid::default();
        let t = 313.15;
        assert!(f.bulk_modulus(0.5e6, t) < 0.5 * f.bulk_modulus_liquid(0.5e6, t));
        assert!(rel(f.bulk_modulus(28e6, t), f.bulk_modulus_liquid(28e6, t)) < 0.01);
    }
}
