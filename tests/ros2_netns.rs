//! ROS 2 tests of `evdp live --bus ros2[:ID]` and `evdp rig emulate --bus ros2[:ID]`.
//!
//! Every process that opens a DDS participant runs inside a network namespace the test creates
//! (`ip netns add`, loopback up, multicast routed to loopback) and deletes afterwards, also on
//! failure ([`Netns`] and [`Proc`] clean up in `Drop`): no DDS traffic leaves the machine's
//! loopback, and parallel tests do not see each other.
//!
//! Needs root (or CAP_SYS_ADMIN) for `ip netns`. Without it the DDS tests print `skipped: ...`
//! and pass, unless `EVDP_REQUIRE_NETNS=1`, when they fail. The Cyclone DDS peer is
//! `$EVDP_PYTHON tests/py/ros2_peer.py` (`EVDP_PYTHON` defaults to `python3`; it needs the
//! `cyclonedds` package); without it those tests skip, unless `EVDP_REQUIRE_PYTHON=1`.

use recordings::msgs::{Diagnostics, Residual, RigSample, RosMessage, TwinPrediction};
use recordings::reader::{read_all, ReadOptions, ReadStatus, Recording};
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const EVDP: &str = env!("CARGO_BIN_EXE_evdp");

fn tmp_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-ros2-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

// ------------------------------------------------------------------------------ namespaces

fn ip(args: &[&str]) -> Result<(), String> {
    match Command::new("ip").args(args).output() {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "`ip {}` failed: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("cannot run `ip` (package iproute2): {e}")),
    }
}

/// A network namespace with loopback up and multicast routed to it; deleted on drop, after
/// killing whatever still runs in it.
struct Netns {
    name: String,
}

static NS_COUNTER: AtomicU32 = AtomicU32::new(0);

impl Netns {
    /// `None` (test skipped) when namespaces cannot be made here and EVDP_REQUIRE_NETNS is not 1.
    fn create(test: &str) -> Option<Netns> {
        let n = NS_COUNTER.fetch_add(1, Ordering::SeqCst);
        let name = format!("evdp-{}-{n}-{test}", std::process::id());
        let name: String = name.chars().take(40).collect();
        if let Err(why) = ip(&["netns", "add", &name]) {
            let msg = format!("cannot create a network namespace ({why}); the DDS tests need root or CAP_SYS_ADMIN");
            if std::env::var("EVDP_REQUIRE_NETNS").is_ok_and(|v| v == "1") {
                panic!("EVDP_REQUIRE_NETNS=1 but {msg}");
            }
            println!("skipped: {msg} (set EVDP_REQUIRE_NETNS=1 to make this a failure)");
            return None;
        }
        let ns = Netns { name };
        ip(&["-n", &ns.name, "link", "set", "lo", "up"]).expect("loopback up in the namespace");
        ip(&["-n", &ns.name, "route", "add", "224.0.0.0/4", "dev", "lo"])
            .expect("multicast route in the namespace");
        Some(ns)
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.name, program]);
        c
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // anything still running in the namespace was started by this test
        if let Ok(o) = Command::new("ip")
            .args(["netns", "pids", &self.name])
            .output()
        {
            for pid in String::from_utf8_lossy(&o.stdout).split_whitespace() {
                let _ = Command::new("kill").args(["-KILL", pid]).status();
            }
        }
        let _ = ip(&["netns", "del", &self.name]);
    }
}

// ------------------------------------------------------------------------------ processes

/// A child process whose stderr is collected; killed on drop if still running.
struct Proc {
    child: Option<Child>,
    stderr: Arc<Mutex<String>>,
    what: String,
}

impl Proc {
    fn spawn(mut cmd: Command, what: &str) -> Proc {
        cmd.stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {what}: {e}"));
        let stderr = Arc::new(Mutex::new(String::new()));
        let err = child.stderr.take().expect("stderr");
        let buf = Arc::clone(&stderr);
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                let mut b = buf.lock().expect("lock");
                b.push_str(&line);
                b.push('\n');
            }
        });
        Proc {
            child: Some(child),
            stderr,
            what: what.to_string(),
        }
    }

    fn stderr(&self) -> String {
        self.stderr.lock().expect("lock").clone()
    }

    /// Wait until stderr contains `needle`.
    fn wait_for(&mut self, needle: &str, timeout: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if self.stderr().contains(needle) {
                return;
            }
            if let Some(Ok(Some(st))) = self.child.as_mut().map(|c| c.try_wait()) {
                panic!(
                    "{} exited ({st}) before printing `{needle}`:\n{}",
                    self.what,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!(
            "{} did not print `{needle}` within {timeout:?}:\n{}",
            self.what,
            self.stderr()
        );
    }

    fn signal(&self, sig: &str) {
        if let Some(c) = &self.child {
            let _ = Command::new("kill")
                .args([sig, &c.id().to_string()])
                .status();
        }
    }

    /// Wait for the exit (killing it after `timeout`); returns (exit code, stdout, stderr).
    fn wait(&mut self, timeout: Duration) -> (Option<i32>, String, String) {
        let mut child = self.child.take().expect("not waited yet");
        let t0 = Instant::now();
        loop {
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
            if t0.elapsed() > timeout {
                let _ = child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().expect("wait");
        std::thread::sleep(Duration::from_millis(50)); // let the stderr thread finish
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            self.stderr(),
        )
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

// ------------------------------------------------------------------------------ the Python peer

fn python() -> String {
    std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn peer_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/ros2_peer.py")
}

/// Whether the Cyclone DDS peer can run; skip (or fail under EVDP_REQUIRE_PYTHON=1) otherwise.
fn cyclone_available() -> bool {
    let ok = Command::new(python())
        .args(["-c", "import cyclonedds.domain, cyclonedds.idl"])
        .output();
    let why = match ok {
        Ok(o) if o.status.success() => return true,
        Ok(o) => format!(
            "`{} -c 'import cyclonedds'` failed: {}",
            python(),
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("cannot run {}: {e}", python()),
    };
    if std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1") {
        panic!("EVDP_REQUIRE_PYTHON=1 but the Cyclone DDS peer is unavailable: {why}");
    }
    println!("skipped: {why} (set EVDP_PYTHON to a Python with `pip install cyclonedds`)");
    false
}

fn run_peer(ns: &Netns, args: &[&str]) -> serde_json::Value {
    let mut cmd = ns.command(&python());
    cmd.arg(peer_script()).args(args);
    let mut p = Proc::spawn(cmd, "the Cyclone DDS peer");
    let (code, out, err) = p.wait(Duration::from_secs(40));
    assert_eq!(code, Some(0), "peer {args:?} failed:\n{err}");
    serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("peer output is not JSON ({e}): {out}\n{err}"))
}

// ------------------------------------------------------------------------------ helpers

fn live(ns: &Netns, bus: &str, record: &Path, env: &[(&str, &str)]) -> Proc {
    let mut cmd = ns.command(EVDP);
    cmd.args([
        "live",
        "--bus",
        bus,
        "--preset",
        "prototype",
        "--record",
        record.to_str().expect("path"),
    ]);
    cmd.env_remove("ROS_DOMAIN_ID");
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut p = Proc::spawn(cmd, "evdp live");
    p.wait_for("live: twin on ROS 2 domain", Duration::from_secs(30));
    p
}

fn stop(p: &mut Proc) -> String {
    stop_with(p, "-INT")
}

fn stop_with(p: &mut Proc, sig: &str) -> String {
    p.signal(sig);
    let (code, _, err) = p.wait(Duration::from_secs(20));
    assert_eq!(
        code,
        Some(0),
        "{} did not exit 0 after kill {sig}:\n{err}",
        p.what
    );
    err
}

fn recording(path: &Path) -> Recording {
    let r = read_all(path, ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        r.status,
        ReadStatus::Complete,
        "{} is not a complete file",
        path.display()
    );
    r
}

fn stamps<M: RosMessage>(r: &Recording, topic: &str, stamp: impl Fn(&M) -> u64) -> Vec<u64> {
    r.messages
        .iter()
        .filter(|m| &*m.topic == topic)
        .map(|m| stamp(&m.decode::<M>().expect("decode")))
        .collect()
}

/// Every recorded sample is answered by a prediction and a residual with its stamp, and the
/// file carries params.toml and diagnostics.
fn check_live_recording(r: &Recording) -> Vec<u64> {
    let samples = stamps::<RigSample>(r, "/evdp/rig/sample", |m| m.header.stamp.to_nanos());
    let preds = stamps::<TwinPrediction>(r, "/evdp/twin/prediction", |m| m.header.stamp.to_nanos());
    let res = stamps::<Residual>(r, "/evdp/twin/residual", |m| m.header.stamp.to_nanos());
    let diags: Vec<Diagnostics> = r
        .messages
        .iter()
        .filter(|m| &*m.topic == "/evdp/twin/diagnostics")
        .map(|m| m.decode().expect("diag"))
        .collect();
    assert!(!samples.is_empty(), "no rig samples recorded");
    assert_eq!(
        samples, preds,
        "a prediction for every received sample, in order"
    );
    assert_eq!(
        samples, res,
        "a residual for every received sample, in order"
    );
    let last = diags.last().expect("diagnostics recorded");
    assert!(last.status.starts_with("stopped"), "{}", last.status);
    assert_eq!(last.samples_received as usize, samples.len());
    assert!(
        last.steps >= samples.len() as u64
            && last.step_time_mean_s > 0.0
            && last.step_time_p99_s >= last.step_time_mean_s * 0.5
    );
    let params = r
        .attachments
        .iter()
        .find(|a| a.name == "params.toml")
        .expect("params.toml attached");
    assert!(!params.data.is_empty(), "params.toml is empty");
    for m in r
        .messages
        .iter()
        .filter(|m| &*m.topic == "/evdp/twin/prediction")
    {
        assert!(
            m.log_time >= m.publish_time,
            "prediction published before its sample was measured"
        );
    }
    samples
}

// ------------------------------------------------------------------------------ tests

#[test]
fn bad_bus_values_exit_2() {
    // parsed before any participant is opened, so no namespace is needed
    let run = |args: &[&str], env: Option<&str>| -> Output {
        let mut c = Command::new(EVDP);
        c.args(args).env_remove("ROS_DOMAIN_ID");
        if let Some(v) = env {
            c.env("ROS_DOMAIN_ID", v);
        }
        c.output().expect("run evdp")
    };
    for bus in [
        "ros2:",
        "ros2:233",
        "ros2:-1",
        "ros2:abc",
        "ros2:1.5",
        "ros2:70000",
    ] {
        for cmd in [
            &["live", "--bus", bus][..],
            &["rig", "emulate", "--preset", "prototype", "--bus", bus][..],
        ] {
            let o = run(cmd, None);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{cmd:?}: {err}");
            assert!(
                err.contains(bus) && err.contains("232"),
                "{cmd:?}: the message names the value and the range: {err}"
            );
        }
    }
    let o = run(&["live", "--bus", "ros2"], Some("banana"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("ROS_DOMAIN_ID") && err.contains("banana"),
        "{err}"
    );
    let o = run(&["live", "--bus", "bogus"], None);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn cyclone_peer_publishes_samples_and_receives_predictions() {
    if !cyclone_available() {
        return;
    }
    let Some(ns) = Netns::create("peer") else {
        return;
    };
    let dir = tmp_dir("peer");
    let rec = dir.join("live.mcap");
    let mut twin = live(&ns, "ros2:17", &rec, &[]);
    let peer = run_peer(
        &ns,
        &[
            "publish", "--domain", "17", "--count", "1000", "--rate", "1000",
        ],
    );
    let err = stop(&mut twin);
    assert_eq!(
        peer["matched_readers"], 1,
        "the peer matched the twin's sample reader: {peer}\n{err}"
    );
    assert_eq!(peer["sent"], 1000);
    assert_eq!(
        peer["answered"], 1000,
        "every sample answered by a prediction: {peer}\n{err}"
    );
    assert!(
        peer["residuals"].as_u64().expect("residuals") >= 1000,
        "{peer}"
    );
    assert!(
        !peer["diagnostics"].as_array().expect("diag").is_empty() || err.contains("stopped"),
        "{peer}"
    );
    let r = recording(&rec);
    let samples = check_live_recording(&r);
    let sent: BTreeSet<u64> = peer["stamps"]
        .as_array()
        .expect("stamps")
        .iter()
        .map(|v| v.as_u64().expect("u64"))
        .collect();
    assert_eq!(
        samples.iter().copied().collect::<BTreeSet<u64>>(),
        sent,
        "the recording holds exactly the peer's samples"
    );
    let first: RigSample = r
        .messages
        .iter()
        .find(|m| &*m.topic == "/evdp/rig/sample")
        .expect("s")
        .decode()
        .expect("d");
    assert_eq!(first.header.frame_id, "cyclone_peer");
    assert!(
        first.shaft_torque.is_nan() && (first.pressure_a - 10e6).abs() < 1e-6,
        "fields arrive in .msg order: {first:?}"
    );
    println!(
        "peer round trip p50 {:?} s, p99 {:?} s (includes the peer's polling); twin: {}",
        peer["rtt_p50_s"],
        peer["rtt_p99_s"],
        err.lines().last().unwrap_or("")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn emulator_and_live_in_one_namespace() {
    let Some(ns) = Netns::create("emu") else {
        return;
    };
    let dir = tmp_dir("emu");
    let (live_rec, emu_rec) = (dir.join("live.mcap"), dir.join("emu.mcap"));
    let mut twin = live(&ns, "ros2", &live_rec, &[]);
    let mut cmd = ns.command(EVDP);
    cmd.args([
        "rig",
        "emulate",
        "--bus",
        "ros2:0",
        "--preset",
        "prototype",
        "--protocol",
        "flow-angle",
        "--record",
        emu_rec.to_str().expect("p"),
    ]);
    cmd.env_remove("ROS_DOMAIN_ID");
    let mut emu = Proc::spawn(cmd, "evdp rig emulate");
    emu.wait_for("emulate: rig on ROS 2 domain 0", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(3));
    let emu_err = stop(&mut emu);
    let live_err = stop(&mut twin);
    let e = recording(&emu_rec);
    let emitted: BTreeSet<u64> =
        stamps::<RigSample>(&e, "/evdp/rig/sample", |m| m.header.stamp.to_nanos())
            .into_iter()
            .collect();
    assert!(
        emitted.len() > 2000,
        "about 1000 samples/s for 3 s: {}\n{emu_err}",
        emitted.len()
    );
    assert!(
        e.attachments.iter().any(|a| a.name == "params.toml")
            && e.attachments.iter().any(|a| a.name == "truth.toml")
    );
    let r = recording(&live_rec);
    let got = check_live_recording(&r);
    assert!(
        got.len() as f64 > 0.8 * emitted.len() as f64,
        "the twin received most samples: {} of {}\n{live_err}",
        got.len(),
        emitted.len()
    );
    assert!(
        got.iter().all(|s| emitted.contains(s)),
        "only the emulator's samples"
    );
    let meta = r.metadata_named("evdp").expect("evdp metadata");
    assert_eq!(meta.get("bus").map(String::as_str), Some("ros2:0"));
    println!(
        "{}",
        live_err
            .lines()
            .filter(|l| l.contains("latency") || l.contains("received"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn domain_ids_are_isolated_and_ros_domain_id_is_read() {
    if !cyclone_available() {
        return;
    }
    let Some(ns) = Netns::create("dom") else {
        return;
    };
    let dir = tmp_dir("dom");
    let rec = dir.join("live.mcap");
    // the twin takes its domain from ROS_DOMAIN_ID
    let mut twin = live(&ns, "ros2", &rec, &[("ROS_DOMAIN_ID", "42")]);
    assert!(twin.stderr().contains("domain 42"), "{}", twin.stderr());
    let other = run_peer(
        &ns,
        &[
            "publish",
            "--domain",
            "43",
            "--count",
            "300",
            "--wait-match",
            "1.5",
            "--linger",
            "0.5",
        ],
    );
    assert_eq!(
        other["matched_readers"], 0,
        "a peer on domain 43 sees no twin: {other}"
    );
    assert_eq!(other["predictions"], 0, "{other}");
    let same = run_peer(&ns, &["publish", "--domain", "42", "--count", "300"]);
    let err = stop_with(&mut twin, "-TERM");
    assert_eq!(
        same["answered"], 300,
        "a peer on domain 42 is answered: {same}\n{err}"
    );
    let r = recording(&rec);
    let got = check_live_recording(&r);
    assert_eq!(got.len(), 300, "only domain 42's samples reached the twin");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn emulator_accepts_protocol_commands() {
    if !cyclone_available() {
        return;
    }
    let Some(ns) = Netns::create("cmd") else {
        return;
    };
    let mut cmd = ns.command(EVDP);
    cmd.args([
        "rig",
        "emulate",
        "--bus",
        "ros2:21",
        "--preset",
        "prototype",
        "--protocol",
        "flow-angle",
    ]);
    let mut emu = Proc::spawn(cmd, "evdp rig emulate");
    emu.wait_for("emulate: rig on ROS 2 domain 21", Duration::from_secs(30));
    let peer = run_peer(
        &ns,
        &[
            "command",
            "--domain",
            "21",
            "--pause",
            "0.7",
            "start flow-pressure",
            "dance",
            "stop",
        ],
    );
    let (code, _, err) = emu.wait(Duration::from_secs(20));
    assert_eq!(code, Some(0), "`stop` ends the run with exit 0:\n{err}");
    assert_eq!(peer["matched_readers"], 1, "{peer}");
    assert!(err.contains("`start flow-pressure` received"), "{err}");
    assert!(err.contains("`dance` ignored"), "{err}");
    assert!(err.contains("`stop` received"), "{err}");
    assert!(
        err.contains("2 run(s)") && err.contains("last `flow-pressure`"),
        "{err}"
    );
    assert!(
        peer["samples_heard_after"][0].as_u64().expect("n") > 300,
        "the rig kept publishing: {peer}"
    );
}
