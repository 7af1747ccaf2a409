use twin::model::*;
use twin::params::*;
fn main() {
    for (mm, lm) in [
        (MotorModel::Dc, LoadMomentModel::Averaged),
        (MotorModel::Dq, LoadMomentModel::Averaged),
        (MotorModel::Dc, LoadMomentModel::PerPiston),
        (MotorModel::Dq, LoadMomentModel::PerPiston),
    ] {
        let mut cfg = Config::preset("evdp37kw").unwrap();
        cfg.options.motor_model = mm;
        cfg.options.load_moment = lm;
        let p = estimate(&cfg).unwrap();
        let m = Evdp::new(&p).unwrap();
        let inp = Inputs {
            angle_cmd_rad: 12f64.to_radians(),
            shaft_speed_rad_s: 733.04,
            load_pressure_pa: 20e6,
            boost_pressure_pa: 0.5e6,
            ambient_k: 343.15,
            hold_temperatures: true,
        };
        let mut st = m.initial_state(&inp, 343.15);
        let (mut sm, mut sa, mut spa, mut n) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..12000 {
            let o = m.step(&inp, &mut st).unwrap();
            if k >= 6000 {
                sm += o.load_moment_nm;
                sa += o.angle_rad;
                spa += o.p_a_pa;
                n += 1.0;
            }
        }
        println!(
            "{mm:?} {lm:?}: M {:.4} a {:.6} pa {:.0} avgformula {:.4}",
            sm / n,
            sa / n,
            spa / n,
            m.load_moment_averaged(sa / n, spa / n, 0.5e6, 733.04)
        );
    }
}
