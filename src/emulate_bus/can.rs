//! `evdp rig emulate --bus can:IFACE`: the virtual rig driving the bus in real time.
//!
//! The emulator's samples are sent at their own pace in real time (absolute deadlines from the
//! start; a sender more than 200 ms late re-anchors and counts it), one sample group per
//! sample and `RigThermal` every 100 ms; stamps are wall-clock times (the emulated clock starts
//! at start-up unless `--epoch-ns`). `RigCommand` frames: `Start` restarts the run from now with
//! the given protocol (and duration), `Stop` ends it. Send errors (interface down, full queue)
//! are counted, never fatal. SIGINT/SIGTERM end the run; exit 0.

use super::{codec, dbc_sha256, fail, open_error, start_recorder};
use crate::cli_rig::EmulateArgs;
use crate::run_record::{finish_threaded, open_recorder, run_info};
use crate::{bad_input, CliResult};
use anyhow::anyhow;
use recordings::msgs::topics;
use rig_io::can::bus::{link_problem, now_ns, LinkProblem};
use rig_io::can::{BusEvent, CommandKind, RawFrame, SyncBus, DBC_FILE_NAME, DBC_TEXT};
use rig_io::emulator::{protocol_duties, Emulator};
use rig_io::live::can::{ros_frame, LogClock};
use serde_json::json;
use std::sync::atomic::Ordering;
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

enum EmuCommand {
    Start(Option<String>, Option<f64>, u8),
    Stop(u8),
}

/// `evdp rig emulate --bus can:IFACE`.
pub fn emulate(a: &EmulateArgs, iface: &str) -> CliResult<()> {
    let crate::cli_rig::EmulationSetup {
        cfg,
        mp,
        truth,
        truth_params,
        duties,
        what,
    } = crate::cli_rig::prepare_emulation(a)?;
    let duties_for = |protocol: &str| -> CliResult<Vec<twin::duty::DutyCycle>> {
        match &a.duty {
            Some(d) if protocol == a.protocol => Ok(vec![crate::cli_sim::load_duty(d)?]),
            _ => protocol_duties(protocol).map_err(bad_input),
        }
    };
    let codec = codec()?;
    let epoch = a.epoch_ns.unwrap_or_else(now_ns);
    let mut em = Emulator::for_truth(&truth, &truth_params, duties, epoch).map_err(bad_input)?;
    let mut total = a
        .duration
        .map_or(em.duration_s(), |d| d.min(em.duration_s()));
    let bus_name = format!("can:{iface}");
    let tx = SyncBus::open_sender(iface).map_err(|e| open_error(iface, &e))?;
    let rx = SyncBus::open(iface, Duration::from_millis(100)).map_err(|e| open_error(iface, &e))?;
    if let Some((id, _)) = codec.command_id() {
        rx.only(&[id])
            .map_err(|e| fail(anyhow!("can:{iface}: cannot set the command filter: {e}")))?;
    }
    let info = run_info(
        &cfg,
        &mp,
        true,
        &[
            (
                "source",
                format!("evdp rig emulate --bus {bus_name} (synthetic data, not a real rig)"),
            ),
            ("protocol", what.clone()),
            ("truth", truth.description.clone()),
            ("bus", bus_name.clone()),
            ("dbc", DBC_FILE_NAME.to_string()),
            ("dbc_sha256", dbc_sha256()),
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
            .map_err(|e| fail(anyhow::Error::from(e)))?;
            r.attach(DBC_FILE_NAME, "text/plain", DBC_TEXT.as_bytes())
                .map_err(|e| fail(anyhow::Error::from(e)))?;
            Some(start_recorder(r)?)
        }
        None => None,
    };
    // signals and commands on helper threads; the paced sender runs here
    let signals = rig_io::signals::SignalWatch::start()
        .map_err(|e| fail(anyhow!("cannot handle signals: {e}")))?;
    let stop = signals.stop_signal().flag();
    let (cmd_tx, cmd_rx) = mpsc::channel::<EmuCommand>();
    let cmd_thread = {
        let stop = Arc::clone(&stop);
        let codec = codec.clone();
        std::thread::Builder::new()
            .name("evdp-commands".into())
            .spawn(move || {
                let mut last_counter = None;
                while !stop.load(Ordering::Relaxed) {
                    match rx.recv() {
                        Ok(Some(BusEvent::Data { frame, .. })) => {
                            if let Some(c) = codec.decode_command(&frame) {
                                if last_counter == Some(c.counter) {
                                    continue; // a repeated command
                                }
                                last_counter = Some(c.counter);
                                let m = match c.kind {
                                    CommandKind::Start => {
                                        EmuCommand::Start(c.protocol, c.duration_s, c.counter)
                                    }
                                    CommandKind::Stop => EmuCommand::Stop(c.counter),
                                    _ => continue,
                                };
                                if cmd_tx.send(m).is_err() {
                                    break;
                                }
                            }
                        }
                        Ok(_) => {}
                        Err(_) => std::thread::sleep(Duration::from_millis(100)), // interface down: keep listening
                    }
                }
            })
            .map_err(|e| fail(anyhow!("cannot start the command thread: {e}")))?
    };
    if !a.quiet {
        eprintln!("emulate: rig on {bus_name} ({DBC_FILE_NAME}): `{what}`, {total:.1} s at {} Hz [synthetic]; SIGINT/SIGTERM to stop", truth.sensors.rate_hz);
    }
    let mut clock = LogClock::default();
    let latest_period_ns = (codec.latest_period_s().unwrap_or(0.1) * 1e9) as u64;
    let mut index: u64 = 0;
    let mut next_latest_ns = 0u64;
    let mut anchor = (Instant::now(), epoch);
    let (
        mut sent,
        mut tx_errors,
        mut down_errors,
        mut queue_full,
        mut samples,
        mut late_events,
        mut commands,
    ) = (0u64, 0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let mut down_reported = false;
    let mut buf: Vec<RawFrame> = Vec::with_capacity(8);
    let mut end_reason = "protocol complete";
    let mut current = what.clone();
    let mut result: CliResult<()> = Ok(());
    'run: loop {
        if stop.load(Ordering::Relaxed) {
            end_reason = "signal";
            break;
        }
        while let Ok(c) = cmd_rx.try_recv() {
            commands += 1;
            match c {
                EmuCommand::Stop(n) => {
                    if !a.quiet {
                        eprintln!("emulate: command Stop (counter {n}): run ended");
                    }
                    end_reason = "Stop command";
                    break 'run;
                }
                EmuCommand::Start(p, d, n) => {
                    let p = p.unwrap_or_else(|| a.protocol.clone());
                    let t0 = now_ns();
                    match duties_for(&p).and_then(|duties| {
                        Emulator::for_truth(&truth, &truth_params, duties, t0).map_err(bad_input)
                    }) {
                        Ok(new) => {
                            em = new;
                            total = d.map_or(em.duration_s(), |d| d.min(em.duration_s()));
                            anchor = (Instant::now(), t0);
                            current = p.clone();
                            if !a.quiet {
                                eprintln!("emulate: command Start (counter {n}): `{p}` from now, {total:.1} s");
                            }
                        }
                        Err(e) => {
                            if !a.quiet {
                                eprintln!(
                                    "emulate: command Start (counter {n}) `{p}` ignored: {:#}",
                                    e.err
                                );
                            }
                        }
                    }
                }
            }
        }
        let e = match em.next_sample() {
            Ok(Some(e)) => e,
            Ok(None) => break,
            Err(e) => {
                result = Err(fail(anyhow::Error::from(e)));
                break;
            }
        };
        if em.time_s() > total + 1e-9 {
            break;
        }
        let stamp = e.sample.header.stamp.to_nanos();
        // real-time pacing on absolute deadlines
        let due = anchor.0 + Duration::from_nanos(stamp.saturating_sub(anchor.1));
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        } else if now - due > Duration::from_millis(200) {
            late_events += 1;
            anchor = (now, stamp);
        }
        buf.clear();
        if stamp >= next_latest_ns {
            codec.rig_latest_frames(&e.sample, &mut buf);
            next_latest_ns = stamp + latest_period_ns;
        }
        codec.rig_group_frames(
            &e.sample,
            index,
            "Running",
            u8::try_from(e.protocol).ok(),
            &mut buf,
        );
        index += 1;
        for f in &buf {
            match tx.send(f) {
                Ok(()) => {
                    sent += 1;
                    down_reported = false;
                    if let Some(r) = rec.as_mut() {
                        let t = clock.now();
                        let _ = r.push(topics::CAN_TX, t, t, &ros_frame(f, t, false, false));
                    }
                }
                Err(err) => {
                    tx_errors += 1;
                    match link_problem(&err) {
                        LinkProblem::Down | LinkProblem::Gone => {
                            down_errors += 1;
                            if !down_reported && !a.quiet {
                                eprintln!("emulate: {bus_name}: {err}: frames not sent (the rig keeps running)");
                            }
                            down_reported = true;
                        }
                        _ => queue_full += 1,
                    }
                }
            }
        }
        samples += 1;
        if let Some(r) = rec.as_mut() {
            let t = clock.now();
            let _ = r.push(topics::RIG_SAMPLE, t, stamp, &e.sample);
        }
    }
    if end_reason == "signal" {
        end_reason = signals.received().unwrap_or("signal");
    }
    signals.stop_signal().set();
    signals.finish();
    let _ = cmd_thread.join();
    let summary = json!({
        "bus": bus_name,
        "protocol": current,
        "end": end_reason,
        "samples": samples,
        "frames_sent": sent,
        "tx_errors": tx_errors,
        "tx_errors_link_down": down_errors,
        "tx_errors_queue_full": queue_full,
        "late_reanchors": late_events,
        "commands_received": commands,
        "emulated_s": em.time_s(),
        "recording_dropped": rec.as_ref().map_or(0, |r| r.dropped()),
    });
    if !a.quiet {
        eprintln!("emulate: {end_reason}: {samples} samples, {sent} frames sent, {tx_errors} send errors [synthetic]");
        eprintln!("summary: {summary}");
    }
    let fin = match (rec, &a.record) {
        (Some(r), Some(p)) => finish_threaded(r, p, a.quiet),
        _ => Ok(()),
    };
    result?;
    fin
}
