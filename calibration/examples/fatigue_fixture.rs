//! Regenerates `calibration/fixtures/ballscrew-fatigue.toml`, the synthetic ball-screw fatigue
//! campaign that `evdp demo` fits the S-N line to:
//! `cargo run --release -p calibration --example fatigue_fixture > calibration/fixtures/ballscrew-fatigue.toml`
//!
//! Truth: slope k = 3.6, N_ref = 2.0e6 revolutions at F_eq = Ca (the generated line is the ISO
//! k = 3, 1e6 rev), log-normal scatter sigma(log10 N) = 0.12. Constant-amplitude tests at six
//! load levels; block tests repeat the frequency-sweep sample's screw-force history (as the
//! refitted twin predicts it, the same history `evdp calibrate` counts) at two load factors.
use calibration::calibrate::{apply_overrides, calibrate, replay_all, CalibrateOptions};
use calibration::data::{replay_resampled, RigData};
use calibration::sn::spectrum;
use std::path::PathBuf;
use twin::life::BallScrewLife;
use twin::params::{estimate, Config};

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../recordings/samples");
    let data: Vec<RigData> = ["flow-angle", "flow-pressure", "frequency-sweep"]
        .iter()
        .map(|n| RigData::load(&dir.join(format!("{n}.mcap")), None).expect("sample"))
        .collect();
    let cfg = Config::from_toml_str(
        data[0].params_toml.as_deref().expect("params.toml"),
        "sample",
    )
    .expect("cfg");
    let mp = estimate(&cfg).expect("params");
    let rep = replay_all(data, &mp, 1000.0).expect("replay");
    let cal = calibrate(&rep, &mp, &CalibrateOptions::default()).expect("calibrate");
    let fitted = apply_overrides(&mp, &cal.overrides).expect("fitted");
    let sweep = rep
        .iter()
        .find(|r| r.data.name == "frequency-sweep")
        .expect("sweep");
    let pred = replay_resampled(&fitted, &sweep.data.samples, 1000.0, "sweep").expect("replay");
    let lever = mp.get("swash.lever_arm_m").expect("lever");
    let x: Vec<f64> = pred.swash_angle.iter().map(|a| lever * a.tan()).collect();
    let (ca, c0a, lead) = (
        mp.get("screw.ca_n").expect("ca"),
        mp.get("screw.c0a_n").expect("c0a"),
        mp.get("screw.lead_m").expect("lead"),
    );
    let bs = BallScrewLife::from_ratings(ca, c0a, lead);
    let (k, nref, sigma) = (3.6f64, 2.0e6f64, 0.12f64);
    let mut seed = 20221105u64;
    let mut uni = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let mut gauss = || (-2.0 * uni().ln()).sqrt() * (2.0 * std::f64::consts::PI * uni()).cos();
    println!("# Ball-screw fatigue campaign for `evdp demo` (SYNTHETIC: generated from a stated truth, not");
    println!(
        "# test data). Regenerate: cargo run --release -p calibration --example fatigue_fixture"
    );
    println!("# Truth: S-N slope k = {k}, N_ref = {nref:e} revolutions at F_eq = Ca = {ca} N, Goodman limit");
    println!("# C0a = {c0a} N, log-normal scatter sigma(log10 life) = {sigma}.");
    println!("description = \"synthetic fatigue campaign: k = {k}, N_ref = {nref:e} rev, sigma(log10) = {sigma}\"\n");
    let stroke = 0.003;
    for (i, amp) in [1500.0f64, 2000.0, 2500.0, 3000.0, 3500.0, 4200.0]
        .iter()
        .enumerate()
    {
        for mean in [0.0f64, 800.0] {
            let feq = amp / (1.0 - mean / c0a);
            let nrev = nref * (feq / ca).powf(-k) * 10f64.powf(sigma * gauss());
            let cycles = nrev / (2.0 * stroke / lead);
            println!("[[constant_amplitude]]  # level {}\namplitude_n = {amp:?}\nmean_n = {mean:?}\nstroke_m = {stroke:?}\ncycles_to_failure = {:.4e}\n", i + 1, cycles);
        }
    }
    for scale in [4.0f64, 6.0] {
        let s = spectrum("frequency-sweep", &pred.screw_force, &x, scale, &bs).expect("spectrum");
        let sum: f64 = s.terms.iter().map(|(feq, n)| n * (feq / ca).powf(k)).sum();
        let b = nref / sum * 10f64.powf(sigma * gauss());
        println!("[[block]]  # the frequency-sweep sample's screw-force history x {scale}: {} cycles, {:.1} revolutions per block\nrecording = \"frequency-sweep\"\nforce_scale = {scale:?}\nrepeats_to_failure = {b:.4e}\n", s.cycles, s.revolutions);
    }
}
