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
