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
