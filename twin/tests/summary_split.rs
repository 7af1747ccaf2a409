//! The summary reports the heat-sink temperature and the drain-over-inlet rise apart (issue 12
//! item 6), checked against the recorded outputs of the same run and against the throttling
//! bound of MODEL.md Eq. 15-16.

use twin::duty::DutyCycle;
use twin::model::Evdp;
use twin::params::{estimate, Config};
use twin::sim::{drain_rise_over_inlet_k, simulate, RunOptions};

#[test]
fn heat_sink_and_drain_rise_are_reported_apart() {
    let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
    let m = Evdp::new(&p).expect("model");
    let d = DutyCycle::builtin("evdp37kw-reference").expect("duty");
    let opts = RunOptions {
        max_time_s: Some(30.0),
        probe_bandwidth: false,
        record_every: 1,
        ..Default::default()
    };
    // every step's record: sink temperature and the drain over the suction port
    let mut rec: Vec<(f64, f64, f64, f64, f64)> = Vec::new();
    let s = simulate(
        &m,
        &p,
        &d,
        opts,
        &mut |o| {
            rec.push((
                o.t_fluid_k[5],
                o.t_fluid_k[2],
                o.t_fluid_k[0],
                o.t_fluid_k[1],
                o.p_a_pa - o.p_b_pa,
            ))
        },
        &mut |_, _| true,
    )
    .expect("run");
    let th = s.thermal.expect("thermal split");
    let methods = s.life_methods.expect("life methods");
    assert!(methods["ball_screw"].starts_with("primary: ISO 3408-5"));
    assert_eq!(th.heat_sink_peak_k, s.temperature_peak_k["heat_sink"]);
    let sink_max = rec.iter().map(|r| r.0).fold(f64::NEG_INFINITY, f64::max);
    assert!((sink_max - th.heat_sink_peak_k).abs() < 1e-9);
    // the rise from the records, inlet = the lower-pressure port (written out here, not the
    // summary's helper)
    let rise = |r: &(f64, f64, f64, f64, f64)| r.1 - if r.4 > 0.0 { r.3 } else { r.2 };
    let rise_max = rec.iter().map(rise).fold(f64::NEG_INFINITY, f64::max);
    assert!(
        (rise_max - th.drain_rise_over_inlet_peak_k).abs() < 1e-9,
        "{rise_max} vs {}",
        th.drain_rise_over_inlet_peak_k
    );
    // physics: leakage throttled from the delivery pressure into the case carries its
    // enthalpy (Eq. 15, after the Eq. 16 compression): at most dp / (rho c_p) above the inlet
    // plus the case's friction heat, less what the housing takes. At 28 MPa
    // dp / (rho c_p) = 28e6 / (830 x 2100) = 16 K: the rise is of that order, well below the
    // sink's own heating above ambient, which comes from the whole duty's losses
    println!(
        "sink peak {:.2} degC, drain over inlet peak {:.2} K mean {:.2} K final {:.2} K",
        th.heat_sink_peak_k - 273.15,
        th.drain_rise_over_inlet_peak_k,
        th.drain_rise_over_inlet_mean_k,
        th.drain_rise_over_inlet_final_k
    );
    assert!(
        th.drain_rise_over_inlet_peak_k > 5.0 && th.drain_rise_over_inlet_peak_k < 80.0,
        "{}",
        th.drain_rise_over_inlet_peak_k
    );
    assert!(th.drain_rise_over_inlet_mean_k > 0.0);
    let _ = drain_rise_over_inlet_k; // the summary's helper is public for other sinks
}
