//! SocketCAN end-to-end tests of the `evdp` binary on virtual CAN interfaces (vcan), with
//! can-utils (`candump`, `cansend`), Python `cantools` and `python-can` as independent peers.
//!
//! # How they run
//! The tests proper are the `#[ignore]`d `vcan_*` functions. They need a kernel with SocketCAN
//! and the right to create interfaces, which the machines of this project do not have, so
//! `vcan_suite` (a normal test) runs them:
//! - **directly** (`THIS_BINARY --ignored vcan_`) where the host has AF_CAN: `modprobe vcan`
//!   and `ip link add ... type vcan` work and a CAN socket opens on the new interface;
//! - otherwise **inside a throw-away VM** (`scripts/vcan-vm.sh`: a Debian kernel under qemu
//!   with the host root shared read-only, so this very test binary, `evdp`, can-utils and the
//!   Python venv run unchanged inside), and the exit code comes back from the guest;
//! - or not at all when neither is possible: then `vcan_suite` says why and passes, unless
//!   `EVDP_REQUIRE_VCAN=1`, when it fails (CI sets it: a test that cannot run is a failure).
//!
//! The inner run executes the functional tests two at a time, then the bench alone (so that its
//! figures are not those of a shared CPU); `vcan_suite` checks that every `vcan_*` test ran
//! and passed. Environment: `EVDP_PYTHON` (a python with cantools and python-can; default
//! `python3`), `EVDP_VCAN_ONLY=SUBSTRING` (run only matching inner tests),
//! `EVDP_VCAN_BENCH_S` (seconds of the 1 kHz latency run of `vcan_bench_latency_and_burst`,
//! default 5; 600 for the 10-minute figure), `EVDP_VCAN_BENCH_RT=1` (the twin under
//! SCHED_FIFO in that run), `EVDP_VCAN_BURST_S` (seconds of the 20,000
//! frames/s burst, default 3), `EVDP_VCAN_BENCH_INPUT` (the bench's pre-computed rig samples,
//! an MCAP; `vcan_suite` makes it natively before it starts the VM, so that the rig's plant
//! model, slow under the VM's emulated floating point, is not computed beside the twin).
//!
//! Every test creates and deletes its own interface and kills what it started (also when it
//! fails); the rig runs at 250 Hz in the functional tests so that they do not depend on how
//! fast an emulated CPU is; the bench runs at the rig's 1 kHz.

use recordings::msgs::{topics, CanFrame, Diagnostics, Residual, RigSample, TwinPrediction};
use recordings::reader::{read_all, ReadOptions, ReadStatus, Recording};
use rig_io::can::{RawFrame, RigCodec, DBC_FILE_NAME, DBC_TEXT};
use serde_json::Value;
use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

const EVDP: &str = env!("CARGO_BIN_EXE_evdp");
const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/rig_io/dbc/evdp_rig.dbc");
const VM_SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/vcan-vm.sh");

fn env_is(name: &str, v: &str) -> bool {
    std::env::var(name).is_ok_and(|x| x == v)
}

fn python() -> String {
    std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into())
}

// ------------------------------------------------------------------------------ the driver

fn run_quiet(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Can this host create vcan interfaces and open CAN sockets on them?
fn host_has_can() -> Result<(), String> {
    let _ = run_quiet("modprobe", &["-q", "vcan"]);
    let name = format!("evprobe{}", std::process::id() % 10_000);
    if !run_quiet("ip", &["link", "add", "dev", &name, "type", "vcan"]) {
        return Err(
            "`ip link add ... type vcan` fails here (no vcan module or no CAP_NET_ADMIN)".into(),
        );
    }
    let ok = rig_io::can::SyncBus::open(&name, Duration::from_millis(10))
        .map(|_| ())
        .map_err(|e| format!("a CAN socket does not open: {e}"));
    let _ = run_quiet("ip", &["link", "del", "dev", &name]);
    ok
}

fn inner_test_names(exe: &Path, filter: &str) -> Vec<String> {
    let out = Command::new(exe)
        .args(["--list", "--ignored", "--format", "terse"])
        .output()
        .expect("list tests");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.strip_suffix(": test"))
        .filter(|n| n.starts_with("vcan_") && *n != "vcan_suite" && n.contains(filter))
        .map(str::to_string)
        .collect()
}

#[test]
fn vcan_suite() {
    if env_is("EVDP_IN_VCAN_VM", "1") || env_is("EVDP_VCAN_DIRECT", "1") {
        return; // the inner run: the ignored tests are what runs there
    }
    let require = env_is("EVDP_REQUIRE_VCAN", "1");
    let exe = std::env::current_exe().expect("test binary");
    let filter = std::env::var("EVDP_VCAN_ONLY").unwrap_or_default();
    let names = inner_test_names(&exe, &filter);
    assert!(!names.is_empty(), "no vcan_ tests match `{filter}`");
    // the functional tests two at a time, then the bench alone (so that its figures are not
    // those of a shared CPU)
    let f = if filter.is_empty() {
        "vcan_".to_string()
    } else {
        filter.clone()
    };
    let e = shell_quote(&exe.display().to_string());
    let script = format!(
        "{e} --ignored --test-threads 2 --color never --skip vcan_bench {f} && {e} --ignored --test-threads 1 --color never vcan_bench --nocapture | grep -v '^running 0 tests' ; exit ${{PIPESTATUS[0]}}",
        f = shell_quote(&f)
    );
    let script = if filter.is_empty() || "vcan_bench".contains(&filter) || filter.contains("bench")
    {
        script
    } else {
        format!(
            "{e} --ignored --test-threads 2 --color never {}",
            shell_quote(&f)
        )
    };
    let runs_bench = names.iter().any(|n| n.starts_with("vcan_bench"));
    // the bench's figures depend on what else this host runs: say so beside them
    let loadavg = || {
        std::fs::read_to_string("/proc/loadavg")
            .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
            .unwrap_or_default()
    };
    let load_before = loadavg();
    let args: Vec<String> = vec!["-c".into(), script];
    let t0 = Instant::now();
    // the bench's rig samples, computed here (natively) rather than beside the twin
    let bench_input = bench_input_path(env_secs("EVDP_VCAN_BENCH_S", 5.0));
    if runs_bench {
        make_bench_input(&bench_input, env_secs("EVDP_VCAN_BENCH_S", 5.0));
    }
    let (how, out): (&str, Output) = match host_has_can() {
        Ok(()) => (
            "directly (this host has SocketCAN)",
            Command::new("bash")
                .args(&args)
                .env("EVDP_VCAN_DIRECT", "1")
                .env("EVDP_VCAN_BENCH_INPUT", &bench_input)
                .output()
                .expect("run the vcan tests"),
        ),
        Err(why_not) => {
            let vm_ready = Path::new(VM_SCRIPT).exists()
                && run_quiet("sh", &["-c", "command -v qemu-system-x86_64"]);
            if !vm_ready {
                let msg = format!("SocketCAN tests cannot run: {why_not}, and no VM (scripts/vcan-vm.sh needs qemu-system-x86, linux-image-amd64, busybox-static, cpio: scripts/deps/40-can.sh)");
                assert!(!require, "EVDP_REQUIRE_VCAN=1 but {msg}");
                println!("skipped: {msg}");
                return;
            }
            let budget = 420.0
                + 2.0 * env_secs("EVDP_VCAN_BENCH_S", 5.0)
                + 2.0 * env_secs("EVDP_VCAN_BURST_S", 3.0);
            let mut vm_args: Vec<String> = vec![
                "--timeout".into(),
                format!("{budget:.0}"),
                "--".into(),
                "bash".into(),
            ];
            vm_args.extend(args.iter().cloned());
            (
                "inside the qemu VM (scripts/vcan-vm.sh)",
                Command::new(VM_SCRIPT)
                    .args(&vm_args)
                    .env("EVDP_VCAN_BENCH_INPUT", &bench_input)
                    .output()
                    .expect("run scripts/vcan-vm.sh"),
            )
        }
    };
    let stdout = String::from_utf8_lossy(&out.stdout);
    if runs_bench {
        let _ = std::fs::remove_file(&bench_input);
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!(
        "vcan tests ran {how} in {:.1} s (host load average before {load_before}, after {}):\n{stdout}",
        t0.elapsed().as_secs_f64(),
        loadavg()
    );
    eprintln!("{stderr}");
    if out.status.code() == Some(125) && !require {
        println!("skipped: the VM could not run the tests (see above)");
        return;
    }
    assert!(
        out.status.success(),
        "vcan tests failed (exit {:?}); see the output above",
        out.status.code()
    );
    let passed: usize = stdout
        .lines()
        .filter_map(|l| {
            l.strip_prefix("test result: ok. ")
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse::<usize>().ok())
        })
        .sum();
    assert_eq!(
        passed,
        names.len(),
        "every vcan test ran and passed: expected {names:?}"
    );
    for n in &names {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("test {n} ...")))
            .unwrap_or_else(|| panic!("{n} did not run"));
        assert!(
            !line.contains("FAILED") && !line.contains("ignored"),
            "{n}: {line}"
        );
    }
}

// ------------------------------------------------------------------------------ helpers

fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn require_can() {
    assert!(
        env_is("EVDP_IN_VCAN_VM", "1") || env_is("EVDP_VCAN_DIRECT", "1") || host_has_can().is_ok(),
        "this test needs SocketCAN with vcan: run it through `vcan_suite` (which uses scripts/vcan-vm.sh when the host has none)"
    );
}

fn work_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-can-{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("work dir");
    d
}

/// A vcan interface for one test; deleted on drop.
struct Vcan {
    name: String,
}

impl Vcan {
    fn new(tag: u32) -> Vcan {
        require_can();
        let _ = run_quiet("modprobe", &["-q", "vcan"]);
        let name = format!("evc{tag}x{}", std::process::id() % 100_000);
        let _ = run_quiet("ip", &["link", "del", "dev", &name]);
        let o = Command::new("ip")
            .args(["link", "add", "dev", &name, "type", "vcan"])
            .output()
            .expect("ip");
        assert!(
            o.status.success(),
            "ip link add {name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        ip_link(&name, "up");
        Vcan { name }
    }
    fn bus(&self) -> String {
        format!("can:{}", self.name)
    }
}

impl Drop for Vcan {
    fn drop(&mut self) {
        let _ = run_quiet("ip", &["link", "del", "dev", &self.name]);
    }
}

fn ip_link(name: &str, state: &str) {
    let o = Command::new("ip")
        .args(["link", "set", name, state])
        .output()
        .expect("ip");
    assert!(
        o.status.success(),
        "ip link set {name} {state}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A child process, killed on drop; stderr goes to a file.
struct Proc {
    child: Child,
    what: String,
    stderr: PathBuf,
}

impl Proc {
    fn spawn(what: &str, cmd: &str, args: &[String], dir: &Path, stdout: Option<&Path>) -> Proc {
        let stderr = dir.join(format!("{what}.stderr"));
        let out = match stdout {
            Some(p) => Stdio::from(std::fs::File::create(p).expect("stdout file")),
            None => Stdio::null(),
        };
        let child = Command::new(cmd)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(Stdio::from(
                std::fs::File::create(&stderr).expect("stderr file"),
            ))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {what} ({cmd}): {e}"));
        Proc {
            child,
            what: what.into(),
            stderr,
        }
    }
    fn evdp(what: &str, args: &[String], dir: &Path) -> Proc {
        Proc::spawn(what, EVDP, args, dir, None)
    }
    fn pid(&self) -> u32 {
        self.child.id()
    }
    fn signal(&self, sig: &str) {
        let _ = run_quiet("kill", &[&format!("-{sig}"), &self.pid().to_string()]);
    }
    fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
    /// Bytes of stderr so far (an offset for [`Proc::wait_for_after`]).
    fn stderr_len(&self) -> usize {
        self.stderr_text().len()
    }
    /// Waits until stderr contains `needle` (panics with the stderr after `timeout`).
    fn wait_for(&mut self, needle: &str, timeout: Duration) {
        self.wait_for_after(0, needle, timeout)
    }
    /// Waits until stderr after byte `offset` contains `needle` (panics with the stderr after
    /// `timeout`, or when the process exits first).
    fn wait_for_after(&mut self, offset: usize, needle: &str, timeout: Duration) {
        let t0 = Instant::now();
        loop {
            if self
                .stderr_text()
                .get(offset..)
                .is_some_and(|t| t.contains(needle))
            {
                return;
            }
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!(
                    "{} exited ({st}) before printing `{needle}`:\n{}",
                    self.what,
                    self.stderr_text()
                );
            }
            assert!(
                t0.elapsed() < timeout,
                "{} did not print `{needle}` within {timeout:?}:\n{}",
                self.what,
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Ok(Some(st)) = self.child.try_wait() {
                return st;
            }
            if t0.elapsed() > timeout {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "{} did not exit within {timeout:?}:\n{}",
                    self.what,
                    self.stderr_text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    /// SIGINT (or another signal), then wait for a successful exit.
    fn stop_ok(&mut self, sig: &str, timeout: Duration) {
        self.signal(sig);
        let st = self.wait(timeout);
        assert!(
            st.success(),
            "{} after SIG{sig}: {st}\n{}",
            self.what,
            self.stderr_text()
        );
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// One frame a [`Monitor`] saw: identifier, kernel receive time (ns since the Unix epoch),
/// data bytes.
#[derive(Clone, Copy)]
struct Seen {
    id: u32,
    rx_ns: u64,
    len: u8,
    data: [u8; 8],
}

/// A receive-only socket on the test's interface, read on a thread: every data frame with one
/// of `ids`, with its kernel receive timestamp. Tests wait on what it saw instead of sleeping.
struct Monitor {
    seen: std::sync::Arc<std::sync::Mutex<Vec<Seen>>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Monitor {
    fn start(iface: &str, ids: &[u32]) -> Monitor {
        use std::sync::atomic::Ordering;
        let bus = rig_io::can::SyncBus::open(iface, Duration::from_millis(50))
            .unwrap_or_else(|e| panic!("monitor socket on {iface}: {e}"));
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let ids: HashSet<u32> = ids.iter().copied().collect();
        let thread = {
            let (seen, stop) = (seen.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    match bus.recv() {
                        Ok(Some(rig_io::can::BusEvent::Data { frame, rx_ns })) => {
                            if ids.contains(&frame.id) {
                                if let Ok(mut v) = seen.lock() {
                                    v.push(Seen {
                                        id: frame.id,
                                        rx_ns,
                                        len: frame.len,
                                        data: frame.data,
                                    });
                                }
                            }
                        }
                        Ok(_) => {}
                        // the interface is down (ENETDOWN): the socket stays bound, keep reading
                        Err(_) => std::thread::sleep(Duration::from_millis(20)),
                    }
                }
            })
        };
        Monitor {
            seen,
            stop,
            thread: Some(thread),
        }
    }
    fn frames(&self, id: u32) -> Vec<Seen> {
        self.seen
            .lock()
            .map(|v| v.iter().filter(|f| f.id == id).copied().collect())
            .unwrap_or_default()
    }
    /// Frames with `id` received after `after_ns`.
    fn count(&self, id: u32, after_ns: u64) -> usize {
        self.seen
            .lock()
            .map(|v| {
                v.iter()
                    .filter(|f| f.id == id && f.rx_ns > after_ns)
                    .count()
            })
            .unwrap_or(0)
    }
    /// Waits until `n` frames with `id` arrived after `after_ns`; panics after `timeout` with
    /// `context()` (e.g. the processes' stderr).
    fn wait_count(
        &self,
        id: u32,
        after_ns: u64,
        n: usize,
        timeout: Duration,
        context: impl Fn() -> String,
    ) {
        let t0 = Instant::now();
        loop {
            let c = self.count(id, after_ns);
            if c >= n {
                return;
            }
            assert!(
                t0.elapsed() < timeout,
                "saw {c} of {n} frames {id:#x} within {timeout:?}:\n{}",
                context()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

fn live_args(bus: &str, dir: &Path, record: bool, extra: &[&str]) -> Vec<String> {
    let mut a = s(&["live", "--bus", bus, "--preset", "prototype", "--summary"]);
    a.push(dir.join("live.json").display().to_string());
    if record {
        a.push("--record".into());
        a.push(dir.join("live.mcap").display().to_string());
    }
    a.extend(extra.iter().map(|x| x.to_string()));
    a
}

fn emulate_args(bus: &str, duration_s: f64, rate_hz: f64, extra: &[&str]) -> Vec<String> {
    let protocol = if extra.contains(&"--protocol") {
        &[][..]
    } else {
        &["--protocol", "flow-angle"][..]
    };
    let mut a = s(&["rig", "emulate", "--bus", bus, "--preset", "prototype"]);
    a.extend(s(protocol));
    a.extend([
        "--duration".to_string(),
        format!("{duration_s}"),
        "--rate-hz".into(),
        format!("{rate_hz}"),
    ]);
    a.extend(extra.iter().map(|x| x.to_string()));
    a
}

fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("live.json")).expect("live summary");
    serde_json::from_str(&text).expect("summary JSON")
}

/// The `summary: {...}` JSON line a process printed on stderr.
fn stderr_summary(p: &Proc) -> Value {
    let text = p.stderr_text();
    let line = text
        .lines()
        .rev()
        .find_map(|l| l.strip_prefix("summary: "))
        .unwrap_or_else(|| panic!("{} printed no summary:\n{text}", p.what));
    serde_json::from_str(line).expect("summary JSON")
}

fn n(v: &Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("summary lacks {k}: {v}"))
}

fn recording(path: &Path) -> Recording {
    let r = read_all(path, ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        r.status,
        ReadStatus::Complete,
        "{} is not a complete MCAP file",
        path.display()
    );
    r
}

fn raw_of(f: &CanFrame) -> RawFrame {
    RawFrame {
        id: f.id,
        extended: f.is_extended,
        len: f.dlc,
        data: f.data,
    }
}

/// Runs a Python script (stdin: `input`), returns its stdout as JSON.
fn run_python(script: &str, args: &[String], input: &str, timeout: Duration) -> Value {
    let mut child = Command::new(python())
        .arg("-c")
        .arg(script)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run {} (set EVDP_PYTHON to a python with cantools and python-can): {e}",
                python()
            )
        });
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("python stdin");
    // a watchdog kills it after `timeout`; the output is read as it comes (a full pipe would
    // block the script)
    let pid = child.id();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watchdog = {
        let done = done.clone();
        std::thread::spawn(move || {
            let t0 = Instant::now();
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                if t0.elapsed() > timeout {
                    let _ = run_quiet("kill", &["-9", &pid.to_string()]);
                    return true;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            false
        })
    };
    let out = child.wait_with_output().expect("python output");
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    assert!(
        !watchdog.join().unwrap_or(false),
        "python did not finish within {timeout:?}"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "python failed ({}):\n{stderr}",
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "python printed no JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

const CANTOOLS_DECODE_CANDUMP: &str = r#"
import json, re, sys, cantools
db = cantools.database.load_file(sys.argv[1])
frames = []
decoded, limit = 0, int(sys.argv[3])
for line in open(sys.argv[2]):
    m = re.match(r"\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)$", line.strip())
    if not m:
        continue
    fid, data = int(m.group(2), 16), bytes.fromhex(m.group(3))
    try:
        msg = db.get_message_by_frame_id(fid)
    except KeyError:
        frames.append({"id": fid, "data": data.hex(), "name": None}); continue
    if len(data) != msg.length:
        frames.append({"id": fid, "data": data.hex(), "name": msg.name, "bad_length": True}); continue
    decoded += msg.name.startswith("Twin")
    if not msg.name.startswith("Twin") or decoded > limit:
        frames.append({"id": fid, "name": msg.name}); continue   # counted, not decoded (time)
    raw = msg.decode(data, decode_choices=False, scaling=False)
    val = msg.decode(data, decode_choices=False, scaling=True)
    frames.append({"id": fid, "data": data.hex(), "name": msg.name, "ts": float(m.group(1)),
                   "raw": {k: int(v) for k, v in raw.items()}, "value": {k: float(v) for k, v in val.items()}})
print(json.dumps(frames))
"#;

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("hex"))
        .collect()
}

// ------------------------------------------------------------------------------ the tests

/// The emulator and `evdp live` on a vcan bus for several seconds; candump captures the bus and
/// cantools decodes the twin's frames with our DBC; SIGINT while samples still arrive leaves a
/// complete recording that holds what the bus carried.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_emulator_and_live_record_decode_and_stop_on_sigint() {
    let dir = work_dir("e2e");
    let can = Vcan::new(1);
    let mut live = Proc::evdp("live", &live_args(&can.bus(), &dir, true, &[]), &dir);
    live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
    // candump: the twin's identifiers (0x200..0x2ff) and the command frame (0x080)
    let dump_path = dir.join("candump.log");
    let mut dump = Proc::spawn(
        "candump",
        "candump",
        &s(&[
            "-L",
            "-r",
            "4194304",
            &format!("{},200:700,080:7FF", can.name),
        ]),
        &dir,
        Some(&dump_path),
    );
    std::thread::sleep(Duration::from_millis(300));
    let emu_rec = dir.join("emu.mcap");
    let mut emu = Proc::evdp(
        "emulate",
        &{
            let mut a = emulate_args(&can.bus(), 6.0, 250.0, &[]);
            a.extend(["--record".into(), emu_rec.display().to_string()]);
            a
        },
        &dir,
    );
    emu.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
    // let samples flow, then SIGINT the twin while the rig still sends
    let t_run = Instant::now();
    while t_run.elapsed() < Duration::from_secs(4) {
        std::thread::sleep(Duration::from_millis(100));
    }
    live.stop_ok("INT", Duration::from_secs(30));
    let st = emu.wait(Duration::from_secs(60));
    assert!(st.success(), "emulator: {st}\n{}", emu.stderr_text());
    dump.stop_ok("INT", Duration::from_secs(10));
    let live_err = live.stderr_text();
    assert!(live_err.contains("stopped (SIGINT)"), "{live_err}");

    // the recording is complete and holds the run
    let rec = recording(&dir.join("live.mcap"));
    let counts = rec.counts();
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    let preds: Vec<TwinPrediction> = rec
        .decode_topic(topics::TWIN_PREDICTION)
        .expect("predictions");
    let res: Vec<Residual> = rec.decode_topic(topics::TWIN_RESIDUAL).expect("residuals");
    let diags: Vec<Diagnostics> = rec
        .decode_topic(topics::TWIN_DIAGNOSTICS)
        .expect("diagnostics");
    let rx: Vec<CanFrame> = rec.decode_topic(topics::CAN_RX).expect("rx");
    let tx: Vec<CanFrame> = rec.decode_topic(topics::CAN_TX).expect("tx");
    assert!(
        samples.len() >= 300,
        "{} samples in ~4 s at 250 Hz: {counts:?}",
        samples.len()
    );
    assert_eq!(preds.len(), samples.len());
    assert_eq!(res.len(), samples.len());
    assert!(
        diags.len() >= 3
            && diags
                .last()
                .is_some_and(|d| d.status.starts_with("stopped")),
        "{:?}",
        diags.last()
    );
    assert!(
        rx.len() >= 3 * samples.len(),
        "every group frame logged raw"
    );
    assert!(tx.len() >= 2 * samples.len(), "two twin frames per sample");
    assert_eq!(
        rec.attachment(DBC_FILE_NAME).expect("DBC attached").data,
        DBC_TEXT.as_bytes()
    );
    assert!(rec.attachment("params.toml").is_some());
    let meta = rec.metadata_named("evdp").expect("evdp metadata");
    assert_eq!(
        meta.get("bus").map(String::as_str),
        Some(can.bus().as_str())
    );
    assert!(
        meta.get("can_timestamps")
            .is_some_and(|v| v.contains("kernel")),
        "{meta:?}"
    );
    // stamps: kernel receive times, increasing, publish_time = stamp; values are the rig's
    let pubs: Vec<u64> = rec
        .messages
        .iter()
        .filter(|m| &*m.topic == topics::RIG_SAMPLE)
        .map(|m| m.publish_time)
        .collect();
    for (s, p) in samples.iter().zip(&pubs) {
        assert_eq!(s.header.stamp.to_nanos(), *p);
    }
    assert!(pubs.windows(2).all(|w| w[1] > w[0]));
    let mid = &samples[samples.len() / 2];
    assert!(
        (mid.shaft_speed - 733.0).abs() < 10.0
            && (mid.pressure_a.max(mid.pressure_b) - 3.5e6).abs() < 0.5e6,
        "{mid:?}"
    );
    assert!(preds
        .iter()
        .skip(50)
        .all(|p| p.swash_angle.is_finite() && p.flow_a.is_finite()));
    // what the twin read is what the rig sent: every rig frame in /can/rx is one of the
    // emulator's /can/tx frames (byte for byte)
    let emu = recording(&emu_rec);
    let emu_tx: HashSet<(u32, Vec<u8>)> = emu
        .decode_topic::<CanFrame>(topics::CAN_TX)
        .expect("emu tx")
        .iter()
        .map(|f| (f.id, f.data[..f.dlc as usize].to_vec()))
        .collect();
    let rig_rx = rx.iter().filter(|f| f.id < 0x200);
    let mut n_rig = 0;
    for f in rig_rx {
        n_rig += 1;
        assert!(
            emu_tx.contains(&(f.id, f.data[..f.dlc as usize].to_vec())),
            "received frame {:#x} not sent by the rig",
            f.id
        );
    }
    assert!(n_rig >= 3 * samples.len());
    // the prediction frames carry the recorded predictions (to the DBC's resolution)
    let codec = RigCodec::builtin().expect("codec");
    let pred_frames: Vec<&CanFrame> = tx.iter().filter(|f| f.id == 0x200).collect();
    assert_eq!(pred_frames.len(), preds.len());
    for (f, p) in pred_frames.iter().zip(&preds) {
        let (_, v) = codec.decode_signals(&raw_of(f)).expect("known");
        let angle = v
            .iter()
            .find(|x| x.0 == "SwashAngle")
            .expect("SwashAngle")
            .1;
        assert!(
            (angle - p.swash_angle).abs() <= 1.26e-5,
            "frame {angle} vs prediction {}",
            p.swash_angle
        );
    }

    // candump saw the twin's frames; cantools decodes them with our DBC exactly as we do
    let frames = run_python(
        CANTOOLS_DECODE_CANDUMP,
        &[
            DBC_PATH.into(),
            dump_path.display().to_string(),
            "400".into(),
        ],
        "",
        Duration::from_secs(150),
    );
    let frames = frames.as_array().expect("frames");
    let twin_ids: HashSet<u32> = codec.twin_ids().into_iter().map(|(id, _)| id).collect();
    let mut per_name: BTreeMap<String, u64> = BTreeMap::new();
    let mut decoded_twin = 0;
    for f in frames {
        let id = f["id"].as_u64().expect("id") as u32;
        let name = f["name"].as_str().unwrap_or("?").to_string();
        assert!(
            f["name"].is_string() && f.get("bad_length").is_none(),
            "candump frame unknown to cantools or bad length: {f}"
        );
        // passive: nothing from the twin but its own frames
        assert!(
            twin_ids.contains(&id),
            "frame {id:#x} ({name}) on the bus of a passive twin"
        );
        *per_name.entry(name).or_default() += 1;
        if !twin_ids.contains(&id) || f.get("data").is_none() {
            continue;
        }
        decoded_twin += 1;
        let raw = RawFrame::new(id, false, &unhex(f["data"].as_str().expect("data")));
        let (m, ours) = codec.decode_signals(&raw).expect("ours");
        for (sig, val) in ours {
            let s = m.signal(sig).expect("signal");
            assert_eq!(
                Some(s.raw(raw.bytes())),
                f["raw"][sig].as_i64(),
                "{}.{sig} raw",
                m.name
            );
            if val.is_finite() {
                let theirs = f["value"][sig].as_f64().expect("value");
                assert!(
                    (val - theirs).abs() <= 1e-9 * theirs.abs().max(1.0),
                    "{}.{sig}: ours {val}, cantools {theirs}",
                    m.name
                );
            }
        }
    }
    for name in [
        "TwinPrediction",
        "TwinResidual",
        "TwinPredictionSlow",
        "TwinResidualSlow",
        "TwinStatus",
    ] {
        assert!(
            per_name.get(name).copied().unwrap_or(0) > 0,
            "candump saw no {name}: {per_name:?}"
        );
    }
    assert!(
        per_name["TwinPrediction"] as usize >= preds.len() * 3 / 4,
        "{per_name:?} for {} predictions",
        preds.len()
    );
    assert!(
        decoded_twin >= 400,
        "cantools decoded {decoded_twin} twin frames"
    );
    let sm = summary(&dir);
    assert_eq!(
        n(&sm, "unknown_frames") + n(&sm, "malformed_frames") + n(&sm, "error_frames"),
        0,
        "{sm}"
    );
    assert_eq!(n(&sm, "commands_sent"), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

const CANTOOLS_ENCODE: &str = r#"
import json, sys, cantools
db = cantools.database.load_file(sys.argv[1])
s = json.loads(sys.stdin.read())
out = []
th = db.get_message_by_name("RigThermal")
out.append("%03X#%s" % (th.frame_id, th.encode({"CaseTemperature": s["case_temperature"]}).hex().upper()))
for c in range(s["n"]):
    v = dict(s)
    v["swash_angle_cmd"] = s["swash_angle_cmd"] + 0.001 * c
    sig = {"SampleCounter": c, "SwashAngleCmd": v["swash_angle_cmd"], "SwashAngle": s["swash_angle"], "ServoCurrent": s["servo_current"],
           "ServoSpeed": s["servo_speed"], "PressureA": s["pressure_a"], "PressureB": s["pressure_b"], "FlowA": s["flow_a"], "FlowB": s["flow_b"],
           "ShaftSpeed": s["shaft_speed"], "ShaftTorque": "NotAvailable", "RigState": "Running", "ProtocolSegment": 0, "SampleSequence": c}
    for name in ("RigAngle", "RigHydraulic", "RigDrive"):
        m = db.get_message_by_name(name)
        data = m.encode({x.name: sig[x.name] for x in m.signals}, strict=True)
        out.append("%03X#%s" % (m.frame_id, data.hex().upper()))
print(json.dumps(out))
"#;

/// Frames injected with cansend (encoded by cantools from our DBC) arrive decoded in the
/// recording; unknown identifiers, a wrong data length, a remote frame and an error frame are
/// counted and logged raw, not fatal.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_cansend_frames_arrive_decoded_and_bad_frames_are_counted() {
    let dir = work_dir("cansend");
    let can = Vcan::new(2);
    let mut live = Proc::evdp("live", &live_args(&can.bus(), &dir, true, &[]), &dir);
    live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
    let truth = serde_json::json!({"n": 5, "swash_angle_cmd": 0.1, "swash_angle": 0.0995, "servo_current": 1.5, "servo_speed": 52.25,
        "pressure_a": 3.5e6, "pressure_b": 0.5e6, "flow_a": 1.0e-4, "flow_b": -0.98e-4, "shaft_speed": 733.05, "case_temperature": 315.5});
    let lines = run_python(
        CANTOOLS_ENCODE,
        &[DBC_PATH.into()],
        &truth.to_string(),
        Duration::from_secs(120),
    );
    let mut lines: Vec<String> = lines
        .as_array()
        .expect("lines")
        .iter()
        .map(|l| l.as_str().expect("str").to_string())
        .collect();
    // the bad ones, between the good groups
    lines.insert(4, "7FF#0102".into()); // unknown identifier
    lines.insert(5, "18FF0001#00".into()); // unknown extended identifier
    lines.insert(8, "100#00112233".into()); // RigAngle with 4 bytes instead of 8
    lines.push("101#R".into()); // remote frame
    lines.push("20000004#0000100000000000".into()); // error frame (controller problem)
    lines.push("20000040#0000000000000000".into()); // error frame: bus-off (a gap, reported)
    for l in &lines {
        let o = Command::new("cansend")
            .args([&can.name, l])
            .output()
            .expect("cansend");
        assert!(
            o.status.success(),
            "cansend {l}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    std::thread::sleep(Duration::from_millis(500));
    live.stop_ok("INT", Duration::from_secs(30));
    let sm = summary(&dir);
    assert_eq!(n(&sm, "samples"), 5, "{sm}");
    assert_eq!(n(&sm, "unknown_frames"), 2, "{sm}");
    assert_eq!(n(&sm, "malformed_frames"), 1, "{sm}");
    assert_eq!(n(&sm, "remote_frames"), 1, "{sm}");
    assert_eq!(n(&sm, "error_frames"), 2, "{sm}");
    assert_eq!(n(&sm, "bus_off_events"), 1, "{sm}");
    assert!(
        sm["gaps"]
            .as_array()
            .expect("gaps")
            .iter()
            .any(|g| g["cause"].as_str().unwrap_or("").contains("bus-off")),
        "{sm}"
    );
    let err = live.stderr_text();
    assert!(
        err.contains("unknown frame id 0x7ff") && err.contains("with 4 data bytes"),
        "{err}"
    );

    let rec = recording(&dir.join("live.mcap"));
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    assert_eq!(samples.len(), 5);
    for (k, x) in samples.iter().enumerate() {
        let close = |a: f64, b: f64, q: f64| (a - b).abs() <= 0.5 * q + 1e-12;
        assert!(
            close(x.swash_angle_cmd, 0.1 + 0.001 * k as f64, 2.5e-5),
            "{x:?}"
        );
        assert!(
            close(x.swash_angle, 0.0995, 2.5e-5)
                && close(x.servo_current, 1.5, 0.005)
                && close(x.servo_speed, 52.25, 0.125),
            "{x:?}"
        );
        assert!(
            close(x.pressure_a, 3.5e6, 2000.0) && close(x.pressure_b, 0.5e6, 2000.0),
            "{x:?}"
        );
        assert!(
            close(x.flow_a, 1.0e-4, 2e-7)
                && close(x.flow_b, -0.98e-4, 2e-7)
                && close(x.shaft_speed, 733.05, 0.05),
            "{x:?}"
        );
        assert!(close(x.case_temperature, 315.5, 0.01), "{x:?}");
        assert!(x.shaft_torque.is_nan(), "NotAvailable torque -> NaN");
    }
    let preds: Vec<TwinPrediction> = rec
        .decode_topic(topics::TWIN_PREDICTION)
        .expect("predictions");
    assert_eq!(preds.len(), 5, "the twin answered every sample");
    let rx: Vec<CanFrame> = rec.decode_topic(topics::CAN_RX).expect("rx");
    assert!(
        rx.iter()
            .any(|f| f.id == 0x7ff && f.dlc == 2 && f.data[..2] == [1, 2] && !f.is_extended),
        "unknown frame logged raw"
    );
    assert!(
        rx.iter().any(|f| f.id == 0x18ff_0001 && f.is_extended),
        "extended unknown frame logged raw"
    );
    assert!(
        rx.iter().any(|f| f.id == 0x100 && f.dlc == 4),
        "wrong-length frame logged raw"
    );
    assert!(
        rx.iter().any(|f| f.is_rtr && f.id == 0x101),
        "remote frame logged"
    );
    assert!(rx.iter().any(|f| f.is_error), "error frame logged");
    let tx: Vec<CanFrame> = rec.decode_topic(topics::CAN_TX).expect("tx");
    let counters: Vec<u8> = tx
        .iter()
        .filter(|f| f.id == 0x200)
        .map(|f| f.data[0] & 0x0f)
        .collect();
    assert_eq!(
        counters,
        [0, 1, 2, 3, 4],
        "predictions echo the sample counters"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

const PYTHON_CAN_PEER: &str = r#"
import json, sys, time, threading
import can, cantools
db = cantools.database.load_file(sys.argv[1])
chan, n, period = sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
bus = can.Bus(interface="socketcan", channel=chan, receive_own_messages=False)
got = {"TwinPrediction": [], "TwinResidual": 0, "TwinStatus": 0, "other": 0}
stop = threading.Event()
def rx():
    while not stop.is_set():
        m = bus.recv(0.2)
        if m is None:
            continue
        try:
            msg = db.get_message_by_frame_id(m.arbitration_id)
        except KeyError:
            got["other"] += 1; continue
        if msg.name == "TwinPrediction":
            d = msg.decode(m.data, decode_choices=False)
            got["TwinPrediction"].append([d["SampleCounter"], d["SwashAngle"]])
        elif msg.name in ("TwinResidual", "TwinStatus"):
            got[msg.name] += 1
t = threading.Thread(target=rx); t.start()
th = db.get_message_by_name("RigThermal")
bus.send(can.Message(arbitration_id=th.frame_id, is_extended_id=False, data=th.encode({"CaseTemperature": 313.15})))
group = [db.get_message_by_name(x) for x in ("RigAngle", "RigHydraulic", "RigDrive")]
t0 = time.monotonic()
sent = []
for k in range(n):
    c = k % 16
    angle = 0.05 + 0.05 * (k // 100 % 2)
    v = {"SampleCounter": c, "SwashAngleCmd": angle, "SwashAngle": angle, "ServoCurrent": 0.5, "ServoSpeed": 0.0,
         "PressureA": 3.5e6, "PressureB": 0.5e6, "FlowA": 4e-5, "FlowB": -4e-5, "ShaftSpeed": 733.0, "ShaftTorque": 2.0,
         "RigState": 1, "ProtocolSegment": 0, "SampleSequence": k % 65536}
    for m in group:
        bus.send(can.Message(arbitration_id=m.frame_id, is_extended_id=False, data=m.encode({s.name: v[s.name] for s in m.signals})))
    sent.append(c)
    due = t0 + (k + 1) * period
    dt = due - time.monotonic()
    if dt > 0:
        time.sleep(dt)
time.sleep(1.5)
stop.set(); t.join(); bus.shutdown()
print(json.dumps({"sent": len(sent), "wall_s": time.monotonic() - t0, "predictions": got["TwinPrediction"], "residuals": got["TwinResidual"], "status": got["TwinStatus"], "other": got["other"]}))
"#;

/// python-can as a second peer: it plays the rig (frames encoded by cantools) and receives the
/// twin's answers, which echo its sample counters.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_python_can_peer_drives_the_twin() {
    let dir = work_dir("pycan");
    let can = Vcan::new(3);
    let mut live = Proc::evdp("live", &live_args(&can.bus(), &dir, false, &[]), &dir);
    live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
    let n_samples = 400;
    let v = run_python(
        PYTHON_CAN_PEER,
        &[
            DBC_PATH.into(),
            can.name.clone(),
            n_samples.to_string(),
            "0.004".into(),
        ],
        "",
        Duration::from_secs(150),
    );
    live.stop_ok("INT", Duration::from_secs(30));
    let sm = summary(&dir);
    assert_eq!(v["sent"].as_u64(), Some(n_samples));
    let preds = v["predictions"].as_array().expect("predictions");
    assert!(
        preds.len() as u64 >= n_samples * 9 / 10,
        "python-can received {} predictions for {n_samples} samples; twin: {sm}",
        preds.len()
    );
    assert!(v["residuals"].as_u64().unwrap_or(0) as usize >= preds.len() * 9 / 10);
    assert!(
        v["status"].as_u64().unwrap_or(0) >= 5,
        "TwinStatus at 10 Hz: {v}"
    );
    assert_eq!(
        v["other"].as_u64(),
        Some(0),
        "only the twin's frames besides the peer's own"
    );
    // the counters come back in order (the twin answers each sample once)
    let counters: Vec<u64> = preds
        .iter()
        .map(|p| p[0].as_u64().expect("counter"))
        .collect();
    let in_order = counters
        .windows(2)
        .filter(|w| w[1] == (w[0] + 1) % 16)
        .count();
    assert!(
        in_order as f64 >= 0.9 * counters.len() as f64,
        "{counters:?}"
    );
    // and the twin tracks the commanded angle (0.05 / 0.10 rad steps)
    let last = preds.last().expect("a prediction")[1]
        .as_f64()
        .expect("angle");
    assert!(last > 0.0 && last < 0.12, "{last}");
    assert!(n(&sm, "samples") >= n_samples * 9 / 10, "{sm}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `ip link set IFACE down` / `up` in the middle of a run: both the twin and the emulator keep
/// running, the gap is reported (stderr, diagnostics, summary) with the samples it missed,
/// samples resume; SIGTERM ends the twin cleanly.
///
/// No timing thresholds: every step waits (generously) for an observed event: the twin's
/// predictions on the bus (a monitor socket), the twin reporting the gap and the emulator its
/// failed sends while the link is down, predictions again after `up`. What is asserted follows
/// from the order of events whatever the load: no frame can be received while the link is
/// down, so the reported gap must span the whole down window.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_link_down_up_is_a_reported_gap() {
    const PRED: u32 = 0x200;
    let slow = Duration::from_secs(120);
    let dir = work_dir("gap");
    let can = Vcan::new(4);
    let mon = Monitor::start(&can.name, &[PRED]);
    let mut live = Proc::evdp("live", &live_args(&can.bus(), &dir, true, &[]), &dir);
    live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(60));
    // long enough never to end by itself; stopped below
    let mut emu = Proc::evdp(
        "emulate",
        &emulate_args(&can.bus(), 600.0, 250.0, &[]),
        &dir,
    );
    emu.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(60));
    let ctx =
        |l: &Proc, e: &Proc| format!("live:\n{}\nemulate:\n{}", l.stderr_text(), e.stderr_text());
    // the twin answers the rig
    mon.wait_count(PRED, 0, 100, slow, || ctx(&live, &emu));
    // down: wait until the twin has reported the gap and the emulator has failed to send
    let (live_off, emu_off) = (live.stderr_len(), emu.stderr_len());
    ip_link(&can.name, "down");
    let down_ns = rig_io::can::bus::now_ns();
    live.wait_for_after(live_off, "gap:", slow);
    emu.wait_for_after(emu_off, "frames not sent", slow);
    // the rig keeps producing samples that cannot be sent: at least a second more of them
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        live.child.try_wait().ok().flatten().is_none()
            && emu.child.try_wait().ok().flatten().is_none(),
        "both keep running while the link is down:\n{}",
        ctx(&live, &emu)
    );
    let live_off = live.stderr_len();
    let up_ns = rig_io::can::bus::now_ns();
    ip_link(&can.name, "up");
    // samples resume: predictions again, and the twin says the gap ended
    mon.wait_count(PRED, up_ns, 200, slow, || ctx(&live, &emu));
    live.wait_for_after(live_off, "resumed after", slow);
    emu.stop_ok("INT", slow);
    live.stop_ok("TERM", slow);

    let es = stderr_summary(&emu);
    let down_errors = n(&es, "tx_errors_link_down");
    assert!(down_errors > 0, "the emulator saw the link down: {es}");
    let sm = summary(&dir);
    let gaps = sm["gaps"].as_array().expect("gaps");
    // the gap spanning the down window: nothing can be received in it, and frames queued
    // before `down` that the twin reads late move the gap's start rather than end it
    let spanning: Vec<&Value> = gaps
        .iter()
        .filter(|g| {
            let start = g["start_ns"].as_u64().unwrap_or(u64::MAX);
            let end = start.saturating_add((g["duration_s"].as_f64().unwrap_or(0.0) * 1e9) as u64);
            start <= down_ns && end >= up_ns
        })
        .collect();
    assert!(
        !spanning.is_empty(),
        "a gap from before `down` ({down_ns}) to after `up` ({up_ns}): {gaps:?}"
    );
    assert!(
        spanning
            .iter()
            .any(|g| g["cause"].as_str().unwrap_or("").contains("down")),
        "the cause is named: {gaps:?}"
    );
    // the samples the rig could not send are counted as missed: a sample group is 3 frames
    // (4 with the 10 Hz RigThermal), and the groups cut by `down`/`up` are incomplete rather
    // than missing; under load the twin's socket may lose a few more, so the rig's count of
    // samples bounds the twin's from above
    let missed: u64 = spanning
        .iter()
        .map(|g| g["samples_missed"].as_u64().unwrap_or(0))
        .sum();
    assert!(
        missed + 2 >= down_errors / 4 && missed <= n(&sm, "samples_missing"),
        "{missed} samples missed for {down_errors} frames not sent: {gaps:?}"
    );
    assert!(
        n(&sm, "samples") + n(&sm, "samples_missing") <= n(&es, "samples"),
        "the twin counts no sample twice: twin {sm}, rig {es}"
    );
    let err = live.stderr_text();
    assert!(
        err.contains("gap: interface") && err.contains("resumed after"),
        "{err}"
    );
    assert!(err.contains("stopped (SIGTERM)"), "{err}");
    let rec = recording(&dir.join("live.mcap"));
    let diags: Vec<Diagnostics> = rec
        .decode_topic(topics::TWIN_DIAGNOSTICS)
        .expect("diagnostics");
    assert!(
        diags.iter().any(|d| d.status.starts_with("gap:")),
        "a gap status in the diagnostics"
    );
    // the twin answered the samples after `up` and recorded them (the monitor saw 200
    // predictions after `up`; their samples were received after it too)
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    let preds: Vec<TwinPrediction> = rec
        .decode_topic(topics::TWIN_PREDICTION)
        .expect("predictions");
    assert_eq!(preds.len(), samples.len());
    let after = samples
        .iter()
        .filter(|s| s.header.stamp.to_nanos() > up_ns)
        .count();
    assert!(
        after >= 200,
        "samples resumed after the link came back: {after}"
    );
    assert!(mon.frames(PRED).len() >= 300);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Commands: a passive twin sends none (see the first test); with `--allow-commands` it sends
/// the requested one, and the emulated rig obeys it.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_commands_only_with_allow_commands() {
    let dir = work_dir("cmd");
    let can = Vcan::new(5);
    let dump_path = dir.join("candump.log");
    let mut dump = Proc::spawn(
        "candump",
        "candump",
        &s(&["-L", "-r", "4194304", &format!("{},080:7FF", can.name)]),
        &dir,
        Some(&dump_path),
    );
    let mut emu = Proc::evdp("emulate", &emulate_args(&can.bus(), 30.0, 250.0, &[]), &dir);
    emu.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(500));
    let mut live = Proc::evdp(
        "live",
        &live_args(
            &can.bus(),
            &dir,
            false,
            &[
                "--allow-commands",
                "--send-command",
                "start:flow-pressure:2",
            ],
        ),
        &dir,
    );
    live.wait_for("sent command Start", Duration::from_secs(30));
    emu.wait_for("command Start", Duration::from_secs(20));
    let st = emu.wait(Duration::from_secs(40));
    assert!(st.success(), "{}", emu.stderr_text());
    let es = stderr_summary(&emu);
    assert_eq!(es["protocol"], "flow-pressure", "{es}");
    assert_eq!(es["end"], "protocol complete", "{es}");
    assert!(
        es["emulated_s"].as_f64().unwrap_or(99.0) < 2.1,
        "the 2 s of the command, not 30 s: {es}"
    );
    live.stop_ok("INT", Duration::from_secs(30));
    dump.stop_ok("INT", Duration::from_secs(10));
    let sm = summary(&dir);
    assert_eq!(n(&sm, "commands_sent"), 1);
    let dumped = std::fs::read_to_string(&dump_path).unwrap_or_default();
    assert_eq!(
        dumped.lines().filter(|l| l.contains(" 080#")).count(),
        1,
        "exactly one command frame on the bus:\n{dumped}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A worn pump: 20 times the generated leakage. The flow and case-temperature residuals of the
/// twin (generated parameters) then exceed the default alarm thresholds within seconds
/// (the default truth, +30 % leakage, stays below them on `flow-angle`).
const WORN_TRUTH: &str = r#"
description = "test truth: a worn pump, leakage x20"
[scale]
"pump.leakage_coefficient_m3" = 20.0
"#;

/// `--allow-commands --stop-on-alarm` end to end: the emulated rig has a worn pump, the twin's
/// residuals raise an alarm, the twin sends one `RigCommand` Stop, the rig obeys (its run ends
/// early with "Stop command"), the twin sees the samples stop (a gap) and both exit 0 with
/// complete recordings. Without `--allow-commands` the flag is refused (exit 2, see
/// `live_can_bad_usage_is_exit_2`).
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_stop_on_alarm_stops_the_rig() {
    const CMD: u32 = 0x080;
    const PRED: u32 = 0x200;
    let slow = Duration::from_secs(120);
    let dir = work_dir("soa");
    let can = Vcan::new(8);
    let truth = dir.join("worn.toml");
    std::fs::write(&truth, WORN_TRUTH).expect("truth file");
    let mon = Monitor::start(&can.name, &[CMD, PRED, 0x102]);
    let mut live = Proc::evdp(
        "live",
        &live_args(
            &can.bus(),
            &dir,
            true,
            &["--allow-commands", "--stop-on-alarm"],
        ),
        &dir,
    );
    live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(60));
    let emu_rec = dir.join("emu.mcap");
    let protocol_s = 300.0;
    let mut emu = Proc::evdp(
        "emulate",
        &{
            let mut a = emulate_args(
                &can.bus(),
                protocol_s,
                250.0,
                &["--truth", truth.to_str().expect("path")],
            );
            a.extend(["--record".into(), emu_rec.display().to_string()]);
            a
        },
        &dir,
    );
    emu.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(60));
    // the alarm, the Stop, the rig obeying
    live.wait_for("--stop-on-alarm sends Stop", slow);
    live.wait_for("sent command Stop", Duration::from_secs(30));
    emu.wait_for("command Stop", slow);
    let st = emu.wait(slow);
    assert!(st.success(), "emulator: {st}\n{}", emu.stderr_text());
    // the twin keeps running and reports that the samples stopped
    let off = live.stderr_text().find("sent command Stop").unwrap_or(0);
    live.wait_for_after(off, "gap: no rig samples", slow);
    assert!(
        live.child.try_wait().ok().flatten().is_none(),
        "the twin runs on after the rig stopped:\n{}",
        live.stderr_text()
    );
    live.stop_ok("INT", slow);

    let es = stderr_summary(&emu);
    assert_eq!(es["end"], "Stop command", "{es}");
    assert_eq!(n(&es, "commands_received"), 1, "{es}");
    let emulated = es["emulated_s"].as_f64().unwrap_or(f64::NAN);
    assert!(
        emulated < protocol_s / 2.0,
        "the run ended at the Stop, not after {protocol_s} s: {es}"
    );
    let sm = summary(&dir);
    assert_eq!(n(&sm, "commands_sent"), 1, "one Stop: {sm}");
    assert!(n(&sm, "alarms_raised") >= 1, "{sm}");
    assert_eq!(
        n(&sm, "foreign_commands"),
        0,
        "the twin's own command is not echoed back: {sm}"
    );
    // on the bus: exactly one command frame, a Stop, after which the rig sent no samples
    let codec = RigCodec::builtin().expect("codec");
    let cmds = mon.frames(CMD);
    assert_eq!(cmds.len(), 1, "one command frame on the bus");
    let stop_frame = RawFrame::new(CMD, false, &cmds[0].data[..cmds[0].len as usize]);
    let c = codec.decode_command(&stop_frame).expect("a RigCommand");
    assert_eq!(c.kind, rig_io::can::CommandKind::Stop);
    let stop_ns = cmds[0].rx_ns;
    // the rig stops at its next sample once its command thread has the frame; under load that
    // thread may wait for the CPU, so allow up to 5 s of samples (the protocol is 300 s)
    let drives_after = mon.count(0x102, stop_ns);
    assert!(
        drives_after <= 5 * 250,
        "{drives_after} rig samples after the Stop frame"
    );
    // an alarm needs 20 consecutive samples above its threshold (the default debounce)
    let before = mon.count(0x102, 0) - drives_after;
    assert!(
        before >= 20,
        "{before} rig samples before the Stop: fewer than the alarm's debounce"
    );
    // the recordings are complete; the twin's holds the alarm and the Stop it sent
    let rec = recording(&dir.join("live.mcap"));
    let res: Vec<Residual> = rec.decode_topic(topics::TWIN_RESIDUAL).expect("residuals");
    let first_alarm = res
        .iter()
        .position(|r| r.alarm_count > 0)
        .expect("a residual with the alarm raised");
    assert!(
        first_alarm >= 19,
        "raised at sample {first_alarm}, before the debounce"
    );
    let r = &res[first_alarm];
    assert!(
        r.alarm_flow || r.alarm_temperature || r.alarm_current || r.alarm_swash_angle,
        "{r:?}"
    );
    let tx: Vec<CanFrame> = rec.decode_topic(topics::CAN_TX).expect("tx");
    let sent_cmds: Vec<&CanFrame> = tx.iter().filter(|f| f.id == CMD).collect();
    assert_eq!(sent_cmds.len(), 1);
    assert_eq!(
        codec.decode_command(&raw_of(sent_cmds[0])).map(|c| c.kind),
        Some(rig_io::can::CommandKind::Stop)
    );
    // the Stop went out right after the alarm: sent after the first alarmed residual's sample
    assert!(sent_cmds[0].header.stamp.to_nanos() >= r.header.stamp.to_nanos());
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
    let emu_rec = recording(&emu_rec);
    let emu_samples = emu_rec
        .counts()
        .get(topics::RIG_SAMPLE)
        .copied()
        .unwrap_or(0);
    assert_eq!(emu_samples, n(&es, "samples"), "{es}");
    let samples_n = samples.len() as u64;
    assert!(
        samples_n <= emu_samples && samples_n + 5 >= emu_samples,
        "the twin got the rig's {emu_samples} samples: {}",
        samples.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (q(0.5), q(0.99), v[v.len() - 1])
}

fn rss_kb(pid: u32) -> (u64, u64) {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(k))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

fn env_secs(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|v: &f64| v.is_finite() && *v > 0.0)
        .unwrap_or(default)
}

/// The rig samples the bench plays: `evdp rig emulate --bus none` (the emulated rig without a
/// bus, as fast as it computes) of duty `evdp37kw-reference` at 1 kHz for `secs`, recorded to
/// `path`. Made before the timed run (by `vcan_suite` on the host, natively, and passed in
/// `EVDP_VCAN_BENCH_INPUT`), so the rig's plant model is not computed beside the twin during
/// the measurement.
fn make_bench_input(path: &Path, secs: f64) {
    let o = Command::new(EVDP)
        .args(s(&[
            "rig",
            "emulate",
            "--bus",
            "none",
            "--preset",
            "prototype",
            "--duty",
            "evdp37kw-reference",
            "--rate-hz",
            "1000",
            "--duration",
            &format!("{secs}"),
            "--quiet",
            "--record",
        ]))
        .arg(path)
        .output()
        .expect("evdp rig emulate --bus none");
    assert!(
        o.status.success(),
        "bench input: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Where `vcan_suite` writes the bench input for a run of `secs` (under the target directory,
/// which the VM sees at the same path).
fn bench_input_path(secs: f64) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("vcan-bench-rig-{secs}s.mcap"))
}

/// The bench: (a) CAN frame in -> prediction frame out at the rig's 1 kHz for
/// `EVDP_VCAN_BENCH_S` s: the rig's frames (pre-computed samples of duty `evdp37kw-reference`,
/// see [`make_bench_input`], encoded with the DBC) are played by a light sender thread on
/// absolute 1 ms deadlines, so the twin has the CPU to itself apart from the sender and the
/// monitor. Latency is measured on the bus by a monitor socket with kernel receive timestamps
/// on both frames (the rig's group-completing `RigDrive` and the twin's `TwinPrediction` with
/// the same counter), next to the twin's own figure (kernel receive time of `RigDrive` to the
/// return of its prediction's write) and its overruns; (b) a burst of 20,000 frames/s for
/// `EVDP_VCAN_BURST_S`: the twin's memory stays bounded and every missing sample is counted.
/// Prints `BENCH {json}` lines; asserts only what must hold on any machine.
#[test]
#[ignore = "needs SocketCAN: run by vcan_suite"]
fn vcan_bench_latency_and_burst() {
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    use std::sync::Arc;
    let dir = work_dir("bench");
    let codec = RigCodec::builtin().expect("codec");
    // (a) latency at 1 kHz
    let secs = env_secs("EVDP_VCAN_BENCH_S", 5.0);
    {
        // the rig's frames, encoded before the run
        let t_prep = Instant::now();
        let input = match std::env::var("EVDP_VCAN_BENCH_INPUT") {
            Ok(p) if Path::new(&p).exists() => PathBuf::from(p),
            _ => {
                let p = dir.join("rig.mcap");
                make_bench_input(&p, secs);
                p
            }
        };
        let (frames, starts) = {
            let rec = recording(&input);
            let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).expect("samples");
            assert!(
                samples.len() as f64 >= secs * 1000.0 * 0.99,
                "{}: {} samples for {secs} s at 1 kHz",
                input.display(),
                samples.len()
            );
            let mut frames: Vec<RawFrame> = Vec::with_capacity(samples.len() * 3 + 100);
            let mut starts: Vec<usize> = Vec::with_capacity(samples.len() + 1);
            for (k, x) in samples.iter().enumerate() {
                starts.push(frames.len());
                if k % 100 == 0 {
                    codec.rig_latest_frames(x, &mut frames);
                }
                codec.rig_group_frames(x, k as u64, "Running", Some(0), &mut frames);
            }
            starts.push(frames.len());
            (frames, starts)
        };
        let prep_s = t_prep.elapsed().as_secs_f64();
        let n_samples = starts.len() - 1;
        let can = Vcan::new(6);
        let mon = rig_io::can::SyncBus::open(&can.name, Duration::from_millis(200))
            .expect("monitor socket");
        mon.only(&[0x102, 0x200]).expect("monitor filter");
        // the frame path alone (no recording: the burst below records)
        // EVDP_VCAN_BENCH_RT=1: the twin under SCHED_FIFO, as a real-time twin would run
        // (where allowed: the VM runs as root)
        let rt = env_is("EVDP_VCAN_BENCH_RT", "1") && run_quiet("chrt", &["-f", "10", "true"]);
        let mut live = if rt {
            let mut a = s(&["-f", "10", EVDP]);
            a.extend(live_args(&can.bus(), &dir, false, &[]));
            Proc::spawn("live", "chrt", &a, &dir, None)
        } else {
            Proc::evdp("live", &live_args(&can.bus(), &dir, false, &[]), &dir)
        };
        live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(60));
        // the sender: one sample group per millisecond on absolute deadlines (re-anchored, and
        // counted, when it is more than 200 ms late, as the emulator does)
        let done = Arc::new(AtomicBool::new(false));
        let sent = Arc::new(AtomicU64::new(0));
        let sender = {
            let (done, sent) = (done.clone(), sent.clone());
            let tx = rig_io::can::SyncBus::open_sender(&can.name).expect("sender socket");
            std::thread::spawn(move || {
                let (mut errors, mut reanchors, mut late) = (0u64, 0u64, 0u64);
                let mut anchor = (Instant::now(), 0usize);
                for k in 0..n_samples {
                    let due = anchor.0 + Duration::from_micros(1000 * (k - anchor.1) as u64);
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    } else if now - due > Duration::from_millis(200) {
                        reanchors += 1;
                        anchor = (now, k);
                    } else if now - due > Duration::from_millis(1) {
                        late += 1;
                    }
                    for f in &frames[starts[k]..starts[k + 1]] {
                        if tx.send(f).is_err() {
                            errors += 1;
                        }
                    }
                    sent.fetch_add(1, Ordering::Relaxed);
                }
                done.store(true, Ordering::Relaxed);
                (errors, reanchors, late)
            })
        };
        // the RigDrive frames not yet answered, in bus order: the twin answers in order, so a
        // prediction with counter c belongs to the first of them with counter c, and those
        // before it are samples the twin did not answer (lost or late on its socket); a 4-bit
        // counter per queue would instead pair every later answer with a stale entry
        let mut pending: std::collections::VecDeque<(u8, u64)> = std::collections::VecDeque::new();
        let mut lat = Vec::with_capacity(n_samples);
        let (mut drives, mut preds, mut unanswered, mut unmatched) = (0u64, 0u64, 0u64, 0u64);
        let t0 = Instant::now();
        let limit = Duration::from_secs_f64(secs * 3.0 + 60.0);
        let mut quiet_since: Option<Instant> = None;
        while t0.elapsed() < limit {
            // after the sender's last sample: until no prediction came for 500 ms
            if done.load(Ordering::Relaxed)
                && quiet_since.is_some_and(|t| t.elapsed() > Duration::from_millis(500))
            {
                break;
            }
            match mon.recv() {
                Ok(Some(rig_io::can::BusEvent::Data { frame, rx_ns })) => {
                    let c = frame.data[0] & 0x0f;
                    match frame.id {
                        0x102 => {
                            drives += 1;
                            pending.push_back((c, rx_ns));
                        }
                        0x200 => {
                            preds += 1;
                            quiet_since = Some(Instant::now());
                            // within one counter period; else (reordered frames) leave
                            // the queue as it is
                            match pending.iter().take(16).position(|p| p.0 == c) {
                                Some(i) => {
                                    unanswered += i as u64;
                                    let t_in = pending[i].1;
                                    pending.drain(..=i);
                                    lat.push(rx_ns.saturating_sub(t_in) as f64 * 1e-9);
                                }
                                None => unmatched += 1,
                            }
                        }
                        _ => {}
                    }
                }
                Ok(_) => {}
                Err(e) => panic!("monitor socket: {e}"),
            }
            if done.load(Ordering::Relaxed) && quiet_since.is_none() {
                quiet_since = Some(Instant::now());
            }
        }
        let (send_errors, reanchors, sender_late) = sender.join().expect("sender thread");
        let wall = t0.elapsed().as_secs_f64();
        live.stop_ok("INT", Duration::from_secs(60));
        let sm = summary(&dir);
        let (p50, p99, max) = quantiles(lat.clone());
        let over_1ms = lat.iter().filter(|&&x| x > 1e-3).count();
        let figures = serde_json::json!({
            "part": "latency", "seconds": secs, "wall_s": wall, "input_prepare_s": prep_s, "rig_rate_hz": 1000,
            "vcpus": std::thread::available_parallelism().map_or(0, |n| n.get()), "twin_sched": if rt { "SCHED_FIFO 10" } else { "SCHED_OTHER" },
            "rig_samples_sent": sent.load(Ordering::Relaxed), "rig_drive_frames_seen": drives, "prediction_frames": preds, "matched": lat.len(), "unanswered_rig_samples": unanswered + pending.len() as u64, "unmatched_predictions": unmatched,
            "latency_us": {"p50": p50 * 1e6, "p99": p99 * 1e6, "max": max * 1e6}, "latency_over_1ms": over_1ms,
            "sender": {"send_errors": send_errors, "late_reanchors": reanchors, "late_over_1ms": sender_late},
            "twin": {"samples": sm["samples"], "samples_missing": sm["samples_missing"], "samples_late": sm["samples_late"], "incomplete_groups": sm["incomplete_groups"], "overruns": sm["overruns"], "late_samples_over_1ms": sm["late_samples"],
                     "step_time_s": sm["step_time_s"], "compute_per_sample_s": sm["compute_per_sample_s"], "internal_latency_s": sm["latency_s"], "gaps": sm["gaps"].as_array().map_or(0, |g| g.len())},
        });
        println!("BENCH {figures}");
        assert_eq!(
            sent.load(Ordering::Relaxed) as usize,
            n_samples,
            "{figures}"
        );
        assert_eq!(send_errors, 0, "{figures}");
        // every sample the twin took was answered, and (but for the few cut at the start and
        // the end) the monitor matched the answers to the samples
        let twin_samples = n(&sm, "samples");
        // exactly: each sample sent was run, counted missing or counted late (the last two
        // may still have been in flight at the stop)
        let accounted = twin_samples + n(&sm, "samples_missing");
        assert!(
            accounted + n(&sm, "samples_late") + 2 >= n_samples as u64
                && accounted <= n_samples as u64,
            "the twin saw or counted every sample, and no sample twice: {figures}"
        );
        assert!(
            preds + 2 >= twin_samples && preds <= twin_samples,
            "one prediction per sample: {figures}"
        );
        assert!(lat.len() as f64 >= 0.99 * preds as f64, "{figures}");
    }
    // (b) burst: 20,000 frames/s = 6,667 sample groups/s
    let burst_s = env_secs("EVDP_VCAN_BURST_S", 3.0);
    {
        let can = Vcan::new(7);
        let mut live = Proc::evdp("live", &live_args(&can.bus(), &dir, true, &[]), &dir);
        live.wait_for("SIGINT/SIGTERM to stop", Duration::from_secs(30));
        let pid = live.pid();
        let tx = rig_io::can::SyncBus::open_sender(&can.name).expect("sender");
        let sample = RigSample {
            swash_angle_cmd: 0.1,
            swash_angle: 0.1,
            shaft_speed: 733.0,
            shaft_torque: 1.0,
            pressure_a: 3.5e6,
            pressure_b: 0.5e6,
            flow_a: 8e-5,
            flow_b: -8e-5,
            servo_current: 0.5,
            servo_speed: 0.0,
            case_temperature: 313.15,
            ..Default::default()
        };
        let mut frames = Vec::new();
        let (mut sent_frames, mut sent_groups, mut send_errors) = (0u64, 0u64, 0u64);
        let (mut rss_max, mut hwm) = (0u64, 0u64);
        let rss0 = rss_kb(pid).0;
        let t0 = Instant::now();
        let mut k = 0u64;
        let mut next_rss = Instant::now();
        while t0.elapsed().as_secs_f64() < burst_s {
            // 20 frames per millisecond, on absolute deadlines
            let due = t0 + Duration::from_micros(k * 1000);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            frames.clear();
            if k.is_multiple_of(100) {
                codec.rig_latest_frames(&sample, &mut frames);
            }
            while frames.len() < 20 {
                codec.rig_group_frames(&sample, sent_groups, "Running", Some(0), &mut frames);
                sent_groups += 1;
            }
            for f in &frames {
                if tx.send(f).is_ok() {
                    sent_frames += 1;
                } else {
                    send_errors += 1;
                }
            }
            k += 1;
            if Instant::now() >= next_rss {
                let (r, h) = rss_kb(pid);
                rss_max = rss_max.max(r);
                hwm = hwm.max(h);
                next_rss = Instant::now() + Duration::from_millis(200);
            }
        }
        let wall = t0.elapsed().as_secs_f64();
        std::thread::sleep(Duration::from_millis(500));
        // a slow tail after the burst: while the socket buffer was full the newest frames were
        // dropped, and groups lost at the very end have nothing after them to reveal them as
        // missing; a few groups 20 ms apart, once the backlog is drained, close the count (their
        // frames are not part of the burst's frame rate)
        for _ in 0..5 {
            frames.clear();
            codec.rig_group_frames(&sample, sent_groups, "Running", Some(0), &mut frames);
            sent_groups += 1;
            for f in &frames {
                if tx.send(f).is_err() {
                    send_errors += 1;
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(300));
        let (r, h) = rss_kb(pid);
        rss_max = rss_max.max(r);
        hwm = hwm.max(h);
        live.stop_ok("INT", Duration::from_secs(120));
        let sm = summary(&dir);
        let rec = recording(&dir.join("live.mcap"));
        let recorded = rec.counts().get(topics::RIG_SAMPLE).copied().unwrap_or(0);
        let counted = n(&sm, "samples") + n(&sm, "samples_missing");
        let figures = serde_json::json!({
            "part": "burst", "seconds": wall, "frames_sent": sent_frames, "frames_per_s": sent_frames as f64 / wall, "send_errors": send_errors,
            "groups_sent": sent_groups, "twin_samples": sm["samples"], "samples_missing_counted": sm["samples_missing"], "incomplete_groups": sm["incomplete_groups"],
            "frames_received": sm["frames_received"], "recording_dropped": sm["recording_dropped"], "recorded_samples": recorded,
            "rss_kb": {"start": rss0, "max": rss_max, "hwm": hwm}, "overruns": sm["overruns"],
            "samples_late": sm["samples_late"],
        });
        println!("BENCH {figures}");
        assert!(
            hwm < 400 * 1024,
            "memory bounded: VmHWM {hwm} kB ({figures})"
        );
        // drops are counted exactly (RigDrive's 16-bit SampleSequence; the slow tail above
        // reveals the groups lost at the end of the burst), but for a few still in flight, and
        // for groups that arrive after a newer one: those are counted late, taken off the
        // missing count (they did arrive) and not turned into samples
        // (rig_io::can::rig::AssemblerStats)
        let true_missing = sent_groups.saturating_sub(n(&sm, "samples"));
        let counted_missing = n(&sm, "samples_missing");
        let late = n(&sm, "samples_late");
        assert!(
            counted_missing <= true_missing && counted_missing + late + 100 >= true_missing,
            "{figures}"
        );
        let _ = counted;
        assert!(recorded <= n(&sm, "samples"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

// ------------------------------------------------------------------------------ host tests

/// The twin's compute path natively (no kernel): frames -> classification -> sample assembly ->
/// runner -> the twin's frames, at 1 kHz for 10 s of the same rig data as the vcan bench (duty
/// `evdp37kw-reference`, see [`make_bench_input`]). Prints `BENCH native {json}` (per-sample
/// time p50/p99/max); this is the part of the frame-in to frame-out latency that does not
/// depend on the kernel, to compare with the bench's figures in the VM.
#[test]
fn can_path_compute_native() {
    use rig_io::can::{FrameClass, SampleAssembler};
    use rig_io::emulator::{Emulator, SensorModels, Truth};
    use rig_io::runner::{Runner, RunnerOptions};
    let p = twin::params::estimate(&twin::params::Config::preset("prototype").expect("preset"))
        .expect("params");
    let truth = Truth::default().apply(&p, "t").expect("truth");
    let mut em = Emulator::new(
        &truth,
        vec![twin::duty::DutyCycle::builtin("evdp37kw-reference").expect("duty")],
        SensorModels::default(),
        1_700_000_000_000_000_000,
    )
    .expect("emulator");
    let codec = RigCodec::builtin().expect("codec");
    let mut asm = SampleAssembler::new(&codec);
    let mut runner = Runner::new(&p, RunnerOptions::default()).expect("runner");
    let (mut frames, mut out) = (Vec::new(), Vec::new());
    let mut times = Vec::new();
    let mut k = 0u64;
    while let Some(e) = em.next_sample().expect("sample") {
        if k >= 10_000 {
            break;
        }
        frames.clear();
        if k.is_multiple_of(100) {
            codec.rig_latest_frames(&e.sample, &mut frames);
        }
        codec.rig_group_frames(&e.sample, k, "Running", Some(0), &mut frames);
        let t_ns = e.sample.header.stamp.to_nanos();
        let t0 = Instant::now();
        for f in &frames {
            let FrameClass::Known { message, .. } = codec.classify(f) else {
                panic!("known frame")
            };
            if let Some(a) = asm.feed(&codec, message, f, t_ns) {
                let (pred, res) = runner.on_sample(&a.sample).expect("runner");
                out.clear();
                codec.twin_sample_frames(a.counter, &pred, &res, &mut out);
            }
        }
        times.push(t0.elapsed().as_secs_f64());
        k += 1;
    }
    assert_eq!(asm.stats().samples, 10_000);
    assert_eq!(asm.stats().missing, 0);
    let (p50, p99, max) = quantiles(times.iter().skip(10).copied().collect());
    println!(
        "BENCH native {}",
        serde_json::json!({"samples": k, "duty": "evdp37kw-reference", "per_sample_us": {"p50": p50 * 1e6, "p99": p99 * 1e6, "max": max * 1e6,
            "mean": times.iter().sum::<f64>() / times.len().max(1) as f64 * 1e6}})
    );
    assert!(p50 < 1e-3, "the compute path takes {p50} s per 1 ms sample");
}

/// Bad usage is exit 2 and names the input, with or without SocketCAN.
#[test]
fn live_can_bad_usage_is_exit_2() {
    let run = |args: &[&str]| Command::new(EVDP).args(args).output().expect("evdp");
    let o = run(&["live", "--bus", "can:vcan0", "--send-command", "stop"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("--allow-commands"));
    // --stop-on-alarm may send a command: refused on a passive twin, before any bus is opened
    let o = run(&[
        "live",
        "--bus",
        "can:vcan0",
        "--preset",
        "prototype",
        "--stop-on-alarm",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--stop-on-alarm") && err.contains("--allow-commands"),
        "{err}"
    );
    let o = run(&[
        "live",
        "--bus",
        "can:vcan0",
        "--allow-commands",
        "--send-command",
        "start:warp-speed",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("warp-speed"));
    let o = run(&["live", "--bus", "can:", "--preset", "prototype"]);
    assert_eq!(o.status.code(), Some(2));
    let dir = work_dir("usage");
    let bad = dir.join("alarms.toml");
    std::fs::write(&bad, "[flow]\nraise = 1.0\nclear = 2.0\n").expect("write");
    let o = run(&[
        "live",
        "--bus",
        "can:vcan0",
        "--alarms",
        bad.to_str().expect("path"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("alarms.toml"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// On a host without the interface (or without CAN at all), `live` and `emulate` fail with a
/// runtime error that names the interface, not a panic.
#[test]
fn live_can_missing_interface_is_a_named_error() {
    for args in [
        vec!["live", "--bus", "can:evdpnone0", "--preset", "prototype"],
        vec![
            "rig",
            "emulate",
            "--bus",
            "can:evdpnone0",
            "--preset",
            "prototype",
            "--duration",
            "1",
        ],
    ] {
        let o = Command::new(EVDP).args(&args).output().expect("evdp");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("can:evdpnone0") && !err.contains("panicked"),
            "{err}"
        );
    }
}
