use super::*;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn assert_close(a: f64, b: f64, tol: f64, what: &str) {
    assert!(close(a, b, tol), "{what}: {a} != {b} (tol {tol})");
}

/// The ```toml block of the module doc comment.
fn doc_example() -> String {
    let src = include_str!("mod.rs");
    let mut out = String::new();
    let mut inside = false;
    for line in src.lines() {
        let Some(rest) = line.strip_prefix("//!") else {
            continue;
        };
        let rest = rest.strip_prefix(' ').unwrap_or(rest);
        if !inside && rest.trim() == "```toml" {
            inside = true;
            continue;
        }
        if inside && rest.trim() == "```" {
            break;
        }
        if inside {
            out.push_str(rest);
            out.push('\n');
        }
    }
    out
}

/// A small valid duty to mutate in the error tests.
const BASE: &str = r#"
name = "t"
label = "test"
initial_temperature_degc = 40
shaft_speed_rpm = 7000
boost_pressure_mpa = 0.5
ambient_temperature_degc = 40
load_pressure = [
  { kind = "constant", duration_s = 2, pressure_mpa = 28 },
  { kind = "constant", duration_s = 2, pressure_mpa = 10 },
]
angle = [
  { kind = "constant", duration_s = 1, angle_deg = 18 },
  { kind = "constant", duration_s = 1, angle_deg = 18 },
  { kind = "ramp", duration_s = 1, from_deg = 18, to_deg = 5 },
  { kind = "sine", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 },
]
"#;

fn err(text: &str) -> String {
    match DutyCycle::from_toml_str(text, "case.toml") {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message lacks `{p}`:\n{msg}");
    }
}

#[test]
fn base_case_is_valid() {
    let d = DutyCycle::from_toml_str(BASE, "case.toml").unwrap();
    assert_close(d.cycle_s(), 4.0, 1e-12, "cycle");
    assert_close(d.duration_s(), 4.0, 1e-12, "duration");
}

#[test]
fn every_builtin_loads_and_validates() {
    for &name in DutyCycle::builtin_names() {
        let d = DutyCycle::builtin(name).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(d.name(), name, "name key must equal the file stem");
        assert!(!d.label().is_empty());
        assert!(!d.description().is_empty(), "{name}: description");
        assert!(d.cycle_s() > 0.0 && d.duration_s() >= d.cycle_s());
        // Every built-in stays within the prototype's and the 37 kW design's 18 deg.
        d.validate_against(18.0 * DEG)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(d.validate_against(10.0 * DEG).is_err(), "{name}");
        assert!(DutyCycle::load(name).is_ok());
        // The name -> text table and the name list agree.
        assert!(DutyCycle::builtin_toml(name).is_some());
        // Windows lie within the cycle.
        for w in d.windows() {
            assert!(
                0.0 <= w.t0_s && w.t0_s < w.t1_s && w.t1_s <= d.cycle_s(),
                "{w:?}"
            );
        }
    }
}

#[test]
fn unknown_builtin_lists_valid_names() {
    let e = DutyCycle::builtin("nope").unwrap_err().to_string();
    has(
        &e,
        &["nope", "evdp37kw-reference", "sweep-8-20hz", "flow-angle"],
    );
    let e = DutyCycle::load("/nonexistent/dir/x.toml")
        .unwrap_err()
        .to_string();
    has(&e, &["/nonexistent/dir/x.toml", "evdp37kw-reference"]);
}

#[test]
fn load_reads_a_file() {
    let dir = std::env::temp_dir().join(format!("duty_test_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mine.toml");
    std::fs::write(&path, BASE).unwrap();
    let p = path.to_string_lossy().to_string();
    let d = DutyCycle::load(&p).unwrap();
    assert_eq!(d.origin(), p);
    std::fs::write(&path, BASE.replace("angle_deg = 18 }", "angle_deg = 95 }")).unwrap();
    let e = DutyCycle::load(&p).unwrap_err().to_string();
    has(&e, &[&p, "angle[0].angle_deg", "95"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reference_samples() {
    let d = DutyCycle::builtin("evdp37kw-reference").unwrap();
    assert_eq!(d.label(), "reconstruction from seed clues");
    assert_close(d.cycle_s(), 10.0, 1e-12, "cycle");
    assert_close(d.duration_s(), 1800.0, 1e-12, "duration");
    assert_close(d.initial_temperature_k(), 343.15, 1e-9, "T0");
    assert!(!d.hold_temperatures());
    let w = 7000.0 * 2.0 * PI / 60.0;
    let check = |t: f64, ang_deg: f64, p_mpa: f64| {
        let s = d.sample(t);
        assert_close(
            s.angle_cmd_rad,
            ang_deg * DEG,
            1e-12,
            &format!("angle at {t}"),
        );
        assert_close(
            s.load_pressure_pa,
            p_mpa * 1e6,
            1e-3,
            &format!("load at {t}"),
        );
        assert_close(s.boost_pressure_pa, 0.5e6, 1e-6, "boost");
        assert_close(s.shaft_speed_rad_s, w, 1e-9, "speed");
        assert_close(s.ambient_k, 343.15, 1e-9, "ambient");
    };
    check(0.0, 18.0, 28.0);
    check(1.0, 18.0, 28.0);
    // square 0 +- 4 at 5 Hz from 2 s (MODEL.md 5, revised), unloaded at 1 MPa: high (4) for
    // 2.0-2.1, low (-4) for 2.1-2.2 ...
    check(2.05, 4.0, 1.0);
    check(2.15, -4.0, 1.0);
    check(2.5, -4.0, 1.0); // 2.5 s is an edge: it belongs to the low half that starts there
    check(2.55, -4.0, 1.0);
    check(2.65, 4.0, 1.0);
    check(5.0, 5.4, 10.0);
    check(9.999, 5.4, 10.0);
    // cycle wrap: 1001 s = cycle 100 + 1 s
    check(1001.0, 18.0, 28.0);
    check(1002.15, -4.0, 1.0);
    check(1795.0, 5.4, 10.0);
    // end of the run: the last value of the last cycle; beyond it: held
    check(1800.0, 5.4, 10.0);
    check(5000.0, 5.4, 10.0);
    check(-1.0, 18.0, 28.0);
    check(f64::NAN, 18.0, 28.0);
    assert_close(d.max_abs_angle_rad(), 18.0 * DEG, 1e-15, "max angle");
}

#[test]
fn reference_windows() {
    let d = DutyCycle::builtin("evdp37kw-reference").unwrap();
    let names: Vec<&str> = d.window_names().collect();
    assert_eq!(names, ["full_load", "part_load", "settled"]);
    assert!(d.in_window("full_load", 1.0));
    assert!(d.in_window("full_load", 0.5));
    assert!(!d.in_window("full_load", 2.0));
    assert!(!d.in_window("full_load", 0.4));
    assert!(d.in_window("part_load", 4.0));
    assert!(!d.in_window("part_load", 3.99));
    assert!(d.in_window("settled", 1.0) && d.in_window("settled", 7.0));
    assert!(!d.in_window("settled", 2.5) && !d.in_window("settled", 3.5));
    // every cycle
    assert!(d.in_window("full_load", 1791.0) && d.in_window("part_load", 1009.0));
    assert!(!d.in_window("full_load", 1802.0) && !d.in_window("full_load", -9.0));
    assert!(!d.in_window("no_such", 1.0));
    let sp = d.set_points();
    assert_eq!(sp.len(), 2, "{sp:?}");
    assert_close(sp[0].t_end_s, 2.0, 1e-12, "sp0 end");
    assert_close(sp[1].t_start_s, 3.0, 1e-12, "sp1 start");
    assert_close(sp[1].load_pressure_pa, 10e6, 1e-6, "sp1 p");
    assert!(d.stepped_sine().is_none());
}

#[test]
fn sweep_frequency_table() {
    let d = DutyCycle::builtin("sweep-8-20hz").unwrap();
    assert!(d.hold_temperatures());
    let info = d.stepped_sine().unwrap();
    assert_close(info.mean_rad, 9.0 * DEG, 1e-15, "mean");
    assert_close(info.amplitude_rad, 2.5 * DEG, 1e-15, "amp");
    let f: Vec<f64> = info.frequencies.iter().map(|s| s.freq_hz).collect();
    assert_eq!(f, [8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]);
    let mut t = 0.3; // lead-in
    for s in &info.frequencies {
        assert_close(s.t_start_s, t, 1e-12, "start");
        assert_close(s.settle_end_s, t + 3.0 / s.freq_hz, 1e-12, "settle end");
        assert_close(s.t_end_s, t + 13.0 / s.freq_hz, 1e-12, "end");
        assert_eq!((s.settle_periods, s.estimate_periods), (3, 10));
        // starts at the mean, quarter period later at mean + amplitude
        assert_close(
            d.sample(s.t_start_s).angle_cmd_rad,
            9.0 * DEG,
            1e-12,
            "at start",
        );
        let q = s.t_start_s + 0.25 / s.freq_hz;
        assert_close(d.sample(q).angle_cmd_rad, 11.5 * DEG, 1e-9, "quarter");
        t = s.t_end_s;
    }
    let expect: f64 = 0.3
        + [8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]
            .iter()
            .map(|f| 13.0 / f)
            .sum::<f64>();
    assert_close(d.cycle_s(), expect, 1e-12, "cycle");
    assert_close(d.duration_s(), expect, 1e-12, "duration");
    let s = d.sample(0.1);
    assert_close(s.angle_cmd_rad, 9.0 * DEG, 1e-15, "lead-in");
    assert_close(s.load_pressure_pa, 28e6, 1e-6, "load");
    assert_close(s.ambient_k, 343.15, 1e-9, "ambient");
    assert_close(d.initial_temperature_k(), 343.15, 1e-9, "T0");
}

#[test]
fn flow_angle_protocol() {
    let d = DutyCycle::builtin("flow-angle").unwrap();
    let sp = d.set_points();
    let angles: Vec<f64> = sp
        .iter()
        .map(|s| (s.angle_cmd_rad / DEG * 10.0).round() / 10.0)
        .collect();
    assert_eq!(
        angles,
        [-18.0, -15.0, -12.0, -10.0, -8.0, -5.0, -2.5, 2.5, 5.0, 8.0, 10.0, 12.0, 15.0, 18.0]
    );
    for s in &sp {
        assert_close(s.load_pressure_pa, 3.5e6, 1e-6, "p");
        assert_close(s.t_end_s - s.t_start_s, 1.5, 1e-9, "dwell");
    }
    assert_close(d.cycle_s(), 21.0, 1e-9, "cycle");
    assert_close(d.initial_temperature_k(), 313.15, 1e-9, "T0");
    assert_close(d.sample(0.0).ambient_k, 313.15, 1e-9, "ambient");
    // settled = last 60 % of each dwell
    let settled: Vec<&Window> = d.windows().iter().filter(|w| w.name == "settled").collect();
    assert_eq!(settled.len(), 14);
    assert_close(settled[0].t0_s, 0.6, 1e-12, "w0");
    assert_close(settled[0].t1_s, 1.5, 1e-12, "w0");
    assert!(!d.in_window("settled", 0.5) && d.in_window("settled", 0.7));
    assert!(!d.in_window("settled", 1.6) && d.in_window("settled", 2.2));
}

#[test]
fn flow_pressure_protocol() {
    let d = DutyCycle::builtin("flow-pressure").unwrap();
    let sp = d.set_points();
    assert_eq!(sp.len(), 44);
    let pressures = [
        3.3, 5.0, 8.0, 10.0, 13.0, 15.0, 17.0, 18.0, 19.0, 20.0, 21.0,
    ];
    for (i, s) in sp.iter().enumerate() {
        let a = [2.5, 5.0, 8.0, 18.0][i / 11];
        assert_close(s.angle_cmd_rad, a * DEG, 1e-12, "angle");
        assert_close(s.load_pressure_pa, pressures[i % 11] * 1e6, 1e-6, "p");
        assert_close(s.t_start_s, i as f64, 1e-9, "start");
        assert_close(s.t_end_s, i as f64 + 1.0, 1e-9, "end");
    }
    assert_close(d.cycle_s(), 44.0, 1e-9, "cycle");
    assert_eq!(
        d.windows().iter().filter(|w| w.name == "settled").count(),
        44
    );
}

#[test]
fn frequency_sweep_protocol() {
    let d = DutyCycle::builtin("frequency-sweep").unwrap();
    let info = d.stepped_sine().unwrap();
    let f: Vec<f64> = info.frequencies.iter().map(|s| s.freq_hz).collect();
    assert_eq!(f.len(), 15);
    assert_eq!(f[0], 0.02);
    assert_eq!(f[14], 20.5);
    for w in f.windows(2) {
        let r = w[1] / w[0];
        assert!(r > 1.55 && r < 1.75, "not log-spaced: {w:?}");
    }
    for s in &info.frequencies {
        let (settle, est) = (s.settle_periods, s.estimate_periods);
        if s.freq_hz >= 1.0 {
            assert_eq!((settle, est), (3, 10));
        } else if s.freq_hz >= 0.1 {
            assert_eq!((settle, est), (1, 2));
        } else {
            assert_eq!((settle, est), (0, 1));
        }
        assert_close(
            s.t_end_s - s.t_start_s,
            f64::from(settle + est) / s.freq_hz,
            1e-9,
            "len",
        );
        assert_close(s.amplitude_rad, 2.5 * DEG, 1e-15, "amp");
        assert_close(s.mean_rad, 9.0 * DEG, 1e-15, "mean");
    }
    assert!(d.duration_s() < 250.0, "{}", d.duration_s());
    assert_close(d.sample(1.0).load_pressure_pa, 3.5e6, 1e-6, "p");
    // contiguous
    for w in info.frequencies.windows(2) {
        assert_close(w[0].t_end_s, w[1].t_start_s, 1e-12, "contiguous");
    }
}

#[test]
fn doc_example_parses() {
    let text = doc_example();
    assert!(text.contains("stepped_sine"), "example not found");
    let d = DutyCycle::from_toml_str(&text, "doc example").unwrap_or_else(|e| panic!("{e}"));
    assert_close(d.cycle_s(), 13.95, 1e-9, "cycle");
    assert_close(d.duration_s(), 60.0, 1e-12, "duration");
    // ramp 9 -> 18 over 1..2 s
    assert_close(d.sample(1.5).angle_cmd_rad, 13.5 * DEG, 1e-12, "ramp");
    // sine 9 +- 2.5 at 2 Hz from 2 s: quarter period at 2.125 s
    assert_close(d.sample(2.125).angle_cmd_rad, 11.5 * DEG, 1e-9, "sine");
    // square from 4 s: high
    assert_close(d.sample(4.01).angle_cmd_rad, 18.0 * DEG, 1e-12, "square");
    // swept sine starts at the mean
    assert_close(d.sample(5.0).angle_cmd_rad, 9.0 * DEG, 1e-12, "chirp");
    // steps 2.5, 5, 8 from 9 s
    assert_close(d.sample(10.5).angle_cmd_rad, 5.0 * DEG, 1e-12, "steps");
    // load: ramp 28 -> 10 over 8.95..9.95, steps 10 | 15
    assert_close(d.sample(9.45).load_pressure_pa, 19e6, 1e-3, "load ramp");
    assert_close(d.sample(12.5).load_pressure_pa, 15e6, 1e-6, "load steps");
    // ambient ramp 40 -> 45 over the cycle
    assert_close(d.sample(13.95 / 2.0).ambient_k, 315.65, 1e-9, "ambient");
    // cycle wrap into the second cycle
    assert_close(
        d.sample(13.95 + 1.5).angle_cmd_rad,
        13.5 * DEG,
        1e-9,
        "wrap",
    );
    assert_eq!(d.assumptions(), ["boost pressure 0.5 MPa"]);
    let info = d.stepped_sine().unwrap();
    assert_eq!(info.frequencies.len(), 2);
    assert_close(info.frequencies[0].t_start_s, 12.0, 1e-9, "ss start");
    // set points: [0,1) 9 deg @28, steps [9,10) [10,11) [11,12) @ 28 / 28 / 10 MPa
    let sp = d.set_points();
    assert_eq!(sp.len(), 5, "{sp:?}");
    assert!(d.in_window("full_load", 0.7));
    assert!(d.in_window("settled", 0.7) && !d.in_window("settled", 0.3));
    // the summary serialises
    let json = serde_json::to_string(&d.summary()).unwrap();
    assert!(json.contains("\"cycle_s\""));
    let json = serde_json::to_string(&d.sample(1.0)).unwrap();
    assert!(json.contains("angle_cmd_rad"));
    // array-of-tables syntax is the same format
    let alt = text.replace(
        "ambient_temperature = [\n  { kind = \"ramp\", duration_s = 13.95, from_degc = 40.0, to_degc = 45.0 },\n]",
        "[[ambient_temperature]]\nkind = \"ramp\"\nduration_s = 13.95\nfrom_degc = 40.0\nto_degc = 45.0",
    );
    assert_ne!(alt, text);
    // [[...]] tables must come after the top-level keys: move that block to the end
    let (head, tail) = alt.split_once("[[ambient_temperature]]").unwrap();
    let (block, rest) = tail.split_once("\nwindows").unwrap();
    let moved = format!("{head}windows{rest}\n[[ambient_temperature]]{block}\n");
    let d2 = DutyCycle::from_toml_str(&moved, "alt").unwrap_or_else(|e| panic!("{e}\n{moved}"));
    assert_eq!(d2.sample(3.3), d.sample(3.3));
}

// ----- bad input -----

#[test]
fn unknown_key() {
    let e = err(&BASE.replace(
        "angle_deg = 18 },\n  { kind = \"ramp\"",
        "angle_deg = 18, speed = 3 },\n  { kind = \"ramp\"",
    ));
    has(
        &e,
        &["case.toml", "angle[1]", "unknown field `speed`", "line"],
    );
    let e = err(&format!("bogus_key = 1\n{BASE}"));
    has(&e, &["case.toml", "unknown field `bogus_key`", "line 1"]);
    let e = err(&format!(
        "{BASE}windows = [{{ name = \"a\", t0_s = 0, t1_s = 1, t2_s = 3 }}]\n"
    ));
    has(&e, &["windows[0]", "unknown field `t2_s`"]);
    let e = err(&BASE.replace("kind = \"ramp\"", "kind = \"rampe\""));
    has(&e, &["angle[2]", "unknown variant `rampe`"]);
}

#[test]
fn missing_key() {
    let e = err(&BASE.replace("label = \"test\"\n", ""));
    has(&e, &["case.toml", "missing field `label`"]);
    let e = err(&BASE.replace(
        "{ kind = \"ramp\", duration_s = 1, from_deg = 18",
        "{ kind = \"ramp\", duration_s = 1",
    ));
    has(&e, &["case.toml", "angle[2]", "missing field `from_deg`"]);
    let e = err(&BASE.replace("shaft_speed_rpm = 7000\n", ""));
    has(
        &e,
        &[
            "case.toml",
            "shaft_speed",
            "missing channel",
            "shaft_speed_rpm",
        ],
    );
    let e = err(&BASE.replace(
        "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"ramp\"",
        "{ angle_deg = 18 },\n  { kind = \"ramp\"",
    ));
    has(&e, &["angle[1]", "missing field `kind`"]);
}

#[test]
fn bad_durations() {
    let ramp = "{ kind = \"ramp\", duration_s = 1,";
    for (bad, shown) in [
        ("-1", "-1"),
        ("0", "0"),
        ("nan", "NaN"),
        ("inf", "inf"),
        ("-inf", "-inf"),
    ] {
        let e = err(&BASE.replace(ramp, &format!("{{ kind = \"ramp\", duration_s = {bad},")));
        has(
            &e,
            &[
                "case.toml",
                &format!("angle[2].duration_s = {shown} s: must be"),
                "> 0 s",
            ],
        );
    }
    let e = err(&BASE.replace(ramp, "{ kind = \"ramp\", duration_s = -1,"));
    has(
        &e,
        &["case.toml: angle[2].duration_s = -1 s: must be > 0 s and <= 3600 s (line 15)"],
    );
    let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = 10, duration_s = 3 }"));
    has(&e, &["case.toml", "duplicate key", "line"]);
    // dwell
    let steps = BASE.replace(
        "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"constant\", duration_s = 1, angle_deg = 18 },",
        "{ kind = \"steps\", levels_deg = [1, 2], dwell_s = [1, -1] },",
    );
    has(&err(&steps), &["angle[0].dwell_s[1] = -1 s", "> 0 s"]);
    let steps2 = steps.replace("dwell_s = [1, -1]", "dwell_s = [1, 1, 1]");
    has(
        &err(&steps2),
        &["angle[0].dwell_s", "3 entries", "2 levels"],
    );
    let steps3 = steps.replace("dwell_s = [1, -1]", "dwell_s = 1");
    assert!(DutyCycle::from_toml_str(&steps3, "x").is_ok());
    let steps4 = steps.replace("dwell_s = [1, -1]", "dwell_s = \"1\"");
    has(&err(&steps4), &["angle[0]", "invalid type"]);
    let e = err(&format!("repeat_until_s = 2\n{BASE}"));
    has(&e, &["repeat_until_s = 2 s", ">= one cycle (4 s"]);
    let e = err(&format!("repeat_until_s = -2\n{BASE}"));
    has(&e, &["repeat_until_s = -2 s", "> 0 s"]);
}

#[test]
fn bad_pressure_speed_temperature() {
    let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = -3 }"));
    has(
        &e,
        &[
            "case.toml",
            "load_pressure[1].pressure_mpa = -3 MPa",
            ">= 0 MPa",
        ],
    );
    let e = err(&BASE.replace("boost_pressure_mpa = 0.5", "boost_pressure_mpa = -0.5"));
    has(&e, &["boost_pressure_mpa = -0.5 MPa", ">= 0 MPa"]);
    let e = err(&BASE.replace("pressure_mpa = 10 }", "pressure_mpa = 280 }"));
    has(
        &e,
        &["load_pressure[1].pressure_mpa = 280 MPa", "<= 100 MPa"],
    );
    let e = err(&BASE.replace("shaft_speed_rpm = 7000", "shaft_speed_rpm = -7000"));
    has(&e, &["shaft_speed_rpm = -7000 rpm", ">= 0 rpm"]);
    let e = err(&BASE.replace(
        "ambient_temperature_degc = 40",
        "ambient_temperature_degc = 343",
    ));
    has(&e, &["ambient_temperature_degc = 343 degC", "<= 300 degC"]);
    let e = err(&BASE.replace(
        "initial_temperature_degc = 40",
        "initial_temperature_degc = nan",
    ));
    has(&e, &["initial_temperature_degc = NaN degC", "finite"]);
    let e = err(&BASE.replace("shaft_speed_rpm = 7000", "shaft_speed_rpm = 7000\nshaft_speed = [{ kind = \"constant\", duration_s = 4, speed_rpm = 7000 }]"));
    has(&e, &["shaft_speed", "given twice"]);
}

#[test]
fn bad_frequency() {
    for bad in ["0", "-5", "nan", "20000"] {
        let e = err(&BASE.replace("freq_hz = 5", &format!("freq_hz = {bad}")));
        has(
            &e,
            &["case.toml", "angle[3].freq_hz = ", " Hz: must be", "> 0 Hz"],
        );
    }
    let e = err(&BASE.replace("freq_hz = 5", "freq_hz = -5"));
    has(&e, &["angle[3].freq_hz = -5 Hz"]);
    let ss = BASE.replace(
        "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
        "{ kind = \"stepped_sine\", mean_deg = 9, amplitude_deg = 2.5, freq_hz = [5, 0], settle_periods = 1, estimate_periods = 4 }",
    );
    has(&err(&ss), &["angle[3].freq_hz[1] = 0 Hz", "> 0 Hz"]);
    let ss0 = ss.replace("freq_hz = [5, 0]", "freq_hz = []");
    has(&err(&ss0), &["angle[3].freq_hz", "empty"]);
    let ss1 = ss
        .replace("freq_hz = [5, 0]", "freq_hz = [5]")
        .replace("estimate_periods = 4", "estimate_periods = 0");
    has(&err(&ss1), &["angle[3].estimate_periods = 0", ">= 1"]);
    let ss2 = ss.replace("settle_periods = 1", "settle_periods = -1");
    has(&err(&ss2), &["angle[3]", "-1", "u32"]);
    // stepped sine 1 + 4 periods at 5 Hz = 1 s: the base case's length again
    let ok = ss.replace("freq_hz = [5, 0]", "freq_hz = [5]");
    assert!(DutyCycle::from_toml_str(&ok, "x").is_ok());
    let chirp = BASE.replace(
        "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
        "{ kind = \"swept_sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, f0_hz = 0, f1_hz = 5, law = \"log\" }",
    );
    has(&err(&chirp), &["angle[3].f0_hz = 0 Hz", "> 0 Hz"]);
    has(
        &err(&chirp.replace("\"log\"", "\"cubic\"")),
        &["angle[3]", "unknown variant `cubic`"],
    );
}

#[test]
fn bad_angle() {
    let e = err(&BASE.replace("from_deg = 18", "from_deg = 95"));
    has(
        &e,
        &[
            "case.toml",
            "angle[2].from_deg = 95 deg",
            ">= -89 deg and <= 89 deg",
        ],
    );
    let e = err(&BASE.replace("from_deg = 18", "from_deg = -90"));
    has(&e, &["angle[2].from_deg = -90 deg"]);
    let e = err(&BASE.replace(
        "mean_deg = 9, amplitude_deg = 2.5",
        "mean_deg = 88, amplitude_deg = 2.5",
    ));
    has(
        &e,
        &[
            "angle[3].amplitude_deg = 2.5 deg",
            "|mean_deg| + amplitude_deg <= 89 deg",
        ],
    );
    let e = err(&BASE.replace("amplitude_deg = 2.5", "amplitude_deg = -2.5"));
    has(&e, &["angle[3].amplitude_deg = -2.5 deg", ">= 0 deg"]);
    // against a pump's own limit
    let d = DutyCycle::from_toml_str(BASE, "case.toml").unwrap();
    d.validate_against(18.0 * DEG).unwrap();
    let e = d.validate_against(15.0 * DEG).unwrap_err().to_string();
    has(
        &e,
        &[
            "case.toml",
            "angle[0]",
            "constant",
            "18 deg",
            "15",
            "line 13",
        ],
    );
    let e = d.validate_against(f64::NAN).unwrap_err().to_string();
    has(&e, &["max_angle_rad", "NaN"]);
    let steps = BASE.replace(
        "{ kind = \"constant\", duration_s = 1, angle_deg = 18 },\n  { kind = \"constant\", duration_s = 1, angle_deg = 18 },",
        "{ kind = \"steps\", levels_deg = [1, 17], dwell_s = 1 },",
    );
    let d = DutyCycle::from_toml_str(&steps, "s.toml").unwrap();
    let e = d.validate_against(16.0 * DEG).unwrap_err().to_string();
    has(&e, &["angle[0].levels_deg[1]", "steps"]);
}

#[test]
fn unequal_and_empty_channels() {
    let e = err(&BASE.replace(
        "duration_s = 2, pressure_mpa = 10",
        "duration_s = 3, pressure_mpa = 10",
    ));
    has(
        &e,
        &[
            "case.toml",
            "load_pressure",
            "5 s",
            "4 s",
            "whole cycle",
            "1e-6 s",
        ],
    );
    let e = err(&BASE.replace(
        "duration_s = 2, pressure_mpa = 10",
        "duration_s = 1.5, pressure_mpa = 10",
    ));
    has(&e, &["load_pressure", "3.5 s"]);
    let (head, _) = BASE.split_once("angle = [").unwrap();
    let e = err(&format!("{head}angle = []\n"));
    has(&e, &["case.toml", "angle = []", "empty"]);
    let e = err(&BASE.replace(
        "load_pressure = [\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 10 },\n]",
        "load_pressure = []",
    ));
    has(&e, &["load_pressure = []", "empty"]);
    let e = err(&BASE.replace(
        "load_pressure = [\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },",
        "load_pressure = [\n  { kind = \"steps\", levels_mpa = [], dwell_s = 1 },\n  { kind = \"constant\", duration_s = 2, pressure_mpa = 28 },",
    ));
    has(&e, &["load_pressure[0].levels_mpa", "empty"]);
    let e = err(&BASE.replace("load_pressure = [\n", "load_pressure = [\n  3,\n"));
    has(&e, &["load_pressure[0]", "must be a table"]);
}

#[test]
fn bad_windows() {
    let w = |s: &str| err(&format!("{BASE}windows = [{s}]\n"));
    has(
        &w("{ name = \"a\", t0_s = 1, t1_s = 0.5 }"),
        &["windows[0].t1_s = 0.5 s", "> 1 s"],
    );
    has(
        &w("{ name = \"a\", t0_s = -1, t1_s = 0.5 }"),
        &["windows[0].t0_s = -1 s", ">= 0 s"],
    );
    has(
        &w("{ name = \"a\", t0_s = 1, t1_s = 9 }"),
        &["windows[0].t1_s = 9 s", "<= 4"],
    );
    has(
        &w("{ name = \"\", t0_s = 1, t1_s = 2 }"),
        &["windows[0].name", "empty"],
    );
    has(
        &w("{ t0_s = 1, t1_s = 2 }"),
        &["windows[0]", "missing field `name`"],
    );
    let e = err(&format!(
        "{BASE}set_point_windows = {{ name = \"settled\", discard_fraction = 1.5 }}\n"
    ));
    has(&e, &["set_point_windows.discard_fraction = 1.5", "< 1"]);
    let d = DutyCycle::from_toml_str(
        &format!("{BASE}set_point_windows = {{ name = \"settled\", discard_fraction = 0.5 }}\n"),
        "x",
    )
    .unwrap();
    // two equal constant segments merge into one set point 0..2 s
    let sp = d.set_points();
    assert_eq!(sp.len(), 1, "{sp:?}");
    assert_close(sp[0].t_end_s, 2.0, 1e-12, "merged");
    assert!(d.in_window("settled", 1.5) && !d.in_window("settled", 0.9));
}

#[test]
fn garbage_is_an_error_not_a_panic() {
    for text in [
        "",
        "=",
        "name = 3",
        "[[angle]]\n[[angle]]",
        "angle = 5",
        "\u{0}",
        "name = \"x\"\nlabel = \"y\"\n",
    ] {
        assert!(DutyCycle::from_toml_str(text, "g").is_err(), "{text:?}");
    }
}

#[test]
fn square_and_chirp_shapes() {
    // linear chirp 1 -> 3 Hz over 1 s: phase(1 s) = 2 pi (1 + 1) = 4 pi -> back at the mean
    let text = BASE.replace(
        "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
        "{ kind = \"swept_sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, f0_hz = 1, f1_hz = 3, law = \"linear\" }",
    );
    let d = DutyCycle::from_toml_str(&text, "c").unwrap();
    assert_close(d.sample(3.0).angle_cmd_rad, 9.0 * DEG, 1e-12, "chirp start");
    assert_close(d.sample(4.0).angle_cmd_rad, 9.0 * DEG, 1e-9, "chirp end");
    // at tau = 0.5: phase = 2 pi (0.5 + 0.25) = 1.5 pi -> mean - amp
    assert_close(d.sample(3.5).angle_cmd_rad, 6.5 * DEG, 1e-9, "chirp mid");
    // log chirp 1 -> e Hz over 1 s: phase(tau) = 2 pi (e^tau - 1)
    let text = text.replace(
        "f1_hz = 3, law = \"linear\"",
        &format!("f1_hz = {}, law = \"log\"", std::f64::consts::E),
    );
    let d = DutyCycle::from_toml_str(&text, "c").unwrap();
    let tau: f64 = 0.3;
    let expect = 9.0 * DEG + 2.5 * DEG * (2.0 * PI * (tau.exp() - 1.0)).sin();
    assert_close(d.sample(3.0 + tau).angle_cmd_rad, expect, 1e-9, "log chirp");
    // a log chirp with f0 == f1 is a sine
    let text = text.replace(&format!("f1_hz = {}", std::f64::consts::E), "f1_hz = 1");
    let d = DutyCycle::from_toml_str(&text, "c").unwrap();
    let expect = 9.0 * DEG + 2.5 * DEG * (2.0 * PI * tau).sin();
    assert_close(
        d.sample(3.0 + tau).angle_cmd_rad,
        expect,
        1e-12,
        "flat log chirp",
    );
    // square with a 180 deg phase starts low
    let text = BASE.replace(
        "{ kind = \"sine\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5 }",
        "{ kind = \"square\", duration_s = 1, mean_deg = 9, amplitude_deg = 2.5, freq_hz = 5, phase_deg = 180 }",
    );
    let d = DutyCycle::from_toml_str(&text, "c").unwrap();
    assert_close(d.sample(3.01).angle_cmd_rad, 6.5 * DEG, 1e-12, "square low");
    assert_close(
        d.sample(3.11).angle_cmd_rad,
        11.5 * DEG,
        1e-12,
        "square high",
    );
}

#[test]
fn sample_is_fast() {
    // A rough guard against an accidental O(n) or allocating lookup: 1e6 samples of the
    // 44-segment protocol must take well under a second even in a debug build.
    let d = DutyCycle::builtin("flow-pressure").unwrap();
    let n = 1_000_000;
    let dt = d.duration_s() / n as f64;
    let start = std::time::Instant::now();
    let mut acc = 0.0;
    for i in 0..n {
        acc += d.sample(i as f64 * dt).load_pressure_pa;
    }
    assert!(acc.is_finite());
    assert!(start.elapsed().as_secs_f64() < 5.0, "{:?}", start.elapsed());
}

// -----------------------------------------------------------------------------------
// DutyCursor: bit-identical to the reference lookups
// -----------------------------------------------------------------------------------

/// Every duty the cursor tests walk: the built-ins, the doc example and the base case.
fn cursor_duties() -> Vec<DutyCycle> {
    let mut v: Vec<DutyCycle> = BUILTIN_NAMES
        .iter()
        .map(|n| DutyCycle::builtin(n).unwrap())
        .collect();
    v.push(DutyCycle::from_toml_str(&doc_example(), "doc").unwrap());
    // a 13.95 s cycle repeated often: just below some (n + 1) * cycle, t / cycle
    // rounds up to n + 1 (the first such n is 8)
    let long = doc_example().replace("repeat_until_s = 60.0", "repeat_until_s = 2000.0");
    assert_ne!(long, doc_example());
    v.push(DutyCycle::from_toml_str(&long, "doc-long").unwrap());
    v.push(DutyCycle::from_toml_str(BASE, "base").unwrap());
    v
}

/// `x` moved by `n` ulps (up for n > 0).
fn ulps(mut x: f64, n: i32) -> f64 {
    for _ in 0..n.unsigned_abs() {
        x = if n > 0 { x.next_up() } else { x.next_down() };
    }
    x
}

/// Cycle times where some answer changes: every piece start and end of every channel,
/// every window edge, 0 and the cycle length.
fn cycle_boundaries(d: &DutyCycle) -> Vec<f64> {
    let mut b = vec![0.0, d.cycle_s()];
    for tr in d.tracks() {
        for p in &tr.pieces {
            b.extend([p.t0, p.t1]);
        }
    }
    for (_, ivs) in &d.window_index {
        for iv in ivs {
            b.extend([iv.0, iv.1]);
        }
    }
    b.sort_by(f64::total_cmp);
    b.dedup_by(|a, b| a.to_bits() == b.to_bits());
    b
}

/// Run times near every boundary, in the first cycles, the middle and the last ones, as
/// `m * cycle + b` and as the simulator's `k * dt` with `dt` of both presets, each
/// +- 0..=2 ulps; plus the ends of the duty. Sorted (total order), with repeats.
fn boundary_times(d: &DutyCycle) -> Vec<f64> {
    let c = d.cycle_s();
    let n_cycles = (d.duration_s() / c).ceil();
    let mut cycles = vec![0.0, 1.0, 2.0, (n_cycles / 2.0).floor(), n_cycles - 1.0];
    cycles.retain(|&m| m >= 0.0 && m < n_cycles);
    let mut out = Vec::new();
    for b in cycle_boundaries(d) {
        for &m in &cycles {
            let t = m * c + b;
            let mut base = vec![t, (t / c).floor() * c + b];
            for dt in [5e-5, 1e-4] {
                let k = (t / dt).round();
                base.extend([(k - 1.0) * dt, k * dt, (k + 1.0) * dt]);
            }
            for x in base {
                for j in -2..=2 {
                    out.push(ulps(x, j));
                }
            }
        }
    }
    // every cycle start, computed both ways, +- 3 ulps (where floor(t / cycle) changes)
    for m in 0..=(n_cycles as u32).min(2000) {
        let m = f64::from(m);
        for x in [m * c, (m - 1.0) * c + c] {
            for j in -3..=3 {
                out.push(ulps(x, j));
            }
        }
    }
    let dur = d.duration_s();
    for j in -3..=3 {
        out.push(ulps(dur, j));
        out.push(ulps(0.0, j));
    }
    out.extend([-0.0, -1.0, dur + 1.0, 2.0 * dur]);
    out.sort_by(f64::total_cmp);
    out
}

/// Compare the cursor with the reference at `t`; `order` varies which lookups are made
/// and in which order (so that the cached cycle time is exercised every way).
fn same_at(d: &DutyCycle, cur: &mut DutyCursor, t: f64, order: u32) -> Result<(), String> {
    let n_ids = d.window_index.len() + 1; // one past the end: no such window
    let check_sample = |cur: &mut DutyCursor| {
        let (a, b) = (cur.sample(t), d.sample(t));
        let fa = [
            a.angle_cmd_rad,
            a.load_pressure_pa,
            a.boost_pressure_pa,
            a.shaft_speed_rad_s,
            a.ambient_k,
        ];
        let fb = [
            b.angle_cmd_rad,
            b.load_pressure_pa,
            b.boost_pressure_pa,
            b.shaft_speed_rad_s,
            b.ambient_k,
        ];
        for (j, (x, y)) in fa.iter().zip(&fb).enumerate() {
            if x.to_bits() != y.to_bits() {
                return Err(format!(
                    "{}: channel {j} at t = {t:e} ({:#x}): cursor {x:e}, reference {y:e}",
                    d.name(),
                    t.to_bits()
                ));
            }
        }
        Ok(())
    };
    let check_windows = |cur: &mut DutyCursor| {
        for id in 0..n_ids {
            let (x, y) = (cur.in_window_id(id, t), d.in_window_id(id, t));
            if x != y {
                return Err(format!(
                    "{}: window {id} at t = {t:e} ({:#x}): cursor {x}, reference {y}",
                    d.name(),
                    t.to_bits()
                ));
            }
        }
        Ok(())
    };
    match order % 4 {
        0 => {
            check_sample(cur)?;
            check_windows(cur)?;
        }
        1 => {
            check_windows(cur)?;
            check_sample(cur)?;
        }
        2 => check_sample(cur)?,
        _ => check_windows(cur)?,
    }
    if order.is_multiple_of(5) {
        let (x, y) = (cur.cycle_time(t), d.cycle_time(t));
        if x.to_bits() != y.to_bits() {
            return Err(format!(
                "{}: cycle time at t = {t:e}: cursor {x:e}, reference {y:e}",
                d.name()
            ));
        }
    }
    Ok(())
}

fn walk(d: &DutyCycle, cur: &mut DutyCursor, times: impl IntoIterator<Item = f64>) {
    for (i, t) in times.into_iter().enumerate() {
        same_at(d, cur, t, i as u32).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn cursor_matches_reference_at_boundaries() {
    for d in cursor_duties() {
        let times = boundary_times(&d);
        // monotone (with the repeats the list has), then backwards, then interleaved
        // forward and backward jumps, each with a fresh and with a used cursor
        let mut cur = d.cursor();
        walk(&d, &mut cur, times.iter().copied());
        walk(&d, &mut cur, times.iter().rev().copied());
        let mut cur = d.cursor();
        walk(&d, &mut cur, times.iter().rev().copied());
        let n = times.len();
        let mut cur = d.cursor();
        walk(
            &d,
            &mut cur,
            (0..n).map(|i| times[if i % 7 == 3 { (i * 31) % n } else { i }]),
        );
        // every time twice in a row, both orders of lookups
        let mut cur = d.cursor();
        walk(&d, &mut cur, times.iter().flat_map(|&t| [t, t, t]));
        // special values, from a cursor somewhere in the run
        walk(
            &d,
            &mut cur,
            [
                f64::NAN,
                d.duration_s() * 0.5,
                f64::INFINITY,
                d.duration_s() * 0.5,
                f64::NEG_INFINITY,
                -0.0,
                0.0,
                f64::MIN_POSITIVE,
                f64::from_bits(1),
                f64::MAX,
                -f64::NAN,
                d.cycle_s(),
            ],
        );
    }
}

#[test]
fn cursor_matches_reference_stepping_like_the_simulator() {
    for d in cursor_duties() {
        let dur = d.duration_s();
        let c = d.cycle_s();
        for dt in [5e-5, 1e-4] {
            let n = (dur / dt).round() as u64;
            // the first two cycles and the last two, at the simulator's step
            let head = ((2.0 * c / dt).ceil() as u64 + 10).min(n + 10);
            let tail = (n.saturating_sub((2.0 * c / dt).ceil() as u64)).max(head);
            let mut cur = d.cursor();
            walk(
                &d,
                &mut cur,
                (0..head).chain(tail..n + 10).map(|k| k as f64 * dt),
            );
        }
        // the whole duty at a coarser step
        let dt = dur / 400_000.0;
        let mut cur = d.cursor();
        walk(&d, &mut cur, (0..=400_010u64).map(|k| k as f64 * dt));
    }
}

mod cursor_props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

        /// Random walks mixing small forward steps, repeats, ulp nudges, snaps to piece
        /// and window boundaries (+- ulps) of random cycles, backward steps and jumps.
        #[test]
        fn cursor_matches_reference_on_random_walks(
            idx in 0usize..8,
            u0 in 0.0f64..1.0,
            ops in proptest::collection::vec((0u32..8, 0.0f64..1.0, -3i32..=3), 1..400),
        ) {
            let duties = cursor_duties();
            let d = &duties[idx % duties.len()];
            let (dur, c) = (d.duration_s(), d.cycle_s());
            let bounds = cycle_boundaries(d);
            let n_cycles = (dur / c).ceil();
            let mut cur = d.cursor();
            let mut t = u0 * dur;
            for (i, &(kind, u, j)) in ops.iter().enumerate() {
                t = match kind {
                    0 => t + 5e-5,
                    1 => t + 1e-4 * (1.0 + (u * 20.0).floor()),
                    2 => t,
                    3 => ulps(t, j),
                    4 | 5 => {
                        let b = bounds[((u * bounds.len() as f64) as usize).min(bounds.len() - 1)];
                        let m = ((u * 7919.0).fract() * n_cycles).floor();
                        ulps(m * c + b, j)
                    }
                    6 => t - u * c,
                    _ => u * dur * 1.1 - 0.05 * dur,
                };
                if let Err(e) = same_at(d, &mut cur, t, i as u32 + kind) {
                    return Err(TestCaseError::fail(e));
                }
            }
        }
    }
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

        #[test]
        fn builtin_samples_are_finite(idx in 0usize..BUILTIN_NAMES.len(), u in 0.0f64..=1.0) {
            let d = DutyCycle::builtin(BUILTIN_NAMES[idx]).unwrap();
            let t = u * d.duration_s();
            let s = d.sample(t);
            prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite()
                && s.boost_pressure_pa.is_finite() && s.shaft_speed_rad_s.is_finite()
                && s.ambient_k.is_finite(), "{:?} at {}", s, t);
            prop_assert!(s.angle_cmd_rad.abs() <= d.max_abs_angle_rad() + 1e-12);
            prop_assert!(s.load_pressure_pa >= 0.0 && s.ambient_k > 0.0);
            let tc = d.cycle_time(t);
            prop_assert!((0.0..=d.cycle_s()).contains(&tc));
        }

        #[test]
        fn any_time_is_finite(idx in 0usize..BUILTIN_NAMES.len(), t in proptest::num::f64::ANY) {
            let d = DutyCycle::builtin(BUILTIN_NAMES[idx]).unwrap();
            let s = d.sample(t);
            prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite());
            let _ = d.in_window("settled", t);
        }

        #[test]
        fn arbitrary_text_never_panics(s in "\\PC*") {
            let _ = DutyCycle::from_toml_str(&s, "fuzz");
        }

        #[test]
        fn mutated_example_never_panics(pos in 0usize..4000, cut in 0usize..40, ins in "[-0-9a-z_.=\\[\\]{}\",\n ]{0,12}") {
            let text = doc_example();
            let b = text.as_bytes();
            let p = pos.min(b.len());
            let q = (p + cut).min(b.len());
            let mut m = b[..p].to_vec();
            m.extend_from_slice(ins.as_bytes());
            m.extend_from_slice(&b[q..]);
            let m = String::from_utf8_lossy(&m);
            if let Ok(d) = DutyCycle::from_toml_str(&m, "fuzz") {
                for k in 0..=20 {
                    let s = d.sample(d.duration_s() * f64::from(k) / 20.0);
                    prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite()
                        && s.boost_pressure_pa.is_finite() && s.shaft_speed_rad_s.is_finite()
                        && s.ambient_k.is_finite());
                }
            }
        }

        #[test]
        fn arbitrary_numbers_never_panic(
            dur in prop_oneof![proptest::num::f64::ANY, 1e-9f64..1e6],
            a in prop_oneof![proptest::num::f64::ANY, -100.0f64..100.0],
            f in prop_oneof![proptest::num::f64::ANY, 1e-300f64..1e5],
            f1 in prop_oneof![proptest::num::f64::ANY, 1e-300f64..1e5],
            law in prop_oneof![Just("linear"), Just("log")],
            p in prop_oneof![proptest::num::f64::ANY, -10.0f64..200.0],
            n in 0u32..5,
        ) {
            let fmt = |x: f64| if x.is_nan() { "nan".to_string() } else if x.is_infinite() {
                if x > 0.0 { "inf".into() } else { "-inf".into() } } else { format!("{x:?}") };
            let text = format!(r#"
name = "p"
label = "prop"
initial_temperature_degc = 40
shaft_speed_rpm = 7000
boost_pressure_mpa = {p}
ambient_temperature_degc = 40
load_pressure_mpa = {p}
angle = [
  {{ kind = "swept_sine", duration_s = {d}, mean_deg = {a}, amplitude_deg = 1, f0_hz = {f}, f1_hz = {f1}, law = "{law}" }},
  {{ kind = "sine", duration_s = {d}, mean_deg = 0, amplitude_deg = {a}, freq_hz = {f} }},
  {{ kind = "square", duration_s = {d}, mean_deg = 0, amplitude_deg = 1, freq_hz = {f1} }},
  {{ kind = "ramp", duration_s = {d}, from_deg = {a}, to_deg = 0 }},
  {{ kind = "stepped_sine", mean_deg = 0, amplitude_deg = 1, freq_hz = [{f}, {f1}], settle_periods = {n}, estimate_periods = {n} }},
]
windows = [{{ name = "w", t0_s = 0, t1_s = {d} }}]
"#, d = fmt(dur), a = fmt(a), f = fmt(f), f1 = fmt(f1), p = fmt(p));
            if let Ok(d) = DutyCycle::from_toml_str(&text, "prop") {
                for k in 0..=50 {
                    let t = d.duration_s() * f64::from(k) / 50.0;
                    let s = d.sample(t);
                    prop_assert!(s.angle_cmd_rad.is_finite() && s.load_pressure_pa.is_finite(), "{:?}", s);
                    prop_assert!(s.angle_cmd_rad.abs() <= MAX_COMMAND_DEG * DEG + 1e-9);
                    let _ = d.in_window("w", t);
                }
                let _ = d.set_points();
                let _ = d.stepped_sine();
                let _ = d.validate_against(0.3);
            }
        }
    }
}
