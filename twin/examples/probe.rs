use twin::model::*;
use twin::params::*;
fn main() {
    let preset = std::env::args().nth(1).unwrap_or("evdp37kw".into());
    let ang: f64 = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(18.0);
    let pl: f64 = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(28e6);
    let p = estimate(&Config::preset(&preset).unwrap()).unwrap();
    let m = Evdp::new(&p).unwrap();
    let inp = Inputs {
        angle_cmd_rad: ang.to_radians(),
        shaft_speed_rad_s: 733.04,
        load_pressure_pa: pl,
        boost_pressure_pa: 0.5e6,
        ambient_k: 343.15,
        hold_temperatures: false,
    };
    let mut st = m.initial_state(&inp, 343.15);
    let dur: f64 = std::env::var("DUR")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    let n = (dur / m.dt) as usize;
    let t0 = std::time::Instant::now();
    let mut o = Outputs::default();
    for k in 0..n {
        let mut i2 = inp;
        if k > n / 2 {
            i2.angle_cmd_rad = (ang - 2.0).to_radians();
        }
        o = m.step(&i2, &mut st).unwrap();
        if k % (n / 10) == 0 {
            println!("t={:.3} a={:.4} deg pA={:.3}MPa pB={:.3} pd={:.3} Q={:.2}L/min i={:.2} u={:.2} P_sh={:.0} P_el={:.1} P_h={:.0} loss={:.0} Tdr={:.2}C", o.t_s, o.angle_rad.to_degrees(), o.p_a_pa/1e6, o.p_b_pa/1e6, o.p_drain_pa/1e6, o.flow_a_m3_s*6e4, o.current_a, o.voltage_v, o.power_shaft_w, o.power_electric_w, o.power_hydraulic_w, o.losses_total_w(), o.t_fluid_k[2]-273.15);
        }
    }
    let el = t0.elapsed().as_secs_f64();
    println!("{:?}", o);
    println!(
        "steps {n} wall {el:.3}s  ns/step {:.1}  RTF {:.0}",
        el / n as f64 * 1e9,
        dur / el
    );
}
