//! Sharded studies and batches (issue 18): `--shard I/N`, the case files, `merge`, and real
//! runners: GNU parallel and a single-node Slurm cluster (slurmctld + slurmd + munged started
//! here in a temporary directory, bound to 127.0.0.1, stopped by PID when the test ends, also
//! on failure). Under the test script (`EVDP_REQUIRE_SLURM=1`) a missing Slurm, munge or GNU
//! parallel is a failure; otherwise those tests are skipped with a message.

mod common;

use common::{emulate, evdp, s};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-shard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn ok(o: &std::process::Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what} (exit {:?}): {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("read {}: {e}", p.display()))
}

const MC: [&str; 8] = [
    "study",
    "uncertainty",
    "--param",
    "motor.kt,motor.inertia",
    "--samples",
    "5",
    "--no-bandwidth-probe",
    "--quiet",
];

fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
    base.iter().chain(extra).copied().collect()
}

/// The unsharded study: JSON, page and table.
fn unsharded_mc(d: &Path) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    let (j, o) = (d.join("whole.json"), d.join("whole"));
    let out = evdp(&with(&MC, &["--json", s(&j), "--out", s(&o)]));
    ok(&out, "unsharded study");
    (read(&j), read(&o.join("index.html")), out.stdout)
}

#[test]
fn study_shards_merge_byte_for_byte_and_reruns_compute_only_what_is_missing() {
    let d = tmp("study");
    let (json, html, table) = unsharded_mc(&d);
    let sh = d.join("shards");
    for i in 0..3 {
        let e = ok(
            &evdp(&with(
                &MC[..7],
                &["--shard", &format!("{i}/3"), "--out", s(&sh)],
            )),
            "shard",
        );
        assert!(e.contains("computed, 0 already done"), "{e}");
    }
    let cases = (0..6).map(|i| sh.join(format!("case-{i:06}.json")));
    assert!(cases.clone().all(|p| p.is_file()), "one file per case");
    let (mj, mo) = (d.join("merged.json"), d.join("merged"));
    let m = evdp(&[
        "study",
        "merge",
        s(&sh),
        "--json",
        s(&mj),
        "--out",
        s(&mo),
        "--quiet",
    ]);
    ok(&m, "merge");
    assert!(
        read(&mj) == json,
        "merged JSON differs from the unsharded one"
    );
    assert!(read(&mo.join("index.html")) == html, "merged page differs");
    assert!(m.stdout == table, "merged table differs");

    // a second run computes nothing and leaves the files alone
    let before = std::fs::metadata(sh.join("case-000001.json"))
        .and_then(|m| m.modified())
        .expect("mtime");
    let e = ok(
        &evdp(&with(&MC, &["--shard", "1/3", "--out", s(&sh)])),
        "rerun",
    );
    let e2 = ok(
        &evdp(&with(&MC[..7], &["--shard", "1/3", "--out", s(&sh)])),
        "rerun",
    );
    assert!(e.is_empty(), "quiet rerun printed {e}");
    assert!(e2.contains("2 cases, 0 computed, 2 already done"), "{e2}");
    let after = std::fs::metadata(sh.join("case-000001.json"))
        .and_then(|m| m.modified())
        .expect("mtime");
    assert_eq!(before, after, "a finished case file was rewritten");

    // a deleted case is redone, and only it
    std::fs::remove_file(sh.join("case-000004.json")).expect("rm");
    let e = ok(
        &evdp(&with(&MC[..7], &["--shard", "1/3", "--out", s(&sh)])),
        "redo",
    );
    assert!(e.contains("2 cases, 1 computed, 1 already done"), "{e}");

    // a damaged case file: merge names it (and every missing one), a rerun redoes it
    let p2 = sh.join("case-000002.json");
    let text = String::from_utf8(read(&p2)).expect("utf-8");
    let pos = text.find("\"metrics\"").expect("metrics");
    let digit = text[pos..]
        .find(|c: char| c.is_ascii_digit())
        .expect("a digit")
        + pos;
    let mut bytes = text.into_bytes();
    bytes[digit] = if bytes[digit] == b'7' { b'8' } else { b'7' };
    std::fs::write(&p2, &bytes).expect("damage");
    std::fs::remove_file(sh.join("case-000003.json")).expect("rm");
    let m = evdp(&["study", "merge", s(&sh), "--json", s(&d.join("x.json"))]);
    assert_eq!(m.status.code(), Some(2));
    let e = String::from_utf8_lossy(&m.stderr);
    assert!(e.contains("2 of 6 cases are missing or damaged"), "{e}");
    assert!(
        e.contains("case 2: ") && e.contains("checksum mismatch"),
        "{e}"
    );
    assert!(e.contains("case 3: missing"), "{e}");
    assert!(
        !d.join("x.json").exists(),
        "a failed merge wrote its output"
    );
    let e = ok(
        &evdp(&with(&MC[..7], &["--shard", "2/3", "--out", s(&sh)])),
        "redo damaged",
    );
    assert!(e.contains("damaged (checksum mismatch"), "{e}");
    ok(
        &evdp(&with(&MC[..7], &["--shard", "0/3", "--out", s(&sh)])),
        "redo 3",
    );
    let m = evdp(&["study", "merge", s(&sh), "--json", s(&mj), "--quiet"]);
    ok(&m, "merge after the reruns");
    assert!(read(&mj) == json, "merged JSON after reruns differs");

    // shards written to separate directories merge too
    let (a, b) = (d.join("a"), d.join("b"));
    for (i, dir) in [(0, &a), (1, &b)] {
        let mut env_run = Command::new(env!("CARGO_BIN_EXE_evdp"));
        env_run
            .args(with(&MC, &["--shard", "2", "--out", s(dir)]))
            .env_remove("SLURM_ARRAY_TASK_ID")
            .env("JOB_COMPLETION_INDEX", i.to_string());
        ok(&env_run.output().expect("run"), "k8s-style shard");
    }
    let m = evdp(&["study", "merge", s(&a), s(&b), "--json", s(&mj), "--quiet"]);
    ok(&m, "merge of two directories");
    assert!(read(&mj) == json);

    // shards of another study: refused
    let other = d.join("other");
    let mut o = with(&MC, &["--shard", "0/1", "--out", s(&other)]);
    o[5] = "4";
    ok(&evdp(&o), "other study");
    let m = evdp(&[
        "study",
        "merge",
        s(&sh),
        s(&other),
        "--json",
        s(&d.join("y.json")),
    ]);
    assert_eq!(m.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&m.stderr).contains("are different studies"),
        "{}",
        String::from_utf8_lossy(&m.stderr)
    );
    // ... and another study into the same directory
    let into_sh: Vec<&str> = o
        .iter()
        .map(|x| if *x == s(&other) { s(&sh) } else { *x })
        .collect();
    let m = evdp(&into_sh);
    assert_eq!(m.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&m.stderr).contains("belongs to another study"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn shard_arguments_are_checked() {
    let d = tmp("args");
    let o = d.join("o");
    for (shard, env, msg) in [
        (
            "3/3",
            None,
            "not below the shard count 3: shards are 0-based",
        ),
        ("0/0", None, "the shard count N is 0"),
        ("a/2", None, "expected I/N"),
        ("1/2/3", None, "expected I/N"),
        ("2", None, "no shard index"),
        (
            "2",
            Some("x"),
            "SLURM_ARRAY_TASK_ID=`x` is not a non-negative integer",
        ),
        (
            "2",
            Some("2"),
            "shard index 2 (from SLURM_ARRAY_TASK_ID) is not below",
        ),
    ] {
        let mut c = Command::new(env!("CARGO_BIN_EXE_evdp"));
        c.args([
            "study",
            "uncertainty",
            "--param",
            "motor.kt",
            "--shard",
            shard,
            "--out",
            s(&o),
        ])
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX");
        if let Some(v) = env {
            c.env("SLURM_ARRAY_TASK_ID", v);
        }
        let r = c.output().expect("run");
        assert_eq!(r.status.code(), Some(2), "--shard {shard}");
        let e = String::from_utf8_lossy(&r.stderr);
        assert!(e.contains(msg), "--shard {shard}: {e}");
    }
    assert!(!o.exists(), "a refused shard wrote files");
    let r = evdp(&[
        "study",
        "uncertainty",
        "--param",
        "motor.kt",
        "--shard",
        "0/2",
    ]);
    assert_eq!(r.status.code(), Some(2), "--shard without --out");
    let r = evdp(&["study", "merge", s(&d)]);
    assert_eq!(
        r.status.code(),
        Some(2),
        "merge of a directory without a manifest"
    );
    assert!(String::from_utf8_lossy(&r.stderr).contains("cannot read the manifest"));
    let _ = std::fs::remove_dir_all(&d);
}

/// Recordings and a list of calibration cases (two recordings together, each alone).
fn recordings(d: &Path) -> PathBuf {
    let fa = emulate(d, "flow-angle", &[]);
    let fp = emulate(d, "flow-pressure", &[]);
    let list = d.join("cases.txt");
    std::fs::write(
        &list,
        format!(
            "# calibration cases\n{} {}\n\n{}\n{}\n",
            fa.display(),
            fp.display(),
            fa.display(),
            fp.display()
        ),
    )
    .expect("list");
    list
}

#[test]
fn batch_shards_merge_byte_for_byte() {
    let d = tmp("batch");
    let list = recordings(&d);
    let whole = d.join("whole.json");
    let o = evdp(&[
        "batch",
        "calibrate",
        "--list",
        s(&list),
        "--json",
        s(&whole),
        "--quiet",
    ]);
    ok(&o, "unsharded batch");
    let v: serde_json::Value = serde_json::from_slice(&read(&whole)).expect("json");
    assert_eq!(v["case_count"], 3);
    assert_eq!(v["failed_cases"], 0);
    assert!(v["cases"][0]["calibration"]["overrides"]
        .as_object()
        .is_some_and(|m| !m.is_empty()));
    let sh = d.join("shards");
    for i in 0..2 {
        ok(
            &evdp(&[
                "batch",
                "calibrate",
                "--list",
                s(&list),
                "--shard",
                &format!("{i}/2"),
                "--out",
                s(&sh),
                "--quiet",
            ]),
            "batch shard",
        );
    }
    let mj = d.join("merged.json");
    let m = evdp(&["batch", "merge", s(&sh), "--json", s(&mj), "--quiet"]);
    ok(&m, "batch merge");
    assert!(read(&mj) == read(&whole), "merged batch differs");
    assert_eq!(m.stdout, o.stdout);

    // batch replay: each case as `evdp replay --summary` writes it
    let fa = d.join("flow-angle.mcap");
    let rj = d.join("replay.json");
    ok(
        &evdp(&["batch", "replay", s(&fa), "--json", s(&rj), "--quiet"]),
        "batch replay",
    );
    let single = d.join("single.json");
    ok(
        &evdp(&["replay", s(&fa), "--summary", s(&single), "--quiet"]),
        "replay",
    );
    let b: serde_json::Value = serde_json::from_slice(&read(&rj)).expect("json");
    let r: serde_json::Value = serde_json::from_slice(&read(&single)).expect("json");
    assert_eq!(b["cases"][0]["replay"], r);
    // an output onto an input is refused before any work
    let r = evdp(&["batch", "replay", s(&fa), "--json", s(&fa)]);
    assert_eq!(r.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&d);
}

// ------------------------------------------------------------------ real runners

fn require() -> bool {
    std::env::var("EVDP_REQUIRE_SLURM").is_ok_and(|v| v == "1")
}

fn have(prog: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {prog}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Skip (or, under EVDP_REQUIRE_SLURM=1, fail) when a program is missing.
fn available(progs: &[&str], test: &str) -> bool {
    let missing: Vec<&str> = progs.iter().copied().filter(|p| !have(p)).collect();
    if missing.is_empty() {
        return true;
    }
    let msg = format!(
        "{test}: {} not installed (scripts/deps/60-slurm.sh installs slurm-wlm, munge and parallel)",
        missing.join(", ")
    );
    assert!(!require(), "{msg}; EVDP_REQUIRE_SLURM=1");
    eprintln!("SKIPPED {msg}");
    false
}

#[test]
fn gnu_parallel_runs_the_shards() {
    if !available(&["parallel"], "gnu_parallel_runs_the_shards") {
        return;
    }
    let d = tmp("parallel");
    let (json, _, _) = unsharded_mc(&d);
    let sh = d.join("shards");
    let mut cmd = vec![env!("CARGO_BIN_EXE_evdp")];
    cmd.extend_from_slice(&MC);
    let line = format!("{} --shard {{}}/3 --out {}", cmd.join(" "), sh.display());
    let o = Command::new("parallel")
        .args([
            "--will-cite",
            "--halt",
            "now,fail=1",
            "-j",
            "2",
            &line,
            ":::",
            "0",
            "1",
            "2",
        ])
        .output()
        .expect("parallel");
    ok(&o, "GNU parallel");
    let mj = d.join("merged.json");
    ok(
        &evdp(&["study", "merge", s(&sh), "--json", s(&mj), "--quiet"]),
        "merge",
    );
    assert!(
        read(&mj) == json,
        "GNU parallel shards merge to other bytes"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// A single-node Slurm cluster in a temporary directory; dropped, it cancels its jobs and
/// stops its daemons by PID.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
    jobs: Vec<String>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for j in &self.jobs {
            let _ = self.cmd("scancel").arg(j).status();
        }
        for (_, c) in self.daemons.iter_mut().rev() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

impl Cluster {
    fn cmd(&self, prog: &str) -> Command {
        let mut c = Command::new(prog);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn log(&self) -> String {
        ["slurmctld.log", "slurmd.log", "munged.log"]
            .iter()
            .map(|f| {
                let t = std::fs::read_to_string(self.dir.join("log").join(f)).unwrap_or_default();
                let tail: Vec<&str> = t.lines().rev().take(15).collect();
                format!(
                    "--- {f}\n{}",
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn start(dir: &Path) -> Cluster {
        use std::os::unix::fs::PermissionsExt;
        for sub in ["munge", "state", "spool", "log"] {
            std::fs::create_dir_all(dir.join(sub)).expect("dir");
        }
        let perm = |p: &Path, m: u32| {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(m)).expect("chmod")
        };
        perm(&dir.join("munge"), 0o700);
        let key = dir.join("munge/munge.key");
        let mut key_bytes = vec![0u8; 1024];
        std::io::Read::read_exact(
            &mut std::fs::File::open("/dev/urandom").expect("/dev/urandom"),
            &mut key_bytes,
        )
        .expect("random key");
        std::fs::write(&key, key_bytes).expect("key");
        perm(&key, 0o400);
        let sock = dir.join("munge/munge.sock");
        let conf = dir.join("slurm.conf");
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let d = dir.display();
        std::fs::write(
            &conf,
            format!(
                "ClusterName=evdptest\nSlurmctldHost=localhost\nSlurmctldAddr=127.0.0.1\n\
SlurmctldPort={}\nSlurmdPort={}\nCommunicationParameters=NoInAddrAny,NoCtldInAddrAny\n\
AuthType=auth/munge\nCredType=cred/munge\nAuthInfo=socket={}\nSlurmUser=root\nSlurmdUser=root\n\
StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\nSlurmctldPidFile={d}/slurmctld.pid\n\
SlurmdPidFile={d}/slurmd.pid\nSlurmctldLogFile={d}/log/slurmctld.log\nSlurmdLogFile={d}/log/slurmd.log\n\
ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nSelectType=select/cons_tres\n\
SelectTypeParameters=CR_Core\nJobAcctGatherType=jobacct_gather/none\n\
AccountingStorageType=accounting_storage/none\nJobCompType=jobcomp/none\nMpiDefault=none\n\
SwitchType=switch/none\nReturnToService=2\nSchedulerParameters=kill_invalid_depend\n\
NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} State=UNKNOWN\n\
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port(),
                sock.display()
            ),
        )
        .expect("slurm.conf");
        let mut c = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
            daemons: Vec::new(),
            jobs: Vec::new(),
        };
        let spawn = |c: &mut Cluster, name: &'static str, cmd: &mut Command| {
            let child = cmd
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("start {name}: {e}"));
            c.daemons.push((name, child));
        };
        spawn(
            &mut c,
            "munged",
            Command::new("munged").args([
                "-F".to_string(),
                "-f".to_string(),
                format!("--socket={}", sock.display()),
                format!("--key-file={}", key.display()),
                format!("--log-file={d}/log/munged.log"),
                format!("--pid-file={d}/munge/munged.pid"),
                format!("--seed-file={d}/munge/munged.seed"),
            ]),
        );
        wait_for(
            Duration::from_secs(10),
            || sock.exists(),
            || c.log(),
            "munged socket",
        );
        let mut ctld = c.cmd("slurmctld");
        ctld.args(["-D", "-i", "-f", s(&conf)]);
        spawn(&mut c, "slurmctld", &mut ctld);
        let mut sd = c.cmd("slurmd");
        sd.args(["-D", "-N", "localhost", "-f", s(&conf)]);
        spawn(&mut c, "slurmd", &mut sd);
        let idle = || {
            c.cmd("sinfo")
                .args(["-h", "-o", "%T"])
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        };
        wait_for(Duration::from_secs(30), idle, || c.log(), "node idle");
        c.check_loopback_only();
        c
    }

    /// Every socket the daemons listen on is bound to 127.0.0.1 (rule: servers bind loopback).
    fn check_loopback_only(&self) {
        let conf = std::fs::read_to_string(&self.conf).expect("conf");
        let ports: Vec<u16> = conf
            .lines()
            .filter_map(|l| {
                l.strip_prefix("SlurmctldPort=")
                    .or(l.strip_prefix("SlurmdPort="))
            })
            .filter_map(|p| p.parse().ok())
            .collect();
        let tcp = std::fs::read_to_string("/proc/net/tcp").unwrap_or_default();
        let tcp6 = std::fs::read_to_string("/proc/net/tcp6").unwrap_or_default();
        for line in tcp.lines().chain(tcp6.lines()).skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 4 || f[3] != "0A" {
                continue; // not LISTEN
            }
            let Some((addr, port)) = f[1].split_once(':') else {
                continue;
            };
            let port = u16::from_str_radix(port, 16).unwrap_or(0);
            if ports.contains(&port) {
                assert_eq!(
                    addr, "0100007F",
                    "port {port} listens on {addr}, not 127.0.0.1"
                );
            }
        }
    }

    /// `sbatch --parsable ARGS`; the job id.
    fn sbatch(&mut self, args: &[&str], env: &[(&str, &str)]) -> String {
        let mut c = self.cmd("sbatch");
        c.arg("--parsable").args(args).current_dir(&self.dir);
        for (k, v) in env {
            c.env(k, v);
        }
        let o = c.output().expect("sbatch");
        assert!(
            o.status.success(),
            "sbatch {args:?}: {}\n{}",
            String::from_utf8_lossy(&o.stderr),
            self.log()
        );
        let id = String::from_utf8_lossy(&o.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap_or("")
            .to_string();
        self.jobs.push(id.clone());
        id
    }

    /// Wait until job `id` (and its array tasks) have left the queue.
    fn wait_job(&self, id: &str, timeout: Duration) {
        wait_for(
            timeout,
            || {
                self.cmd("squeue")
                    .args(["-h", "-j", id])
                    .output()
                    .is_ok_and(|o| o.status.success() && o.stdout.is_empty())
            },
            || self.log(),
            &format!("job {id}"),
        );
    }
}

fn wait_for(
    timeout: Duration,
    mut done: impl FnMut() -> bool,
    log: impl Fn() -> String,
    what: &str,
) {
    let t0 = Instant::now();
    while !done() {
        assert!(
            t0.elapsed() < timeout,
            "timed out waiting for {what}\n{}",
            log()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn slurm_job_arrays_of_a_study_and_a_batch_calibration() {
    if !available(
        &[
            "munged",
            "slurmctld",
            "slurmd",
            "sbatch",
            "squeue",
            "sinfo",
            "scancel",
        ],
        "slurm_job_arrays_of_a_study_and_a_batch_calibration",
    ) {
        return;
    }
    let d = tmp("slurm");
    let (json, html, _) = unsharded_mc(&d);
    let list = recordings(&d);
    let whole = d.join("whole-batch.json");
    ok(
        &evdp(&[
            "batch",
            "calibrate",
            "--list",
            s(&list),
            "--json",
            s(&whole),
            "--quiet",
        ]),
        "unsharded batch",
    );
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/slurm");
    let array = examples.join("array.sbatch");
    let merge = examples.join("merge.sbatch");
    let mut cluster = Cluster::start(&d.join("cluster"));
    let bin = env!("CARGO_BIN_EXE_evdp");

    // the Monte Carlo study: 3 array tasks, the merge as a dependent job
    let study_out = d.join("study-shards");
    let env = [("EVDP", bin), ("OUT", s(&study_out))];
    let mut args = vec!["--array=0-2", s(&array)];
    args.extend_from_slice(&MC[..7]);
    let a = cluster.sbatch(&args, &env);
    let dep = format!("--dependency=afterok:{a}");
    let m = cluster.sbatch(&[&dep, s(&merge), "study"], &env);

    // the batch calibration: 2 array tasks and its merge
    let batch_out = d.join("batch-shards");
    let env_b = [("EVDP", bin), ("OUT", s(&batch_out))];
    let b = cluster.sbatch(
        &[
            "--array=0-1",
            s(&array),
            "batch",
            "calibrate",
            "--list",
            s(&list),
        ],
        &env_b,
    );
    let dep_b = format!("--dependency=afterok:{b}");
    let mb = cluster.sbatch(&[&dep_b, s(&merge), "batch"], &env_b);
    for j in [&a, &m, &b, &mb] {
        cluster.wait_job(j, Duration::from_secs(300));
    }
    let outs = || {
        std::fs::read_dir(&cluster.dir)
            .map(|r| {
                r.flatten()
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".out"))
                    .map(|e| std::fs::read_to_string(e.path()).unwrap_or_default())
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .unwrap_or_default()
    };
    let merged = study_out.join("merged.json");
    assert!(
        merged.is_file(),
        "no merged study: job output:\n{}\n{}",
        outs(),
        cluster.log()
    );
    assert!(
        read(&merged) == json,
        "Slurm-sharded study differs from the unsharded one"
    );
    assert!(
        read(&study_out.join("report/index.html")) == html,
        "page differs"
    );
    let merged_b = batch_out.join("merged.json");
    assert!(
        merged_b.is_file(),
        "no merged batch: job output:\n{}\n{}",
        outs(),
        cluster.log()
    );
    assert!(
        read(&merged_b) == read(&whole),
        "Slurm-sharded batch differs"
    );
    drop(cluster);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn sensitivity_shards_with_a_config_file_merge_byte_for_byte() {
    let d = tmp("sens");
    let cfg = d.join("design.toml");
    let p = evdp(&["params", "--preset", "evdp37kw", "--format", "toml"]);
    ok(&p, "params");
    std::fs::write(&cfg, &p.stdout).expect("config");
    let base = [
        "study",
        "sensitivity",
        "--config",
        s(&cfg),
        "--param",
        "gear_ratio",
        "--values",
        "2,3,4",
        "--no-bandwidth-probe",
        "--quiet",
    ];
    let (j, o) = (d.join("whole.json"), d.join("whole"));
    let whole = evdp(&with(&base, &["--json", s(&j), "--out", s(&o)]));
    ok(&whole, "unsharded sensitivity");
    let sh = d.join("shards");
    for i in 0..2 {
        ok(
            &evdp(&with(
                &base,
                &["--shard", &format!("{i}/2"), "--out", s(&sh)],
            )),
            "shard",
        );
    }
    // the manifest keeps the configuration's text: the merge needs no access to the file
    std::fs::remove_file(&cfg).expect("rm config");
    let (mj, mo) = (d.join("merged.json"), d.join("merged"));
    let m = evdp(&[
        "study",
        "merge",
        s(&sh),
        "--json",
        s(&mj),
        "--out",
        s(&mo),
        "--quiet",
    ]);
    ok(&m, "merge");
    assert!(read(&mj) == read(&j), "merged sensitivity JSON differs");
    assert!(read(&mo.join("index.html")) == read(&o.join("index.html")));
    assert!(m.stdout == whole.stdout);
    let _ = std::fs::remove_dir_all(&d);
}
