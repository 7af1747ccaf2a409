//! S-N line from fatigue tests + rainflow spectra (slope within 10 %), and the pump wear
//! constants from the leakage drift of an emulated wear series.
mod common;

use calibration::calibrate::{calibrate, replay_all, CalibrateOptions, FitKind};
use calibration::sn::{fit_sn, spectrum, BlockTest, ConstantAmplitudeTest, FatigueCampaign};
use calibration::wear::{LogBlock, SeriesPoint, WearSeries};
use calibration::CalibError;
use common::*;
use rig_io::emulator::{Truth, Wear, WearBlock};
use std::collections::BTreeMap;
use twin::life::BallScrewLife;

struct Lcg(u64);
impl Lcg {
    fn uni(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (a, b) = (self.uni(), self.uni());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

#[test]
fn sn_line_is_recovered_from_constant_amplitude_and_block_tests() {
    let (_, mp) = prototype();
    let (ca, c0a, lead) = (
        mp.get("screw.ca_n").expect("ca"),
        mp.get("screw.c0a_n").expect("c0a"),
        mp.get("screw.lead_m").expect("lead"),
    );
    let bs = BallScrewLife::from_ratings(ca, c0a, lead);
    let (k, nref, sigma) = (3.4f64, 1.5e6f64, 0.12f64);
    let mut g = Lcg(99);
    // a recorded-like load history: random reversals, the nut moving with the load
    let mut force = Vec::new();
    let mut pos = Vec::new();
    for i in 0..4000 {
        let amp = 800.0 + 1500.0 * g.uni();
        let f = 300.0 + amp * if i % 2 == 0 { 1.0 } else { -1.0 };
        force.push(f);
        pos.push(0.002 * (f / 2300.0));
    }
    let dir = std::env::temp_dir().join(format!("evdp-sn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let csv: String = std::iter::once("force_n,nut_position_m".to_string())
        .chain(force.iter().zip(&pos).map(|(f, x)| format!("{f},{x}")))
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(dir.join("history.csv"), csv).expect("csv");
    let mut ca_tests = Vec::new();
    for amp in [1200.0f64, 1600.0, 2100.0, 2700.0, 3300.0, 4100.0, 5000.0] {
        for mean in [0.0f64, 500.0, 1000.0] {
            let feq = amp / (1.0 - mean / c0a);
            let stroke = 0.004;
            let nrev = nref * (feq / ca).powf(-k) * 10f64.powf(sigma * g.gauss());
            ca_tests.push(ConstantAmplitudeTest {
                amplitude_n: amp,
                mean_n: mean,
                stroke_m: stroke,
                cycles_to_failure: nrev / (2.0 * stroke / lead),
            });
        }
    }
    let mut blocks = Vec::new();
    for scale in [1.0f64, 1.6] {
        let s = spectrum("history", &force, &pos, scale, &bs).expect("spectrum");
        let sum: f64 = s.terms.iter().map(|(f, n)| n * (f / ca).powf(k)).sum();
        blocks.push(BlockTest {
            recording: None,
            history: Some("history.csv".into()),
            force_scale: scale,
            repeats_to_failure: nref / sum * 10f64.powf(sigma * g.gauss()),
        });
    }
    let c = FatigueCampaign {
        description: "test".into(),
        reference_force_n: None,
        goodman_limit_n: None,
        constant_amplitude: ca_tests.clone(),
        block: blocks,
    };
    let text = toml::to_string(&c).expect("toml");
    let c = FatigueCampaign::from_toml_str(&text, "campaign.toml").expect("parse");
    let f = fit_sn(&c, &mp, &BTreeMap::new(), &dir).expect("fit");
    assert!(rel(f.slope, k) < 0.10, "slope {} vs truth {k}", f.slope);
    assert!(
        (f.log10_intercept - nref.log10()).abs() < 0.3,
        "intercept 10^{} vs {nref}",
        f.log10_intercept
    );
    assert!(
        f.slope_std_error > 0.0 && f.slope_std_error < 0.5,
        "se {}",
        f.slope_std_error
    );
    assert!(
        f.residual_rms_after < f.residual_rms_before,
        "{} -> {}",
        f.residual_rms_before,
        f.residual_rms_after
    );
    assert_eq!((f.constant_amplitude_tests, f.block_tests), (21, 2));
    // one load level only: the slope is not determined
    let one = FatigueCampaign {
        constant_amplitude: ca_tests
            .iter()
            .filter(|t| t.amplitude_n == 3000.0 && t.mean_n == 0.0)
            .cloned()
            .chain(ca_tests.iter().take(0).cloned())
            .collect::<Vec<_>>()
            .repeat(3),
        block: vec![],
        ..c.clone()
    };
    let e = fit_sn(&one, &mp, &BTreeMap::new(), &dir).expect_err("one level");
    assert!(
        matches!(e, CalibError::MissingData { .. }) && e.to_string().contains("load level"),
        "{e}"
    );
    // a block test that names a recording that is not an input
    let missing = FatigueCampaign {
        block: vec![BlockTest {
            recording: Some("frequency-sweep".into()),
            history: None,
            force_scale: 1.0,
            repeats_to_failure: 1e6,
        }],
        ..c.clone()
    };
    let e = fit_sn(&missing, &mp, &BTreeMap::new(), &dir).expect_err("missing recording");
    assert!(e.to_string().contains("frequency-sweep.mcap"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pump_wear_constants_follow_from_the_leakage_drift() {
    let (_, mp) = prototype();
    let (alpha, beta, lref) = (2.5f64, 1.5f64, 8000.0f64);
    let p_ref = mp.get("pump.pressure_nominal_pa").expect("p");
    let w_ref = mp.get("pump.speed_nominal_rad_s").expect("w");
    let log = [
        (0.0, 21e6, 733.04),
        (2000.0, 21e6, 733.04),
        (3000.0, 10.5e6, 733.04),
        (2000.0, 21e6, 440.0),
        (2000.0, 14e6, 733.04),
        (2000.0, 21e6, 600.0),
        (1500.0, 17.5e6, 550.0),
    ];
    let dir = std::env::temp_dir().join(format!("evdp-wear-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let mut history: Vec<WearBlock> = Vec::new();
    let mut points = Vec::new();
    for (i, &(h, p, w)) in log.iter().enumerate() {
        if h > 0.0 {
            history.push(WearBlock {
                hours: h,
                pressure_pa: p,
                speed_rad_s: w,
            });
        }
        let truth = Truth {
            wear: Some(Wear {
                alpha,
                beta,
                reference_life_h: lref,
                reference_pressure_pa: p_ref,
                reference_speed_rad_s: w_ref,
                end_of_life_leakage_ratio: 2.0,
                history: history.clone(),
            }),
            ..Truth::default()
        };
        let (d, _) = emulate(
            &format!("wear-{i}"),
            SHORT_FLOW,
            &truth,
            1000.0,
            100 + i as u64,
        );
        let file = format!("wear-{i}.mcap");
        write_mcap(&d, &dir.join(&file));
        points.push(SeriesPoint {
            recording: file,
            since_previous: if h > 0.0 {
                vec![LogBlock {
                    hours: h,
                    pressure_pa: p,
                    speed_rad_s: w,
                }]
            } else {
                vec![]
            },
        });
    }
    let series = WearSeries {
        description: "test".into(),
        end_of_life_leakage_ratio: 2.0,
        point: points,
    };
    let series = WearSeries::from_toml_str(&toml::to_string(&series).expect("toml"), "series.toml")
        .expect("parse");
    // the wear fit alone (the base recording list can be any: wear reads its own files)
    let (first, _) = emulate("flow", SHORT_FLOW, &Truth::default(), 1000.0, 7);
    let rep = replay_all(vec![first], &mp, 1000.0).expect("replay");
    let c = calibrate(
        &rep,
        &mp,
        &CalibrateOptions {
            fits: Some(vec![FitKind::Wear]),
            wear: Some((series.clone(), dir.clone())),
            ..Default::default()
        },
    )
    .expect("wear fit");
    let w = c.pump_wear.as_ref().expect("wear");
    eprintln!(
        "alpha {} +- {}, beta {} +- {}, L_ref {} +- {}",
        w.alpha,
        w.alpha_std_error,
        w.beta,
        w.beta_std_error,
        w.reference_life_h,
        w.reference_life_std_error
    );
    assert!(rel(w.alpha, alpha) < 0.15, "alpha {} vs {alpha}", w.alpha);
    assert!(rel(w.beta, beta) < 0.15, "beta {} vs {beta}", w.beta);
    assert!(
        rel(w.reference_life_h, lref) < 0.10,
        "L_ref {} vs {lref}",
        w.reference_life_h
    );
    assert_eq!(c.overrides.get("life.pump_alpha"), Some(&w.alpha));
    // too few recordings, or one operating condition only: named, with the data that fixes it
    let short = WearSeries {
        point: series.point[..3].to_vec(),
        ..series.clone()
    };
    let e = calibrate(
        &rep,
        &mp,
        &CalibrateOptions {
            fits: Some(vec![FitKind::Wear]),
            wear: Some((short, dir.clone())),
            ..Default::default()
        },
    )
    .expect_err("too few");
    assert!(e.to_string().contains("at least 5"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
