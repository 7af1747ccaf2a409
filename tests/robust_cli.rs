//! Issue 19 ("nothing lost, nothing silently wrong"): each test reproduces one case of the issue
//! and pins the behaviour wanted.

mod common;

use common::{evdp, s};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-robust-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings/samples")
        .join(name)
}

fn code(o: &Output) -> Option<i32> {
    o.status.code()
}

// ------------------------------------------------------------------------------ item 1

#[test]
fn outputs_onto_an_input_are_refused_through_hard_and_symbolic_links() {
    let d = dir("onto");
    let x = d.join("x.mcap");
    std::fs::copy(sample("flow-angle.mcap"), &x).expect("copy");
    let original = std::fs::read(&x).expect("read");
    let hard = d.join("hard.mcap");
    std::fs::hard_link(&x, &hard).expect("hard link");
    let sym = d.join("sym.mcap");
    std::os::unix::fs::symlink(&x, &sym).expect("symlink");
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "preset = \"prototype\"\n").expect("write");
    let cases: Vec<Vec<&str>> = vec![
        vec!["replay", s(&x), "--record", s(&x)],
        vec!["replay", s(&x), "--record", s(&hard)],
        vec!["replay", s(&x), "--record", s(&sym)],
        vec!["replay", s(&x), "--summary", s(&x)],
        vec!["calibrate", s(&x), "--out", s(&hard)],
        vec!["calibrate", s(&x), "--summary", s(&sym)],
        vec![
            "simulate",
            "--config",
            s(&cfg),
            "--duty",
            "flow-angle",
            "--csv",
            s(&cfg),
        ],
        vec![
            "simulate",
            "--config",
            s(&cfg),
            "--duty",
            "flow-angle",
            "--summary",
            s(&cfg),
        ],
        vec!["rig", "emulate", "--config", s(&cfg), "--record", s(&cfg)],
    ];
    for args in cases {
        let mut a = args.clone();
        a.push("--quiet");
        let o = evdp(&a);
        assert_eq!(code(&o), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains("is the input"), "{args:?}: {e}");
        assert_eq!(
            std::fs::read(&x).expect("read"),
            original,
            "{args:?} changed the input"
        );
    }
    // two outputs on one path
    let o = evdp(&[
        "replay",
        s(&x),
        "--record",
        s(&d.join("o.mcap")),
        "--summary",
        s(&d.join("o.mcap")),
        "--quiet",
    ]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("same file"), "{}", stderr(&o));
    assert!(!d.join("o.mcap").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn failed_runs_leave_no_empty_or_partial_outputs() {
    let d = dir("failed");
    // a recording without messages on the topic: calibrate and report fail after starting
    let bad = d.join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file").expect("write");
    let toml = d.join("f.toml");
    let o = evdp(&["calibrate", s(&bad), "--out", s(&toml), "--quiet"]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    let report = d.join("rep");
    let o = evdp(&["report", s(&bad), "--out", s(&report), "--quiet"]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    assert!(!toml.exists(), "calibrate left {}", toml.display());
    assert!(
        !report.join("index.html").exists(),
        "report left index.html"
    );
    // a replay whose recorder fails half-way leaves no file at the destination
    let rec = d.join("r.mcap");
    let o = evdp(&["replay", s(&bad), "--record", s(&rec), "--quiet"]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    assert!(!rec.exists());
    let left: Vec<_> = std::fs::read_dir(&d)
        .expect("ls")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.contains("partial"))
        .collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
    // an unwritable output is a runtime failure (exit 1) for every option
    let nowhere = Path::new("/nonexistent-evdp-dir/out");
    for args in [
        vec![
            "replay",
            s(&sample("flow-angle.mcap")),
            "--record",
            s(nowhere),
        ],
        vec![
            "replay",
            s(&sample("flow-angle.mcap")),
            "--summary",
            s(nowhere),
        ],
        vec![
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            "flow-angle",
            "--csv",
            s(nowhere),
            "--duration",
            "0.01",
        ],
        vec![
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            "flow-angle",
            "--out",
            s(nowhere),
            "--duration",
            "0.01",
        ],
        vec![
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            "flow-angle",
            "--summary",
            s(nowhere),
            "--duration",
            "0.01",
        ],
        vec![
            "rig",
            "emulate",
            "--preset",
            "prototype",
            "--protocol",
            "flow-angle",
            "--duration",
            "0.1",
            "--record",
            s(nowhere),
        ],
    ] {
        let mut a = args.clone();
        a.push("--quiet");
        let o = evdp(&a);
        assert_eq!(code(&o), Some(1), "{args:?}: {}", stderr(&o));
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_finished_recording_is_renamed_into_place_and_leaves_no_partial_file() {
    let d = dir("rename");
    let out = d.join("e.mcap");
    std::fs::write(&out, b"old").expect("write");
    let o = evdp(&[
        "rig",
        "emulate",
        "--preset",
        "prototype",
        "--protocol",
        "flow-angle",
        "--duration",
        "0.5",
        "--record",
        s(&out),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&out)
        .expect("read")
        .starts_with(b"\x89MCAP0\r\n"));
    assert!(!d.join("e.mcap.partial").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// Runs `evdp` with `args` in the background (for the signal tests).
fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_evdp"))
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn evdp")
}

/// Opens `file` with the Python `mcap` reader: `Some((indexed, messages))`, or `None` when the
/// module is missing (a failure under `EVDP_REQUIRE_PYTHON=1`, as the test script sets).
fn python_mcap(file: &Path) -> Option<(bool, u64)> {
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let script = "import sys\n\
try:\n    from mcap.reader import make_reader\nexcept ImportError:\n    sys.exit(3)\n\
with open(sys.argv[1], 'rb') as f:\n    r = make_reader(f)\n    s = r.get_summary()\n    n = sum(1 for _ in r.iter_messages())\n\
print(int(s is not None and s.statistics is not None and len(s.chunk_indexes) > 0), n)\n";
    let o = Command::new(&py).arg("-c").arg(script).arg(file).output();
    match o {
        Ok(o) if o.status.success() => {
            let t = String::from_utf8_lossy(&o.stdout).to_string();
            let v: Vec<u64> = t
                .split_whitespace()
                .map(|x| x.parse().expect("number"))
                .collect();
            Some((v[0] == 1, v[1]))
        }
        Ok(o) if o.status.code() == Some(3) => {
            assert!(!required, "python module mcap missing for {py}");
            eprintln!("skipped: python module mcap missing ({py})");
            None
        }
        Ok(o) => panic!(
            "python mcap reader failed on {}: {}",
            file.display(),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => {
            assert!(!required, "cannot run {py}: {e}");
            None
        }
    }
}

fn signal(child: &std::process::Child, sig: &str) {
    let st = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(child.id().to_string())
        .status()
        .expect("kill");
    assert!(st.success());
}

// ------------------------------------------------------------------------------ item 4

#[test]
fn sigint_and_sigterm_stop_a_paced_replay_and_emulate_with_complete_files() {
    let d = dir("signals");
    for sig in ["INT", "TERM"] {
        let rec = d.join(format!("replay-{sig}.mcap"));
        let sum = d.join(format!("replay-{sig}.json"));
        let child = spawn(&[
            "replay",
            s(&sample("flow-angle.mcap")),
            "--speed",
            "1",
            "--record",
            s(&rec),
            "--summary",
            s(&sum),
            "--quiet",
        ]);
        std::thread::sleep(std::time::Duration::from_millis(2500));
        signal(&child, sig);
        let o = child.wait_with_output().expect("wait");
        assert_eq!(code(&o), Some(0), "replay SIG{sig}: {}", stderr(&o));
        assert!(!d.join(format!("replay-{sig}.mcap.partial")).exists());
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&sum).expect("summary")).expect("json");
        assert_eq!(v["stopped_by"], format!("SIG{sig}"), "{v}");
        let samples = v["samples"].as_u64().expect("samples");
        // about 2.5 s of a 1 kHz recording at real time
        assert!((1000..=4000).contains(&samples), "{samples} samples");
        if let Some((indexed, n)) = python_mcap(&rec) {
            assert!(indexed, "SIG{sig}: replay recording has no summary/index");
            // rig sample, prediction and residual per sample, plus diagnostics
            assert!(n >= 3 * samples, "{n} messages for {samples} samples");
        }

        let rec = d.join(format!("emulate-{sig}.mcap"));
        let child = spawn(&[
            "rig",
            "emulate",
            "--preset",
            "prototype",
            "--protocol",
            "flow-angle",
            "--speed",
            "1",
            "--record",
            s(&rec),
        ]);
        std::thread::sleep(std::time::Duration::from_millis(2500));
        signal(&child, sig);
        let o = child.wait_with_output().expect("wait");
        assert_eq!(code(&o), Some(0), "emulate SIG{sig}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("stopped by SIG{sig}")),
            "{}",
            stderr(&o)
        );
        if let Some((indexed, n)) = python_mcap(&rec) {
            assert!(indexed, "SIG{sig}: emulated recording has no summary/index");
            assert!((1000..=4000).contains(&n), "{n} messages");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

// ------------------------------------------------------------------------------ item 5

#[test]
fn runaway_durations_rates_and_speeds_are_refused_with_their_bound() {
    let d = dir("bounds");
    let duty = |body: &str| {
        let p = d.join(format!("d{}.toml", body.len()));
        std::fs::write(
            &p,
            format!("name = \"x\"\nlabel = \"x\"\ninitial_temperature_degc = 40\nload_pressure_mpa = 10\nboost_pressure_mpa = 0.5\nshaft_speed_rpm = 1500\nambient_temperature_degc = 20\n{body}"),
        )
        .expect("write");
        p
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            duty("angle = [{ kind = \"constant\", duration_s = 1e12, angle_deg = 5 }]\n"),
            "angle[0].duration_s = 1000000000000 s",
        ),
        (
            duty("angle = [{ kind = \"stepped_sine\", mean_deg = 5, amplitude_deg = 1, freq_hz = [1e-9], settle_periods = 1, estimate_periods = 2 }]\n"),
            "freq_hz[0]",
        ),
        (
            duty("repeat_until_s = 1e12\nangle = [{ kind = \"constant\", duration_s = 1, angle_deg = 5 }]\n"),
            "repeat_until_s = 1000000000000 s",
        ),
    ];
    for (p, needle) in &cases {
        let o = evdp(&[
            "simulate",
            "--preset",
            "prototype",
            "--duty",
            s(p),
            "--quiet",
        ]);
        assert_eq!(code(&o), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains(needle) && (e.contains("at most") || e.contains("<= ")),
            "`{e}` lacks `{needle}` or its bound"
        );
        let o = evdp(&[
            "rig",
            "emulate",
            "--preset",
            "prototype",
            "--duty",
            s(p),
            "--quiet",
        ]);
        assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    }
    let rec = sample("flow-angle.mcap");
    for (args, needle) in [
        (
            vec!["replay", s(&rec), "--speed", "1e-300"],
            "--speed 1e-300",
        ),
        (vec!["replay", s(&rec), "--speed", "1e300"], "--speed 1e300"),
        (
            vec![
                "rig",
                "emulate",
                "--preset",
                "prototype",
                "--rate-hz",
                "1e-300",
            ],
            "--rate-hz",
        ),
        (
            vec![
                "rig",
                "emulate",
                "--preset",
                "prototype",
                "--duration",
                "1e12",
            ],
            "--duration",
        ),
        (
            vec!["rig", "emulate", "--preset", "prototype", "--speed", "0"],
            "--speed 0",
        ),
        (
            vec![
                "rig",
                "emulate",
                "--preset",
                "prototype",
                "--epoch-ns",
                "18446744073709551615",
            ],
            "--epoch-ns",
        ),
        (
            vec!["seed-table", "--reference-duration=-1"],
            "reference-duration",
        ),
        (
            vec!["seed-table", "--reference-duration", "1e9"],
            "--reference-duration",
        ),
    ] {
        let mut a = args.clone();
        a.push("--quiet");
        if args[0] == "seed-table" {
            a.pop();
        }
        let o = evdp(&a);
        assert_eq!(code(&o), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains(needle) && !e.contains("panicked"),
            "{args:?}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

// ------------------------------------------------------------------------------ items 6, 8

#[test]
fn bad_overrides_and_fluid_values_exit_2_in_params_and_simulate_alike() {
    let d = dir("overrides");
    let cases = [
        (
            "[overrides]\n\"motor.inertia_kgm2\" = -1\n",
            "motor.inertia_kgm2",
        ),
        (
            "[overrides]\n\"motor.inertia_kgm2\" = 0\n",
            "motor.inertia_kgm2",
        ),
        (
            "[overrides]\n\"motor.resistance_ohm\" = 0\n",
            "motor.resistance_ohm",
        ),
        (
            "[overrides]\n\"motor.inductance_h\" = -1e-3\n",
            "motor.inductance_h",
        ),
        ("[overrides]\n\"gear.ratio\" = 0\n", "gear.ratio"),
        ("[overrides]\n\"gear.ratio\" = 1e300\n", "<= 1000"),
        (
            "[fluid]\nrho0_kg_m3 = -854\n",
            "[fluid].rho0_kg_m3 = -854 kg/m^3",
        ),
    ];
    for (i, (body, needle)) in cases.iter().enumerate() {
        let cfg = d.join(format!("c{i}.toml"));
        std::fs::write(&cfg, format!("preset = \"prototype\"\n{body}")).expect("write");
        for cmd in [
            vec!["params", "--config", s(&cfg)],
            vec![
                "simulate",
                "--config",
                s(&cfg),
                "--duty",
                "flow-angle",
                "--duration",
                "0.01",
                "--quiet",
            ],
        ] {
            let o = evdp(&cmd);
            assert_eq!(code(&o), Some(2), "{body} {cmd:?}: {}", stderr(&o));
            assert!(stderr(&o).contains(needle), "{body}: {}", stderr(&o));
        }
    }
    // the active gear ratio has the same range
    let cfg = d.join("active.toml");
    let o = evdp(&["params", "--preset", "prototype", "--format", "toml"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("gear_ratio"))
        .expect("gear_ratio line")
        .to_string();
    std::fs::write(&cfg, text.replace(&line, "gear_ratio = 1e300")).expect("write");
    let o = evdp(&["params", "--config", s(&cfg)]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("[active].gear_ratio"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}

// ------------------------------------------------------------------------------ item 10

#[test]
fn rainflow_refuses_values_whose_range_would_overflow() {
    let d = dir("rainflow");
    let f = d.join("big.txt");
    std::fs::write(&f, "1e308\n-1e308\n1e308\n").expect("write");
    let o = evdp(&["rainflow", s(&f)]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("overflow"), "{}", stderr(&o));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("null"));
    // half the largest f64 still counts, with a finite range
    std::fs::write(&f, "8e307\n-8e307\n8e307\n").expect("write");
    let o = evdp(&["rainflow", s(&f)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert!(v[0]["range"].as_f64().expect("finite range") > 1.5e308);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn error_messages_do_not_repeat_their_cause() {
    let o = evdp(&[
        "replay",
        s(&sample("flow-angle.mcap")),
        "--record",
        "/nonexistent-evdp-dir/o.mcap",
        "--quiet",
    ]);
    let e = stderr(&o);
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
    let o = evdp(&[
        "simulate",
        "--duty",
        "/nonexistent-evdp-dir/d.toml",
        "--quiet",
    ]);
    let e = stderr(&o);
    assert_eq!(code(&o), Some(2), "{e}");
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
}

// ------------------------------------------------------------------------------ item 7

#[test]
fn duplicate_zero_and_backward_stamps_are_refused_alike_by_replay_and_calibrate() {
    use recordings::msgs::{topics, Header, RigSample};
    use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions};
    let d = dir("stamps");
    let t0 = 1_767_225_600_000_000_000u64;
    for (name, stamps) in [
        (
            "dup",
            vec![t0, t0 + 1_000_000, t0 + 1_000_000, t0 + 2_000_000],
        ),
        ("zero", vec![0, 0, 0]),
        ("back", vec![t0, t0 + 2_000_000, t0 + 1_000_000]),
    ] {
        let f = d.join(format!("{name}.mcap"));
        let mut rec = Recorder::create(&f, &EvdpMetadata::default(), RecorderOptions::default())
            .expect("create");
        for (k, &t) in stamps.iter().enumerate() {
            // plausible values (a 0 K case would be dropped as damage before the stamp rule)
            let s = RigSample {
                header: Header::new(t, "rig"),
                case_temperature: 320.0,
                ..Default::default()
            };
            rec.write(topics::RIG_SAMPLE, t0 + k as u64, t, &s)
                .expect("write");
        }
        rec.finish().expect("finish");
        for cmd in ["replay", "calibrate"] {
            let o = evdp(&[cmd, s(&f), "--preset", "prototype", "--quiet"]);
            let e = stderr(&o);
            assert_eq!(code(&o), Some(2), "{cmd} {name}: {e}");
            assert!(
                e.contains("need stamps > 0 ns, each later than the previous one"),
                "{cmd} {name}: {e}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}
