use twin::model::*;
use twin::params::*;
fn main() {
    let p = estimate(&Config::preset("evdp37kw").unwrap()).unwrap();
    let m = Evdp::new(&p).unwrap();
    for (a, pa, pb) in [
        (12f64, 20e6, 0.5e6),
        (18.0, 28e6, 0.5e6),
        (5.0, 10e6, 0.5e6),
    ] {
        let n = 100000;
        let mean: f64 = (0..n)
            .map(|k| {
                m.load_moment_per_piston(
                    a.to_radians(),
                    pa,
                    pb,
                    733.0,
                    2.0 * std::f64::consts::PI * k as f64 / n as f64,
                )
            })
            .sum::<f64>()
            / n as f64;
        println!(
            "{a}: per-piston mean {mean:.4} averaged {:.4}",
            m.load_moment_averaged(a.to_radians(), pa, pb, 733.0)
        );
    }
}
