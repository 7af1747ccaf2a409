use twin::model::*;
use twin::params::*;
fn main() {
    let ang: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(18.0);
    let pl: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(28e6);
    let dec: f64 = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(20.0);
    let mut cfg = Config::preset("evdp37kw").unwrap();
    cfg.overrides
        .insert("thermal.h_shell_ambient_w_m2_k".into(), 0.0);
    cfg.overrides
        .insert("thermal.h_sink_ambient_w_m2_k".into(), 0.0);
    cfg.overrides.insert("thermal.decimation".into(), dec);
    let p = estimate(&cfg).unwrap();
    let m = match Evdp::new(&p) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("energy: {e}");
            std::process::exit(2);
        }
    };
    let inp = Inputs {
        angle_cmd_rad: ang.to_radians(),
        shaft_speed_rad_s: 733.04,
        load_pressure_pa: pl,
        boost_pressure_pa: 0.5e6,
        ambient_k: 343.15,
        hold_temperatures: false,
    };
    let mut st = m.initial_state(&inp, 343.15);
    let vol = |n: &str| p.get(n).unwrap();
    let vols = [
        vol("hyd.volume_port_a_m3"),
        vol("hyd.volume_port_b_m3"),
        vol("hyd.volume_drain_m3"),
        vol("hyd.volume_transmission_m3"),
        vol("hyd.volume_motor_m3"),
        vol("hyd.volume_sink_m3"),
    ];
    let caps = [
        vol("motor.winding_capacity_j_k"),
        vol("motor.shell_capacity_j_k"),
        vol("thermal.housing_capacity_j_k"),
    ];
    let (mut ein, mut es) = (0.0, [0.0; 9]);
    for _ in 0..200000 {
        let b = st;
        let o = m.step(&inp, &mut st).unwrap();
        ein += (o.power_shaft_w + o.power_electric_w) * m.dt;
        if st.t_fluid_k != b.t_fluid_k {
            for i in 0..6 {
                let tm = 0.5 * (st.t_fluid_k[i] + b.t_fluid_k[i]);
                es[i] += b.cache.rho[i]
                    * vols[i]
                    * m.fluid.specific_heat(tm)
                    * (st.t_fluid_k[i] - b.t_fluid_k[i]);
            }
            for i in 0..3 {
                es[6 + i] += caps[i] * (st.t_solid_k[i] - b.t_solid_k[i]);
            }
        }
    }
    let tot: f64 = es.iter().sum();
    println!(
        "in {ein:.0} stored {tot:.0} err {:.3}% per node {:?}",
        (tot - ein) / ein * 100.0,
        es.iter().map(|x| (*x / 1.0).round()).collect::<Vec<_>>()
    );
}
