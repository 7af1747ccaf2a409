//! Scenario tests of the live loop on the in-process link with a manual clock: gap, resync
//! forward and back, alarms with hysteresis, stop on alarm, stop and drain, the summary. The
//! expected figures are derived by hand from the scripted samples (times, offsets, thresholds),
//! not from the loop. The same scenarios run over SocketCAN (tests/can_vcan.rs, in the VM) and
//! ROS 2 (tests/ros2_netns.rs, network namespaces).

use super::memory::{MemoryLink, Scripted};
use super::*;
use crate::emulator::DEFAULT_EPOCH_NS;
use crate::runner::{AlarmConfig, Threshold};
use std::sync::Mutex;
use twin::params::{estimate, Config};

const MS: u64 = 1_000_000;
const T0: u64 = DEFAULT_EPOCH_NS;

fn params() -> ModelParams {
    estimate(&Config::preset("prototype").expect("preset")).expect("estimate")
}

/// A rig holding 10 deg at 150 rad/s against 10 MPa: the twin settles on the measured angle,
/// so the angle residual is `offset_deg` (flows, current, torque not measured: NaN).
fn sample(t_ns: u64, offset_deg: f64) -> RigSample {
    let cmd = 10f64.to_radians();
    RigSample {
        header: Header::new(t_ns, "rig"),
        swash_angle_cmd: cmd,
        swash_angle: cmd + offset_deg.to_radians(),
        shaft_speed: 150.0,
        shaft_torque: f64::NAN,
        pressure_a: 10e6,
        pressure_b: 0.3e6,
        flow_a: f64::NAN,
        flow_b: f64::NAN,
        servo_current: f64::NAN,
        servo_speed: 0.0,
        case_temperature: 313.15,
    }
}

fn at(at_ns: u64, s: RigSample) -> Scripted {
    Scripted {
        at_ns,
        event: LinkEvent::Sample(Incoming {
            rx_ns: at_ns,
            sample: s,
            missing_before: 0,
            counter: 0,
        }),
    }
}

/// `n` samples 1 ms apart from stamp `t_ns`, each received when stamped.
fn run_of(t_ns: u64, n: u64) -> Vec<Scripted> {
    (0..n)
        .map(|k| at(t_ns + k * MS, sample(t_ns + k * MS, 0.0)))
        .collect()
}

fn angle_only_alarms() -> AlarmConfig {
    let off = Threshold {
        raise: 0.0,
        clear: 0.0,
    };
    AlarmConfig {
        swash_angle: Threshold {
            raise: 0.5f64.to_radians(),
            clear: 0.3f64.to_radians(),
        },
        flow: off,
        pressure: off,
        current: off,
        temperature: off,
        debounce: 20,
    }
}

/// (topic, stamp, last, type name) of every tapped message.
type Seen = Arc<Mutex<Vec<(String, u64, bool, String)>>>;

struct Run {
    summary: LiveSummary,
    link: MemoryLink<ManualClock>,
    log: Vec<String>,
    last: Diagnostics,
    taps: Seen,
}

/// Collects (topic, stamp, last, type) of every tapped message.
struct Collect(Seen);

impl MessageSink for Collect {
    fn name(&self) -> &str {
        "test"
    }
    fn offer(&mut self, m: &TapMessage<'_>) {
        // every message encodes as the recording's CDR
        let mut buf = Vec::new();
        m.msg.encode_into(&mut buf).expect("encodes");
        assert!(buf.len() > 4);
        if let Ok(mut v) = self.0.lock() {
            v.push((
                m.topic.to_string(),
                m.stamp_ns,
                m.last,
                m.msg.type_name().to_string(),
            ));
        }
    }
}

fn run_with(
    events: Vec<Scripted>,
    cfg: LiveConfig,
    setup: impl FnOnce(MemoryLink<ManualClock>, &StopSignal) -> MemoryLink<ManualClock>,
) -> Run {
    let mp = params();
    let clock = ManualClock::new(T0);
    let stop = StopSignal::new();
    let link = setup(
        MemoryLink::new(events, clock.clone()).stop_at_end(stop.clone()),
        &stop,
    );
    let taps = Arc::new(Mutex::new(Vec::new()));
    let cx = Ctx {
        taps: Taps::new(vec![Box::new(Collect(Arc::clone(&taps)))]),
        log: Log::new("live: memory: ", true).capturing(),
    };
    let lp = LiveLoop::new(&mp, cfg, link, clock, cx).expect("loop");
    let out = lp.run(&stop).expect("run");
    Run {
        summary: out.summary,
        link: out.link,
        log: out.cx.log.lines().to_vec(),
        last: out.last_diagnostics,
        taps,
    }
}

fn run(events: Vec<Scripted>, cfg: LiveConfig) -> Run {
    run_with(events, cfg, |l, _| l)
}

fn logged(r: &Run, needle: &str) -> usize {
    r.log.iter().filter(|l| l.contains(needle)).count()
}

#[test]
fn every_sample_is_answered_in_order_and_counted() {
    let r = run(run_of(T0, 500), LiveConfig::default());
    let s = &r.summary;
    assert_eq!((s.samples, s.answered, s.samples_rejected), (500, 500, 0));
    assert_eq!((s.resyncs, s.gaps.len(), s.drained_at_stop), (0, 0, 0));
    let stamps: Vec<u64> = r.link.answers().iter().map(|a| a.stamp_ns).collect();
    assert_eq!(stamps, (0..500).map(|k| T0 + k * MS).collect::<Vec<_>>());
    // 1 ms samples: at least one twin step each
    assert!(s.steps >= 500, "{}", s.steps);
    assert_eq!(s.period_s, Some(1e-3));
    assert_eq!(s.stop_reason, "stop requested");
    assert!(
        r.last.status.starts_with("stopped: 500 samples"),
        "{}",
        r.last.status
    );
    assert_eq!(r.last.samples_received, 500);
    // the twin holds the measured 10 deg: residual far below the 0.3 deg clear level
    let worst = r
        .link
        .answers()
        .iter()
        .skip(100)
        .map(|a| a.residual.swash_angle.abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "angle residual {worst} deg");
    // the taps saw sample, prediction and residual per sample, and the final diagnostics last
    let taps = r.taps.lock().expect("taps");
    let per: Vec<&str> = taps.iter().take(3).map(|t| t.0.as_str()).collect();
    assert_eq!(per, [SAMPLE_TOPIC, PREDICTION_TOPIC, RESIDUAL_TOPIC]);
    let n = |t: &str| taps.iter().filter(|x| x.0 == t).count();
    assert_eq!(
        (n(SAMPLE_TOPIC), n(PREDICTION_TOPIC), n(RESIDUAL_TOPIC)),
        (500, 500, 500)
    );
    let last = taps.last().expect("a message");
    assert!(last.0 == DIAGNOSTICS_TOPIC && last.2, "{last:?}");
    assert_eq!(last.3, "evdp_msgs/msg/Diagnostics");
}

#[test]
fn a_silence_is_one_gap_with_its_duration_and_missed_samples() {
    // 300 samples, 400 ms of silence (samples 300..700 lost), then 300 more; the link counts
    // the 400 missing samples on the first one after the silence
    let mut ev = run_of(T0, 300);
    let resume = T0 + 700 * MS;
    let mut rest = run_of(resume, 300);
    if let LinkEvent::Sample(i) = &mut rest[0].event {
        i.missing_before = 400;
    }
    ev.extend(rest);
    let r = run(ev, LiveConfig::default());
    let s = &r.summary;
    assert_eq!(s.gaps.len(), 1, "{:?}", s.gaps);
    let g = &s.gaps[0];
    // from the last sample before (stamp 299 ms) to the first after (700 ms)
    assert_eq!(g.start_ns, T0 + 299 * MS);
    assert!((g.duration_s - 0.401).abs() < 1e-9, "{}", g.duration_s);
    assert_eq!(g.samples_missed, 400);
    assert!(g.cause.starts_with("no rig samples for 1"), "{}", g.cause);
    // 0.4 s < 1 s: the twin integrates on (no restart); every sample answered
    assert_eq!((s.resyncs, s.answered), (0, 600));
    assert_eq!(logged(&r, "gap: no rig samples"), 1, "{:?}", r.log);
    assert_eq!(logged(&r, "resumed after a 0.401 s gap"), 1, "{:?}", r.log);
    // the gap's diagnostics say so
    let diags: Vec<&str> = r
        .link
        .diagnostics()
        .iter()
        .map(|d| d.status.as_str())
        .collect();
    assert!(
        diags.iter().any(|d| d.starts_with("gap: no rig samples")),
        "{diags:?}"
    );
}

#[test]
fn a_link_gap_names_its_cause_and_a_backlog_moves_its_start() {
    // the interface goes down at 200 ms; two samples the link had queued before (received
    // at 199 ms and 200 ms but handed out after the event) move the gap's start; samples
    // resume at 600 ms
    let mut ev = run_of(T0, 199);
    ev.push(Scripted {
        at_ns: T0 + 200 * MS,
        event: LinkEvent::Gap("interface vcan0 down".into()),
    });
    for k in [199u64, 200] {
        ev.push(at(T0 + 200 * MS, sample(T0 + k * MS, 0.0)));
        if let Some(Scripted {
            event: LinkEvent::Sample(i),
            ..
        }) = ev.last_mut()
        {
            i.rx_ns = T0 + k * MS - MS / 2;
        }
    }
    ev.extend(run_of(T0 + 600 * MS, 100));
    let r = run(ev, LiveConfig::default());
    let s = &r.summary;
    assert_eq!(s.gaps.len(), 1, "{:?}", s.gaps);
    let g = &s.gaps[0];
    assert_eq!(g.cause, "interface vcan0 down");
    assert_eq!(g.start_ns, T0 + 200 * MS, "the backlog's last sample");
    assert!((g.duration_s - 0.4).abs() < 1e-9, "{}", g.duration_s);
    assert_eq!(s.answered, 301);
}

#[test]
fn a_forward_stamp_jump_restarts_the_twin() {
    // 200 samples, then the rig restarts 5 s later (stamps jump by 5.000 s after 199 ms)
    let mut ev = run_of(T0, 200);
    ev.extend(run_of(T0 + 199 * MS + 5_000 * MS, 200));
    let r = run(ev, LiveConfig::default());
    let s = &r.summary;
    assert_eq!(s.resyncs, 1);
    assert_eq!((s.answered, s.samples_rejected), (400, 0));
    assert_eq!(
        logged(&r, "sample stamps jumped by 5.000 s"),
        1,
        "{:?}",
        r.log
    );
    // the 5 s silence is also a gap (idle for more than 100 sample periods)
    assert_eq!(s.gaps.len(), 1);
    // the restarted twin integrates 200 ms, not 5.2 s: fewer steps than across the jump
    let dt = Runner::new(&params(), RunnerOptions::default())
        .expect("r")
        .dt();
    let per_ms = (1e-3 / dt).round() as u64;
    assert!(s.steps < 420 * per_ms, "steps {} ({per_ms} a ms)", s.steps);
}

#[test]
fn a_backward_stamp_jump_restarts_the_twin_and_a_small_step_back_is_rejected() {
    // a rig clock set back by 3 s after 200 samples: restart, no rejection
    let mut ev = run_of(T0 + 10_000 * MS, 200);
    ev.extend(run_of(T0 + 7_199 * MS, 100).into_iter().map(|mut e| {
        e.at_ns += 3_001 * MS;
        e
    }));
    // then one sample 0.2 s back (below the 1 s resync threshold): refused and counted
    let back = T0 + 7_298 * MS - 200 * MS;
    ev.push(at(T0 + 10_300 * MS, sample(back, 0.0)));
    let r = run(ev, LiveConfig::default());
    let s = &r.summary;
    assert_eq!(s.resyncs, 1, "{:?}", r.log);
    assert_eq!((s.samples, s.answered, s.samples_rejected), (301, 300, 1));
    assert_eq!(
        logged(&r, "sample stamps jumped by -3.000 s"),
        1,
        "{:?}",
        r.log
    );
    assert_eq!(logged(&r, "sample rejected"), 1, "{:?}", r.log);
    assert!(r.last.status.contains("rejected 1"), "{}", r.last.status);
    assert_eq!(r.last.samples_dropped, 1);
}

/// Samples with the angle residual stepping 0 -> 1 deg -> 0.4 deg -> 0 -> 1 deg, 100 ms each
/// after a 300 ms settling run.
fn alarm_script() -> Vec<Scripted> {
    let offset = |k: u64| match k {
        0..300 => 0.0,
        300..400 => 1.0,
        400..500 => 0.4,
        500..600 => 0.0,
        _ => 1.0,
    };
    (0..700)
        .map(|k| at(T0 + k * MS, sample(T0 + k * MS, offset(k))))
        .collect()
}

#[test]
fn alarms_rise_after_the_debounce_hold_between_clear_and_raise_and_clear_below() {
    let cfg = LiveConfig {
        runner: RunnerOptions {
            alarms: angle_only_alarms(),
            ..RunnerOptions::default()
        },
        ..LiveConfig::default()
    };
    let r = run(alarm_script(), cfg);
    let on: Vec<bool> = r
        .link
        .answers()
        .iter()
        .map(|a| a.residual.alarm_swash_angle)
        .collect();
    // raised on the 20th sample above 0.5 deg (index 319), held through 0.4 deg (> 0.3),
    // cleared at the first sample below 0.3 deg (500), raised again at 619
    let edges: Vec<(usize, bool)> = on
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[0] != w[1])
        .map(|(i, w)| (i + 1, w[1]))
        .collect();
    assert_eq!(edges, [(319, true), (500, false), (619, true)]);
    assert_eq!(r.summary.alarms_raised, 2);
    assert_eq!(
        r.link.answers().last().map(|a| a.residual.alarm_count),
        Some(2)
    );
    assert_eq!(r.link.stop_requests(), 0, "not without --stop-on-alarm");
}

#[test]
fn stop_on_alarm_asks_the_rig_to_stop_once() {
    let cfg = LiveConfig {
        runner: RunnerOptions {
            alarms: angle_only_alarms(),
            ..RunnerOptions::default()
        },
        stop_on_alarm: true,
        ..LiveConfig::default()
    };
    let r = run(alarm_script(), cfg);
    assert_eq!(r.link.stop_requests(), 1, "two alarms, one Stop");
    assert!(r.summary.stop_sent_on_alarm);
    assert_eq!(
        logged(
            &r,
            "residual alarm raised (count 1): --stop-on-alarm sends Stop"
        ),
        1,
        "{:?}",
        r.log
    );
    // the twin keeps answering after the Stop
    assert_eq!(r.summary.answered, 700);
}

#[test]
fn a_stop_drains_what_was_received_before_it_and_nothing_after() {
    // 100 samples; at the 60th the stop comes (as SIGINT would) while 10 more had already
    // been received (due at the same instant): those are drained, the last 30 (due later)
    // are not read
    let mut ev = run_of(T0, 60);
    ev.extend((60..70).map(|k| at(T0 + 59 * MS, sample(T0 + k * MS, 0.0))));
    ev.extend(run_of(T0 + 70 * MS, 30));
    let r = run_with(ev, LiveConfig::default(), |l, stop| {
        l.stop_after(60, stop.clone())
    });
    let s = &r.summary;
    assert_eq!(s.stop_reason, "stop requested");
    assert_eq!((s.samples, s.answered, s.drained_at_stop), (70, 70, 10));
    assert_eq!(r.link.pending(), 30);
    assert!(
        r.last.status.starts_with("stopped: 70 samples"),
        "{}",
        r.last.status
    );
}

#[test]
fn duration_stops_the_run_and_a_quiet_rig_is_waiting() {
    let cfg = LiveConfig {
        duration: Some(Duration::from_secs(3)),
        ..LiveConfig::default()
    };
    let r = run(Vec::new(), cfg);
    assert_eq!(r.summary.stop_reason, "--duration");
    assert!(
        (r.summary.wall_s - 3.0).abs() < 0.05,
        "{}",
        r.summary.wall_s
    );
    let diags = r.link.diagnostics();
    // once a second (1 s, 2 s), then the final one
    assert_eq!(diags.len(), 3, "{diags:?}");
    assert!(
        diags[0].status.starts_with("waiting"),
        "{}",
        diags[0].status
    );
    assert!(diags[2].status.starts_with("stopped: 0 samples"));
    assert!(r.summary.gaps.is_empty(), "no gap before the first sample");
}

#[test]
fn the_summary_holds_the_counters_the_gaps_and_the_histograms() {
    let mut ev = run_of(T0, 300);
    ev.extend(run_of(T0 + 2_299 * MS, 100));
    let r = run_with(ev, LiveConfig::default(), |l, _| l.with_lost(7));
    let v = serde_json::to_value(&r.summary).expect("json");
    for (k, want) in [
        ("samples", 400u64),
        ("answered", 400),
        ("samples_missing", 7),
        ("resyncs", 1),
        ("events_pending", 0),
        ("drained_at_stop", 0),
    ] {
        assert_eq!(v[k].as_u64(), Some(want), "{k}: {v}");
    }
    assert_eq!(v["bus"], "memory");
    assert_eq!(v["gaps"].as_array().map(Vec::len), Some(1), "{v}");
    assert!((v["gaps"][0]["duration_s"].as_f64().expect("d") - 2.0).abs() < 1e-9);
    assert_eq!(v["latency_s"]["count"].as_u64(), Some(400));
    assert!(v["step_time_s"]["p99"].is_number() || v["step_time_s"]["p99"].is_null());
    assert_eq!(v["period_s"].as_f64(), Some(1e-3));
    assert_eq!(v["sink_dropped"]["test"].as_u64(), Some(0));
    assert!(r.summary.counters_text().contains("400 answered"));
}
