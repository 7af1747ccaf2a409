use calibration::data::*;
use calibration::steady::*;
use std::path::Path;
use twin::params::{estimate, Config};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let cfg = Config::from_toml_str(d.params_toml.as_ref().unwrap(), "p").unwrap();
    let mp = estimate(&cfg).unwrap();
    let t1 = std::time::Instant::now();
    let pred = replay(&mp, &d.samples, "x").unwrap();
    println!("replay {:?}", t1.elapsed());
    let t1 = std::time::Instant::now();
    let pts = detect(&d, Some(&pred), &SteadyOptions::default());
    println!("detect {:?} {} points", t1.elapsed(), pts.len());
    for p in &pts {
        let pr = p.predicted.unwrap();
        println!("{:6.2}-{:6.2} n {:5} ang {:7.3} p {:6.2} Tc {:6.2}/{:6.2} Q {:8.4}±{:.4} pred {:8.4} err {:7.4} | T {:6.3} pred {:6.3}", p.t_start_s, p.t_end_s, p.samples, p.angle_rad.mean.to_degrees(), p.p_high_pa()/1e6, p.case_temperature_k.mean-273.15, pr.temperature_drain_k-273.15, p.flow_m3_s.mean*6e4, p.flow_m3_s.se*6e4, pr.flow_m3_s*6e4, (p.flow_m3_s.mean-pr.flow_m3_s)*6e4, p.torque_nm.mean, pr.torque_nm);
    }
}
