use calibration::data::*;
use calibration::frf::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let tstart: f64 = a[2].parse().unwrap();
    let t = &d.t_s;
    let cmd = d.column(Signal::AngleCmd);
    let ang = d.column(Signal::Angle);
    let dw: Vec<Dwell> = detect_dwells(t, &cmd).into_iter().filter(|w| w.t_start_s() >= tstart).collect();
    let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
    let mp = estimate(&cfg).unwrap();
    let truth = rig_io::emulator::Truth::from_toml_str(d.truth_toml.as_ref().unwrap(), "t").unwrap();
    let tp = truth.apply(&mp, "t").unwrap();
    let i0 = index_at(t, tstart);
    let m = stepped_sine_frf(t, &cmd, &ang, &dw, &SteppedSineOptions::default());
    for (name, p) in [("gen", &mp), ("truth", &tp)] {
        let t1 = std::time::Instant::now();
        let pred = if a.len() > 3 { replay_resampled(p, &d.samples[i0..], a[3].parse().unwrap(), "x").unwrap() } else { replay(p, &d.samples[i0..], "x").unwrap() };
        let el = t1.elapsed();
        let mut pa = vec![f64::NAN; i0]; pa.extend(pred.swash_angle.iter());
        let pf = stepped_sine_frf(t, &cmd, &pa, &dw, &SteppedSineOptions::default());
        println!("{name} seg replay {:?}", el);
        for (x, y) in m.iter().zip(&pf) {
            println!("{:7.3} Hz meas {:7.2} dB {:7.1} deg | {name} {:7.2} dB {:7.1} deg  err {:6.2} dB {:6.1} deg", x.freq_hz, x.gain_db, x.phase_deg, y.gain_db, y.phase_deg, y.gain_db-x.gain_db, y.phase_deg-x.phase_deg);
        }
    }
}
