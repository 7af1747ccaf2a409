//! `evdp calibrate` on the bundled samples (issue 13 items 3-5): every pump parameter carries
//! `{value, std_error, ci95, ci_method, before, after}`; the pump block carries
//! `model_selection`, `correlation` and `lack_of_fit` (CONTRACT.md section 5).

mod common;

use common::{evdp, s};
use std::path::PathBuf;

#[test]
fn calibrate_summary_has_the_section_5_keys() {
    let samples = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("recordings/samples");
    let d = std::env::temp_dir().join(format!("evdp-fitform-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp");
    let (out, sum) = (d.join("fitted.toml"), d.join("summary.json"));
    let (fa, fp) = (
        samples.join("flow-angle.mcap"),
        samples.join("flow-pressure.mcap"),
    );
    let o = evdp(&[
        "calibrate",
        s(&fa),
        s(&fp),
        "--fit",
        "leakage,friction",
        "--out",
        s(&out),
        "--summary",
        s(&sum),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&sum).expect("summary")).expect("json");
    let p = &v["pump"];
    for c in ["leakage_coefficient_m3", "friction_coefficient_m3"] {
        let e = &p[c];
        for k in ["value", "std_error", "before", "after"] {
            assert!(e[k].is_number(), "pump.{c}.{k}");
        }
        let (lo, hi, x) = (
            e["ci95"][0].as_f64().expect("lo"),
            e["ci95"][1].as_f64().expect("hi"),
            e["value"].as_f64().expect("v"),
        );
        assert!(lo <= x && x <= hi && lo < hi, "{e}");
        assert_eq!(e["ci_method"], "bootstrap-blocks");
    }
    // the other fitted forms, same keys
    for (k, e) in p
        .as_object()
        .expect("pump")
        .iter()
        .filter(|(k, _)| k.contains('.'))
    {
        for f in ["value", "std_error", "before", "after"] {
            assert!(e[f].is_number(), "{k}.{f}");
        }
        assert!(e["ci95"].as_array().is_some_and(|a| a.len() == 2), "{k}");
    }
    let ms = &p["model_selection"];
    assert_eq!(ms["criterion"], "AICc");
    let chosen: Vec<&str> = ms["chosen"]
        .as_array()
        .expect("chosen")
        .iter()
        .filter_map(|x| x.as_str())
        .collect();
    assert!(
        chosen.contains(&"pump.leakage_coefficient_m3")
            && chosen.contains(&"pump.friction_coefficient_m3"),
        "{chosen:?}"
    );
    let cands = ms["candidates"].as_array().expect("candidates");
    assert!(
        cands.len() > 2
            && cands
                .iter()
                .all(|c| c["parameters"].is_array()
                    && (c["score"].is_number() || c["valid"] == false))
    );
    let names = p["correlation"]["names"].as_array().expect("names");
    let m = p["correlation"]["matrix"].as_array().expect("matrix");
    assert_eq!(names.len(), chosen.len());
    assert!(
        m.len() == names.len()
            && m.iter()
                .enumerate()
                .all(|(i, r)| r
                    .as_array()
                    .is_some_and(|r| r.len() == names.len()
                        && (r[i].as_f64().unwrap_or(0.0) - 1.0).abs() < 1e-9))
    );
    let l = &p["lack_of_fit"];
    assert!(
        l["flagged"].is_boolean()
            && l["p_value"].is_number()
            && l["pattern"].is_string()
            && l["message"].is_string(),
        "{l}"
    );
    // the emulator's plant has the twin's forms: adequate
    assert_eq!(l["flagged"], false, "{l}");
    // every overlay value is a fitted parameter the twin has
    let text = std::fs::read_to_string(&out).expect("overlay");
    assert!(
        !text.contains("flow.compressibility"),
        "diagnostics stay out of the overlay"
    );
    let _ = std::fs::remove_dir_all(&d);
}
