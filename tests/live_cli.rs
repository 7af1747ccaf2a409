//! `evdp live` through the in-process link (`--bus mcap:FILE`: a recording's samples at their
//! own pace) and the real-time options: success where the system permits them (the twin's
//! thread is SCHED_FIFO at the given priority, pinned, the other threads are not), and a
//! clear error where it does not (capabilities dropped with `setpriv`), never a fallback.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const EVDP: &str = env!("CARGO_BIN_EXE_evdp");

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-live-cli-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    d
}

/// A 1 kHz emulator recording of `secs` s.
fn rig_recording(d: &Path, secs: &str) -> PathBuf {
    let p = d.join("rig.mcap");
    let o = Command::new(EVDP)
        .args(["rig", "emulate", "--bus", "none", "--preset", "prototype"])
        .args([
            "--protocol",
            "flow-angle",
            "--duration",
            secs,
            "--quiet",
            "--record",
        ])
        .arg(&p)
        .output()
        .expect("emulate");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    p
}

fn live(rig: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(EVDP);
    c.arg("live")
        .arg("--bus")
        .arg(format!("mcap:{}", rig.display()))
        .args(["--preset", "prototype", "--quiet"])
        .args(extra);
    c
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn live_over_a_recording_answers_every_sample_and_records_them() {
    let d = dir("mcap");
    let rig = rig_recording(&d, "1.5");
    let (sum, rec) = (d.join("s.json"), d.join("live.mcap"));
    let o = live(&rig, &[])
        .arg("--summary")
        .arg(&sum)
        .arg("--record")
        .arg(&rec)
        .output()
        .expect("live");
    assert!(o.status.success(), "{}", text(&o));
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&sum).expect("s")).expect("j");
    // the emulator's sensor model drops a few samples: the recording's count is the reference
    let r = recordings::read_all(&rig, recordings::ReadOptions::default()).expect("rig");
    let n = r.counts()["/evdp/rig/sample"];
    assert!(n > 1400, "{n}");
    assert_eq!(s["samples"].as_u64(), Some(n), "{s}");
    assert_eq!(s["answered"].as_u64(), Some(n));
    assert_eq!(s["stop_reason"], "stop requested");
    assert_eq!(s["realtime"], "none");
    assert_eq!(s["period_s"].as_f64(), Some(1e-3));
    let l = recordings::read_all(&rec, recordings::ReadOptions::default()).expect("live");
    let c = l.counts();
    assert_eq!(c["/evdp/rig/sample"], n);
    assert_eq!(c["/evdp/twin/prediction"], n);
    assert_eq!(c["/evdp/twin/residual"], n);
    let diags: Vec<recordings::msgs::Diagnostics> =
        l.decode_topic("/evdp/twin/diagnostics").expect("diag");
    assert!(diags
        .last()
        .is_some_and(|d| d.status.starts_with("stopped")));
    let _ = std::fs::remove_dir_all(&d);
}

/// `/proc/PID/task/*`: (thread name, policy, CPUs allowed).
fn threads(pid: u32) -> Vec<(String, u32, String)> {
    let mut v = Vec::new();
    let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return v;
    };
    for t in rd.flatten() {
        let p = t.path();
        let comm = std::fs::read_to_string(p.join("comm")).unwrap_or_default();
        let stat = std::fs::read_to_string(p.join("stat")).unwrap_or_default();
        // field 41 is the policy (after the `(comm)` field, which may hold spaces)
        let policy = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(38))
            .and_then(|x| x.parse().ok())
            .unwrap_or(99);
        let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap_or("")
            .trim()
            .to_string();
        v.push((comm.trim().to_string(), policy, cpus));
    }
    v
}

#[test]
fn rt_options_put_the_twin_thread_alone_under_sched_fifo_where_permitted() {
    let d = dir("rt");
    let rig = rig_recording(&d, "3");
    let sum = d.join("s.json");
    let child = live(&rig, &["--rt-priority", "10", "--cpu", "0", "--mlock"])
        .arg("--summary")
        .arg(&sum)
        .stderr(Stdio::piped())
        .spawn()
        .expect("live");
    let pid = child.id();
    // look at the threads while it runs
    let t0 = Instant::now();
    let mut seen = Vec::new();
    while t0.elapsed() < Duration::from_secs(20) {
        seen = threads(pid);
        if seen.iter().any(|t| t.0 == "evdp-twin") {
            std::thread::sleep(Duration::from_millis(300));
            seen = threads(pid);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().expect("wait");
    let err = text(&o);
    if !o.status.success() && err.contains("refused") {
        // a host that does not permit SCHED_FIFO or mlockall (a container without the
        // capabilities): the error is the clear one tested below; nothing more to see here
        println!("real-time settings not permitted here: {err}");
        return;
    }
    assert!(o.status.success(), "{err}");
    let twin = seen
        .iter()
        .find(|t| t.0 == "evdp-twin")
        .unwrap_or_else(|| panic!("no evdp-twin thread: {seen:?}"));
    assert_eq!(twin.1, 1, "SCHED_FIFO (1): {seen:?}");
    assert_eq!(twin.2, "0", "{seen:?}");
    assert!(
        seen.iter().filter(|t| t.0 != "evdp-twin").all(|t| t.1 == 0),
        "the other threads stay SCHED_OTHER: {seen:?}"
    );
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&sum).expect("s")).expect("j");
    assert_eq!(s["realtime"], "SCHED_FIFO 10, CPU 0, memory locked");
    assert!(s["answered"].as_u64().unwrap_or(0) > 2800, "{s}");
    let _ = std::fs::remove_dir_all(&d);
}

fn has_setpriv() -> bool {
    Command::new("setpriv")
        .arg("--help")
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn rt_options_the_system_refuses_are_clear_errors() {
    let d = dir("rterr");
    let rig = rig_recording(&d, "0.5");
    // bad values: exit 2 naming the option, before any work
    for (args, needle) in [
        (vec!["--rt-priority", "0"], "--rt-priority 0"),
        (vec!["--rt-priority", "100"], "--rt-priority 100"),
        (vec!["--cpu", "4096"], "CPU 4096 does not exist"),
        (vec!["--cpu", "1-0"], "runs backwards"),
    ] {
        let o = live(&rig, &args).output().expect("live");
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(needle), "{}", text(&o));
    }
    if !has_setpriv() {
        println!("skipped the capability part: no setpriv (util-linux)");
        return;
    }
    // without CAP_SYS_NICE (and RLIMIT_RTPRIO 0) SCHED_FIFO is refused; without CAP_IPC_LOCK
    // the 8 MiB `ulimit -l` is too small for mlockall: exit 1, the option, the value, the cause
    for (cap, args, needle) in [
        (
            "-sys_nice",
            vec!["--rt-priority", "10"],
            "--rt-priority 10: SCHED_FIFO refused",
        ),
        ("-ipc_lock", vec!["--mlock"], "--mlock: mlockall"),
    ] {
        let mut c = Command::new("setpriv");
        c.args(["--bounding-set", cap])
            .arg("prlimit")
            .args(["--rtprio=0", "--memlock=8388608", "--"])
            .arg(EVDP)
            .arg("live")
            .arg("--bus")
            .arg(format!("mcap:{}", rig.display()))
            .args(["--preset", "prototype", "--quiet"])
            .args(&args);
        let o = c.output().expect("setpriv");
        let err = text(&o);
        if err.contains("prlimit")
            && !err.contains("evdp")
            && !o.status.success()
            && !err.contains("refused")
        {
            println!("skipped {cap}: prlimit failed: {err}");
            continue;
        }
        assert_eq!(o.status.code(), Some(1), "{cap}: {err}");
        assert!(err.contains(needle) && !err.contains("panicked"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
