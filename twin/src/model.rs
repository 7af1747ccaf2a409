//! The coupled EVDP model (seed Step 3, MODEL.md section 3) and its fixed-step integrator.
//!
//! # Structure
//! One mechanical degree of freedom (the motor angle; gearbox, ball screw, bar and swashplate are
//! rigidly coupled through the kinematics of MODEL.md 3.2.2, so the stiff spring-dampers of seed
//! Step 3.2.6 are eliminated), the motor's electrical state, five fluid volumes with pressure
//! (Eq. 12) and temperature (Eq. 14), a heat-sink fluid node (pressure = boost boundary) and
//! three solid thermal nodes (Eq. 13). The triple-loop controller runs at its own sample rates.
//!
//! # Integrator (why)
//! Fixed step `dt` (default 100 us = the 10 kHz current-loop sample period, so one step = one drive
//! interrupt). Multirate split on three clocks:
//! * fast clock (every step): controller and the motor current by the exact exponential solution
//!   of the RL circuit over the step (stable at any step), with the motor speed held.
//! * mechanical clock (every `numerics.mechanical_decimation` steps, default 2: h = 200 us, the
//!   speed loop's 5 kHz sample period): mechanics driven by the mean motor torque of the
//!   interval's electrical steps, the speed by backward Euler in the viscous terms, the angle by
//!   the trapezoidal rule on the old and new speed (second order: with the first-order update
//!   `theta += h w_new` the 20 Hz phase was 0.35 deg off at h = 200 us and 0.08 deg at 100 us);
//!   the pump node at the interval's new angle (where backward Euler takes the pressures; the
//!   old angle made the displacement lag the angle by h); pressures by backward Euler solved
//!   exactly for the piecewise-linear valve
//!   characteristics (check valves, load valve) and Gauss-Seidel along the leakage path.
//!   Backward Euler makes the port volumes (time constants of 0.1-5 ms against stiff valves)
//!   unconditionally stable at this step; piecewise-exact solution avoids chattering at the
//!   valve kinks. On the steps in between, the angle sensor and the reported angle advance the
//!   last mechanical step's angle at its speed ([`Evdp::motor_angle_now`]: the 2 kHz position
//!   loop samples between mechanical steps on every other sample), and the outputs report that
//!   step's flows, torques and losses ([`Held`]), so a loss integrated over the reported steps
//!   is the energy the thermal network receives (up to one step's shift). The evdp37kw 8-20 Hz
//!   FRF agrees to 0.0006 dB and 0.015 % of phase with the mechanics every step and at dt/2
//!   (the prototype's, whose drive saturates above 14 Hz, to 0.003 dB and 0.25 %);
//!   twin/tests/model.rs holds each clock within 0.5 % of its refinement.
//! * slow clock (every `thermal.decimation` steps, default 20 = 2 ms, a whole number of
//!   mechanical steps): the thermal network, with flows averaged over the interval (so mass and
//!   energy are consistent), each node implicit in its own temperature (Gauss-Seidel along the
//!   flow path), then fluid properties, Eq. 9 heat transfer and the winding resistance are
//!   refreshed. Properties are never evaluated on the fast path.
//!
//! * per-piston option only: the pump node and the pressures on sub-steps of the mechanical step
//!   (`numerics.piston_substep_s`, default 20 us), see twin/src/model/ripple.rs.
//!
//! Why the mechanics are not on the fast clock: they cost four times the electrical step, the
//! twin must replay hundreds of times faster than real time (the replay goal is >= 500x), and
//! nothing mechanical or hydraulic is faster than the 5 kHz speed loop that samples it.
//!
//! The step size is part of the model (`numerics.step_s`), not an argument of `step`: the
//! integrator caches step-dependent factors (RL decay over dt, mass capacitances V rho / (B h)) on the slow
//! clock, and the controller's sample rates must be whole multiples of it. A run at another step
//! is another [`Evdp`] (the convergence test builds one at dt/2).
//!
//! No heap allocation happens inside [`Evdp::step`] (tested with a counting allocator); the state
//! is a plain `Copy` struct that serialises with serde, so a run can be snapshot and resumed
//! bit-for-bit.

use crate::fluid::Fluid;
use crate::params::{LoadMomentModel, ModelParams, MotorModel, ParamError};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

mod ripple;

/// Boundary conditions and commands for one step (SI).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Inputs {
    /// Commanded swashplate angle, rad.
    pub angle_cmd_rad: f64,
    /// Pump shaft speed, rad/s.
    pub shaft_speed_rad_s: f64,
    /// Load-valve set pressure (absolute), Pa.
    pub load_pressure_pa: f64,
    /// Boost / heat-sink pressure (absolute), Pa.
    pub boost_pressure_pa: f64,
    /// Ambient temperature, K.
    pub ambient_k: f64,
    /// Freeze the thermal states (frequency-response runs at fixed temperature).
    pub hold_temperatures: bool,
}

/// Errors of model construction and stepping.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("parameter `{name}` = {value} {unit}: {expected}")]
    BadParam {
        name: &'static str,
        value: f64,
        unit: &'static str,
        expected: String,
    },
    #[error("state `{state}` became non-finite ({value}) at t = {t_s:.6} s (step {step}); inputs: angle_cmd {angle_cmd_rad} rad, shaft {shaft_speed_rad_s} rad/s, load {load_pressure_pa} Pa")]
    NonFinite {
        state: &'static str,
        value: f64,
        t_s: f64,
        step: u64,
        angle_cmd_rad: f64,
        shaft_speed_rad_s: f64,
        load_pressure_pa: f64,
    },
    #[error("input `{name}` = {value} {unit} is not usable: {expected}")]
    BadInput {
        name: &'static str,
        value: f64,
        unit: &'static str,
        expected: &'static str,
    },
}

/// Fluid nodes, in the order used by arrays in [`State`].
pub const FLUID_NODES: [&str; 6] = [
    "port_a",
    "port_b",
    "drain",
    "transmission",
    "motor_volume",
    "heat_sink",
];
/// Solid nodes.
pub const SOLID_NODES: [&str; 3] = ["winding", "motor_shell", "pump_housing"];

const A: usize = 0;
const B: usize = 1;
const DR: usize = 2;
const TR: usize = 3;
const MV: usize = 4;
const SK: usize = 5;
const WD: usize = 0;
const SH: usize = 1;
const HS: usize = 2;

/// Controller state (integrators, held outputs, references).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ControllerState {
    pub int_position: f64,
    pub int_speed: f64,
    pub int_current: f64,
    pub int_current_d: f64,
    pub prev_angle_rad: f64,
    pub speed_ref_rad_s: f64,
    pub current_ref_a: f64,
    pub voltage_v: f64,
    pub voltage_d_v: f64,
    pub saturated_voltage: bool,
    pub saturated_current: bool,
    pub saturated_speed: bool,
    /// Steps until the next position / speed / current sample.
    pub tick_pos: u64,
    pub tick_spd: u64,
    pub tick_cur: u64,
}

/// Quantities accumulated over one thermal interval (`v_*`: masses in kg, `e_*`: energies in J).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Accum {
    pub n: u32,
    pub v_th: f64,
    pub v_leak: [f64; 2],
    pub v_cv: [f64; 2],
    pub v_lv: [f64; 2],
    pub v_dt: f64,
    pub v_tm: f64,
    pub v_ms: f64,
    pub e_cu: f64,
    pub e_mr: f64,
    pub e_pm: f64,
    pub e_g: f64,
    pub e_s: f64,
    pub e_sw: f64,
    pub abs_motor_speed: f64,
    pub abs_nut_speed: f64,
    pub shaft_speed: f64,
}

/// Derived quantities cached in the state, refreshed on every thermal update (kept in the state
/// so that a restored snapshot continues bit-for-bit).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Cache {
    /// Effective bulk modulus per fluid node, Pa.
    pub bulk_pa: [f64; 6],
    /// Density per fluid node, kg/m^3.
    pub rho: [f64; 6],
    /// 1 / density of ports A and B, m^3/kg.
    pub inv_rho_ports: [f64; 2],
    /// Viscosity per fluid node, Pa s (not computed for the heat sink, index 5: left 0, unused).
    pub mu: [f64; 6],
    /// Conductivity per fluid node, W/(m K) (not computed for the heat sink: left 0, unused).
    pub lambda: [f64; 6],
    /// Specific heat per fluid node, J/(kg K).
    pub cp: [f64; 6],
    /// Viscosity in the leakage gaps of port A and B (case temperature, mean gap pressure), Pa s.
    pub mu_gap: [f64; 2],
    /// Motor terminal resistance at winding temperature, ohm.
    pub r_motor_ohm: f64,
    /// exp(-dt R/L) for the electrical update.
    pub decay: f64,
    /// tau (1 - decay) / dt: mean of the exponential over the step, relative.
    pub mean_factor: f64,
    /// 1 / R, 1/ohm.
    pub inv_r: f64,
    /// Pressures at the last thermal update, Pa.
    pub p_prev: [f64; 6],
    /// Mass capacitances V rho / (B h) of the five dynamic volumes at the mechanical step `h`,
    /// kg/Pa.
    pub c_mass: [f64; 5],
    /// Mass conductances rho E / mu: leakage A, leakage B (without g_v), drain->transmission,
    /// transmission->motor, motor->sink, kg/(s Pa).
    pub g_mass: [f64; 5],
}

/// The quantities of the last mechanical step (the slow half of the fast clock, see the module
/// documentation): reported unchanged by the electrical-only steps in between, so that a loss
/// held over its interval integrates to the energy the thermal network receives.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Held {
    pub screw_force_n: f64,
    pub load_moment_nm: f64,
    pub displacement_m3_rev: f64,
    pub shaft_speed_rad_s: f64,
    pub shaft_torque_nm: f64,
    pub flow_ideal_m3_s: f64,
    pub flow_a_m3_s: f64,
    pub flow_b_m3_s: f64,
    pub flow_load_m3_s: f64,
    pub flow_leak_m3_s: f64,
    pub power_hydraulic_w: f64,
    pub loss_rotor_w: f64,
    pub loss_volumetric_w: f64,
    pub loss_mechanical_w: f64,
    pub loss_gear_w: f64,
    pub loss_screw_w: f64,
    pub loss_swash_w: f64,
    pub loss_compression_w: f64,
    /// Per-piston option: the swashplate moment averaged over the last mechanical interval's
    /// sub-steps, N m (drives the next mechanical step); the averaged model's moment otherwise.
    #[serde(default)]
    pub load_moment_mean_nm: f64,
}

/// The full model state (serde snapshot-able).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct State {
    pub t_s: f64,
    pub step: u64,
    /// DC-equivalent current, or q-axis current in the dq model, A.
    pub current_a: f64,
    /// d-axis current (dq model only), A.
    pub current_d_a: f64,
    /// Motor angle measured from the alpha = 0 position, rad.
    pub motor_angle_rad: f64,
    pub motor_speed_rad_s: f64,
    /// Pump shaft angle (for the per-piston load moment), rad, wrapped to [0, 2 pi).
    pub shaft_angle_rad: f64,
    pub shaft_speed_prev_rad_s: f64,
    /// Fluid node pressures (see [`FLUID_NODES`]; heat sink = boost boundary), Pa.
    pub p_pa: [f64; 6],
    /// Fluid node temperatures, K.
    pub t_fluid_k: [f64; 6],
    /// Solid node temperatures (see [`SOLID_NODES`]), K.
    pub t_solid_k: [f64; 3],
    pub ctrl: ControllerState,
    pub acc: Accum,
    pub cache: Cache,
    /// Fast steps until the next mechanical step (0 = this step ends a mechanical interval).
    pub tick_mech: u64,
    /// Sum of the motor torque over the electrical steps of the current mechanical interval,
    /// N m (its mean drives the mechanics).
    pub torque_e_sum_nm: f64,
    /// Quantities of the last mechanical step.
    pub held: Held,
}

/// What one step reports (SI). Powers in W; flows in m^3/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Outputs {
    pub t_s: f64,
    pub angle_cmd_rad: f64,
    pub angle_rad: f64,
    pub motor_speed_rad_s: f64,
    pub current_a: f64,
    pub voltage_v: f64,
    pub nut_position_m: f64,
    pub screw_force_n: f64,
    pub load_moment_nm: f64,
    pub displacement_m3_rev: f64,
    pub shaft_speed_rad_s: f64,
    pub shaft_torque_nm: f64,
    pub p_a_pa: f64,
    pub p_b_pa: f64,
    pub p_drain_pa: f64,
    pub p_transmission_pa: f64,
    pub p_motor_volume_pa: f64,
    /// Ideal (geometric) flow from port B to port A, m^3/s.
    pub flow_ideal_m3_s: f64,
    /// Net flow out of the pump to the circuit at port A, m^3/s.
    pub flow_a_m3_s: f64,
    /// Net flow out of the pump to the circuit at port B, m^3/s.
    pub flow_b_m3_s: f64,
    /// Flow through the load valve, m^3/s.
    pub flow_load_m3_s: f64,
    /// Internal leakage to the case, m^3/s.
    pub flow_leak_m3_s: f64,
    pub power_shaft_w: f64,
    pub power_electric_w: f64,
    /// Fluid power out = (p_delivery - p_suction) x load-valve flow, W.
    pub power_hydraulic_w: f64,
    pub loss_copper_w: f64,
    pub loss_rotor_w: f64,
    pub loss_volumetric_w: f64,
    pub loss_mechanical_w: f64,
    pub loss_gear_w: f64,
    pub loss_screw_w: f64,
    pub loss_swash_w: f64,
    /// Compression loss of the pump node (ideal work not delivered as volume x dp), W.
    pub loss_compression_w: f64,
    pub t_fluid_k: [f64; 6],
    pub t_solid_k: [f64; 3],
}

impl Outputs {
    /// Sum of the Eq. 10 losses plus swash friction, W.
    pub fn losses_total_w(&self) -> f64 {
        self.loss_copper_w
            + self.loss_rotor_w
            + self.loss_volumetric_w
            + self.loss_mechanical_w
            + self.loss_gear_w
            + self.loss_screw_w
            + self.loss_swash_w
            + self.loss_compression_w
    }
}

/// Pump steady characteristic at one operating point (Eq. 4-5 and the theoretical node).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PumpPoint {
    pub flow_ideal_m3_s: f64,
    pub flow_leak_m3_s: f64,
    pub torque_ideal_nm: f64,
    pub torque_loss_nm: f64,
}

impl PumpPoint {
    /// Volumetric efficiency (delivered / ideal flow).
    pub fn eta_v(&self) -> f64 {
        (self.flow_ideal_m3_s.abs() - self.flow_leak_m3_s) / self.flow_ideal_m3_s.abs()
    }
    /// Mechanical (hydro-mechanical) efficiency.
    pub fn eta_m(&self) -> f64 {
        self.torque_ideal_nm.abs() / (self.torque_ideal_nm.abs() + self.torque_loss_nm)
    }
}

/// All constants the step needs, read once from the parameter set.
#[derive(Debug, Clone, PartialEq)]
pub struct Evdp {
    pub fluid: Fluid,
    pub motor_model: MotorModel,
    pub load_moment: LoadMomentModel,
    pub dt: f64,
    /// Fast steps per mechanical step (`numerics.mechanical_decimation`).
    n_mech: u64,
    /// Mechanical step h = n_mech dt, s.
    dt_mech: f64,
    /// 1 / n_mech.
    inv_n_mech: f64,
    n_cur: u64,
    n_spd: u64,
    n_pos: u64,
    n_th: u32,
    // pump
    pub z: f64,
    pub d_max: f64,
    pub alpha_max: f64,
    /// g d_max / tan(alpha_max): displacement per unit tan(alpha), m^3/rev, with the
    /// displacement gain g (`pump.displacement_gain`, 1 by default).
    d_per_tan: f64,
    /// tan of the swash-angle sensor offset (`swash.angle_sensor_offset_rad`, 0 by default):
    /// the twin's swash angle is the sensor's reading, the displacement follows the true
    /// angle = reading - offset.
    tan_angle_offset: f64,
    /// 1 / h (the mechanical step), 1/s.
    inv_dt_mech: f64,
    /// d_max / (2 tan(alpha_max)) = z A_piston R_pitch (the pistons' area moment about the
    /// shaft, from the kinematics of MODEL.md 3.2.3), m^3; the pressure term of the load moment.
    zapr: f64,
    piston_area: f64,
    piston_mass: f64,
    pitch_radius: f64,
    sin_delta: f64,
    delta: f64,
    inv_transition: f64,
    pivot_offset: f64,
    /// Per-piston option: sub-steps of the pump node and the pressures per mechanical step
    /// (`numerics.piston_substep_s`, see twin/src/model/ripple.rs); 0 = the averaged pump node.
    piston_substeps: u64,
    pub e_pv: f64,
    /// Turbulent leakage coefficient E_pt, m^2 (`pump.turbulent_leakage_coefficient_m2`).
    pub e_pt: f64,
    pub e_pm: f64,
    k_v: f64,
    k_m: f64,
    c_f: f64,
    t_c: f64,
    j_pump: f64,
    // motor
    pub kt: f64,
    r_tt: f64,
    l_tt: f64,
    alpha_cu: f64,
    t_r_ref: f64,
    t0: f64,
    inv_w_smooth: f64,
    pole_pairs: f64,
    // drivetrain
    j_fixed: f64,
    k_lin: f64,
    l_arm: f64,
    j_sw: f64,
    f_g: f64,
    f_s: f64,
    c_sw: f64,
    m_c: f64,
    inv_sw_smooth: f64,
    theta_stop: f64,
    // controller
    kp_i: f64,
    ki_i: f64,
    kp_w: f64,
    ki_w: f64,
    kp_a: f64,
    ki_a: f64,
    kd_a: f64,
    i_lim: f64,
    w_lim: f64,
    u_lim: f64,
    /// dq model: flux linkage psi = (2/3) Kt / p, V s.
    psi_dq: f64,
    /// dq model: phase voltage limit U_dc / sqrt(3) (linear SVPWM range), V.
    v_max_dq: f64,
    kt_ctrl: f64,
    angle_resolution: f64,
    // hydraulics
    vol: [f64; 6],
    g_cv: f64,
    g_lv: f64,
    e_dt: f64,
    e_tm: f64,
    e_ms: f64,
    p_min: f64,
    // thermal
    port_len: f64,
    port_dia: f64,
    case_area: f64,
    block_dia: f64,
    trans_area: f64,
    trans_len: f64,
    rotor_dia: f64,
    motor_area: f64,
    ua_shell: f64,
    ua_sink: f64,
    h_min: f64,
    c_winding: f64,
    c_shell: f64,
    c_housing: f64,
    r_sst: f64,
}

fn ratio_of(period_s: f64, dt: f64, name: &'static str) -> Result<u64, ModelError> {
    let r = period_s / dt;
    let n = r.round();
    if !(n >= 1.0 && (r - n).abs() < 1e-6 * n) {
        return Err(ModelError::BadParam {
            name,
            value: 1.0 / period_s,
            unit: "Hz",
            expected: format!("its period must be a whole multiple of the step {dt} s"),
        });
    }
    Ok(n as u64)
}

/// Smooth replacement of sgn(x) used for Coulomb-type friction: x / sqrt(1 + x^2)
/// [assumption: avoids the discontinuity at a fixed step; cheaper than tanh].
#[inline]
fn smooth_sign(x: f64) -> f64 {
    x / (1.0 + x * x).sqrt()
}

/// Nusselt number of Eq. 9 for the three geometries (MODEL.md 2.4 tables).
fn nusselt_plate(re: f64, pr: f64) -> f64 {
    let re = re.max(1.0);
    if re < 5e5 {
        0.664 * re.sqrt() * pr.cbrt()
    } else {
        0.037 * re.powf(0.8) * pr.cbrt()
    }
}

fn nusselt_cylinder(re: f64, pr: f64) -> f64 {
    // Hilpert constants (Incropera ch. 7)
    let re = re.clamp(0.4, 4e5);
    let (c, m) = if re < 4.0 {
        (0.989, 0.330)
    } else if re < 40.0 {
        (0.911, 0.385)
    } else if re < 4000.0 {
        (0.683, 0.466)
    } else if re < 40000.0 {
        (0.193, 0.618)
    } else {
        (0.027, 0.805)
    };
    c * re.powf(m) * pr.cbrt()
}

/// Inlet (boost) pressure at which the loss fits run the nominal point, Pa: the reference
/// duty's (MODEL.md section 5).
pub const NOMINAL_BOOST_PA: f64 = 0.5e6;

/// The running model at the seed's nominal point (MODEL.md 2.3: full displacement, the nominal
/// pressure as load, the nominal speed, boost [`NOMINAL_BOOST_PA`], every temperature held at
/// `pump.fit_temperature_k`), means over 0.25-0.4 s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NominalPoint {
    /// flow_a / flow_ideal (compressibility included).
    pub eta_v: f64,
    /// D (p_a - p_b) / (2 pi T_shaft).
    pub eta_m: f64,
    pub flow_ideal_m3_s: f64,
    pub flow_a_m3_s: f64,
    pub flow_leak_m3_s: f64,
    pub torque_ideal_nm: f64,
    pub torque_shaft_nm: f64,
    /// Viscosity the step's pump loss torque uses there, Pa s.
    pub friction_viscosity_pa_s: f64,
}

impl Evdp {
    /// Run the nominal point (see [`NominalPoint`]); `p` must be the set this model was built
    /// from.
    pub fn nominal_point(&self, p: &ModelParams) -> Result<NominalPoint, ModelError> {
        let t = p.get("pump.fit_temperature_k")?;
        let inp = Inputs {
            angle_cmd_rad: p.get("pump.swash_angle_max_rad")?,
            shaft_speed_rad_s: p.get("pump.speed_nominal_rad_s")?,
            load_pressure_pa: p.get("pump.pressure_nominal_pa")?,
            boost_pressure_pa: NOMINAL_BOOST_PA,
            ambient_k: t,
            hold_temperatures: true,
        };
        let mut st = self.initial_state(&inp, t);
        let n = (0.4 / self.dt).round() as usize;
        let n0 = (0.25 / self.dt).round() as usize;
        let mut r = NominalPoint::default();
        let mut mu = 0.0;
        for k in 0..n {
            let o = self.step(&inp, &mut st)?;
            if k >= n0 {
                r.flow_ideal_m3_s += o.flow_ideal_m3_s;
                r.flow_a_m3_s += o.flow_a_m3_s;
                r.flow_leak_m3_s += o.flow_leak_m3_s;
                r.torque_ideal_nm += o.displacement_m3_rev * (o.p_a_pa - o.p_b_pa) / (2.0 * PI);
                r.torque_shaft_nm += o.shaft_torque_nm;
                mu += st.cache.mu_gap[0].min(st.cache.mu_gap[1]);
            }
        }
        let k = 1.0 / (n - n0) as f64;
        r.flow_ideal_m3_s *= k;
        r.flow_a_m3_s *= k;
        r.flow_leak_m3_s *= k;
        r.torque_ideal_nm *= k;
        r.torque_shaft_nm *= k;
        r.friction_viscosity_pa_s = mu * k;
        r.eta_v = r.flow_a_m3_s / r.flow_ideal_m3_s;
        r.eta_m = r.torque_ideal_nm / r.torque_shaft_nm;
        Ok(r)
    }
}

/// Refit `pump.leakage_coefficient_m3` (E_pv, Eq. 4) and `pump.friction_coefficient_m3`
/// (E_pm, Eq. 5) on the running model (MODEL.md 2.3), so that the model that runs gives
/// `pump.eta_v_nominal` and `pump.eta_m_nominal` at its nominal point ([`Evdp::nominal_point`]),
/// with the compressibility of the delivered volume, the step's gap viscosities, the valve
/// pressure drops and every other loss term as they are. The closed forms are the first guess;
/// each iteration corrects the leakage by the delivered-flow error and the viscous friction by
/// the shaft-torque error (both nearly linear: 2-3 iterations reach 1e-5). A coefficient the
/// configuration overrides is left alone; if the model cannot be built or run the closed forms
/// stay (the same error then comes from the caller's own model).
pub(crate) fn fit_losses_on_running_model(
    mp: &mut ModelParams,
    fit_leak: bool,
    fit_friction: bool,
) {
    if !(fit_leak || fit_friction) {
        return;
    }
    let (Ok(eta_v), Ok(eta_m), Ok(w)) = (
        mp.get("pump.eta_v_nominal"),
        mp.get("pump.eta_m_nominal"),
        mp.get("pump.speed_nominal_rad_s"),
    ) else {
        return;
    };
    const SRC: &str = "at the nominal point (full displacement, p_nom, S_nom, boost 0.5 MPa, oil held at T_fit) of the running model, compressibility included (MODEL.md 2.3)";
    for _ in 0..4 {
        let Ok(m) = Evdp::new(mp) else { return };
        let Ok(np) = m.nominal_point(mp) else { return };
        let err_v = np.eta_v - eta_v;
        let err_m = np.eta_m - eta_m;
        if err_v.abs() < 1e-5 && err_m.abs() < 1e-5 {
            break;
        }
        if fit_leak && np.flow_leak_m3_s > 0.0 {
            let target = np.flow_leak_m3_s + err_v * np.flow_ideal_m3_s;
            let f = (target / np.flow_leak_m3_s).clamp(0.0, 10.0);
            let _ = mp.set(
                "pump.leakage_coefficient_m3",
                m.e_pv * f,
                &format!("Eq. 4 fitted to eta_v = {eta_v} {SRC}"),
            );
        }
        if fit_friction {
            let viscous = m.e_pm * np.friction_viscosity_pa_s * w.abs();
            let d = np.torque_ideal_nm / eta_m - np.torque_shaft_nm;
            if viscous > 0.0 {
                let f = ((viscous + d) / viscous).clamp(0.0, 10.0);
                let _ = mp.set(
                    "pump.friction_coefficient_m3",
                    m.e_pm * f,
                    &format!("Eq. 5 fitted to eta_m = {eta_m} {SRC}"),
                );
            }
        }
        let _ = mp.set(
            "pump.fit_viscosity_pa_s",
            np.friction_viscosity_pa_s,
            "the gap viscosity the step's pump friction uses at the nominal point (MODEL.md 2.3)",
        );
    }
}

/// Pressure difference (Pa) below which the turbulent leakage is linearised as laminar
/// (conductance held at its value there), 1 kPa: far below any working pressure, so the flow
/// there is negligible, and the conductance stays finite at dp = 0.
pub const TURBULENT_DP_FLOOR_PA: f64 = 1e3;

/// Mass flows of one pressure (sub-)step ([`Evdp::port_pressures`]), kg/s, and the new port and
/// drain pressures, Pa.
#[derive(Debug, Clone, Copy, Default)]
struct PortFlows {
    pa1: f64,
    pb1: f64,
    pd1: f64,
    m_th: f64,
    m_la: f64,
    m_lb: f64,
    m_cva: f64,
    m_cvb: f64,
    m_lva: f64,
    m_lvb: f64,
    m_dt: f64,
    m_tm: f64,
    m_ms: f64,
}

/// Masses moved over one mechanical interval, kg (what the thermal clock accumulates).
#[derive(Debug, Clone, Copy, Default)]
struct Masses {
    th: f64,
    la: f64,
    lb: f64,
    cva: f64,
    cvb: f64,
    lva: f64,
    lvb: f64,
    dt: f64,
    tm: f64,
    ms: f64,
}

impl PortFlows {
    /// The masses these flows (and the pump's `m_th`) move over `h` seconds.
    #[inline(always)]
    fn masses(&self, m_th: f64, h: f64) -> Masses {
        Masses {
            th: m_th * h,
            la: self.m_la * h,
            lb: self.m_lb * h,
            cva: self.m_cva * h,
            cvb: self.m_cvb * h,
            lva: self.m_lva * h,
            lvb: self.m_lvb * h,
            dt: self.m_dt * h,
            tm: self.m_tm * h,
            ms: self.m_ms * h,
        }
    }
}

/// Solve backward Euler for a port volume with the piecewise-linear suction check valve and
/// load valve exactly (the residual is monotone in the new pressure, so the root is unique).
/// `c` = V/(B dt) (m^3/(s Pa)); `q` = source flow; `g_l`, `p_dr` leakage to the case.
#[allow(clippy::too_many_arguments)]
#[inline]
fn solve_port(
    p: f64,
    c: f64,
    q: f64,
    g_l: f64,
    p_dr: f64,
    g_cv: f64,
    p_s: f64,
    g_lv: f64,
    p_set: f64,
) -> f64 {
    let lin = |cv: f64, lv: f64| {
        (c * p + q + g_l * p_dr + cv * g_cv * p_s + lv * g_lv * p_set)
            / (c + g_l + cv * g_cv + lv * g_lv)
    };
    let resid = |x: f64| {
        c * (x - p)
            - (q + g_l * (p_dr - x) + g_cv * (p_s - x).max(0.0) - g_lv * (x - p_set).max(0.0))
    };
    let (b1, b2) = if p_s <= p_set {
        (p_s, p_set)
    } else {
        (p_set, p_s)
    };
    if resid(b1) >= 0.0 {
        lin(1.0, 0.0)
    } else if resid(b2) <= 0.0 {
        lin(0.0, 1.0)
    } else if p_s <= p_set {
        lin(0.0, 0.0)
    } else {
        lin(1.0, 1.0)
    }
}

impl Evdp {
    /// Build the model from a generated parameter set.
    pub fn new(p: &ModelParams) -> Result<Self, ModelError> {
        let g = |n: &str| p.get(n);
        let dt = g("numerics.step_s")?;
        if !(dt.is_finite() && dt > 0.0 && dt <= 1e-3) {
            return Err(ModelError::BadParam {
                name: "numerics.step_s",
                value: dt,
                unit: "s",
                expected: "> 0 and <= 1e-3 s".into(),
            });
        }
        let n_cur = ratio_of(
            1.0 / g("controller.current_sample_hz")?,
            dt,
            "controller.current_sample_hz",
        )?;
        let n_spd = ratio_of(
            1.0 / g("controller.speed_sample_hz")?,
            dt,
            "controller.speed_sample_hz",
        )?;
        let n_pos = ratio_of(
            1.0 / g("controller.position_sample_hz")?,
            dt,
            "controller.position_sample_hz",
        )?;
        let n_th_f = g("thermal.decimation")?;
        if !((1.0..=1e5).contains(&n_th_f) && n_th_f.fract() == 0.0) {
            return Err(ModelError::BadParam {
                name: "thermal.decimation",
                value: n_th_f,
                unit: "-",
                expected: "an integer from 1 to 100000".into(),
            });
        }
        let n_mech_f = g("numerics.mechanical_decimation")?;
        if !((1.0..=100.0).contains(&n_mech_f) && n_mech_f.fract() == 0.0) {
            return Err(ModelError::BadParam {
                name: "numerics.mechanical_decimation",
                value: n_mech_f,
                unit: "-",
                expected: "an integer from 1 to 100".into(),
            });
        }
        let n_mech = n_mech_f as u64;
        if !(n_th_f as u64).is_multiple_of(n_mech) {
            return Err(ModelError::BadParam {
                name: "thermal.decimation",
                value: n_th_f,
                unit: "-",
                expected: format!(
                    "a whole multiple of numerics.mechanical_decimation = {n_mech} (the thermal \
                     network takes the flows of whole mechanical steps)"
                ),
            });
        }
        let piston_substeps = match p.options.load_moment {
            LoadMomentModel::Averaged => 0,
            LoadMomentModel::PerPiston => ripple::substeps(p, n_mech as f64 * dt)?,
        };
        let z = g("pump.pistons")?;
        let d_max = g("pump.displacement_max_m3_per_rev")?;
        let alpha_max = g("pump.swash_angle_max_rad")?;
        let i_g = g("gear.ratio")?;
        let lead = g("screw.lead_m")?;
        let k_lin = lead / (2.0 * PI * i_g);
        let l_arm = g("swash.lever_arm_m")?;
        let m_nut = g("screw.nut_mass_kg")? + g("swash.bar_mass_kg")?;
        let j_fixed = g("motor.inertia_kgm2")?
            + g("gear.inertia_input_kgm2")?
            + g("screw.shaft_inertia_kgm2")? / (i_g * i_g)
            + m_nut * k_lin * k_lin;
        let stop = g("swash.stop_angle_rad")?;
        for (name, v, unit) in [
            ("swash.lever_arm_m", l_arm, "m"),
            ("motor.kt", g("motor.kt")?, "N m/A"),
            ("motor.resistance_ohm", g("motor.resistance_ohm")?, "ohm"),
            ("motor.inductance_h", g("motor.inductance_h")?, "H"),
            ("motor.inertia_kgm2", g("motor.inertia_kgm2")?, "kg m^2"),
            ("gear.ratio", i_g, "-"),
            ("screw.lead_m", lead, "m/rev"),
            ("pump.pistons", z, "-"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::BadParam {
                    name,
                    value: v,
                    unit,
                    expected: "must be > 0".into(),
                });
            }
        }
        Ok(Self {
            fluid: p.fluid_model(),
            motor_model: p.options.motor_model,
            load_moment: p.options.load_moment,
            dt,
            n_mech,
            dt_mech: n_mech as f64 * dt,
            inv_n_mech: 1.0 / n_mech as f64,
            n_cur,
            n_spd,
            n_pos,
            n_th: n_th_f as u32,
            z,
            d_max,
            alpha_max,
            d_per_tan: d_max / alpha_max.tan() * p.get("pump.displacement_gain").unwrap_or(1.0),
            tan_angle_offset: p.get("swash.angle_sensor_offset_rad").unwrap_or(0.0).tan(),
            inv_dt_mech: 1.0 / (n_mech as f64 * dt),
            zapr: d_max / (2.0 * alpha_max.tan()),
            piston_area: g("pump.piston_area_m2")?,
            piston_mass: g("pump.piston_mass_kg")?,
            pitch_radius: g("pump.pitch_radius_m")?,
            sin_delta: g("pump.timing_delta_rad")?.sin(),
            delta: g("pump.timing_delta_rad")?,
            inv_transition: 1.0 / g("pump.port_transition_rad")?.max(1e-6),
            pivot_offset: g("pump.pivot_offset_m")?,
            piston_substeps,
            e_pv: g("pump.leakage_coefficient_m3")?,
            e_pt: g("pump.turbulent_leakage_coefficient_m2")?,
            e_pm: g("pump.friction_coefficient_m3")?,
            k_v: g("pump.leakage_displacement_slope")?,
            k_m: g("pump.friction_displacement_slope")?,
            c_f: g("pump.friction_pressure_coeff")?,
            t_c: g("pump.friction_constant_nm")?,
            j_pump: g("pump.inertia_kgm2")?,
            kt: g("motor.kt")?,
            r_tt: g("motor.resistance_ohm")?,
            l_tt: g("motor.inductance_h")?,
            alpha_cu: g("motor.copper_temp_coeff_per_k")?,
            t_r_ref: g("motor.resistance_ref_temperature_k")?,
            t0: g("motor.friction_torque_nm")?,
            inv_w_smooth: 1.0 / g("motor.rotor_smoothing_speed_rad_s")?.max(1e-9),
            pole_pairs: g("motor.pole_pairs")?.max(1.0),
            j_fixed,
            k_lin,
            l_arm,
            j_sw: g("swash.inertia_kgm2")?,
            f_g: g("gear.viscous_nms_rad")?,
            f_s: g("screw.viscous_ns_m")?,
            c_sw: g("swash.viscous_nms_rad")?,
            m_c: g("swash.coulomb_nm")?,
            inv_sw_smooth: 1.0 / g("swash.coulomb_smoothing_rad_s")?.max(1e-12),
            theta_stop: l_arm * stop.tan() / k_lin,
            kp_i: g("controller.kp_current_v_a")?,
            ki_i: g("controller.ki_current_v_as")?,
            kp_w: g("controller.kp_speed_a_s_rad")?,
            ki_w: g("controller.ki_speed_a_rad")?,
            kp_a: g("controller.kp_position_1_s")?,
            ki_a: g("controller.ki_position_1_s2")?,
            kd_a: g("controller.kd_position")?,
            i_lim: g("controller.current_limit_a")?,
            w_lim: g("controller.speed_limit_rad_s")?,
            u_lim: g("controller.voltage_limit_v")?,
            v_max_dq: g("controller.voltage_limit_v")? / 3f64.sqrt(),
            psi_dq: 2.0 * g("motor.kt")? / (3.0 * g("motor.pole_pairs")?.max(1.0)),
            kt_ctrl: g("controller.backemf_constant_v_s_rad")?,
            angle_resolution: g("sensor.angle_resolution_rad")?,
            vol: [
                g("hyd.volume_port_a_m3")?,
                g("hyd.volume_port_b_m3")?,
                g("hyd.volume_drain_m3")?,
                g("hyd.volume_transmission_m3")?,
                g("hyd.volume_motor_m3")?,
                g("hyd.volume_sink_m3")?,
            ],
            g_cv: g("hyd.check_valve_conductance_m3_s_pa")?,
            g_lv: g("hyd.load_valve_conductance_m3_s_pa")?,
            e_dt: g("hyd.path_drain_transmission_m3")?,
            e_tm: g("hyd.path_transmission_motor_m3")?,
            e_ms: g("hyd.path_motor_sink_m3")?,
            p_min: g("hyd.pressure_min_pa")?,
            port_len: g("thermal.port_length_m")?,
            port_dia: g("thermal.port_diameter_m")?,
            case_area: g("thermal.case_wall_area_m2")?,
            block_dia: g("thermal.block_diameter_m")?,
            trans_area: g("thermal.transmission_area_m2")?,
            trans_len: g("thermal.transmission_length_m")?,
            rotor_dia: g("thermal.motor_rotor_diameter_m")?,
            motor_area: g("thermal.motor_fluid_area_m2")?,
            ua_shell: g("thermal.h_shell_ambient_w_m2_k")? * g("thermal.shell_area_m2")?,
            ua_sink: g("thermal.h_sink_ambient_w_m2_k")? * g("thermal.sink_area_m2")?,
            h_min: g("thermal.h_min_w_m2_k")?,
            c_winding: g("motor.winding_capacity_j_k")?,
            c_shell: g("motor.shell_capacity_j_k")?,
            c_housing: g("thermal.housing_capacity_j_k")?,
            r_sst: g("thermal.rsst_winding_shell_k_w")?,
        })
    }

    /// Number of fast steps per thermal update.
    pub fn thermal_decimation(&self) -> u32 {
        self.n_th
    }

    /// Number of fast steps per mechanical step (`numerics.mechanical_decimation`).
    pub fn mechanical_decimation(&self) -> u64 {
        self.n_mech
    }

    /// The mechanical step h = `mechanical_decimation` x `dt`, s.
    pub fn mechanical_step_s(&self) -> f64 {
        self.dt_mech
    }

    /// The motor angle at the time of `st`, rad: the last mechanical step's, advanced at its
    /// speed over the fast steps since and kept within the end stops (the same value on a
    /// mechanical step). What the angle sensor reads and the outputs report between two
    /// mechanical steps, so that a position loop sampling between them (2 kHz against 5 kHz)
    /// sees no stale angle.
    #[inline]
    pub fn motor_angle_now(&self, st: &State) -> f64 {
        self.angle_advanced(st.motor_angle_rad, st.motor_speed_rad_s, st.tick_mech)
    }

    /// [`Evdp::motor_angle_now`] from the state's fields (so the step can call it while it
    /// holds the controller state mutably).
    #[inline]
    fn angle_advanced(&self, motor_angle_rad: f64, motor_speed_rad_s: f64, tick_mech: u64) -> f64 {
        let since = (self.n_mech - 1).saturating_sub(tick_mech);
        if since == 0 {
            motor_angle_rad
        } else {
            (motor_angle_rad + motor_speed_rad_s * (since as f64 * self.dt))
                .clamp(-self.theta_stop, self.theta_stop)
        }
    }

    /// Whether the step that produced `st` ended a mechanical interval (its mechanical
    /// outputs are new; on the other steps they repeat the last mechanical step's).
    #[inline]
    pub fn stepped_mechanics(&self, st: &State) -> bool {
        st.tick_mech == self.n_mech - 1
    }

    /// Steps after which the sampling pattern of the three control loops, the mechanical and
    /// the thermal clock repeats (their least common multiple; 20 at the default rates). A twin
    /// started from [`Evdp::initial_state`] samples every loop on its first step and takes its
    /// first mechanical step at the end of its first mechanical interval.
    pub fn schedule_period_steps(&self) -> u64 {
        fn gcd(a: u64, b: u64) -> u64 {
            if b == 0 {
                a
            } else {
                gcd(b, a % b)
            }
        }
        [self.n_spd, self.n_pos, self.n_th as u64, self.n_mech]
            .iter()
            .fold(self.n_cur.max(1), |l, &n| {
                let n = n.max(1);
                (l / gcd(l, n)).saturating_mul(n)
            })
    }

    /// Swash angle from the motor angle (MODEL.md 3.2.2: tan alpha = x_nut / L_arm).
    #[inline]
    pub fn angle_of(&self, motor_angle_rad: f64) -> f64 {
        (self.k_lin * motor_angle_rad / self.l_arm).atan()
    }

    /// Motor angle for a swash angle.
    pub fn motor_angle_for(&self, angle_rad: f64) -> f64 {
        self.l_arm * angle_rad.tan() / self.k_lin
    }

    /// Displacement (signed, over-centre), m^3/rev (MODEL.md 3.2.3 item 1); the step's formula.
    #[inline]
    pub fn displacement(&self, angle_rad: f64) -> f64 {
        self.d_per_tan * self.true_tan(angle_rad.tan())
    }

    /// tan of the true swash angle from tan of the sensor's reading (the offset removed; exact
    /// identity at offset 0).
    #[inline]
    fn true_tan(&self, tan_reading: f64) -> f64 {
        if self.tan_angle_offset == 0.0 {
            tan_reading
        } else {
            (tan_reading - self.tan_angle_offset) / (1.0 + tan_reading * self.tan_angle_offset)
        }
    }

    /// Steady pump characteristic (Eq. 4, Eq. 5, theoretical node) at displacement `d`
    /// (m^3/rev), speed `w` (rad/s), high-side/low-side pressure difference `dp` (Pa) and gap
    /// viscosity `mu` (Pa s). Leakage from the high-pressure port to a case at the low pressure.
    /// Without a density the turbulent leakage term is left out: see
    /// [`Evdp::pump_point_with_density`].
    pub fn pump_point(&self, d: f64, w: f64, dp: f64, mu: f64) -> PumpPoint {
        self.pump_point_with_density(d, w, dp, mu, f64::INFINITY)
    }

    /// [`Evdp::pump_point`] with the turbulent leakage term at the oil density `rho` (kg/m^3).
    pub fn pump_point_with_density(&self, d: f64, w: f64, dp: f64, mu: f64, rho: f64) -> PumpPoint {
        let x = (d / self.d_max).abs();
        PumpPoint {
            flow_ideal_m3_s: d * w / (2.0 * PI),
            flow_leak_m3_s: self.leakage_flow_m3_s(x, dp, mu, rho),
            torque_ideal_nm: d * dp / (2.0 * PI),
            torque_loss_nm: self.loss_torque_nm(x, d, w.abs(), dp.abs(), mu),
        }
    }

    /// Pump leakage, m^3/s, the one definition: laminar `E_pv dp / mu g_v(x)` plus turbulent
    /// `E_pt sign(dp) sqrt(2 |dp| / rho)`, at relative displacement `x`, pressure difference `dp`
    /// (Pa), gap viscosity `mu` (Pa s) and density `rho` (kg/m^3; infinite leaves the turbulent
    /// term out). The step uses the same law as mass conductances ([`Evdp::turbulent_conductance`]).
    #[inline]
    pub fn leakage_flow_m3_s(&self, x: f64, dp: f64, mu: f64, rho: f64) -> f64 {
        let laminar = self.e_pv * dp / mu * self.leakage_factor(x);
        if self.e_pt == 0.0 || !rho.is_finite() {
            return laminar;
        }
        laminar + self.e_pt * dp.signum() * (2.0 * dp.abs() / rho).sqrt()
    }

    /// Mass conductance (kg/(s Pa)) of the turbulent leakage term linearised as a secant through
    /// the origin at the pressure difference `dp_prev` (Pa) of the step's start:
    /// `m = rho E_pt sqrt(2 |dp| / rho) = G dp` with `G = E_pt sqrt(2 rho / |dp|)`, |dp| floored at
    /// [`TURBULENT_DP_FLOOR_PA`] (below it the law is linear, so G stays finite at dp = 0). At a
    /// steady state the secant is exact; the lag converges (contraction 1/2 per step when the
    /// leakage dominates the node), checked by step halving in twin/tests/model.rs.
    #[inline]
    fn turbulent_conductance(&self, dp_prev: f64, rho: f64) -> f64 {
        if self.e_pt == 0.0 {
            return 0.0;
        }
        self.e_pt * (2.0 * rho / dp_prev.abs().max(TURBULENT_DP_FLOOR_PA)).sqrt()
    }

    /// Displacement dependence of the leakage (Eq. 4 with the slope `k_v`) at relative
    /// displacement `x` = |D| / D_max.
    #[inline]
    fn leakage_factor(&self, x: f64) -> f64 {
        1.0 + self.k_v * (x - 1.0)
    }

    /// Pump loss torque (Eq. 5 with the displacement slope, the pressure term and the constant),
    /// N m, at relative displacement `x`, displacement `d`, |shaft speed|, |dp| and viscosity.
    /// The one formula used by the step and by [`Evdp::pump_point`].
    #[inline]
    fn loss_torque_nm(&self, x: f64, d: f64, w_abs: f64, dp_abs: f64, mu: f64) -> f64 {
        let hm = 1.0 + self.k_m * (x - 1.0);
        self.e_pm * mu * w_abs * hm + self.c_f * d.abs() * dp_abs / (2.0 * PI) + self.t_c
    }

    /// Revolution-averaged swashplate load moment (MODEL.md 3.2.4), N m, positive = strokes.
    #[inline]
    pub fn load_moment_averaged(&self, angle_rad: f64, p_a: f64, p_b: f64, w_p: f64) -> f64 {
        self.load_moment_averaged_tan(angle_rad.tan(), p_a, p_b, w_p)
    }

    /// [`Self::load_moment_averaged`] from tan(alpha).
    #[inline]
    pub fn load_moment_averaged_tan(&self, t: f64, p_a: f64, p_b: f64, w_p: f64) -> f64 {
        let c2 = 1.0 / (1.0 + t * t);
        let m_p = -self.zapr * (p_a - p_b) * self.sin_delta / (PI * c2);
        let r = self.pitch_radius;
        let m_i = self.z * self.piston_mass * r * r * w_p * w_p * t / (2.0 * c2);
        let m_e = -self.pivot_offset * t * self.z * self.piston_area * 0.5 * (p_a + p_b);
        m_p + m_i + m_e
    }

    /// Per-piston swashplate moment at shaft angle `phi` (MODEL.md 3.2.4), N m.
    pub fn load_moment_per_piston(
        &self,
        angle_rad: f64,
        p_a: f64,
        p_b: f64,
        w_p: f64,
        phi: f64,
    ) -> f64 {
        let s = self.piston_sums(phi);
        self.moment_from_sums(&s, angle_rad.tan(), p_a, p_b, w_p)
    }

    /// Share of a cylinder at shaft angle `phik` (rad from bottom dead centre) open to kidney A,
    /// 0..1: kidney A spans [delta, pi + delta]; the cylinder's connection changes over a
    /// transition of `pump.port_transition_rad` around each switch (relief grooves), linearly.
    /// The one definition for the per-piston moment and the per-piston flow.
    #[inline]
    fn kidney_a_weight(&self, phik: f64) -> f64 {
        let psi = (phik - self.delta).rem_euclid(2.0 * PI);
        let dist = if psi < PI {
            psi.min(PI - psi)
        } else {
            -(psi - PI).min(2.0 * PI - psi)
        };
        (0.5 + dist * self.inv_transition).clamp(0.0, 1.0)
    }

    /// A state at rest on the operating point of `inputs`: angle at the command, pressures at
    /// their quasi-steady values, all temperatures at `temperature_k`, controller integrators
    /// pre-loaded with the holding current (a warm start).
    pub fn initial_state(&self, inputs: &Inputs, temperature_k: f64) -> State {
        self.initial_state_with_temperatures(inputs, [temperature_k; 6], [temperature_k; 3])
    }

    /// [`Evdp::initial_state`] with each node's temperature: fluid nodes in the order of
    /// [`FLUID_NODES`], solids in that of [`SOLID_NODES`], K (e.g. the thermal state of an
    /// earlier run, so that a replay of a late segment starts as warm as the rig was).
    pub fn initial_state_with_temperatures(
        &self,
        inputs: &Inputs,
        t_fluid_k: [f64; 6],
        t_solid_k: [f64; 3],
    ) -> State {
        let alpha = inputs.angle_cmd_rad.clamp(-self.alpha_max, self.alpha_max);
        let ps = inputs.boost_pressure_pa;
        let pset = inputs.load_pressure_pa.max(ps);
        let (pa, pb) = if alpha >= 0.0 { (pset, ps) } else { (ps, pset) };
        let mut st = State {
            t_s: 0.0,
            step: 0,
            current_a: 0.0,
            current_d_a: 0.0,
            motor_angle_rad: self.motor_angle_for(alpha),
            motor_speed_rad_s: 0.0,
            shaft_angle_rad: 0.0,
            shaft_speed_prev_rad_s: inputs.shaft_speed_rad_s,
            p_pa: [pa, pb, ps + 0.1e6, ps + 0.05e6, ps + 0.02e6, ps],
            t_fluid_k,
            t_solid_k,
            ctrl: ControllerState {
                prev_angle_rad: alpha,
                ..Default::default()
            },
            acc: Accum::default(),
            cache: Cache::default(),
            tick_mech: self.n_mech - 1,
            torque_e_sum_nm: 0.0,
            held: Held::default(),
        };
        self.refresh_cache(&mut st);
        st.cache.p_prev = st.p_pa;
        // warm start: holding current against the load moment
        let m = self.load_moment_averaged(alpha, pa, pb, inputs.shaft_speed_rad_s);
        let t = alpha.tan();
        let k = self.k_lin / (self.l_arm * (1.0 + t * t));
        let i_hold = (-m * k / self.kt).clamp(-self.i_lim, self.i_lim);
        st.current_a = i_hold;
        st.ctrl.current_ref_a = i_hold;
        if self.ki_w > 0.0 {
            st.ctrl.int_speed = i_hold / self.ki_w;
        }
        let r = st.cache.r_motor_ohm;
        let r_ctrl = match self.motor_model {
            MotorModel::Dc => r,
            MotorModel::Dq => 0.5 * r,
        };
        st.ctrl.voltage_v = r_ctrl * i_hold;
        if self.ki_i > 0.0 {
            let ki = match self.motor_model {
                MotorModel::Dc => self.ki_i,
                MotorModel::Dq => 0.5 * self.ki_i,
            };
            st.ctrl.int_current = r_ctrl * i_hold / ki;
        }
        // the steps before the first mechanical step report the initial operating point: the
        // quantities of one mechanical step from this state on the holding torque (Kt i in
        // both motor models), taken from a copy so the state itself does not advance
        let mut probe = st;
        probe.held.load_moment_mean_nm = m;
        probe.torque_e_sum_nm = self.kt * i_hold * self.n_mech as f64;
        let (p_s, p_set) = (
            inputs.boost_pressure_pa.max(self.p_min),
            inputs.load_pressure_pa.max(self.p_min),
        );
        self.mechanical_step(inputs, &mut probe, p_s, p_set);
        st.held = probe.held;
        st
    }

    fn refresh_cache(&self, st: &mut State) {
        let f = &self.fluid;
        let mut mu_p0 = [0.0; 6];
        #[allow(clippy::needless_range_loop)] // n indexes three node arrays at once
        for n in 0..6 {
            let (p, t) = (st.p_pa[n], st.t_fluid_k[n]);
            st.cache.bulk_pa[n] = f.bulk_modulus(p, t);
            st.cache.rho[n] = f.density(p, t);
            st.cache.cp[n] = f.specific_heat(t);
            // the heat sink exchanges heat with ambient through a fixed UA: its viscosity and
            // conductivity are never used (the most expensive properties: log10 and 3 exp)
            if n != SK {
                mu_p0[n] = f.viscosity_at_p0(t);
                st.cache.mu[n] = mu_p0[n] * f.viscosity_pressure_factor(p);
                st.cache.lambda[n] = f.conductivity(t);
            }
        }
        // the gaps are at the case temperature: reuse the drain node's temperature part
        let mu_dr_p0 = mu_p0[DR];
        st.cache.mu_gap[0] =
            mu_dr_p0 * f.viscosity_pressure_factor(0.5 * (st.p_pa[A] + st.p_pa[DR]));
        st.cache.mu_gap[1] =
            mu_dr_p0 * f.viscosity_pressure_factor(0.5 * (st.p_pa[B] + st.p_pa[DR]));
        let c = &mut st.cache;
        c.inv_rho_ports = [1.0 / c.rho[A], 1.0 / c.rho[B]];
        for n in 0..5 {
            c.c_mass[n] = self.vol[n] * c.rho[n] / (c.bulk_pa[n] * self.dt_mech);
        }
        c.g_mass = [
            c.rho[A] * self.e_pv / c.mu_gap[0],
            c.rho[B] * self.e_pv / c.mu_gap[1],
            c.rho[DR] * self.e_dt / c.mu[DR],
            c.rho[TR] * self.e_tm / c.mu[TR],
            c.rho[MV] * self.e_ms / c.mu[MV],
        ];
        let r = self.r_tt * (1.0 + self.alpha_cu * (st.t_solid_k[WD] - self.t_r_ref));
        st.cache.r_motor_ohm = r.max(1e-6);
        st.cache.decay = (-self.dt * st.cache.r_motor_ohm / self.l_tt).exp();
        st.cache.mean_factor = self.l_tt / st.cache.r_motor_ohm * (1.0 - st.cache.decay) / self.dt;
        st.cache.inv_r = 1.0 / st.cache.r_motor_ohm;
    }

    /// Advance the state by one fixed step `self.dt`. Allocation-free.
    pub fn step(&self, inp: &Inputs, st: &mut State) -> Result<Outputs, ModelError> {
        let mut out = Outputs::default();
        self.step_into(inp, st, &mut out)?;
        Ok(out)
    }

    /// [`Evdp::step`] writing the outputs into `out` (saves moving the large [`Outputs`]
    /// through a `Result` on every step in tight loops such as replay). On error `out` is left
    /// as it was.
    pub fn step_into(
        &self,
        inp: &Inputs,
        st: &mut State,
        out: &mut Outputs,
    ) -> Result<(), ModelError> {
        self.step_impl(inp, st, Some(out))
    }

    /// [`Evdp::step`] without outputs: the state advances exactly as with `step` (bit for bit),
    /// but the output record is not written (the mechanical step's reported quantities are
    /// still kept in [`State::held`], since a later step may report them). For the steps between
    /// two rig samples, whose outputs nobody reads.
    pub fn advance(&self, inp: &Inputs, st: &mut State) -> Result<(), ModelError> {
        self.step_impl(inp, st, None)
    }

    /// One step; the reported quantities are computed only when `out` is given (each caller
    /// passes a constant, so the inlined copies keep only their half).
    #[inline(always)]
    fn step_impl(
        &self,
        inp: &Inputs,
        st: &mut State,
        out: Option<&mut Outputs>,
    ) -> Result<(), ModelError> {
        if !(inp.angle_cmd_rad.is_finite()
            && inp.shaft_speed_rad_s.is_finite()
            && inp.load_pressure_pa.is_finite()
            && inp.boost_pressure_pa.is_finite()
            && inp.ambient_k.is_finite())
        {
            return Err(self.bad_input(inp));
        }
        let dt = self.dt;
        let p_s = inp.boost_pressure_pa.max(self.p_min);
        let p_set = inp.load_pressure_pa.max(self.p_min);
        st.p_pa[SK] = p_s;

        // ------------------------------------------------ controller (MODEL.md 3.2.5)
        let c = &mut st.ctrl;
        // sample-rate counters (count down; 0 = this step samples), cheaper than a modulo
        let (do_pos, do_spd, do_cur) = (c.tick_pos == 0, c.tick_spd == 0, c.tick_cur == 0);
        c.tick_pos = if do_pos {
            self.n_pos - 1
        } else {
            c.tick_pos - 1
        };
        c.tick_spd = if do_spd {
            self.n_spd - 1
        } else {
            c.tick_spd - 1
        };
        c.tick_cur = if do_cur {
            self.n_cur - 1
        } else {
            c.tick_cur - 1
        };
        if do_pos {
            let ts = self.n_pos as f64 * dt;
            // angle sensor (quantised when sensor.angle_resolution_rad > 0); the angle is
            // derived when needed (here, every n_pos steps), not on every step
            // (between mechanical steps: the last one's angle advanced at its speed)
            let theta = self.angle_advanced(st.motor_angle_rad, st.motor_speed_rad_s, st.tick_mech);
            let alpha = self.angle_of(theta);
            let a_meas = if self.angle_resolution > 0.0 {
                (alpha / self.angle_resolution).round() * self.angle_resolution
            } else {
                alpha
            };
            let e = inp.angle_cmd_rad - a_meas;
            let d_meas = (a_meas - c.prev_angle_rad) / ts;
            c.prev_angle_rad = a_meas;
            let raw = self.kp_a * e + self.ki_a * c.int_position - self.kd_a * d_meas;
            let out = raw.clamp(-self.w_lim, self.w_lim);
            c.saturated_speed = out != raw;
            if !c.saturated_speed || raw.signum() != e.signum() {
                c.int_position += e * ts;
            }
            c.speed_ref_rad_s = out;
        }
        if do_spd {
            let ts = self.n_spd as f64 * dt;
            let e = c.speed_ref_rad_s - st.motor_speed_rad_s;
            let raw = self.kp_w * e + self.ki_w * c.int_speed;
            let out = raw.clamp(-self.i_lim, self.i_lim);
            c.saturated_current = out != raw;
            if !c.saturated_current || raw.signum() != e.signum() {
                c.int_speed += e * ts;
            }
            c.current_ref_a = out;
        }
        if do_cur {
            let ts = self.n_cur as f64 * dt;
            match self.motor_model {
                MotorModel::Dc => {
                    let e = c.current_ref_a - st.current_a;
                    let raw = self.kp_i * e
                        + self.ki_i * c.int_current
                        + self.kt_ctrl * st.motor_speed_rad_s;
                    let out = raw.clamp(-self.u_lim, self.u_lim);
                    c.saturated_voltage = out != raw;
                    if !c.saturated_voltage || raw.signum() != e.signum() {
                        c.int_current += e * ts;
                    }
                    c.voltage_v = out;
                }
                MotorModel::Dq => {
                    // phase values: R_s = R_tt/2, L_s = L_tt/2, psi = (2/3) Kt / p (MODEL.md 3.2.1)
                    let ls = 0.5 * self.l_tt;
                    let pw = self.pole_pairs * st.motor_speed_rad_s;
                    let psi = self.psi_dq;
                    let (kp, ki) = (0.5 * self.kp_i, 0.5 * self.ki_i);
                    let eq = c.current_ref_a - st.current_a;
                    let ed = -st.current_d_a;
                    let vq_raw = kp * eq + ki * c.int_current + pw * (ls * st.current_d_a + psi);
                    let vd_raw = kp * ed + ki * c.int_current_d - pw * ls * st.current_a;
                    // voltage limit |v| <= U_dc / sqrt(3) (linear SVPWM range), d axis first
                    let vmax = self.v_max_dq;
                    let vd = vd_raw.clamp(-vmax, vmax);
                    let vq_max = (vmax * vmax - vd * vd).max(0.0).sqrt();
                    let vq = vq_raw.clamp(-vq_max, vq_max);
                    c.saturated_voltage = vq != vq_raw || vd != vd_raw;
                    if vq == vq_raw || vq_raw.signum() != eq.signum() {
                        c.int_current += eq * ts;
                    }
                    if vd == vd_raw || vd_raw.signum() != ed.signum() {
                        c.int_current_d += ed * ts;
                    }
                    c.voltage_v = vq;
                    c.voltage_d_v = vd;
                }
            }
        }
        let u = st.ctrl.voltage_v;

        // ------------------------------------------------ motor electrical (MODEL.md 3.2.1)
        let w_m = st.motor_speed_rad_s;
        let r = st.cache.r_motor_ohm;
        let a = st.cache.decay;
        let (torque_e, p_elec, q_cu, i_out);
        match self.motor_model {
            MotorModel::Dc => {
                // exact solution of L di/dt = u - R i - Kt w over the step (w held)
                let i0 = st.current_a;
                let i_inf = (u - self.kt * w_m) * st.cache.inv_r;
                let i1 = a * i0 + (1.0 - a) * i_inf;
                // mean current over the step (exact for the exponential)
                let i_mean = i_inf + (i0 - i_inf) * st.cache.mean_factor;
                st.current_a = i1;
                torque_e = self.kt * i_mean;
                p_elec = u * i_mean;
                q_cu = r * i_mean * i_mean;
                i_out = i1;
            }
            MotorModel::Dq => {
                let rs = 0.5 * r;
                let ls = 0.5 * self.l_tt;
                let pw = self.pole_pairs * w_m;
                let psi = self.psi_dq;
                let (iq0, id0) = (st.current_a, st.current_d_a);
                let vd = st.ctrl.voltage_d_v;
                let iq_inf = (u - pw * (ls * id0 + psi)) / rs;
                let id_inf = (vd + pw * ls * iq0) / rs;
                let iq1 = a * iq0 + (1.0 - a) * iq_inf;
                let id1 = a * id0 + (1.0 - a) * id_inf;
                // tau (1 - a) / dt with tau = L_s / R_s = L_tt / R_tt: the cached mean factor
                let f = st.cache.mean_factor;
                let iq_m = iq_inf + (iq0 - iq_inf) * f;
                let id_m = id_inf + (id0 - id_inf) * f;
                st.current_a = iq1;
                st.current_d_a = id1;
                torque_e = 1.5 * self.pole_pairs * psi * iq_m;
                p_elec = 1.5 * (u * iq_m + vd * id_m);
                q_cu = 1.5 * rs * (iq_m * iq_m + id_m * id_m);
                i_out = iq1;
            }
        }

        // the electrical energy of every fast step; the torque's mean drives the mechanics
        st.acc.e_cu += q_cu * dt;
        st.torque_e_sum_nm += torque_e;
        let do_mech = st.tick_mech == 0;
        st.tick_mech = if do_mech {
            self.n_mech - 1
        } else {
            st.tick_mech - 1
        };
        if do_mech {
            self.mechanical_step(inp, st, p_s, p_set);
        }

        st.acc.n += 1;
        st.step += 1;
        st.t_s = st.step as f64 * dt;
        let thermal = st.acc.n >= self.n_th;
        if thermal {
            self.thermal_update(inp, st);
        }
        self.check_finite(inp, st, thermal)?;
        let Some(out) = out else {
            return Ok(());
        };

        let hd = &st.held;
        let theta = self.motor_angle_now(st);
        *out = Outputs {
            t_s: st.t_s,
            angle_cmd_rad: inp.angle_cmd_rad,
            angle_rad: self.angle_of(theta),
            motor_speed_rad_s: st.motor_speed_rad_s,
            current_a: i_out,
            voltage_v: u,
            nut_position_m: self.k_lin * theta,
            screw_force_n: hd.screw_force_n,
            load_moment_nm: hd.load_moment_nm,
            displacement_m3_rev: hd.displacement_m3_rev,
            shaft_speed_rad_s: hd.shaft_speed_rad_s,
            shaft_torque_nm: hd.shaft_torque_nm,
            p_a_pa: st.p_pa[A],
            p_b_pa: st.p_pa[B],
            p_drain_pa: st.p_pa[DR],
            p_transmission_pa: st.p_pa[TR],
            p_motor_volume_pa: st.p_pa[MV],
            flow_ideal_m3_s: hd.flow_ideal_m3_s,
            flow_a_m3_s: hd.flow_a_m3_s,
            flow_b_m3_s: hd.flow_b_m3_s,
            flow_load_m3_s: hd.flow_load_m3_s,
            flow_leak_m3_s: hd.flow_leak_m3_s,
            power_shaft_w: hd.shaft_torque_nm * hd.shaft_speed_rad_s,
            power_electric_w: p_elec,
            power_hydraulic_w: hd.power_hydraulic_w,
            loss_copper_w: q_cu,
            loss_rotor_w: hd.loss_rotor_w,
            loss_volumetric_w: hd.loss_volumetric_w,
            loss_mechanical_w: hd.loss_mechanical_w,
            loss_gear_w: hd.loss_gear_w,
            loss_screw_w: hd.loss_screw_w,
            loss_swash_w: hd.loss_swash_w,
            loss_compression_w: hd.loss_compression_w,
            t_fluid_k: st.t_fluid_k,
            t_solid_k: st.t_solid_k,
        };
        Ok(())
    }

    /// The mechanical step, every `n_mech` fast steps over h = n_mech dt: load moment,
    /// mechanics (driven by the mean motor torque of the interval's electrical steps), the pump
    /// node and the pressures; accumulates the interval's flows and losses for the thermal clock
    /// and stores what the outputs report in [`State::held`]. `p_s` and `p_set` are the boost
    /// and load-valve pressures (floored).
    #[inline(always)]
    fn mechanical_step(&self, inp: &Inputs, st: &mut State, p_s: f64, p_set: f64) {
        // ------------------------------------------------ kinematics (MODEL.md 3.2.2)
        let x_nut = self.k_lin * st.motor_angle_rad;
        let tan_a = x_nut / self.l_arm;
        let cos2 = 1.0 / (1.0 + tan_a * tan_a);
        let k_a = self.k_lin * cos2 / self.l_arm; // dalpha/dtheta_m

        let h = self.dt_mech;
        let w_p = inp.shaft_speed_rad_s;
        let torque_e = st.torque_e_sum_nm * self.inv_n_mech;
        st.torque_e_sum_nm = 0.0;
        let w_m = st.motor_speed_rad_s;

        // ------------------------------------------------ load moment and mechanics
        let p_a = st.p_pa[A];
        let p_b = st.p_pa[B];
        let m_sw = match self.load_moment {
            LoadMomentModel::Averaged => self.load_moment_averaged_tan(tan_a, p_a, p_b, w_p),
            // the mean over the last interval's sub-steps (the ripple at 2 z n is not resolved
            // by the mechanical step; its mean is what the swashplate integrates)
            LoadMomentModel::PerPiston => st.held.load_moment_mean_nm,
        };
        let j_eff = self.j_fixed + self.j_sw * k_a * k_a;
        let b_lin = self.f_g + self.f_s * self.k_lin * self.k_lin + self.c_sw * k_a * k_a;
        let t_rotor = self.t0 * smooth_sign(w_m * self.inv_w_smooth);
        let t_coul = self.m_c * k_a * smooth_sign(k_a * w_m * self.inv_sw_smooth);
        let drive = torque_e - t_rotor - t_coul + m_sw * k_a;
        let mut w_new = (j_eff * w_m + h * drive) / (j_eff + h * b_lin);
        let mut th_new = st.motor_angle_rad + 0.5 * h * (w_m + w_new);
        if th_new > self.theta_stop {
            th_new = self.theta_stop;
            w_new = w_new.min(0.0);
        } else if th_new < -self.theta_stop {
            th_new = -self.theta_stop;
            w_new = w_new.max(0.0);
        }
        st.motor_speed_rad_s = w_new;
        st.motor_angle_rad = th_new;
        let v_nut = self.k_lin * w_new;
        let a_dot = k_a * w_new;
        let q_g = self.f_g * w_new * w_new;
        let q_s = self.f_s * v_nut * v_nut;
        let q_sw =
            self.c_sw * a_dot * a_dot + self.m_c * smooth_sign(a_dot * self.inv_sw_smooth) * a_dot;
        let q_mr = t_rotor * w_new;

        // ------------------------------------------------ pump node (MODEL.md 3.2.3)
        let phi0 = st.shaft_angle_rad;
        let mut phi = st.shaft_angle_rad + w_p * h;
        if !(0.0..2.0 * PI).contains(&phi) {
            phi = phi.rem_euclid(2.0 * PI);
        }
        st.shaft_angle_rad = phi;
        // the displacement at the end of the interval, where backward Euler takes the pressures
        // (the start's would lag the angle by h)
        let tan_new = self.true_tan(self.k_lin * th_new / self.l_arm);
        let d_p = self.d_per_tan * tan_new;
        let q_th = d_p * w_p / (2.0 * PI);
        let x = (d_p / self.d_max).abs();
        let gv = self.leakage_factor(x);
        let mu_pm = st.cache.mu_gap[0].min(st.cache.mu_gap[1]);
        let t_pm = self.loss_torque_nm(x, d_p, w_p.abs(), (p_a - p_b).abs(), mu_pm);
        let dwp = (w_p - st.shaft_speed_prev_rad_s) * self.inv_dt_mech;
        st.shaft_speed_prev_rad_s = w_p;
        let t_shaft = d_p * (p_a - p_b) / (2.0 * PI) + w_p.signum() * t_pm + self.j_pump * dwp;
        let q_pm = t_pm * w_p.abs();
        // ------------------------------------------------ pressures (Eq. 12 in mass flows, Eq. 4 orifices)
        let (q_th, f, mi, m_sw_now, m_sw_mean) = if self.piston_substeps == 0 {
            let m_th = if q_th >= 0.0 {
                st.cache.rho[B] * q_th
            } else {
                st.cache.rho[A] * q_th
            }; // B -> A, kg/s
            let f = self.port_pressures(st, m_th, gv, 1.0, p_s, p_set);
            let mi = f.masses(m_th, h);
            (q_th, f, mi, m_sw, m_sw)
        } else {
            let tan_end = self.k_lin * th_new / self.l_arm;
            self.pump_substeps(st, w_p, phi0, tan_a, tan_end, gv, p_s, p_set)
        };
        let (pa1, pb1, pd1) = (f.pa1, f.pb1, f.pd1);
        let PortFlows {
            m_la,
            m_lb,
            m_cva,
            m_cvb,
            m_lva,
            m_lvb,
            ..
        } = f;
        // volume flows at the conditions of the node they leave
        let [inv_ka, inv_kb] = st.cache.inv_rho_ports;
        let (q_la, q_lb) = (m_la * inv_ka, m_lb * inv_kb);
        let (q_cva, q_cvb) = (m_cva * inv_ka, m_cvb * inv_kb); // as measured in the port
        let (q_lva, q_lvb) = (m_lva * inv_ka, m_lvb * inv_kb);
        let q_pv = q_la * (pa1 - pd1) + q_lb * (pb1 - pd1);
        // compression loss: ideal work m dp / rho_suction minus delivered volume x dp
        let (inv_suc, inv_del) = if q_th >= 0.0 {
            (inv_kb, inv_ka)
        } else {
            (inv_ka, inv_kb)
        };
        let q_comp = f.m_th.abs() * (pa1 - pb1).abs() * (inv_suc - inv_del);

        // ------------------------------------------------ accumulate for the thermal clock (kg, J)
        let ac = &mut st.acc;
        ac.v_th += mi.th;
        ac.v_leak[0] += mi.la;
        ac.v_leak[1] += mi.lb;
        ac.v_cv[0] += mi.cva;
        ac.v_cv[1] += mi.cvb;
        ac.v_lv[0] += mi.lva;
        ac.v_lv[1] += mi.lvb;
        ac.v_dt += mi.dt;
        ac.v_tm += mi.tm;
        ac.v_ms += mi.ms;
        ac.e_mr += q_mr * h;
        ac.e_pm += q_pm * h;
        ac.e_g += q_g * h;
        ac.e_s += q_s * h;
        ac.e_sw += q_sw * h;
        ac.abs_motor_speed += w_new.abs() * h;
        ac.abs_nut_speed += v_nut.abs() * h;
        ac.shaft_speed += w_p.abs() * h;

        let (p_del, p_suc) = if q_lva >= q_lvb {
            (pa1, pb1)
        } else {
            (pb1, pa1)
        };
        let q_load = q_lva + q_lvb;
        st.held = Held {
            screw_force_n: -(m_sw - self.c_sw * a_dot) * cos2 / self.l_arm,
            load_moment_nm: m_sw_now,
            displacement_m3_rev: d_p,
            shaft_speed_rad_s: w_p,
            shaft_torque_nm: t_shaft,
            flow_ideal_m3_s: q_th,
            flow_a_m3_s: q_lva - q_cva,
            flow_b_m3_s: q_lvb - q_cvb,
            flow_load_m3_s: q_load,
            flow_leak_m3_s: q_la + q_lb,
            power_hydraulic_w: (p_del - p_suc) * q_load,
            loss_rotor_w: q_mr,
            loss_volumetric_w: q_pv,
            loss_mechanical_w: q_pm,
            loss_gear_w: q_g,
            loss_screw_w: q_s,
            loss_swash_w: q_sw,
            loss_compression_w: q_comp,
            load_moment_mean_nm: m_sw_mean,
        };
    }

    /// The pressures of the five dynamic volumes over one (sub-)step by backward Euler (Eq. 12
    /// in mass flows, Eq. 4 orifices) with the pump node's mass flow `m_th` (kg/s, B -> A), the
    /// leakage's displacement factor `gv`, and the mechanical step's mass capacitances times
    /// `c_scale` (1 on the mechanical step; the sub-step count on a sub-step). Writes the new
    /// pressures into `st` and returns the branch mass flows.
    ///
    /// Every branch carries a mass flow rho_upstream * G * dp; node equations are
    /// dp/dt = B/(rho V) (sum m_in - sum m_out), solved by backward Euler (densities frozen
    /// over the step). Mass flows make the thermal network conserve energy exactly: the pump
    /// delivers the mass it draws, so at 28 MPa the delivered volume is ~2 % below the
    /// geometric flow (compressibility), and the ideal work that does not reach the delivered
    /// volume is the compression loss.
    #[inline(always)]
    fn port_pressures(
        &self,
        st: &mut State,
        m_th: f64,
        gv: f64,
        c_scale: f64,
        p_s: f64,
        p_set: f64,
    ) -> PortFlows {
        let rho = st.cache.rho;
        let cm = st.cache.c_mass;
        let gm = st.cache.g_mass;
        let (p_a, p_b) = (st.p_pa[A], st.p_pa[B]);
        let p_dr0 = st.p_pa[DR];
        let (ka, kb, ks) = (rho[A], rho[B], rho[SK]);
        let (gma, gmb) = if self.e_pt == 0.0 {
            (gm[0] * gv, gm[1] * gv)
        } else {
            (
                gm[0] * gv + self.turbulent_conductance(p_a - p_dr0, rho[A]),
                gm[1] * gv + self.turbulent_conductance(p_b - p_dr0, rho[B]),
            )
        };
        let (c_a, c_b) = (cm[A] * c_scale, cm[B] * c_scale);
        let pa1 = solve_port(
            p_a,
            c_a,
            m_th,
            gma,
            p_dr0,
            ks * self.g_cv,
            p_s,
            ka * self.g_lv,
            p_set,
        )
        .max(self.p_min);
        let pb1 = solve_port(
            p_b,
            c_b,
            -m_th,
            gmb,
            p_dr0,
            ks * self.g_cv,
            p_s,
            kb * self.g_lv,
            p_set,
        )
        .max(self.p_min);
        let (g_dt, g_tm, g_ms) = (gm[2], gm[3], gm[4]);
        let (c_d, c_t, c_m) = (cm[DR] * c_scale, cm[TR] * c_scale, cm[MV] * c_scale);
        let pd1 = ((c_d * p_dr0 + gma * pa1 + gmb * pb1 + g_dt * st.p_pa[TR])
            / (c_d + gma + gmb + g_dt))
            .max(self.p_min);
        let pt1 = ((c_t * st.p_pa[TR] + g_dt * pd1 + g_tm * st.p_pa[MV]) / (c_t + g_dt + g_tm))
            .max(self.p_min);
        let pm1 =
            ((c_m * st.p_pa[MV] + g_tm * pt1 + g_ms * p_s) / (c_m + g_tm + g_ms)).max(self.p_min);
        st.p_pa[A] = pa1;
        st.p_pa[B] = pb1;
        st.p_pa[DR] = pd1;
        st.p_pa[TR] = pt1;
        st.p_pa[MV] = pm1;
        // mass flows, kg/s
        PortFlows {
            pa1,
            pb1,
            pd1,
            m_th,
            m_la: gma * (pa1 - pd1),
            m_lb: gmb * (pb1 - pd1),
            m_cva: ks * self.g_cv * (p_s - pa1).max(0.0),
            m_cvb: ks * self.g_cv * (p_s - pb1).max(0.0),
            m_lva: ka * self.g_lv * (pa1 - p_set).max(0.0),
            m_lvb: kb * self.g_lv * (pb1 - p_set).max(0.0),
            m_dt: g_dt * (pd1 - pt1),
            m_tm: g_tm * (pt1 - pm1),
            m_ms: g_ms * (pm1 - p_s),
        }
    }

    #[cold]
    fn bad_input(&self, inp: &Inputs) -> ModelError {
        let (name, value, unit) = if !inp.angle_cmd_rad.is_finite() {
            ("angle_cmd_rad", inp.angle_cmd_rad, "rad")
        } else if !inp.shaft_speed_rad_s.is_finite() {
            ("shaft_speed_rad_s", inp.shaft_speed_rad_s, "rad/s")
        } else if !inp.load_pressure_pa.is_finite() {
            ("load_pressure_pa", inp.load_pressure_pa, "Pa")
        } else if !inp.boost_pressure_pa.is_finite() {
            ("boost_pressure_pa", inp.boost_pressure_pa, "Pa")
        } else {
            ("ambient_k", inp.ambient_k, "K")
        };
        ModelError::BadInput {
            name,
            value,
            unit,
            expected: "a finite number",
        }
    }

    /// Every state finite? The states the fast path changes are checked on every step, the
    /// temperatures only on the steps that ran the thermal update (`thermal`), the only place
    /// they change. A sum is finite exactly when its terms are (barring overflow of finite
    /// terms near 1e308, which `name_nonfinite` then reports as such); summed pairwise, so the
    /// check is a short dependency chain, not one add after another.
    #[inline]
    fn check_finite(&self, inp: &Inputs, st: &State, thermal: bool) -> Result<(), ModelError> {
        let p = &st.p_pa;
        let c = &st.ctrl;
        let fast = ((st.current_a + st.current_d_a) + (st.motor_angle_rad + st.motor_speed_rad_s))
            + ((p[0] + p[1]) + (p[2] + p[3]))
            + ((p[4] + c.int_position) + (c.int_speed + c.int_current));
        let ok = if thermal {
            let (tf, ts) = (&st.t_fluid_k, &st.t_solid_k);
            let slow =
                ((tf[0] + tf[1]) + (tf[2] + tf[3])) + ((tf[4] + tf[5]) + (ts[0] + ts[1])) + ts[2];
            (fast + slow).is_finite()
        } else {
            fast.is_finite()
        };
        if ok {
            return Ok(());
        }
        Err(self.name_nonfinite(inp, st))
    }

    #[cold]
    fn name_nonfinite(&self, inp: &Inputs, st: &State) -> ModelError {
        let mut list: [(&'static str, f64); 23] = [
            ("current_a", st.current_a),
            ("current_d_a", st.current_d_a),
            ("motor_angle_rad", st.motor_angle_rad),
            ("motor_speed_rad_s", st.motor_speed_rad_s),
            ("p_port_a_pa", st.p_pa[0]),
            ("p_port_b_pa", st.p_pa[1]),
            ("p_drain_pa", st.p_pa[2]),
            ("p_transmission_pa", st.p_pa[3]),
            ("p_motor_volume_pa", st.p_pa[4]),
            ("t_port_a_k", st.t_fluid_k[0]),
            ("t_port_b_k", st.t_fluid_k[1]),
            ("t_drain_k", st.t_fluid_k[2]),
            ("t_transmission_k", st.t_fluid_k[3]),
            ("t_motor_volume_k", st.t_fluid_k[4]),
            ("t_heat_sink_k", st.t_fluid_k[5]),
            ("t_winding_k", st.t_solid_k[0]),
            ("t_motor_shell_k", st.t_solid_k[1]),
            ("t_pump_housing_k", st.t_solid_k[2]),
            ("ctrl.int_position", st.ctrl.int_position),
            ("ctrl.int_speed", st.ctrl.int_speed),
            ("ctrl.int_current", st.ctrl.int_current),
            ("p_heat_sink_pa", st.p_pa[5]),
            ("t_s", st.t_s),
        ];
        let (state, value) = list
            .iter_mut()
            .find(|(_, v)| !v.is_finite())
            .map(|x| *x)
            .unwrap_or(("unknown", f64::NAN));
        ModelError::NonFinite {
            state,
            value,
            t_s: st.t_s,
            step: st.step,
            angle_cmd_rad: inp.angle_cmd_rad,
            shaft_speed_rad_s: inp.shaft_speed_rad_s,
            load_pressure_pa: inp.load_pressure_pa,
        }
    }

    /// Thermal network update over the accumulated interval (Eq. 13, 14, 15, 16; MODEL.md 3.6).
    fn thermal_update(&self, inp: &Inputs, st: &mut State) {
        let ac = st.acc;
        let tau = ac.n as f64 * self.dt;
        st.acc = Accum::default();
        if inp.hold_temperatures {
            st.cache.p_prev = st.p_pa;
            self.refresh_cache(st);
            return;
        }
        let f = &self.fluid;
        let inv = 1.0 / tau;
        // interval-mean mass flows, kg/s
        let q_th = ac.v_th * inv;
        let q_leak = [ac.v_leak[0] * inv, ac.v_leak[1] * inv];
        let q_cv = [ac.v_cv[0] * inv, ac.v_cv[1] * inv];
        let q_lv = [ac.v_lv[0] * inv, ac.v_lv[1] * inv];
        let (q_dt, q_tm, q_ms) = (ac.v_dt * inv, ac.v_tm * inv, ac.v_ms * inv);
        let p = st.p_pa;
        let rho = st.cache.rho;
        let t_amb = inp.ambient_k;

        // Eq. 9 conductances (W/K) from the interval-mean velocities
        let cc = st.cache;
        // properties from the last refresh (lagged by one thermal interval)
        let props = |n: usize, _t: &[f64; 6]| crate::fluid::FluidState {
            rho_kg_m3: cc.rho[n],
            cp_j_kg_k: cc.cp[n],
            mu_pa_s: cc.mu[n],
            lambda_w_m_k: cc.lambda[n],
            bulk_modulus_pa: cc.bulk_pa[n],
            alpha_p_per_k: f.c.alpha_p_per_k,
        };
        let h_of = |nu: f64, lambda: f64, l: f64| (nu * lambda / l).max(self.h_min);
        let tf = st.t_fluid_k;
        let ua_port = |n: usize| {
            let s = props(n, &tf);
            let area_flow = PI * 0.25 * self.port_dia * self.port_dia;
            let v = q_th.abs() / (cc.rho[n] * area_flow);
            let re = s.rho_kg_m3 * v * self.port_len / s.mu_pa_s;
            h_of(
                nusselt_plate(re, s.prandtl()),
                s.lambda_w_m_k,
                self.port_len,
            ) * PI
                * self.port_dia
                * self.port_len
        };
        let ua_a = ua_port(A);
        let ua_b = ua_port(B);
        let ua_dr = {
            let s = props(DR, &tf);
            let v = ac.shaft_speed * inv * 0.5 * self.block_dia;
            let re = s.rho_kg_m3 * v * self.block_dia / s.mu_pa_s;
            h_of(
                nusselt_cylinder(re, s.prandtl()),
                s.lambda_w_m_k,
                self.block_dia,
            ) * self.case_area
        };
        let ua_tr = {
            let s = props(TR, &tf);
            let v = ac.abs_nut_speed * inv;
            let re = s.rho_kg_m3 * v * self.trans_len / s.mu_pa_s;
            h_of(
                nusselt_plate(re, s.prandtl()),
                s.lambda_w_m_k,
                self.trans_len,
            ) * self.trans_area
        };
        let ua_mv = {
            let s = props(MV, &tf);
            let v = ac.abs_motor_speed * inv * 0.5 * self.rotor_dia;
            let re = s.rho_kg_m3 * v * self.rotor_dia / s.mu_pa_s;
            h_of(
                nusselt_cylinder(re, s.prandtl()),
                s.lambda_w_m_k,
                self.rotor_dia,
            ) * self.motor_area
        };

        let cp = |t: f64| f.specific_heat(t);
        let h = |n: usize, t: f64| f.enthalpy(p[n], t, rho[n]);
        let th_hs = st.t_solid_k[HS];
        // fluid node: returns new T. inflows: (mass flow kg/s, specific enthalpy J/kg)
        let node = |n: usize,
                    t: f64,
                    inflows: &[(f64, f64)],
                    walls: &[(f64, f64)],
                    q_direct: f64|
         -> f64 {
            let m = rho[n] * self.vol[n];
            let c = m * cp(t);
            let hn = h(n, t);
            let mut num =
                q_direct + f.c.alpha_p_per_k * t * self.vol[n] * (p[n] - st.cache.p_prev[n]) * inv;
            let mut den = c * inv;
            for &(md, hin) in inflows {
                if md > 0.0 {
                    num += md * (hin - hn);
                    den += md * cp(t);
                }
            }
            for &(ua, tw) in walls {
                num += ua * (tw - t);
                den += ua;
            }
            t + num / den
        };
        let mut t = st.t_fluid_k;
        // suction and delivery ports (Eq. 16 enthalpy transport of the pump node)
        let (suc, del) = if q_th >= 0.0 { (B, A) } else { (A, B) };
        let md_th = q_th.abs();
        let sink_h = h(SK, t[SK]);
        let ua_port_of = |n: usize| if n == A { ua_a } else { ua_b };
        // reverse leakage (case into a port) enters the port at drain enthalpy
        let rev = |q: f64| if q < 0.0 { -q } else { 0.0 };
        t[suc] = node(
            suc,
            t[suc],
            &[(q_cv[suc], sink_h), (rev(q_leak[suc]), h(DR, t[DR]))],
            &[(ua_port_of(suc), th_hs)],
            0.0,
        );
        let h_pump_out = h(suc, t[suc]) + (p[del] - p[suc]) / rho[suc];
        t[del] = node(
            del,
            t[del],
            &[
                (md_th, h_pump_out),
                (q_cv[del], sink_h),
                (rev(q_leak[del]), h(DR, t[DR])),
            ],
            &[(ua_port_of(del), th_hs)],
            0.0,
        );
        // drain: leakage in (Eq. 15 throttling appears through the enthalpy), friction heat
        let ha = h(A, t[A]);
        let hb = h(B, t[B]);
        t[DR] = node(
            DR,
            t[DR],
            &[
                (q_leak[A].max(0.0), ha),
                (q_leak[B].max(0.0), hb),
                ((-q_dt).max(0.0), h(TR, t[TR])),
            ],
            &[(ua_dr, th_hs)],
            (ac.e_pm + ac.e_sw) * inv,
        );
        t[TR] = node(
            TR,
            t[TR],
            &[
                (q_dt.max(0.0), h(DR, t[DR])),
                ((-q_tm).max(0.0), h(MV, t[MV])),
            ],
            &[(ua_tr, th_hs)],
            (ac.e_g + ac.e_s) * inv,
        );
        let t_sh = st.t_solid_k[SH];
        t[MV] = node(
            MV,
            t[MV],
            &[(q_tm.max(0.0), h(TR, t[TR])), ((-q_ms).max(0.0), sink_h)],
            &[(ua_mv, t_sh)],
            0.0,
        );
        t[SK] = node(
            SK,
            t[SK],
            &[
                (q_lv[A], h(A, t[A])),
                (q_lv[B], h(B, t[B])),
                (q_ms.max(0.0), h(MV, t[MV])),
            ],
            &[(self.ua_sink, t_amb)],
            0.0,
        );
        // solids (Eq. 13), implicit in their own temperature
        let mut ts = st.t_solid_k;
        let solid = |c: f64, t0: f64, q: f64, links: &[(f64, f64)]| -> f64 {
            let mut num = q;
            let mut den = c * inv;
            for &(g, tw) in links {
                num += g * (tw - t0);
                den += g;
            }
            t0 + num / den
        };
        let g_ws = 1.0 / self.r_sst;
        ts[WD] = solid(self.c_winding, ts[WD], ac.e_cu * inv, &[(g_ws, ts[SH])]);
        ts[SH] = solid(
            self.c_shell,
            ts[SH],
            ac.e_mr * inv,
            &[(g_ws, ts[WD]), (ua_mv, t[MV])],
        );
        ts[HS] = solid(
            self.c_housing,
            ts[HS],
            0.0,
            &[
                (ua_dr, t[DR]),
                (ua_a, t[A]),
                (ua_b, t[B]),
                (ua_tr, t[TR]),
                (self.ua_shell, t_amb),
            ],
        );
        st.t_fluid_k = t;
        st.t_solid_k = ts;
        st.cache.p_prev = st.p_pa;
        self.refresh_cache(st);
    }

    /// Energy stored in the thermal network relative to `t_ref_k`, J: fluid nodes as
    /// rho V (h - h_ref) at their pressure, solids as C (T - T_ref). Used by conservation tests.
    pub fn stored_thermal_energy_j(&self, st: &State, t_ref_k: f64) -> f64 {
        let f = &self.fluid;
        let mut e = 0.0;
        for n in 0..6 {
            let cp0 = f.c.cp0_j_kg_k;
            let b01 = f.c.b01_per_k;
            let x1 = st.t_fluid_k[n] - f.c.t0_k;
            let x0 = t_ref_k - f.c.t0_k;
            let du = cp0 * ((x1 - x0) + 0.5 * b01 * (x1 * x1 - x0 * x0));
            e += st.cache.rho[n] * self.vol[n] * du;
        }
        e += self.c_winding * (st.t_solid_k[WD] - t_ref_k);
        e += self.c_shell * (st.t_solid_k[SH] - t_ref_k);
        e += self.c_housing * (st.t_solid_k[HS] - t_ref_k);
        e
    }
}
