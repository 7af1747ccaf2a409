use calibration::data::*;
use std::path::Path;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d = RigData::load(Path::new(&a[1]), None).unwrap();
    let t0: f64 = a[2].parse().unwrap();
    let t1: f64 = a[3].parse().unwrap();
    let step: usize = a.get(4).map(|s| s.parse().unwrap()).unwrap_or(1);
    println!("n={} dur={}", d.len(), d.duration_s());
    for (i, s) in d.samples.iter().enumerate().step_by(step) {
        let t = d.t_s[i];
        if t < t0 || t > t1 { continue; }
        println!("{:.3} cmd {:.4} ang {:.4} w {:.1} T {:.3} pa {:.3} pb {:.3} qa {:.3} qb {:.3} i {:.3} wm {:.1} Tc {:.2}", t, s.swash_angle_cmd.to_degrees(), s.swash_angle.to_degrees(), s.shaft_speed, s.shaft_torque, s.pressure_a/1e6, s.pressure_b/1e6, s.flow_a*6e4, s.flow_b*6e4, s.servo_current, s.servo_speed, s.case_temperature-273.15);
    }
}
