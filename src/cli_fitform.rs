//! `evdp calibrate`'s console lines for the pump's loss forms (issue 13): the other fitted
//! parameters with their 95 % intervals, the held ones, the chosen model and the lack of fit.

use calibration::calibrate::Calibration;

pub fn print_pump_forms(c: &Calibration) {
    let p = &c.pump;
    for (k, f) in [
        ("pump.leakage_coefficient_m3", &p.leakage_coefficient_m3),
        ("pump.friction_coefficient_m3", &p.friction_coefficient_m3),
    ] {
        if let Some(f) = f {
            eprintln!(
                "    {k} 95 % interval [{:.5e}, {:.5e}] ({})",
                f.ci95[0], f.ci95[1], f.ci_method
            );
        }
    }
    for (k, f) in &p.fitted {
        eprintln!(
            "{k:<44} {:>13.5e} {:>13.5e} {:>9.2}% 95 % [{:.5e}, {:.5e}]{}",
            f.before,
            f.value,
            100.0 * f.std_error / f.value.abs().max(1e-300),
            f.ci95[0],
            f.ci95[1],
            if f.in_twin {
                ""
            } else {
                " (diagnostic, not in the overlay)"
            }
        );
    }
    for h in &p.held {
        eprintln!("    held {} = {:.5e}: {}", h.parameter, h.value, h.reason);
    }
    for (name, lf) in &p.fits {
        eprintln!(
            "    {name} fit: chosen by {} from {} candidates: {}",
            lf.model_selection.criterion,
            lf.model_selection.candidates.len(),
            lf.model_selection.chosen.join(", ")
        );
        eprintln!(
            "    {name} fit lack of fit: {} (p = {:.3e}, pattern {}): {}",
            if lf.lack_of_fit.flagged {
                "FLAGGED"
            } else {
                "pass"
            },
            lf.lack_of_fit.p_value,
            lf.lack_of_fit.pattern,
            lf.lack_of_fit.message
        );
    }
}

/// The motor fit's intervals, held parameters, chosen model and lack of fit (issue 13 item 5).
pub fn print_motor_forms(m: &calibration::motor::MotorFit) {
    for p in [&m.kt, &m.inertia, &m.damping] {
        match &p.held {
            Some(why) => eprintln!("    held {} = {:.5e}: {why}", p.parameter, p.value),
            None => eprintln!(
                "    {} 95 % interval [{:.5e}, {:.5e}] ({}, {} replicates)",
                p.parameter, p.ci95[0], p.ci95[1], p.ci_method, m.bootstrap_replicates
            ),
        }
    }
    eprintln!(
        "    motor fit: chosen by AICc from {} candidates: {}",
        m.model_selection.candidates.len(),
        m.model_selection.chosen.join(", ")
    );
    eprintln!(
        "    motor fit lack of fit: {} (p = {:.3e}, pattern {}): {}",
        if m.lack_of_fit.flagged {
            "FLAGGED"
        } else {
            "pass"
        },
        m.lack_of_fit.p_value,
        m.lack_of_fit.pattern,
        m.lack_of_fit.message
    );
    eprintln!("    drive voltage: {}", m.drive_voltage);
}
