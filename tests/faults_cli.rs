//! End-to-end test of issue 15: `rig emulate --fault` injects a fault into the virtual rig, the
//! recording's truth.toml lists it, and `replay` detects and isolates it (summary `faults[]`
//! and `estimates`, FaultEvent messages on /evdp/twin/faults, the diagnostics status).

use recordings::reader::{read_all, ReadOptions};
use std::path::PathBuf;

fn evdp() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_evdp"))
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-faults-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

#[test]
fn fault_specs_are_checked_with_the_part_and_the_unit() {
    for (spec, want) in [
        ("pump.leakage:+60@120", "% sign is missing"),
        ("sensor.flow_a.bias:2%@60", "m^3/s"),
        ("sensor.flow_z.stuck@1", "unknown sensor `flow_z`"),
        ("motor.kt:-15%@-3", "START_S `-3`"),
    ] {
        let o = evdp()
            .args([
                "rig",
                "emulate",
                "--protocol",
                "flow-angle",
                "--duration",
                "0.1",
                "--fault",
                spec,
            ])
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{spec}: {err}");
        assert!(
            err.contains("--fault") && err.contains(want),
            "{spec}: {err}"
        );
    }
}

#[test]
fn an_emulated_leakage_fault_is_detected_and_isolated_by_replay() {
    let d = dir("leak");
    let duty = d.join("monitoring.toml");
    let text = String::from_utf8(
        evdp()
            .args(["duty", "flow-pressure"])
            .output()
            .expect("duty")
            .stdout,
    )
    .expect("utf8");
    std::fs::write(&duty, format!("repeat_until_s = 200.0\n{text}")).expect("duty file");
    let rec = d.join("leak.mcap");
    let o = evdp()
        .args(["rig", "emulate", "--truth", "nominal", "--duty"])
        .arg(&duty)
        .args(["--fault", "pump.leakage:+25%@120", "--quiet", "--record"])
        .arg(&rec)
        .output()
        .expect("emulate");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read_all(&rec, ReadOptions::default()).expect("read");
    let truth = r
        .attachments
        .iter()
        .find(|a| a.name == "truth.toml")
        .expect("truth.toml");
    let truth = String::from_utf8_lossy(&truth.data);
    assert!(
        truth.contains("[[faults]]") && truth.contains("pump.leakage:+25%@120"),
        "{truth}"
    );
    let (sum, out) = (d.join("s.json"), d.join("replay.mcap"));
    let o = evdp()
        .args(["replay", "--quiet", "--summary"])
        .arg(&sum)
        .arg("--record")
        .arg(&out)
        .arg(&rec)
        .output()
        .expect("replay");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sum).expect("summary")).expect("json");
    let f = &s["faults"][0];
    assert_eq!(f["isolated_as"], "pump.leakage", "{}", s["faults"]);
    let at = f["detected_at_s"].as_f64().expect("time");
    assert!((120.0..130.0).contains(&at), "{at}");
    let est = f["estimate"].as_f64().expect("estimate");
    assert!((est - 25.0).abs() < 4.0, "{est} %");
    assert_eq!(f["unit"], "%");
    assert!(f["statistic"].as_f64().expect("stat") > f["threshold"].as_f64().expect("h"));
    let e = &s["estimates"]["pump.leakage_coefficient_m3"];
    let ratio = e["final"].as_f64().expect("f") / e["initial"].as_f64().expect("i");
    assert!((ratio - 1.25).abs() < 0.04, "{e}");
    assert_eq!(e["unit"], "m^3");
    // the events as they happened: a FaultEvent and the diagnostics status
    let r = read_all(&out, ReadOptions::default()).expect("read replay");
    let ev: Vec<recordings::msgs::FaultEvent> = r
        .messages
        .iter()
        .filter(|m| &*m.topic == "/evdp/twin/faults")
        .map(|m| m.decode().expect("decode"))
        .collect();
    assert_eq!(ev.len(), s["faults"].as_array().expect("faults").len());
    assert_eq!(ev[0].isolated_as, "pump.leakage");
    let diag: Vec<recordings::msgs::Diagnostics> = r
        .messages
        .iter()
        .filter(|m| &*m.topic == "/evdp/twin/diagnostics")
        .map(|m| m.decode().expect("decode"))
        .collect();
    assert!(
        diag.iter()
            .any(|d| d.status.contains("fault: pump.leakage")),
        "no diagnostics status names the fault"
    );
    let _ = std::fs::remove_dir_all(&d);
}
