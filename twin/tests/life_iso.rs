//! The primary ball-screw life (issue 12 item 6) against a hand computation of ISO 3408-5's
//! rating life on a small load spectrum, through the summary's own path
//! ([`twin::sim::evaluate_life`]).
//!
//! ISO 3408-5: `L = (Ca / F_m)^3 x 1e6` revolutions (90 % reliability, no further factors),
//! with the equivalent (cubic mean) load over the spectrum
//! `F_m = (sum_i |F_i|^3 n_i t_i / sum_i n_i t_i)^(1/3)`, `n_i t_i` the revolutions of level i.

use twin::params::{estimate, Config};
use twin::sim::{evaluate_life, LIFE_METHODS};

/// Histories at `dt` for the spectrum (force N, nut speed m/s, duration s); the force changes
/// only over a stationary interval, so no interval mixes two levels.
fn spectrum(levels: &[(f64, f64, f64)], dt: f64) -> (Vec<f64>, Vec<f64>) {
    let (mut f, mut x) = (vec![levels[0].0], vec![0.0]);
    for &(force, v, dur) in levels {
        let x0 = *x.last().expect("x");
        f.push(force);
        x.push(x0); // the level change, without travel
        let n = (dur / dt).round() as usize;
        for k in 1..=n {
            f.push(force);
            x.push(x0 + v * dt * k as f64);
        }
    }
    (f, x)
}

#[test]
fn ball_screw_life_is_iso_3408_5_on_a_hand_computed_spectrum() {
    let p = estimate(&Config::preset("evdp37kw").expect("preset")).expect("estimate");
    let ca = p.get("screw.ca_n").expect("ca");
    let lead = p.get("screw.lead_m").expect("lead");
    assert_eq!(
        (ca, lead),
        (5500.0, 0.005),
        "the hand numbers below assume these"
    );
    let dt = 1e-3;
    // level: force N, nut speed m/s, duration s
    //   1: 1000 N, 0.05 m/s, 2 s  -> 0.10 m = 20 rev
    //   2: 3000 N, -0.02 m/s, 1 s -> 0.02 m =  4 rev
    //   3: -500 N, 0.10 m/s, 1 s  -> 0.10 m = 20 rev
    //   4: 4000 N, standing, 1 s  ->          0 rev (a load without travel rolls nothing)
    let levels = [
        (1000.0, 0.05, 2.0),
        (3000.0, -0.02, 1.0),
        (-500.0, 0.10, 1.0),
        (4000.0, 0.0, 1.0),
    ];
    let (f, x) = spectrum(&levels, dt);
    // by hand: sum n = 44 rev; sum F^3 n = 1e9 x 20 + 2.7e10 x 4 + 1.25e8 x 20 = 1.305e11 N^3 rev
    // F_m^3 = 1.305e11 / 44 = 2.965909e9 N^3 (F_m = 1436.8 N);
    // L = 5500^3 / 2.965909e9 x 1e6 = 1.66375e11 / 2.965909e9 x 1e6 = 5.609579e7 rev
    let l_rev_hand = 5.609579e7;
    let duration_s = (f.len() - 1) as f64 * dt; // 5 s + the 4 level changes
    let rev_per_s = 44.0 / duration_s;
    let l_h_hand = l_rev_hand / rev_per_s / 3600.0;
    let dp = vec![20e6; f.len()];
    let w = vec![733.0; f.len()];
    let (life, rel) = evaluate_life(&p, &f, &x, &dp, &w, dt).expect("life");
    println!(
        "ISO {:.6e} h (hand {:.6e} h), Eq. 17 {:.6e} h",
        life.ball_screw, l_h_hand, life.ball_screw_eq17
    );
    assert!(
        ((life.ball_screw - l_h_hand) / l_h_hand).abs() < 1e-5,
        "{} vs {l_h_hand}",
        life.ball_screw
    );
    // the cross-check is another figure (rainflow cycles of the level changes, Goodman-
    // corrected), finite here
    assert!(life.ball_screw_eq17.is_finite() && life.ball_screw_eq17 > 0.0);
    assert_eq!(life.evdp, life.ball_screw.min(life.pump));
    assert!(rel.ball_screw > 0.0 && rel.ball_screw <= 1.0);
    // the summary's method names put ISO first for the ball screw
    let (k, m) = LIFE_METHODS[0];
    assert!(
        k == "ball_screw" && m.starts_with("primary: ISO 3408-5"),
        "{m}"
    );
    assert!(LIFE_METHODS
        .iter()
        .any(|(k, m)| *k == "ball_screw_eq17" && m.starts_with("cross-check")));

    // why ISO is primary: one steady 2000 N carried over 0.2 m (40 rev) is no rainflow cycle,
    // so Eq. 17 gives no damage (infinite life), while ISO gives (5500/2000)^3 x 1e6 rev
    let (f, x) = spectrum(&[(2000.0, 0.05, 4.0)], dt);
    let (life, _) = evaluate_life(&p, &f, &x, &dp[..f.len()], &w[..f.len()], dt).expect("life");
    let rev_per_s = 40.0 / ((f.len() - 1) as f64 * dt);
    let hand = 20.796875e6 / rev_per_s / 3600.0; // 2.75^3 = 20.796875
    assert!(
        ((life.ball_screw - hand) / hand).abs() < 1e-9,
        "{} vs {hand}",
        life.ball_screw
    );
    assert_eq!(life.ball_screw_eq17, f64::INFINITY);
}
