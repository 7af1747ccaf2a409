use calibration::data::*;
use calibration::steady::*;
use calibration::pump::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let t0 = std::time::Instant::now();
    let mut pts = Vec::new();
    let mut mp0 = None;
    let mut truth = None;
    for f in &a[1..] {
        let d = RigData::load(Path::new(f), None).unwrap();
        let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
        let mp = estimate(&cfg).unwrap();
        let pred = replay(&mp, &d.samples, "x").unwrap();
        pts.extend(detect(&d, Some(&pred), &SteadyOptions::default()));
        truth = Some(rig_io::emulator::Truth::from_toml_str(d.truth_toml.as_ref().unwrap(), "t").unwrap().apply(&mp, "t").unwrap());
        mp0 = Some(mp);
    }
    let mp = mp0.unwrap(); let tp = truth.unwrap();
    let l = fit_leakage(&pts, &mp).unwrap();
    let f = fit_friction(&pts, &mp).unwrap();
    println!("elapsed {:?}", t0.elapsed());
    for c in [&l, &f] {
        let tv = tp.get(&c.parameter).unwrap();
        println!("{} value {:.5e} se {:.2e} ({:.3}%) before {:.5e} truth {:.5e} err {:.3}% rms {:.4e} -> {:.4e} max {:.4e} -> {:.4e}", c.parameter, c.value, c.std_error, 100.0*c.std_error/c.value, c.before, tv, 100.0*(c.value/tv-1.0), c.residual_rms_before, c.residual_rms_after, c.residual_max_before, c.residual_max_after);
    }
}
