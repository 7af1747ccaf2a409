//! `evdp import` of a candump `-l` log written by candump itself (can-utils), inside the
//! throw-away vcan VM (`scripts/vcan-vm.sh`; this host's kernel has no CAN): python-can sends
//! rig sample groups that cantools encoded from our DBC, `cansend` a few frames the DBC does
//! not know and a remote frame; candump logs them all. On the host the log is imported and
//! the RigSamples compared with cantools' values, the frame count with the log's lines and the
//! sample stamps with the times candump wrote for each group's first frame.
//!
//! Skipped (passes) when the VM cannot run (no qemu or Debian kernel), unless
//! `EVDP_REQUIRE_VCAN=1` (scripts/test.sh sets it). `EVDP_PYTHON`: a python with python-can
//! and cantools.

mod common;

use common::{evdp, s};
use recordings::msgs::{topics, CanFrame, RigSample};
use recordings::reader::{read_all, ReadOptions};
use std::path::Path;
use std::process::Command;

const VM_SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/vcan-vm.sh");
const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/rig_io/dbc/evdp_rig.dbc");
const SENDER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/py/vcan_send_samples.py");
const N: usize = 400;

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

#[test]
fn candump_log_from_the_vcan_vm() {
    let require = std::env::var("EVDP_REQUIRE_VCAN").is_ok_and(|v| v == "1");
    let vm_ready = Path::new(VM_SCRIPT).exists()
        && Command::new("sh")
            .args(["-c", "command -v qemu-system-x86_64 && ls /boot/vmlinuz-*"])
            .output()
            .is_ok_and(|o| o.status.success());
    if !vm_ready {
        assert!(!require, "EVDP_REQUIRE_VCAN=1 but the vcan VM cannot run (scripts/deps/40-can.sh installs qemu and a kernel)");
        println!("skipped: no qemu or no Debian kernel for scripts/vcan-vm.sh");
        return;
    }
    let py = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let dir = std::env::temp_dir().join(format!("evdp-import-vcan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let d = shell_quote(s(&dir));
    // candump -l writes candump-DATE.log in the current directory
    let script = format!(
        "set -e; cd {d}; candump -l vcan0 2> candump.err & p=$!; sleep 1; \
         cansend vcan0 7F0#010203; cansend vcan0 12345678#R4; \
         {py} {sender} {dbc} vcan0 {N} > expected.json; \
         cansend vcan0 7F1#04; sleep 1; kill -INT $p; wait $p || true; ls candump-*.log",
        py = shell_quote(&py),
        sender = shell_quote(SENDER),
        dbc = shell_quote(DBC_PATH),
    );
    let o = Command::new(VM_SCRIPT)
        .args([
            "--share",
            s(&dir),
            "--timeout",
            "400",
            "--",
            "bash",
            "-c",
            &script,
        ])
        .output()
        .expect("run scripts/vcan-vm.sh");
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    if o.status.code() == Some(125) && !require {
        println!("skipped: the VM could not run: {err}");
        return;
    }
    assert!(
        o.status.success(),
        "VM run failed (exit {:?}):\n{out}\n{err}",
        o.status.code()
    );
    let log = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("candump-"))
        })
        .expect("candump log");
    let text = std::fs::read_to_string(&log).expect("log");
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 3 * N + 4, "candump logged every frame sent");
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("expected.json")).expect("expected"),
    )
    .expect("json");
    let expected = expected["samples"].as_array().expect("samples");
    let rec_path = dir.join("imported.mcap");
    let o = evdp(&["import", s(&log), "--out", s(&rec_path), "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = read_all(&rec_path, ReadOptions::default()).expect("read");
    let frames: Vec<CanFrame> = rec.decode_topic(topics::CAN_RX).expect("frames");
    assert_eq!(frames.len(), lines.len(), "every logged frame on /can/rx");
    assert_eq!(
        frames.iter().filter(|f| f.is_rtr).count(),
        1,
        "the remote frame"
    );
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    assert_eq!(samples.len(), N, "every sample group");
    // the times candump wrote for the groups' first frames (RigAngle, id 100)
    let angle_times: Vec<u64> = lines
        .iter()
        .filter(|l| {
            l.split_whitespace()
                .nth(2)
                .is_some_and(|f| f.starts_with("100#"))
        })
        .map(|l| {
            let t = l.split(')').next().expect("time").trim_start_matches('(');
            let (a, b) = t.split_once('.').expect("seconds.micros");
            a.parse::<u64>().expect("s") * 1_000_000_000 + b.parse::<u64>().expect("us") * 1000
        })
        .collect();
    assert_eq!(angle_times.len(), N);
    for (k, (got, want)) in samples.iter().zip(expected).enumerate() {
        assert_eq!(
            got.header.stamp.to_nanos(),
            angle_times[k],
            "sample {k}: stamp = candump's time of RigAngle"
        );
        for (f, g) in [
            ("swash_angle_cmd", got.swash_angle_cmd),
            ("swash_angle", got.swash_angle),
            ("servo_current", got.servo_current),
            ("servo_speed", got.servo_speed),
            ("pressure_a", got.pressure_a),
            ("pressure_b", got.pressure_b),
            ("flow_a", got.flow_a),
            ("flow_b", got.flow_b),
            ("shaft_speed", got.shaft_speed),
            ("shaft_torque", got.shaft_torque),
            ("case_temperature", got.case_temperature),
        ] {
            let w = want[f].as_f64().expect("value");
            assert!(
                (g - w).abs() <= 1e-9 * w.abs().max(1e-6),
                "sample {k}: {f} {g} vs cantools {w}"
            );
        }
    }
    let m = rec.metadata_named("evdp_import").expect("metadata");
    assert_eq!(m["unknown_frames"], "2");
    assert_eq!(m["samples_missing"], "0");
    let _ = std::fs::remove_dir_all(&dir);
}
