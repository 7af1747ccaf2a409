#[path = "../tests/common/mod.rs"]
mod common;
use calibration::motor::*;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let rate: f64 = a[1].parse().unwrap();
    let seed: u64 = a[2].parse().unwrap();
    let truth = rig_io::emulator::Truth::default();
    let (d, tp) = common::emulate("short", common::SHORT_SWEEP, &truth, rate, seed);
    let (_, mp) = common::prototype();
    let m = fit_motor(&d, &mp, &MotorFitOptions::default()).unwrap();
    println!("kt err {:.2}% J err {:.2}% b {:.3} rms {:.4} -> {:.4} evals {} {:.1}s", 100.0*(m.kt.value/tp.get("motor.kt").unwrap()-1.0), 100.0*(m.inertia.value/tp.get("motor.inertia_kgm2").unwrap()-1.0), m.damping_factor, m.residual_rms_before, m.residual_rms_after, m.evaluations, m.wall_time_s);
    for f in &m.frf { println!("{:7.3} Hz meas {:6.2} dB {:7.1} | before {:6.2} {:7.1} | after {:6.2} {:7.1}", f.freq_hz, f.measured.gain_db, f.measured.phase_deg, f.before_gain_db, f.before_phase_deg, f.after_gain_db, f.after_phase_deg); }
}
