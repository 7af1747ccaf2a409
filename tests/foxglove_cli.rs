//! `--foxglove HOST:PORT` of `evdp replay` and `evdp rig emulate` (issue 14 item 4), tested
//! with a client that shares no code with the server: `tests/py/foxglove_client.py` (Python
//! `websockets`, the Foxglove WebSocket protocol written out by hand, CDR decoded by `rosbags`
//! from the advertised schema text, the MCAP file of the same run read by the Python `mcap`
//! reader). Every server binds 127.0.0.1 port 0 (a free port, printed by evdp and read here).
//!
//! `EVDP_PYTHON` names the interpreter; a missing module is a skip, or a failure under
//! `EVDP_REQUIRE_PYTHON=1`.

mod common;

use common::{evdp, s};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-foxglove-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn python() -> String {
    std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into())
}

fn client_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/foxglove_client.py")
}

fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("recordings/samples")
        .join(name)
}

/// Whether the client's modules are there (else skip, or fail under EVDP_REQUIRE_PYTHON=1).
fn client_available() -> bool {
    let o = Command::new(python())
        .args(["-c", "import websockets, rosbags, mcap"])
        .output();
    let ok = o.as_ref().is_ok_and(|o| o.status.success());
    if !ok {
        let required = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "{} lacks websockets/rosbags/mcap (scripts/deps/10-python.sh installs them)",
            python()
        );
        eprintln!("skipped: {} lacks websockets/rosbags/mcap", python());
    }
    ok
}

/// Waits for `child` at most `limit`; kills it (by its own PID) past that.
fn wait_bounded(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.try_wait().expect("try_wait") {
            return st;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

struct Run {
    code: Option<i32>,
    stderr: String,
    /// the client's report (None: no client was started)
    report: Option<Value>,
}

/// Run evdp with `args` plus `--foxglove 127.0.0.1:0 --foxglove-wait 60 --quiet`; with
/// `client`, connect the Python client to the address evdp prints, and compare what it
/// received with `mcap` (the run's --record file) once both have finished.
fn run(args: &[&str], client: bool, mcap: &Path, d: &Path) -> Run {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_evdp"));
    cmd.args(args)
        .args(["--foxglove", "127.0.0.1:0", "--quiet"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if client {
        cmd.args(["--foxglove-wait", "60"]);
    }
    let mut child = cmd.spawn().expect("spawn evdp");
    let stderr = child.stderr.take().expect("stderr");
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        let mut all = String::new();
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(a) = line.strip_prefix("foxglove: serving ws://") {
                let _ = tx.send(a.to_string());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    let addr = rx.recv_timeout(Duration::from_secs(120));
    let received = d.join("received.json");
    let mut py = None;
    if let (true, Ok(addr)) = (client, &addr) {
        // a loopback address the server bound (port 0 -> a free port)
        assert!(addr.starts_with("127.0.0.1:"), "{addr}");
        eprintln!("foxglove server at {addr}");
        py = Some(
            Command::new(python())
                .arg(client_script())
                .args(["listen", &format!("ws://{addr}"), s(&received)])
                .args(["--timeout", "150"])
                .stdout(Stdio::piped())
                .spawn()
                .expect("spawn the python client"),
        );
    }
    let st = wait_bounded(&mut child, Duration::from_secs(180), "evdp");
    let stderr = reader.join().expect("stderr reader");
    assert!(addr.is_ok(), "evdp printed no address: {stderr}");
    let report = py.map(|mut p| {
        let pst = wait_bounded(&mut p, Duration::from_secs(60), "the python client");
        assert!(pst.success(), "client failed: {pst:?}");
        let o = Command::new(python())
            .arg(client_script())
            .args(["compare", s(&received), s(mcap)])
            .output()
            .expect("compare");
        assert!(
            o.status.success(),
            "compare: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_slice(&o.stdout).expect("compare JSON")
    });
    Run {
        code: st.code(),
        stderr,
        report,
    }
}

fn summary(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("summary")).expect("summary JSON")
}

fn total(v: &Value) -> u64 {
    v.as_object()
        .map(|m| m.values().filter_map(Value::as_u64).sum())
        .unwrap_or(0)
}

const REPLAY_TOPICS: [&str; 4] = [
    "/evdp/rig/sample",
    "/evdp/twin/prediction",
    "/evdp/twin/residual",
    "/evdp/twin/diagnostics",
];

#[test]
fn replay_serves_the_recordings_topics_schemas_and_cdr_payloads() {
    if !client_available() {
        return;
    }
    let d = dir("replay");
    let out = d.join("run.mcap");
    let sum = d.join("summary.json");
    // 1.5 s of the sample at half real time: a client that keeps up receives everything
    let r = run(
        &[
            "replay",
            s(&sample("flow-angle.mcap")),
            "--start",
            "0",
            "--end",
            "1.5",
            "--speed",
            "0.5",
            "--record",
            s(&out),
            "--summary",
            s(&sum),
        ],
        true,
        &out,
        &d,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let rep = r.report.expect("report");
    eprintln!("{rep:#}");
    assert_eq!(rep["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(rep["server_name"], "evdp");
    assert!(
        rep["capabilities"]
            .as_array()
            .is_some_and(|c| c.iter().any(|x| x == "time")),
        "{rep}"
    );
    // the same topics, ros2msg schemas (text equal to the file's) and cdr encoding
    for t in REPLAY_TOPICS {
        let a = &rep["advertised"][t];
        assert_eq!(a["encoding"], "cdr", "{t}");
        assert_eq!(a["schemaEncoding"], "ros2msg", "{t}");
        assert_eq!(a["schema_equal_to_mcap"], true, "{t}: {a}");
    }
    // every message of the file, each with the file's log time, payload bytes and values
    assert_eq!(rep["received"], rep["mcap"], "{rep}");
    let n = total(&rep["received"]);
    assert_eq!(rep["mcap"]["/evdp/rig/sample"], 1501, "{rep}");
    assert_eq!(rep["matched"], n);
    assert_eq!(rep["payload_equal"], n);
    assert_eq!(rep["values_equal"], n);
    assert_eq!(rep["missing_in_mcap"], 0);
    assert_eq!(rep["log_times_sorted"], true);
    // server time from the recording's stamps: increasing, ending on the last log time
    assert!(rep["times"].as_u64().unwrap_or(0) >= 2, "{rep}");
    assert_eq!(rep["times_increasing"], true);
    let range = rep["mcap_log_time_range"].as_array().expect("range");
    assert_eq!(rep["time_last"], range[1], "{rep}");
    assert!(rep["time_first"].as_u64() >= range[0].as_u64(), "{rep}");
    // the decoded sample is a real measurement (angle within +-20 deg, pressure in bar range)
    let s0 = &rep["first_decoded"]["/evdp/rig/sample"];
    assert!(
        s0["swash_angle"].as_f64().is_some_and(|a| a.abs() < 0.35),
        "{s0}"
    );
    assert!(
        s0["pressure_a"]
            .as_f64()
            .is_some_and(|p| p > 1e4 && p < 1e8),
        "{s0}"
    );
    // the summary counts what was sent
    let f = &summary(&sum)["foxglove"];
    assert_eq!(f["clients_max"], 1, "{f}");
    assert_eq!(f["dropped"], 0, "{f}");
    assert_eq!(f["sent"], n, "{f}");
    assert_eq!(f["published"], n, "{f}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn replay_as_fast_as_possible_counts_what_it_drops_and_sends_only_the_files_messages() {
    if !client_available() {
        return;
    }
    let d = dir("max");
    let out = d.join("run.mcap");
    let sum = d.join("summary.json");
    let r = run(
        &[
            "replay",
            s(&sample("flow-angle.mcap")),
            "--speed",
            "max",
            "--record",
            s(&out),
            "--summary",
            s(&sum),
        ],
        true,
        &out,
        &d,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let rep = r.report.expect("report");
    let n = total(&rep["received"]);
    assert!(n > 0, "{rep}");
    // whatever arrived is the file's, byte for byte and value for value
    assert_eq!(rep["matched"], n, "{rep}");
    assert_eq!(rep["payload_equal"], n, "{rep}");
    assert_eq!(rep["values_equal"], n, "{rep}");
    let f = &summary(&sum)["foxglove"];
    let (published, sent, dropped) = (
        f["published"].as_u64().expect("published"),
        f["sent"].as_u64().expect("sent"),
        f["dropped"].as_u64().expect("dropped"),
    );
    // the replay is not held back: all 21000 samples were replayed and published
    assert_eq!(summary(&sum)["samples"], 21000);
    assert_eq!(published, total(&rep["mcap"]), "{f} {rep}");
    // every channel was subscribed: each message was either queued and sent, or dropped
    assert_eq!(sent + dropped, published, "{f}");
    assert!(n <= sent, "received {n} > sent {sent}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn emulate_serves_the_rig_samples_it_records() {
    if !client_available() {
        return;
    }
    let d = dir("emulate");
    let out = d.join("emu.mcap");
    let r = run(
        &[
            "rig",
            "emulate",
            "--preset",
            "prototype",
            "--bus",
            "none",
            "--protocol",
            "flow-angle",
            "--duration",
            "0.8",
            "--speed",
            "0.5",
            "--record",
            s(&out),
        ],
        true,
        &out,
        &d,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let rep = r.report.expect("report");
    assert_eq!(
        rep["advertised"]["/evdp/rig/sample"]["schema_equal_to_mcap"],
        true
    );
    assert_eq!(rep["received"], rep["mcap"], "{rep}");
    let n = total(&rep["received"]);
    assert!(n >= 700, "{rep}");
    assert_eq!(rep["values_equal"], n);
    assert_eq!(rep["payload_equal"], n);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn live_serves_what_it_records() {
    // the one live loop on a recording fed in real time (`--bus mcap:`): the Foxglove tap
    // serves every message the recorder tap writes, with the recording's payload bytes
    if !client_available() {
        return;
    }
    let d = dir("live");
    let out = d.join("live.mcap");
    let sum = d.join("live.json");
    let input = sample("flow-angle.mcap");
    let bus = format!("mcap:{}", s(&input));
    let r = run(
        &[
            "live",
            "--bus",
            &bus,
            "--duration",
            "1.5",
            "--record",
            s(&out),
            "--summary",
            s(&sum),
        ],
        true,
        &out,
        &d,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let rep = r.report.expect("report");
    for t in REPLAY_TOPICS {
        assert_eq!(
            rep["advertised"][t]["schema_equal_to_mcap"], true,
            "{t}: {rep}"
        );
    }
    assert_eq!(rep["received"], rep["mcap"], "{rep}");
    let n = total(&rep["received"]);
    // 1.5 s at 1 kHz: about 1500 samples, each answered by a prediction and a residual
    assert!(n >= 3000, "{rep}");
    assert_eq!(rep["payload_equal"], n);
    assert_eq!(rep["values_equal"], n);
    let f = &summary(&sum)["foxglove"];
    assert_eq!(f["dropped"], 0, "{f}");
    assert_eq!(f["clients_max"], 1, "{f}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn without_a_client_the_replay_is_unchanged_and_nothing_is_sent() {
    let d = dir("noclient");
    let with = d.join("with.mcap");
    let without = d.join("without.mcap");
    let (sw, so) = (d.join("with.json"), d.join("without.json"));
    let input = sample("flow-pressure.mcap");
    let r = run(
        &[
            "replay",
            s(&input),
            "--record",
            s(&with),
            "--summary",
            s(&sw),
        ],
        false,
        &with,
        &d,
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let o = evdp(&[
        "replay",
        s(&input),
        "--record",
        s(&without),
        "--summary",
        s(&so),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (mut a, b) = (summary(&sw), summary(&so));
    let f = a
        .as_object_mut()
        .and_then(|m| m.remove("foxglove"))
        .expect("foxglove block");
    assert_eq!(f["clients_max"], 0, "{f}");
    assert_eq!(f["sent"], 0, "{f}");
    assert_eq!(f["dropped"], 0, "{f}");
    assert!(f["published"].as_u64().unwrap_or(0) > 0, "{f}");
    // the same figures with and without the server
    assert_eq!(a, b);
    assert!(b.get("foxglove").is_none(), "{b}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_addresses_are_refused_with_the_value() {
    for bad in ["127.0.0.1:65536", "8765", "127.0.0.1:x"] {
        let o = evdp(&[
            "replay",
            s(&sample("flow-angle.mcap")),
            "--foxglove",
            bad,
            "--quiet",
        ]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(bad) && e.contains("HOST:PORT"), "{e}");
    }
    let o = evdp(&[
        "rig",
        "emulate",
        "--preset",
        "prototype",
        "--bus",
        "none",
        "--protocol",
        "flow-angle",
        "--foxglove-wait",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(2), "--foxglove-wait needs --foxglove");
    // a port that is taken is a runtime failure that names the address
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = taken.local_addr().expect("addr").to_string();
    let o = evdp(&[
        "replay",
        s(&sample("flow-angle.mcap")),
        "--foxglove",
        &addr,
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains(&addr));
}

/// Every message path of the shipped layout names a field of its topic's message type.
#[test]
fn the_layout_plots_fields_that_exist() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/foxglove/evdp-layout.json");
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(&p).expect("layout")).expect("JSON");
    let types = [
        ("/evdp/rig/sample", "evdp_msgs/msg/RigSample"),
        ("/evdp/twin/prediction", "evdp_msgs/msg/TwinPrediction"),
        ("/evdp/twin/residual", "evdp_msgs/msg/Residual"),
        ("/evdp/twin/diagnostics", "evdp_msgs/msg/Diagnostics"),
    ];
    let mut paths = Vec::new();
    fn collect(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    match (k.as_str(), x) {
                        ("value" | "path" | "topicPath", Value::String(s)) => out.push(s.clone()),
                        _ => collect(x, out),
                    }
                }
            }
            Value::Array(a) => a.iter().for_each(|x| collect(x, out)),
            _ => {}
        }
    }
    collect(&v["configById"], &mut paths);
    assert!(paths.len() >= 15, "{paths:?}");
    let mut seen = std::collections::BTreeSet::new();
    for path in &paths {
        let (topic, ty) = types
            .iter()
            .find(|(t, _)| path == t || path.starts_with(&format!("{t}.")))
            .unwrap_or_else(|| panic!("{path}: not a topic evdp publishes"));
        seen.insert(*topic);
        if let Some(field) = path.strip_prefix(&format!("{topic}.")) {
            let text = recordings::schema::definition(ty).expect("schema");
            let fields = recordings::schema::parse_fields(text);
            assert!(
                fields.iter().any(|f| f.name == field),
                "{path}: {ty} has no field {field}"
            );
        }
    }
    // measured, predicted, residual (alarms) and diagnostics are all shown
    assert_eq!(seen.len(), 4, "{seen:?}");
    for f in ["alarm_swash_angle", "alarm_flow", "alarm_pressure"] {
        assert!(paths.iter().any(|p| p.ends_with(f)), "{f}");
    }
}

/// SIGTERM while waiting for a client ends the run as it ends any replay: exit 0, a summary
/// with `stopped_by` and no sample.
#[test]
fn a_stop_during_the_wait_ends_the_replay_cleanly() {
    let d = dir("stopwait");
    let sum = d.join("summary.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_evdp"))
        .args([
            "replay",
            s(&sample("flow-angle.mcap")),
            "--summary",
            s(&sum),
        ])
        .args([
            "--foxglove",
            "127.0.0.1:0",
            "--foxglove-wait",
            "60",
            "--quiet",
        ])
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn evdp");
    let stderr = child.stderr.take().expect("stderr");
    let mut lines = BufReader::new(stderr).lines().map_while(Result::ok);
    let line = lines.next().unwrap_or_default();
    assert!(
        line.starts_with("foxglove: serving ws://127.0.0.1:"),
        "{line}"
    );
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(st.success());
    let rest: Vec<String> = lines.collect();
    let st = wait_bounded(&mut child, Duration::from_secs(60), "evdp");
    assert_eq!(st.code(), Some(0), "{rest:?}");
    let v = summary(&sum);
    assert_eq!(v["samples"], 0, "{v}");
    assert_eq!(v["stopped_by"], "SIGTERM", "{v}");
    assert_eq!(v["foxglove"]["clients_max"], 0, "{v}");
    let _ = std::fs::remove_dir_all(&d);
}
