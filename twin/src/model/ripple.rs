//! The per-piston option (`[options] load_moment = "per_piston"`, issue 12 item 5): the pump
//! node and the pressures on a sub-step that resolves the kidney switching, so that the flow,
//! the port pressures and the swashplate moment carry the piston ripple.
//!
//! # Why a sub-step
//! The mechanical step (200 us by default) is 8.4 deg of shaft rotation at 7000 rpm, while the
//! kinematic ripple of an odd piston count z has the period 2 pi / (2 z) of shaft angle (25.7 deg
//! at z = 7, 20 deg at z = 9): the mechanical step samples it two or three times per period and
//! aliases it. With the option the pump node and the five pressures advance on
//! `numerics.piston_substep_s` (default 20 us: 0.84 deg at 7000 rpm, 24-31 sub-steps per ripple
//! period; the step is divided into the smallest whole number of sub-steps not longer than it).
//! The mechanics (motor, screw, swashplate) stay on the mechanical step, driven by the mean of
//! the per-piston moment over the previous interval's sub-steps; the thermal network takes the
//! masses of every sub-step.
//!
//! # Pump node per piston (MODEL.md 3.2.3-3.2.4)
//! Piston k at shaft angle phi_k = phi + 2 pi k / z (from bottom dead centre) moves into its bore
//! at `dx_k/dt = R tan(alpha) w sin(phi_k)`; its cylinder is open to kidney A with the weight
//! w_a(phi_k) of [`Evdp::kidney_a_weight`] (kidney A over [delta, pi + delta], linear transitions
//! of `pump.port_transition_rad`), to B with 1 - w_a. The kinematic flow into port A is
//! `Q_A = A_p R tan(alpha) w sum_k w_a(phi_k) sin(phi_k)` with `A_p R = D_per_tan / (2 z)`
//! (`D_per_tan` = displacement per unit tan alpha), and since `sum_k sin(phi_k) = 0` the flow
//! drawn from B is exactly -Q_A: no chamber compressibility (the ideal, kinematic pump). Its
//! mean over a revolution is `D w / (2 pi) cos(delta) sin(tau/2) / (tau/2)` (tau the transition:
//! the pistons between pi and pi + delta push back into A), for an ideal switch (delta = 0,
//! tau -> 0) the averaged model's `D w / (2 pi)`, with the classical non-uniformity of an odd
//! piston count `(Q_max - Q_min) / Q_mean = pi / (2 z) tan(pi / (4 z))` at `2 z n`
//! (twin/tests/ripple.rs checks both against these closed forms, and the convergence of the
//! amplitude and frequency under sub-step halving with numpy's FFT of the outputs).
//!
//! # What the outputs report with the option
//! On a mechanical step: the flows, the pressures and the load moment at the end of the last
//! sub-step (instantaneous values: the ripple, sampled at the mechanical step); the screw force
//! from the moment that drives the mechanics (the interval mean). Means over whole revolutions
//! are the option's averages.

use super::*;

/// Sub-steps per mechanical step `h` (s) for the per-piston option: the smallest whole number
/// of sub-steps not longer than `numerics.piston_substep_s`.
pub(super) fn substeps(p: &ModelParams, h: f64) -> Result<u64, ModelError> {
    let s = p.get("numerics.piston_substep_s")?;
    if !(s.is_finite() && s > 0.0 && s <= h * (1.0 + 1e-9) && h / s <= 10_000.0) {
        return Err(ModelError::BadParam {
            name: "numerics.piston_substep_s",
            value: s,
            unit: "s",
            expected: format!(
                "> 0 and at most the mechanical step {h:e} s (numerics.step_s x \
                 numerics.mechanical_decimation), at least 1/10000 of it"
            ),
        });
    }
    Ok(((h / s) * (1.0 - 1e-12)).ceil().max(1.0) as u64)
}

/// Sums over the pistons at one shaft angle that the per-piston flow and moment are linear
/// combinations of (`w` = kidney-A weight, `s`/`c` = sin/cos of the piston's angle).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct PistonSums {
    /// sum w s
    ws: f64,
    /// sum w c
    wc: f64,
    /// sum w
    w: f64,
    /// sum c
    c: f64,
    /// sum c^2
    cc: f64,
    /// z
    n: f64,
}

impl Evdp {
    /// Sub-steps of the pump node per mechanical step (0 = the averaged pump node).
    pub fn piston_substeps(&self) -> u64 {
        self.piston_substeps
    }

    /// The per-piston sums at shaft angle `phi` (rad from bottom dead centre).
    #[inline]
    pub(super) fn piston_sums(&self, phi: f64) -> PistonSums {
        let zr = self.z.round();
        let zi = zr as usize;
        let step = 2.0 * PI / zr;
        let (sd, cd) = step.sin_cos();
        let (mut s, mut c) = phi.sin_cos();
        let mut r = PistonSums {
            n: zr,
            ..Default::default()
        };
        for k in 0..zi {
            let w = self.kidney_a_weight(phi + step * k as f64);
            r.ws += w * s;
            r.wc += w * c;
            r.w += w;
            r.c += c;
            r.cc += c * c;
            let c_new = c * cd - s * sd;
            s = s * cd + c * sd;
            c = c_new;
        }
        r
    }

    /// Per-piston swashplate moment (MODEL.md 3.2.4), N m, positive = strokes, from the sums at
    /// the shaft angle, tan of the swash angle `t`, port pressures (Pa) and shaft speed (rad/s):
    /// `M = sum_k F_k R cos(phi_k) / cos^2(alpha) - e_s tan(alpha) sum_k F_k` with
    /// `F_k = p_k A_p + m_p R w^2 tan(alpha) cos(phi_k)`, `p_k = p_b + w_a (p_a - p_b)`.
    #[inline]
    pub(super) fn moment_from_sums(
        &self,
        s: &PistonSums,
        t: f64,
        p_a: f64,
        p_b: f64,
        w_p: f64,
    ) -> f64 {
        let inv_c2 = 1.0 + t * t;
        let r = self.pitch_radius;
        let (a, dp) = (self.piston_area, p_a - p_b);
        let inertia = self.piston_mass * r * w_p * w_p * t;
        let sum = a * r * (p_b * s.c + dp * s.wc) + inertia * r * s.cc;
        let sum_f = a * (p_b * s.n + dp * s.w) + inertia * s.c;
        sum * inv_c2 - self.pivot_offset * t * sum_f
    }

    /// Kinematic flow into port A (m^3/s) from the sums, tan of the true swash angle `t_true`
    /// and the shaft speed (rad/s): `A_p R tan(alpha) w sum_k w_a sin(phi_k)`.
    #[inline]
    pub(super) fn flow_a_from_sums(&self, s: &PistonSums, t_true: f64, w_p: f64) -> f64 {
        self.d_per_tan / (2.0 * s.n) * t_true * w_p * s.ws
    }

    /// Kinematic (ideal, incompressible) flow into port A of the per-piston pump node at shaft
    /// angle `phi` (rad from bottom dead centre), swash angle `angle_rad` (the sensor's reading,
    /// as [`Evdp::displacement`]) and shaft speed `w_p` (rad/s), m^3/s. Its revolution mean and
    /// ripple: see the module documentation.
    pub fn piston_flow_a_m3_s(&self, angle_rad: f64, w_p: f64, phi: f64) -> f64 {
        let s = self.piston_sums(phi);
        self.flow_a_from_sums(&s, self.true_tan(angle_rad.tan()), w_p)
    }

    /// The pump node and the pressures over one mechanical interval in `piston_substeps`
    /// sub-steps. `phi0` is the shaft angle at the interval's start; `tan_old`/`tan_new` the
    /// sensor's tan(alpha) at its start and end (linear in between). Returns the last sub-step's
    /// kinematic flow into A (m^3/s) and branch flows, the masses of the whole interval, and the
    /// swashplate moment at the last sub-step and averaged over the sub-steps (N m).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    pub(super) fn pump_substeps(
        &self,
        st: &mut State,
        w_p: f64,
        phi0: f64,
        tan_old: f64,
        tan_new: f64,
        gv: f64,
        p_s: f64,
        p_set: f64,
    ) -> (f64, PortFlows, Masses, f64, f64) {
        let n = self.piston_substeps.max(1);
        let inv_n = 1.0 / n as f64;
        let hs = self.dt_mech * inv_n;
        let (rho_a, rho_b) = (st.cache.rho[A], st.cache.rho[B]);
        let mut mi = Masses::default();
        let mut f = PortFlows::default();
        let (mut q, mut m_now, mut m_sum) = (0.0, 0.0, 0.0);
        for j in 1..=n {
            let fr = j as f64 * inv_n;
            let phi = phi0 + w_p * hs * j as f64;
            let t = tan_old + (tan_new - tan_old) * fr;
            let sums = self.piston_sums(phi);
            q = self.flow_a_from_sums(&sums, self.true_tan(t), w_p);
            let m_th = if q >= 0.0 { rho_b * q } else { rho_a * q };
            f = self.port_pressures(st, m_th, gv, n as f64, p_s, p_set);
            let d = f.masses(m_th, hs);
            mi.th += d.th;
            mi.la += d.la;
            mi.lb += d.lb;
            mi.cva += d.cva;
            mi.cvb += d.cvb;
            mi.lva += d.lva;
            mi.lvb += d.lvb;
            mi.dt += d.dt;
            mi.tm += d.tm;
            mi.ms += d.ms;
            m_now = self.moment_from_sums(&sums, t, st.p_pa[A], st.p_pa[B], w_p);
            m_sum += m_now;
        }
        (q, f, mi, m_now, m_sum * inv_n)
    }
}
