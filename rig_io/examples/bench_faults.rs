//! Fault-detection benchmark (issue 15; run by scripts/bench-faults.sh, not a test): each fault
//! kind at three magnitudes and several seeds on the monitoring duty (the flow-pressure
//! protocol repeated), on a plant variant, plus healthy runs: detection rate, isolation
//! accuracy (the first decision names the injected kind), median detection delay and false
//! alarms per hour. Prints a Markdown table.
//!
//! `bench_faults [SEEDS] [HEALTHY_HOURS] [VARIANT] [FAULT_RUN_S]`, `bench_faults cost`
use rig_io::emulator::{Emulator, Truth, DEFAULT_EPOCH_NS};
use rig_io::faults::{DetectorConfig, FaultDetector, FaultSpec, FaultSummary};
use rig_io::runner::{Runner, RunnerOptions};
use std::time::Instant;
use twin::duty::DutyCycle;
use twin::params::{estimate, Config};

fn duty(duration_s: f64) -> DutyCycle {
    let text = DutyCycle::builtin_toml("flow-pressure").expect("builtin");
    DutyCycle::from_toml_str(
        &format!("repeat_until_s = {duration_s}\n{text}"),
        "monitoring",
    )
    .expect("duty")
}

fn run(faults: &[String], variant: &str, seed: u64, duration_s: f64) -> FaultSummary {
    let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
    let mut truth = Truth::nominal();
    truth.sensors.seed = seed;
    truth.variant = rig_io::variant::Variant::named(variant).expect("variant");
    truth.faults = faults
        .iter()
        .map(|f| FaultSpec::parse(f).expect("spec"))
        .collect();
    let tp = truth.apply(&p, "t").expect("t");
    let mut em =
        Emulator::for_truth(&truth, &tp, vec![duty(duration_s)], DEFAULT_EPOCH_NS).expect("em");
    let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
    r.set_fault_detector(FaultDetector::new(DetectorConfig::default()).expect("det"));
    while let Some(e) = em.next_sample().expect("sample") {
        r.on_sample(&e.sample).expect("runner");
    }
    r.fault_detector().expect("det").summary()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Per-sample cost of the detector beside the twin: the same 120 s of samples (past the
/// warm-up, so every test runs) through the runner with and without it, best of 3.
fn cost() {
    let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
    let truth = Truth::nominal();
    let tp = truth.apply(&p, "t").expect("t");
    let mut em = Emulator::for_truth(&truth, &tp, vec![duty(120.0)], DEFAULT_EPOCH_NS).expect("em");
    let mut samples = Vec::new();
    while let Some(e) = em.next_sample().expect("sample") {
        samples.push(e.sample);
    }
    let cfg = DetectorConfig {
        warmup_s: 20.0,
        ..DetectorConfig::default()
    };
    let time = |with: bool| {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
            if with {
                r.set_fault_detector(FaultDetector::new(cfg).expect("det"));
            }
            let (mut pred, mut res) = Default::default();
            let t = Instant::now();
            for s in &samples {
                r.on_sample_into(s, &mut pred, &mut res).expect("runner");
            }
            best = best.min(t.elapsed().as_secs_f64() / samples.len() as f64);
        }
        best
    };
    let (without, with) = (time(false), time(true));
    println!(
        "per sample (1 kHz, {} samples, best of 3): twin {:.2} us, twin + detector {:.2} us: detector {:.3} us = {:.2} % of the twin's",
        samples.len(),
        without * 1e6,
        with * 1e6,
        (with - without) * 1e6,
        100.0 * (with - without) / without
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("cost") {
        cost();
        return;
    }
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let healthy_h: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let variant = args.get(3).cloned().unwrap_or_else(|| "default".into());
    let run_s: f64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(200.0);
    let start = 120.0;
    // (kind, three magnitudes, spec suffix): steps at 120 s; drift as a rate
    let kinds: [(&str, [&str; 3]); 12] = [
        ("pump.leakage", ["+5%", "+10%", "+20%"]),
        ("pump.friction", ["+10%", "+20%", "+40%"]),
        ("motor.kt", ["-3%", "-6%", "-12%"]),
        ("sensor.swash_angle.bias", ["2e-5", "5e-5", "2e-4"]),
        ("sensor.flow_a.bias", ["5e-7", "1e-6", "4e-6"]),
        ("sensor.flow_b.bias", ["5e-7", "1e-6", "4e-6"]),
        ("sensor.pressure_a.bias", ["1e5", "2e5", "5e5"]),
        ("sensor.pressure_b.bias", ["1e5", "2e5", "5e5"]),
        ("sensor.flow_a.drift", ["2e-8", "5e-8", "2e-7"]),
        ("sensor.swash_angle.stuck", ["", "", ""]),
        ("sensor.flow_a.stuck", ["", "", ""]),
        ("sensor.pressure_b.stuck", ["", "", ""]),
    ];
    println!("variant `{variant}`, {seeds} seeds, fault runs {run_s} s (faults at {start} s, detector warm-up 90 s, false-alarm rate 0.01 /h)\n");
    println!("| fault | magnitude | detected | isolated (kind) | isolated (component) | median delay s | estimate (median) |");
    println!("|---|---|---|---|---|---|---|");
    let wall = Instant::now();
    let (mut tot, mut det_all, mut iso_all) = (0u32, 0u32, 0u32);
    // BENCH_KINDS=a,b: only these kinds (to rerun part of the table)
    let only: Option<Vec<String>> = std::env::var("BENCH_KINDS")
        .ok()
        .map(|v| v.split(',').map(String::from).collect());
    for (kind, mags) in kinds {
        if only.as_ref().is_some_and(|o| !o.iter().any(|x| x == kind)) {
            continue;
        }
        let stuck = kind.ends_with(".stuck");
        for m in mags.iter().take(if stuck { 1 } else { 3 }) {
            let spec = if stuck {
                format!("{kind}@{start}")
            } else {
                format!("{kind}:{m}@{start}")
            };
            let (mut det, mut iso, mut comp) = (0, 0, 0);
            let (mut delays, mut ests) = (Vec::new(), Vec::new());
            for seed in 1..=seeds {
                let s = run(std::slice::from_ref(&spec), &variant, seed, run_s);
                // the first decision after the fault's start (earlier ones are false alarms)
                if let Some(d) = s.faults.iter().find(|d| d.detected_at_s >= start) {
                    det += 1;
                    delays.push(d.detected_at_s - start);
                    ests.push(d.estimate);
                    if d.isolated_as == kind {
                        iso += 1;
                    }
                    let c = |k: &str| {
                        k.rsplit_once('.')
                            .map_or(k.to_string(), |x| x.0.to_string())
                    };
                    if c(&d.isolated_as) == c(kind)
                        || (kind.starts_with("pump") || kind.starts_with("motor"))
                            && d.isolated_as == kind
                    {
                        comp += 1;
                    }
                }
            }
            tot += seeds as u32;
            det_all += det;
            iso_all += iso;
            println!(
                "| {kind} | {} | {det}/{seeds} | {iso}/{seeds} | {comp}/{seeds} | {:.1} | {:.3e} |",
                if stuck { "-" } else { m },
                median(&mut delays),
                median(&mut ests)
            );
        }
    }
    println!(
        "\nfault runs: detected {det_all}/{tot}, isolated (kind) {iso_all}/{tot}; {:.0} s wall",
        wall.elapsed().as_secs_f64()
    );
    // healthy hours: runs of one hour each (the warm-up excluded from the monitored time)
    let wall = Instant::now();
    if healthy_h <= 0.0 {
        return;
    }
    let runs = healthy_h.ceil().max(1.0) as u64;
    let each = healthy_h * 3600.0 / runs as f64;
    let (mut alarms, mut monitored_s) = (0usize, 0.0);
    for k in 0..runs {
        let s = run(&[], &variant, 1000 + k, each);
        alarms += s.faults.len();
        monitored_s += each - s.detector.warmup_s;
        for d in &s.faults {
            println!(
                "healthy run {k}: false alarm {} at {:.1} s",
                d.isolated_as, d.detected_at_s
            );
        }
    }
    println!(
        "healthy: {runs} runs, {:.2} h monitored (after the warm-ups), {alarms} false alarms ({:.3} per hour); {:.0} s wall",
        monitored_s / 3600.0,
        alarms as f64 / (monitored_s / 3600.0),
        wall.elapsed().as_secs_f64()
    );
}
