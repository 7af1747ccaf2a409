//! Fault injection in the virtual rig and the online detector (issue 15): each fault kind is
//! injected by the emulator (its own plant and sensor chain) and must be detected and isolated
//! by the detector beside the twin; the healthy run raises nothing.
use rig_io::emulator::{Emulator, Truth, DEFAULT_EPOCH_NS};
use rig_io::faults::{DetectorConfig, FaultDetector, FaultSpec, FaultSummary};
use rig_io::runner::{Runner, RunnerOptions};
use twin::duty::DutyCycle;
use twin::params::{estimate, Config};

/// The monitoring duty: the flow-pressure protocol (4 angles x 11 load pressures) repeated.
pub fn monitoring_duty(duration_s: f64) -> DutyCycle {
    let text = DutyCycle::builtin_toml("flow-pressure").expect("builtin");
    let text = format!("repeat_until_s = {duration_s}\n{text}");
    DutyCycle::from_toml_str(&text, "monitoring").expect("duty")
}

/// Emulate `duration_s` of monitoring with `faults` (nominal truth: the twin runs on the
/// plant's own parameters) and return the detector's summary.
pub fn run(faults: &[&str], variant: &str, seed: u64, duration_s: f64) -> FaultSummary {
    let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
    let mut truth = Truth::nominal();
    truth.sensors.seed = seed;
    truth.variant = rig_io::variant::Variant::named(variant).expect("variant");
    truth.faults = faults
        .iter()
        .map(|f| FaultSpec::parse(f).expect(f))
        .collect();
    let tp = truth.apply(&p, "t").expect("t");
    let mut em = Emulator::for_truth(
        &truth,
        &tp,
        vec![monitoring_duty(duration_s)],
        DEFAULT_EPOCH_NS,
    )
    .expect("em");
    let mut r = Runner::new(&p, RunnerOptions::default()).expect("runner");
    r.set_fault_detector(FaultDetector::new(DetectorConfig::default()).expect("det"));
    while let Some(e) = em.next_sample().expect("s") {
        r.on_sample(&e.sample).expect("runner");
    }
    r.fault_detector().expect("det").summary()
}

fn first(s: &FaultSummary) -> Option<&rig_io::faults::FaultDecision> {
    s.faults.first()
}

#[test]
fn healthy_monitoring_raises_no_fault() {
    let s = run(&[], "default", 3, 240.0);
    assert!(s.detector.armed, "armed after the warm-up");
    assert!(s.faults.is_empty(), "false alarms: {:?}", s.faults);
    // the threshold follows from the configured rate: ln(21 tests x 3600 blocks / 0.01)
    let h = (21.0f64 * 3600.0 / 0.01).ln();
    assert!((s.detector.cusum_threshold - h).abs() < 1e-9);
}

#[test]
fn a_leakage_step_is_detected_isolated_and_estimated() {
    let s = run(&["pump.leakage:+20%@120"], "default", 1, 220.0);
    let d = first(&s).expect("detected");
    assert_eq!(d.isolated_as, "pump.leakage", "{:?}", s.faults);
    assert!(d.detected_at_s >= 120.0 && d.detected_at_s < 130.0, "{d:?}");
    assert!((d.estimate - 20.0).abs() < 3.0, "estimate {} %", d.estimate);
    // the tracked coefficient moved by about +20 % from its baseline
    let e = &s.estimates["pump.leakage_coefficient_m3"];
    let r = e.final_ / e.initial - 1.0;
    assert!((r - 0.2).abs() < 0.03, "{e:?}");
}

#[test]
fn kt_loss_friction_growth_and_sensor_faults_are_isolated() {
    for (spec, want, magnitude) in [
        ("motor.kt:-10%@120", "motor.kt", -10.0),
        ("pump.friction:+30%@120", "pump.friction", 30.0),
        ("sensor.flow_b.bias:2e-6@120", "sensor.flow_b.bias", 2e-6),
        (
            "sensor.swash_angle.stuck@120",
            "sensor.swash_angle.stuck",
            f64::NAN,
        ),
    ] {
        let s = run(&[spec], "default", 2, 200.0);
        let d = first(&s).unwrap_or_else(|| panic!("{spec}: not detected"));
        assert_eq!(d.isolated_as, want, "{spec}: {:?}", s.faults);
        assert!(
            d.detected_at_s >= 120.0 && d.detected_at_s < 135.0,
            "{spec}: {d:?}"
        );
        if magnitude.is_finite() {
            assert!(
                (d.estimate - magnitude).abs() < 0.15 * magnitude.abs(),
                "{spec}: estimate {} {}",
                d.estimate,
                d.unit
            );
        }
    }
}

#[test]
fn sensor_faults_act_on_the_readings_only() {
    // the same seed with and without a flow bias: the readings differ by the bias (applied
    // before the noise and the 0.01 L/min quantisation), the plant and the other sensors not
    let p = estimate(&Config::preset("prototype").expect("p")).expect("e");
    let go = |faults: &[&str]| {
        let mut truth = Truth::nominal();
        truth.faults = faults
            .iter()
            .map(|f| FaultSpec::parse(f).expect(f))
            .collect();
        let tp = truth.apply(&p, "t").expect("t");
        let mut em =
            Emulator::for_truth(&truth, &tp, vec![monitoring_duty(44.0)], DEFAULT_EPOCH_NS)
                .expect("em");
        let mut v = Vec::new();
        while let Some(e) = em.next_sample().expect("s") {
            v.push(e.sample);
            if v.len() == 3000 {
                break;
            }
        }
        v
    };
    let a = go(&[]);
    let b = go(&["sensor.flow_a.bias:+1e-5@1", "sensor.pressure_b.stuck@2"]);
    assert_eq!(a.len(), b.len());
    let q = 0.01 / 60_000.0;
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        let t = (i + 1) as f64 * 1e-3;
        let want = if t >= 1.0 { 1e-5 } else { 0.0 };
        assert!(
            (y.flow_a - x.flow_a - want).abs() <= q * 1.01,
            "t = {t}: {} vs {}",
            y.flow_a,
            x.flow_a
        );
        assert_eq!(x.flow_b, y.flow_b);
        assert_eq!(x.shaft_torque, y.shaft_torque);
        if t < 2.0 - 1e-9 {
            assert_eq!(x.pressure_b, y.pressure_b);
        } else {
            assert_eq!(
                y.pressure_b, b[1998].pressure_b,
                "stuck at its last reading before 2 s"
            );
        }
    }
    // a parameter fault moves the plant: +100 % leakage lowers the delivered flow
    let c = go(&["pump.leakage:+100%@0"]);
    let (ma, mc) = (
        a[2500..]
            .iter()
            .map(|s| s.flow_a.max(s.flow_b))
            .sum::<f64>(),
        c[2500..]
            .iter()
            .map(|s| s.flow_a.max(s.flow_b))
            .sum::<f64>(),
    );
    assert!(mc < ma, "{mc} vs {ma}");
}

#[test]
fn truth_toml_lists_the_faults_and_reads_them_back() {
    let mut t = Truth::nominal();
    t.faults = vec![
        FaultSpec::parse("pump.leakage:+60%@120+300").expect("f"),
        FaultSpec::parse("sensor.swash_angle.stuck@90").expect("f"),
    ];
    let text = t.to_toml_string();
    assert!(
        text.contains("[[faults]]") && text.contains("pump.leakage:+60%@120+300"),
        "{text}"
    );
    let back = Truth::from_toml_str(&text, "truth.toml").expect("back");
    assert_eq!(back, t);
    let bad = text.replace("start_s = 120.0", "start_s = 121.0");
    let e = Truth::from_toml_str(&bad, "truth.toml")
        .expect_err("inconsistent")
        .to_string();
    assert!(
        e.contains("truth.toml") && e.contains("pump.leakage"),
        "{e}"
    );
}
