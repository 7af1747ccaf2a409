//! Real-time settings of `evdp live`: `--rt-priority N` (SCHED_FIFO), `--cpu LIST` (affinity)
//! for the twin's thread only (the bus runtime's threads keep the normal policy and every
//! CPU), and `--mlock` (`mlockall(MCL_CURRENT | MCL_FUTURE)` for the process, and the twin
//! thread's stack pre-faulted). Where the system does not permit one, the run stops with an
//! error naming the option, the value and what is missing (never a silent fallback).

use crate::{bad_input, CliResult, Failure};
use anyhow::anyhow;
use clap::Args;

#[derive(Args, Debug, Clone, Default)]
pub struct RtArgs {
    /// Run the twin's thread under SCHED_FIFO at this priority (1 to 99; needs root,
    /// CAP_SYS_NICE or `ulimit -r` >= N).
    #[arg(long, value_name = "N")]
    pub rt_priority: Option<i32>,
    /// Pin the twin's thread to these CPUs, e.g. `1` or `0,2-3` (the bus threads stay free).
    #[arg(long, value_name = "LIST")]
    pub cpu: Option<String>,
    /// Lock the process's memory (mlockall, current and future pages) and pre-fault the
    /// twin thread's stack, so that no page fault delays a sample (needs CAP_IPC_LOCK or a
    /// large enough `ulimit -l`).
    #[arg(long)]
    pub mlock: bool,
}

/// Checked real-time settings.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtOptions {
    pub priority: Option<i32>,
    pub cpus: Option<Vec<usize>>,
    pub mlock: bool,
}

impl RtOptions {
    pub fn any(&self) -> bool {
        self.priority.is_some() || self.cpus.is_some() || self.mlock
    }

    /// What is set, for the start-up line and the recording's metadata.
    pub fn describe(&self) -> String {
        let mut v = Vec::new();
        if let Some(p) = self.priority {
            v.push(format!("SCHED_FIFO {p}"));
        }
        if let Some(c) = &self.cpus {
            v.push(format!(
                "CPU {}",
                c.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
            ));
        }
        if self.mlock {
            v.push("memory locked".into());
        }
        if v.is_empty() {
            "none".into()
        } else {
            v.join(", ")
        }
    }
}

fn cpus_configured() -> usize {
    // SAFETY: sysconf has no preconditions
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).ok().filter(|n| *n > 0).unwrap_or(1)
}

/// `0,2-3` -> [0, 2, 3] (each below the CPUs this machine has).
pub fn parse_cpu_list(s: &str) -> CliResult<Vec<usize>> {
    let have = cpus_configured();
    let bad = |why: String| {
        bad_input(anyhow!(
            "--cpu {s}: {why} (expected a list like `1` or `0,2-3` of CPUs 0 to {})",
            have - 1
        ))
    };
    let mut out = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) else {
            return Err(bad(format!("`{part}` is not a CPU number or range")));
        };
        if a > b {
            return Err(bad(format!("range `{part}` runs backwards")));
        }
        if b >= have.min(libc::CPU_SETSIZE as usize) {
            return Err(bad(format!("CPU {b} does not exist here ({have} CPUs)")));
        }
        out.extend(a..=b);
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

impl RtArgs {
    pub fn options(&self) -> CliResult<RtOptions> {
        let priority = match self.rt_priority {
            None => None,
            Some(p) => {
                // SAFETY: no preconditions
                let (lo, hi) = unsafe {
                    (
                        libc::sched_get_priority_min(libc::SCHED_FIFO),
                        libc::sched_get_priority_max(libc::SCHED_FIFO),
                    )
                };
                let (lo, hi) = if lo < 1 || hi < lo { (1, 99) } else { (lo, hi) };
                if !(lo..=hi).contains(&p) {
                    return Err(bad_input(anyhow!(
                        "--rt-priority {p}: expected a SCHED_FIFO priority from {lo} to {hi}"
                    )));
                }
                Some(p)
            }
        };
        let cpus = self.cpu.as_deref().map(parse_cpu_list).transpose()?;
        Ok(RtOptions {
            priority,
            cpus,
            mlock: self.mlock,
        })
    }
}

fn os_error() -> std::io::Error {
    std::io::Error::last_os_error()
}

/// The process-wide part (`--mlock`), before the bus ends start their threads.
pub fn apply_process(o: &RtOptions) -> CliResult<()> {
    if o.mlock {
        // SAFETY: mlockall takes flags only
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r != 0 {
            let e = os_error();
            let mut lim = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            // SAFETY: lim is a valid rlimit to write into
            let have = if unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) } == 0 {
                if lim.rlim_cur == libc::RLIM_INFINITY {
                    "unlimited".to_string()
                } else {
                    format!("{} KiB", lim.rlim_cur / 1024)
                }
            } else {
                "unknown".into()
            };
            return Err(Failure::from(anyhow!(
                "--mlock: mlockall(MCL_CURRENT | MCL_FUTURE) refused: {e} (needs CAP_IPC_LOCK or a `ulimit -l` as large as the process; the limit here is {have})"
            )));
        }
    }
    Ok(())
}

/// The twin thread's part: affinity, SCHED_FIFO, the pre-faulted stack. Call on that thread.
pub fn apply_thread(o: &RtOptions) -> CliResult<()> {
    if let Some(cpus) = &o.cpus {
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET indexes below CPU_SETSIZE
        // (checked by parse_cpu_list); pid 0 is the calling thread
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for c in cpus {
                libc::CPU_SET(*c, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            let e = os_error();
            return Err(Failure::from(anyhow!(
                "--cpu {}: sched_setaffinity refused: {e} (are these CPUs online and allowed to this process, e.g. by its cgroup cpuset?)",
                cpus.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
            )));
        }
    }
    if let Some(p) = o.priority {
        let param = libc::sched_param { sched_priority: p };
        // SAFETY: param is valid for the call; pid 0 is the calling thread
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if r != 0 {
            let e = os_error();
            return Err(Failure::from(anyhow!(
                "--rt-priority {p}: SCHED_FIFO refused: {e} (needs root, CAP_SYS_NICE or `ulimit -r` >= {p}; in a container, the capability and the cgroup's real-time budget)"
            )));
        }
    }
    if o.mlock {
        prefault_stack();
    }
    Ok(())
}

/// Touches 512 KiB of the calling thread's stack (the twin thread gets 2 MiB) so that its
/// pages are mapped and, under `mlockall(MCL_FUTURE)`, locked before the first sample.
#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; 512 * 1024];
    for i in (0..buf.len()).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists() {
        assert_eq!(parse_cpu_list("0").ok(), Some(vec![0]));
        if cpus_configured() >= 2 {
            assert_eq!(parse_cpu_list("1,0-1").ok(), Some(vec![0, 1]));
        }
        for bad in ["", "x", "1-0", "4096", "0,,1"] {
            let e = parse_cpu_list(bad).expect_err(bad);
            assert_eq!(e.code, 2, "{bad}");
            assert!(e.err.to_string().contains("--cpu"), "{}", e.err);
        }
    }

    #[test]
    fn priorities_out_of_range_are_bad_input() {
        for p in [0, 100, -1] {
            let a = RtArgs {
                rt_priority: Some(p),
                ..RtArgs::default()
            };
            let e = a.options().expect_err("refused");
            assert_eq!(e.code, 2);
            assert!(e.err.to_string().contains(&format!("--rt-priority {p}")));
        }
    }
}
