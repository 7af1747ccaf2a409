use calibration::data::*;
use calibration::frf::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let t = &d.t_s;
    let cmd = d.column(Signal::AngleCmd);
    let ang = d.column(Signal::Angle);
    let t0 = std::time::Instant::now();
    let dw = detect_dwells(t, &cmd);
    println!("detect {:?}", t0.elapsed());
    for w in &dw { println!("f {:.4} periods {} t {:.3}-{:.3} mean {:.3} amp {:.3}", w.freq_hz, w.periods(), w.t_start_s(), w.t_end_s(), w.mean.to_degrees(), w.amplitude.to_degrees()); }
    let m = stepped_sine_frf(t, &cmd, &ang, &dw, &SteppedSineOptions::default());
    let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
    let mp = estimate(&cfg).unwrap();
    let t1 = std::time::Instant::now();
    let pred = replay(&mp, &d.samples, "x").unwrap();
    println!("replay {:?}", t1.elapsed());
    let p = stepped_sine_frf(t, &cmd, &pred.swash_angle, &dw, &SteppedSineOptions::default());
    for (x, y) in m.iter().zip(&p) {
        println!("{:7.3} Hz meas {:7.2} dB {:7.1} deg coh {:.3} settle {} est {} | gen {:7.2} dB {:7.1} deg coh {:.3}", x.freq_hz, x.gain_db, x.phase_deg, x.coherence, x.settle_periods, x.estimate_periods, y.gain_db, y.phase_deg, y.coherence);
    }
}
