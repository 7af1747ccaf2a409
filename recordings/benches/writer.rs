//! Recorder vs the bare mcap crate, writing N RigSample messages at 1 kHz of log time.
//!
//! Both use the same write options (profile ros2, zstd, 1 MiB chunks, compression on the calling
//! thread) and the same flush rule (a chunk closed every second of log time). The bare writer
//! gets the payload bytes already encoded; the Recorder encodes each message (CDR), looks up
//! its channel, applies the flush rules and adds its metadata records. Run:
//!
//!     cargo bench -p recordings --bench writer
//!
//! Besides criterion's report, the end prints messages/s of both and their ratio.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::io::Cursor;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion, Throughput};

use recordings::msgs::{topics, Header, RigSample};
use recordings::writer::{EvdpMetadata, Qos, Recorder, RecorderOptions, Rosbag2Dialect};
use recordings::RosMessage;

const N: u64 = 10_000;
const T0: u64 = 1_700_000_000_000_000_000;
const DT: u64 = 1_000_000; // 1 kHz

fn sample(i: u64) -> RigSample {
    let x = i as f64 * 1e-3;
    RigSample {
        header: Header::new(T0 + i * DT, "rig"),
        swash_angle_cmd: 0.15 + 0.04 * (x * 50.0).sin(),
        swash_angle: 0.15 + 0.039 * (x * 50.0 - 0.1).sin(),
        shaft_speed: 157.0 + 0.1 * (x * 3.0).cos(),
        shaft_torque: f64::NAN,
        pressure_a: 28e6 + 1e5 * (x * 7.0).sin(),
        pressure_b: 0.5e6,
        flow_a: 1.2e-3 * (1.0 + 0.1 * x.sin()),
        flow_b: -1.2e-3,
        servo_current: 3.5 + (x * 50.0).cos(),
        servo_speed: 300.0 * (x * 50.0).cos(),
        case_temperature: 323.15 + x * 0.01,
    }
}

fn options() -> RecorderOptions {
    RecorderOptions {
        flush_wall_interval: None, // both sides flush on log time only
        ..RecorderOptions::default()
    }
}

fn with_recorder(samples: &[RigSample]) -> usize {
    let evdp = EvdpMetadata::default();
    let mut rec = Recorder::new(
        Cursor::new(Vec::with_capacity(2 << 20)),
        "bench",
        &evdp,
        options(),
    )
    .unwrap();
    for (i, s) in samples.iter().enumerate() {
        let t = T0 + i as u64 * DT;
        rec.write(topics::RIG_SAMPLE, t, t, s).unwrap();
    }
    let (_, cursor) = rec.finish_into_inner().unwrap();
    cursor.into_inner().len()
}

fn with_bare_mcap(payloads: &[Vec<u8>]) -> usize {
    let mut writer = options()
        .mcap_write_options()
        .create(Cursor::new(Vec::with_capacity(2 << 20)))
        .unwrap();
    let schema = writer
        .add_schema(
            RigSample::TYPE_NAME,
            "ros2msg",
            RigSample::schema_text().as_bytes(),
        )
        .unwrap();
    let metadata = BTreeMap::from([(
        "offered_qos_profiles".to_string(),
        Qos::default().offered_qos_profiles_yaml(Rosbag2Dialect::V9),
    )]);
    let channel = writer
        .add_channel(schema, topics::RIG_SAMPLE, "cdr", &metadata)
        .unwrap();
    let mut last_flush = T0;
    for (i, payload) in payloads.iter().enumerate() {
        let t = T0 + i as u64 * DT;
        if t >= last_flush + 1_000_000_000 {
            writer.flush().unwrap();
            last_flush = t;
        }
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: t,
            publish_time: t,
        };
        writer.write_to_known_channel(&header, payload).unwrap();
    }
    writer.finish().unwrap();
    writer.into_inner().into_inner().len()
}

fn bench(c: &mut Criterion) {
    let samples: Vec<RigSample> = (0..N).map(sample).collect();
    let payloads: Vec<Vec<u8>> = samples.iter().map(|s| s.encode().unwrap()).collect();
    let mut group = c.benchmark_group("write_rig_samples");
    group.throughput(Throughput::Elements(N));
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(5));
    group.bench_function("recorder", |b| {
        b.iter(|| black_box(with_recorder(black_box(&samples))))
    });
    group.bench_function("bare_mcap", |b| {
        b.iter(|| black_box(with_bare_mcap(black_box(&payloads))))
    });
    group.finish();
}

criterion_group!(benches, bench);

/// Best of `rounds` timings of `f`, seconds.
fn best_of(rounds: usize, mut f: impl FnMut() -> usize) -> f64 {
    (0..rounds)
        .map(|_| {
            let start = Instant::now();
            black_box(f());
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    // An independent, interleaved best-of measurement for the ratio.
    let samples: Vec<RigSample> = (0..N).map(sample).collect();
    let payloads: Vec<Vec<u8>> = samples.iter().map(|s| s.encode().unwrap()).collect();
    let (mut rec_best, mut bare_best) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..15 {
        rec_best = rec_best.min(best_of(1, || with_recorder(&samples)));
        bare_best = bare_best.min(best_of(1, || with_bare_mcap(&payloads)));
    }
    let rec_rate = N as f64 / rec_best;
    let bare_rate = N as f64 / bare_best;
    println!(
        "writer ratio: recorder {:.0} msg/s, bare mcap {:.0} msg/s, ratio {:.3} (goal >= 0.8); \
         file sizes {} vs {} bytes",
        rec_rate,
        bare_rate,
        rec_rate / bare_rate,
        with_recorder(&samples),
        with_bare_mcap(&payloads)
    );
}
