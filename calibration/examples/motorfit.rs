use calibration::data::*;
use calibration::motor::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
    let mp = estimate(&cfg).unwrap();
    let tp = rig_io::emulator::Truth::from_toml_str(d.truth_toml.as_ref().unwrap(), "t").unwrap().apply(&mp, "t").unwrap();
    let m = fit_motor(&d, &mp, &MotorFitOptions::default());
    match m {
        Err(e) => println!("error: {e}"),
        Ok(m) => {
            for p in [&m.kt, &m.inertia] {
                let tv = tp.get(&p.parameter).unwrap();
                println!("{} {:.5e} se {:.2}% truth {:.5e} err {:.2}%", p.parameter, p.value, 100.0*p.std_error/p.value, tv, 100.0*(p.value/tv-1.0));
            }
            println!("damping factor {:.4} se {:.4}; b {:.4e}->{:.4e}", m.damping_factor, m.damping_factor_std_error, m.damping.before, m.damping.after);
            println!("rms {:.4} -> {:.4}; evals {} wall {:.2}s {}", m.residual_rms_before, m.residual_rms_after, m.evaluations, m.wall_time_s, m.termination);
            println!("corr {:?}", m.correlation);
            for f in &m.frf { println!("{:7.3} Hz meas {:6.2} dB {:7.1} | before {:6.2} {:7.1} | after {:6.2} {:7.1}", f.freq_hz, f.measured.gain_db, f.measured.phase_deg, f.before_gain_db, f.before_phase_deg, f.after_gain_db, f.after_phase_deg); }
        }
    }
}
