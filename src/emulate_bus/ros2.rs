//! `evdp rig emulate --bus ros2[:ID]`: the virtual rig publishing its samples in real time.

use super::start_recorder;
use crate::cli_rig::EmulateArgs;
use crate::run_record::{finish_threaded, open_recorder, run_info};
use crate::{bad_input, CliResult, Failure};
use rig_io::emulator::{protocol_duties, Emulator};
use rig_io::ros2::{now_ns, RigCommand, RigNode, Ros2Options};
use std::time::{Duration, Instant};

/// How long `rig emulate --bus ros2` waits for a first subscriber before starting the protocol.
pub const SUBSCRIBER_WAIT: Duration = Duration::from_secs(2);

fn ros2_failure(e: rig_io::ros2::Ros2Error) -> Failure {
    Failure::from(anyhow::Error::from(e))
}

/// `evdp rig emulate --bus ros2[:ID]`: the emulator's samples published in real time, from the
/// moment a subscriber matched (at most [`SUBSCRIBER_WAIT`] later). Stamps are wall-clock times
/// (the emulated clock starts then, unless `--epoch-ns` is given). Commands on
/// `/evdp/rig/command` (`std_msgs/msg/String`): `start PROTOCOL` restarts the run with that
/// protocol from now, `stop` ends it.
pub fn emulate(a: &EmulateArgs, domain_id: u16) -> CliResult<()> {
    let crate::cli_rig::EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    } = crate::cli_rig::prepare_emulation(a)?;
    let mut what = what;
    let mut epoch = a.epoch_ns.unwrap_or_else(now_ns);
    let mut em = Emulator::for_truth(&truth, &truth_params, duties, epoch).map_err(bad_input)?;
    let limit = |em: &Emulator| {
        a.duration
            .map_or(em.duration_s(), |d| d.min(em.duration_s()))
    };
    let mut total = limit(&em);
    let bus = format!("ros2:{domain_id}");
    let info = run_info(
        &cfg,
        &mp,
        true,
        &[
            (
                "source",
                "evdp rig emulate (synthetic data, not a real rig)".into(),
            ),
            ("protocol", what.clone()),
            ("truth", truth.description.clone()),
            ("bus", bus.clone()),
        ],
    )?;
    let mut rec = match &a.record {
        Some(p) => {
            let mut r = open_recorder(p, &info, false)?;
            r.attach(
                "truth.toml",
                "application/toml",
                truth.to_toml_string().as_bytes(),
            )
            .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
            Some(start_recorder(r)?)
        }
        None => None,
    };
    let ros = Ros2Options::new(domain_id);
    let mut node = RigNode::start(&ros).map_err(ros2_failure)?;
    let stop = node.stop_signal();
    if !a.quiet {
        eprintln!(
            "emulate: rig on ROS 2 domain {domain_id}: `{what}` ({total:.1} s) -> {} in real time; commands on {} (SIGINT/SIGTERM to stop) [synthetic]",
            ros.topics.rig_sample, ros.topics.rig_command
        );
    }
    // the protocol starts once a subscriber matched (a twin started at the same time then sees
    // its beginning), or after SUBSCRIBER_WAIT without one
    let t_wait = Instant::now();
    while node.sample_subscribers() == 0 && t_wait.elapsed() < SUBSCRIBER_WAIT {
        if node.sleep(Duration::from_millis(10)) {
            break;
        }
    }
    if !a.quiet && node.sample_subscribers() == 0 {
        eprintln!(
            "emulate: no subscriber after {:.1} s; starting anyway",
            SUBSCRIBER_WAIT.as_secs_f64()
        );
    }
    if a.epoch_ns.is_none() {
        epoch = now_ns();
        em = Emulator::for_truth(&truth, &truth_params, em.duties().to_vec(), epoch)
            .map_err(bad_input)?;
    }
    let mut wall0 = Instant::now();
    let (mut sent, mut late, mut runs) = (0u64, 0u64, 1u32);
    let mut result: CliResult<()> = Ok(());
    let mut k = 0u64;
    'run: loop {
        k += 1;
        if k.is_multiple_of(20) {
            while let Some(cmd) = node.try_command() {
                match cmd {
                    RigCommand::Stop => {
                        if !a.quiet {
                            eprintln!("emulate: `stop` received");
                        }
                        break 'run;
                    }
                    RigCommand::Start(p) => match protocol_duties(&p)
                        .map_err(|e| e.to_string())
                        .and_then(|d| {
                            let e0 = now_ns();
                            Emulator::for_truth(&truth, &truth_params, d, e0)
                                .map(|em| (em, e0))
                                .map_err(|e| e.to_string())
                        }) {
                        Ok((new_em, e0)) => {
                            em = new_em;
                            epoch = e0;
                            wall0 = Instant::now();
                            total = limit(&em);
                            what = p;
                            runs += 1;
                            if !a.quiet {
                                eprintln!("emulate: `start {what}` received: running it from now ({total:.1} s)");
                            }
                        }
                        Err(e) => {
                            if !a.quiet {
                                eprintln!("emulate: command `start {p}` ignored: {e}");
                            }
                        }
                    },
                    RigCommand::Unknown(t) => {
                        if !a.quiet {
                            eprintln!(
                                "emulate: command `{t}` ignored (known: `start PROTOCOL`, `stop`)"
                            );
                        }
                    }
                }
            }
        }
        let e = match em.next_sample() {
            Ok(Some(e)) => e,
            Ok(None) => break,
            Err(e) => {
                result = Err(Failure::from(anyhow::Error::from(e)));
                break;
            }
        };
        if em.time_s() > total + 1e-9 {
            break;
        }
        let due = wall0 + Duration::from_nanos(e.log_time_ns.saturating_sub(epoch));
        let now = Instant::now();
        if due > now {
            if node.sleep(due - now) {
                break;
            }
        } else if now - due > Duration::from_millis(5) {
            late += 1;
        }
        if stop.is_set() {
            break;
        }
        let stamp = e.sample.header.stamp.to_nanos();
        if let Some(r) = rec.as_mut() {
            let _ = r.push(&ros.topics.rig_sample, now_ns(), stamp, &e.sample);
        }
        node.publish_sample(e.sample);
        sent += 1;
    }
    let (subs, pub_err) = (node.sample_subscribers(), node.publish_errors());
    node.shutdown();
    let fin = match (rec, &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    };
    if !a.quiet {
        let (_, dropped) = em.counts();
        eprintln!(
            "emulate: published {sent} samples of {runs} run(s), last `{what}` at {:.1} s ({dropped} dropped by the sensor model, {late} sent over 5 ms late, {pub_err} publish errors; {subs} subscriber(s) at the end) [synthetic]",
            em.time_s().min(total)
        );
    }
    result?;
    fin
}
