//! The FMU's variables: inputs, parameters and outputs, with their value references and SI
//! units. Value references are unique across the types (Real, Integer, Boolean).

use twin::model::Outputs;

/// One Real variable.
#[derive(Debug, Clone, Copy)]
pub struct RealVar {
    pub name: &'static str,
    pub unit: &'static str,
    pub description: &'static str,
}

/// Inputs, value references `INPUT_VR0 + i` in this order (the twin's [`twin::model::Inputs`]).
pub const INPUTS: [RealVar; 5] = [
    RealVar {
        name: "angle_cmd_rad",
        unit: "rad",
        description: "Commanded swashplate angle",
    },
    RealVar {
        name: "shaft_speed_rad_s",
        unit: "rad/s",
        description: "Pump shaft speed",
    },
    RealVar {
        name: "load_pressure_pa",
        unit: "Pa",
        description: "Load-valve set pressure (absolute)",
    },
    RealVar {
        name: "boost_pressure_pa",
        unit: "Pa",
        description: "Boost / heat-sink pressure (absolute)",
    },
    RealVar {
        name: "ambient_temperature_k",
        unit: "K",
        description: "Ambient temperature",
    },
];
pub const INPUT_VR0: u32 = 0;

/// Index of each Real parameter in [`REAL_PARAMS`] (value reference `PARAM_VR0 + index`).
pub mod p {
    pub const DISPLACEMENT_MAX: usize = 0;
    pub const SWASH_ANGLE_MAX: usize = 1;
    pub const SPEED_NOMINAL: usize = 2;
    pub const PRESSURE_NOMINAL: usize = 3;
    pub const MOTOR_TORQUE_NOMINAL: usize = 4;
    pub const MOTOR_VOLTAGE_NOMINAL: usize = 5;
    pub const GEAR_RATIO: usize = 6;
    pub const BALLSCREW_LEAD: usize = 7;
    pub const BALLSCREW_FORCE_NOMINAL: usize = 8;
    pub const INITIAL_TEMPERATURE: usize = 9;
}

/// Real parameters (applied at initialisation): the active parameters in SI, then the initial
/// temperature of every thermal node.
pub const REAL_PARAMS: [RealVar; 10] = [
    RealVar {
        name: "active.displacement_max_m3_per_rev",
        unit: "m3/rev",
        description: "Maximum displacement (active parameter)",
    },
    RealVar {
        name: "active.swash_angle_max_rad",
        unit: "rad",
        description: "Maximum swashplate angle (active parameter)",
    },
    RealVar {
        name: "active.speed_nominal_rad_s",
        unit: "rad/s",
        description: "Nominal shaft speed (active parameter)",
    },
    RealVar {
        name: "active.pressure_nominal_pa",
        unit: "Pa",
        description: "Nominal pressure (active parameter)",
    },
    RealVar {
        name: "active.motor_torque_nominal_nm",
        unit: "N.m",
        description: "Servo motor nominal torque (active parameter)",
    },
    RealVar {
        name: "active.motor_voltage_nominal_v",
        unit: "V",
        description: "Servo motor nominal voltage (active parameter)",
    },
    RealVar {
        name: "active.gear_ratio",
        unit: "1",
        description: "Gearbox ratio, >= 1 (1 = no gearbox) (active parameter)",
    },
    RealVar {
        name: "active.ballscrew_lead_m",
        unit: "m/rev",
        description: "Ball-screw lead (active parameter)",
    },
    RealVar {
        name: "active.ballscrew_force_nominal_n",
        unit: "N",
        description: "Ball-screw nominal force (active parameter; the start value 0 means: derived from what the motor can push through the screw)",
    },
    RealVar {
        name: "initial_temperature_k",
        unit: "K",
        description: "Initial temperature of every fluid and solid node",
    },
];
pub const PARAM_VR0: u32 = 100;
/// Integer parameter `active.pistons`.
pub const VR_PISTONS: u32 = 120;
/// Boolean parameter `hold_temperatures`.
pub const VR_HOLD_TEMPERATURES: u32 = 121;

/// One output: a TwinPrediction field and how it comes from the twin's outputs.
#[derive(Clone, Copy)]
pub struct OutputVar {
    pub name: &'static str,
    pub unit: &'static str,
    pub get: fn(&Outputs) -> f64,
}

macro_rules! out {
    ($name:literal, $unit:literal, |$o:ident| $e:expr) => {
        OutputVar {
            name: $name,
            unit: $unit,
            get: |$o: &Outputs| $e,
        }
    };
}

/// The TwinPrediction fields (`recordings::msgs::TwinPrediction`, without the header) in the
/// message's order, computed as `rig_io::runner::prediction_from` does (checked by a test).
pub const OUTPUTS: [OutputVar; 39] = [
    out!("swash_angle_cmd", "rad", |o| o.angle_cmd_rad),
    out!("swash_angle", "rad", |o| o.angle_rad),
    out!("shaft_speed", "rad/s", |o| o.shaft_speed_rad_s),
    out!("shaft_torque", "N.m", |o| o.shaft_torque_nm),
    out!("pressure_a", "Pa", |o| o.p_a_pa),
    out!("pressure_b", "Pa", |o| o.p_b_pa),
    out!("flow_a", "m3/s", |o| o.flow_a_m3_s),
    out!("flow_b", "m3/s", |o| o.flow_b_m3_s),
    out!("servo_current", "A", |o| o.current_a),
    out!("servo_speed", "rad/s", |o| o.motor_speed_rad_s),
    out!("case_temperature", "K", |o| o.t_fluid_k[2]),
    out!("servo_voltage", "V", |o| o.voltage_v),
    out!("pressure_drain", "Pa", |o| o.p_drain_pa),
    out!("pressure_transmission", "Pa", |o| o.p_transmission_pa),
    out!("pressure_motor_volume", "Pa", |o| o.p_motor_volume_pa),
    out!("flow_ideal", "m3/s", |o| o.flow_ideal_m3_s),
    out!("flow_leak", "m3/s", |o| o.flow_leak_m3_s),
    out!("temperature_port_a", "K", |o| o.t_fluid_k[0]),
    out!("temperature_port_b", "K", |o| o.t_fluid_k[1]),
    out!("temperature_drain", "K", |o| o.t_fluid_k[2]),
    out!("temperature_transmission", "K", |o| o.t_fluid_k[3]),
    out!("temperature_motor_volume", "K", |o| o.t_fluid_k[4]),
    out!("temperature_heat_sink", "K", |o| o.t_fluid_k[5]),
    out!("temperature_winding", "K", |o| o.t_solid_k[0]),
    out!("temperature_motor_shell", "K", |o| o.t_solid_k[1]),
    out!("temperature_pump_housing", "K", |o| o.t_solid_k[2]),
    out!("power_shaft", "W", |o| o.power_shaft_w),
    out!("power_electric", "W", |o| o.power_electric_w),
    out!("power_hydraulic", "W", |o| o.power_hydraulic_w),
    out!("loss_copper", "W", |o| o.loss_copper_w),
    out!("loss_rotor", "W", |o| o.loss_rotor_w),
    out!("loss_volumetric", "W", |o| o.loss_volumetric_w),
    out!("loss_mechanical", "W", |o| o.loss_mechanical_w),
    out!("loss_gear", "W", |o| o.loss_gear_w),
    out!("loss_screw", "W", |o| o.loss_screw_w),
    out!("loss_swash", "W", |o| o.loss_swash_w),
    out!("efficiency_total", "1", |o| efficiency_total(o)),
    out!("screw_force", "N", |o| o.screw_force_n),
    out!("load_moment", "N.m", |o| o.load_moment_nm),
];
pub const OUTPUT_VR0: u32 = 200;

/// Number of outputs.
pub const N_OUTPUTS: usize = OUTPUTS.len();

/// Total efficiency: hydraulic power over shaft plus electric input power (NaN at no input).
#[inline]
pub fn efficiency_total(o: &Outputs) -> f64 {
    let pin = o.power_shaft_w + o.power_electric_w;
    if pin.abs() > 1e-9 {
        o.power_hydraulic_w / pin
    } else {
        f64::NAN
    }
}

/// The unit names used above, for the model description's UnitDefinitions: (name, SI base
/// unit exponents kg, m, s, A, K, mol, cd, rad).
pub const UNITS: [(&str, [i32; 8]); 12] = [
    ("rad", [0, 0, 0, 0, 0, 0, 0, 1]),
    ("rad/s", [0, 0, -1, 0, 0, 0, 0, 1]),
    ("Pa", [1, -1, -2, 0, 0, 0, 0, 0]),
    ("K", [0, 0, 0, 0, 1, 0, 0, 0]),
    ("m3/rev", [0, 3, 0, 0, 0, 0, 0, -1]),
    ("m/rev", [0, 1, 0, 0, 0, 0, 0, -1]),
    ("N.m", [1, 2, -2, 0, 0, 0, 0, 0]),
    ("N", [1, 1, -2, 0, 0, 0, 0, 0]),
    ("V", [1, 2, -3, -1, 0, 0, 0, 0]),
    ("A", [0, 0, 0, 1, 0, 0, 0, 0]),
    ("m3/s", [0, 3, -1, 0, 0, 0, 0, 0]),
    ("W", [1, 2, -3, 0, 0, 0, 0, 0]),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// The outputs are the TwinPrediction fields, in its order, with the values
    /// `rig_io::runner::prediction_from` gives (every field distinct, so a swap shows).
    #[test]
    fn outputs_are_the_prediction_fields() {
        let mut o = Outputs::default();
        let mut x = 1.0;
        let mut next = || {
            x += 1.0;
            x
        };
        o.t_s = next();
        o.angle_cmd_rad = next();
        o.angle_rad = next();
        o.motor_speed_rad_s = next();
        o.current_a = next();
        o.voltage_v = next();
        o.nut_position_m = next();
        o.screw_force_n = next();
        o.load_moment_nm = next();
        o.displacement_m3_rev = next();
        o.shaft_speed_rad_s = next();
        o.shaft_torque_nm = next();
        o.p_a_pa = next();
        o.p_b_pa = next();
        o.p_drain_pa = next();
        o.p_transmission_pa = next();
        o.p_motor_volume_pa = next();
        o.flow_ideal_m3_s = next();
        o.flow_a_m3_s = next();
        o.flow_b_m3_s = next();
        o.flow_load_m3_s = next();
        o.flow_leak_m3_s = next();
        o.power_shaft_w = next();
        o.power_electric_w = next();
        o.power_hydraulic_w = next();
        o.loss_copper_w = next();
        o.loss_rotor_w = next();
        o.loss_volumetric_w = next();
        o.loss_mechanical_w = next();
        o.loss_gear_w = next();
        o.loss_screw_w = next();
        o.loss_swash_w = next();
        o.loss_compression_w = next();
        for k in 0..6 {
            o.t_fluid_k[k] = next();
        }
        for k in 0..3 {
            o.t_solid_k[k] = next();
        }
        let pred = rig_io::runner::prediction_from(
            &o,
            recordings::msgs::Header::new(0, "twin"),
            o.angle_cmd_rad,
        );
        let v = serde_json::to_value(&pred).unwrap();
        let m = v.as_object().unwrap();
        let names: Vec<&str> = m
            .keys()
            .map(|k| k.as_str())
            .filter(|k| *k != "header")
            .collect();
        assert_eq!(names.len(), N_OUTPUTS, "{names:?}");
        for ov in OUTPUTS.iter() {
            let want = m[ov.name].as_f64().unwrap();
            assert_eq!((ov.get)(&o), want, "{}", ov.name);
        }
        // and in the message's field order
        use recordings::msgs::RosMessage;
        let fields: Vec<&str> = recordings::msgs::TwinPrediction::FIELDS
            .iter()
            .map(|(_, n)| *n)
            .filter(|n| *n != "header")
            .collect();
        let ours: Vec<&str> = OUTPUTS.iter().map(|v| v.name).collect();
        assert_eq!(ours, fields);
    }
}
