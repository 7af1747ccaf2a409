//! Truncated and damaged files: recovery returns a prefix of what was written, flushed data
//! survive, and no input makes the reader panic.

use std::io::Cursor;
use std::time::Duration;

use proptest::prelude::*;

use recordings::msgs::{topics, CanFrame, Diagnostics, Residual, RigSample, TwinPrediction};
use recordings::reader::{self, DamageKind, ReadOptions, ReadStatus, Reader};
use recordings::writer::{Recorder, RecorderOptions};

use crate::common::*;

fn recover(bytes: &[u8]) -> reader::Recording {
    reader::read_all_from_bytes(bytes, "cut.mcap", ReadOptions::default())
        .expect("a cut MCAP file is never an error in recovering mode")
}

/// The recovered messages are the first n written ones, byte for byte.
fn assert_prefix(rec: &reader::Recording, written: &[Written]) {
    assert!(rec.messages.len() <= written.len());
    for (got, want) in rec.messages.iter().zip(written) {
        assert_eq!(&*got.topic, want.topic);
        assert_eq!(got.log_time, want.log_time);
        assert_eq!(got.publish_time, want.publish_time);
        assert_eq!(got.data, want.data);
    }
}

/// The recovered messages are some of the written ones, byte for byte, in the order written
/// (a damaged chunk is skipped and reading goes on).
fn assert_subsequence(rec: &reader::Recording, written: &[Written]) {
    let mut next = 0;
    for got in &rec.messages {
        let found = written[next..].iter().position(|w| {
            *got.topic == *w.topic
                && got.log_time == w.log_time
                && got.publish_time == w.publish_time
                && got.data == w.data
        });
        match found {
            Some(k) => next += k + 1,
            None => panic!(
                "recovered message on {} at {} ns is not one written (in order)",
                got.topic, got.log_time
            ),
        }
    }
}

/// Decodes a message as the type its schema names; errors are fine, panics are not.
fn decode_any(m: &reader::RecordedMessage) {
    let _ = m.decode::<RigSample>();
    let _ = m.decode::<TwinPrediction>();
    let _ = m.decode::<Residual>();
    let _ = m.decode::<Diagnostics>();
    let _ = m.decode::<CanFrame>();
}

#[test]
fn cut_at_every_flush_point_recovers_everything_flushed() {
    let fx = small_fixture();
    // Flushes at 1 s, 2 s and 3 s of log time (20 steps of 50 ms each).
    assert_eq!(fx.flush_points.len(), 3, "{:?}", fx.flush_points);
    for (k, point) in fx.flush_points.iter().enumerate() {
        // The flush happens before the first message of second k+1 is written.
        let boundary = T0 + (k as u64 + 1) * 1_000_000_000;
        let before: usize = fx.written.iter().filter(|w| w.log_time < boundary).count();
        assert_eq!(point.messages_flushed as usize, before, "flush {k}");
        for extra in [0usize, 1, 9, 100] {
            let cut = (point.bytes_flushed as usize + extra).min(fx.bytes.len());
            let rec = recover(&fx.bytes[..cut]);
            assert_prefix(&rec, &fx.written);
            assert!(
                rec.messages.len() >= before,
                "cut {extra} bytes after flush {k}: {} < {before} messages",
                rec.messages.len()
            );
            match &rec.status {
                ReadStatus::Damaged(d) => {
                    assert_eq!(d.kind, DamageKind::Truncated, "{d:?}");
                    assert_eq!(d.offset, cut as u64);
                }
                other => panic!("{other:?}"),
            }
            // Metadata and attachments written at the start survive any cut after them.
            assert!(rec.metadata_named("evdp").is_some());
            assert!(rec.metadata_named("rosbag2").is_some());
            assert_eq!(rec.attachment("params.toml").unwrap().data, PARAMS_TOML);
        }
        // Exactly at the flush point, nothing after it is there yet.
        let rec = recover(&fx.bytes[..point.bytes_flushed as usize]);
        assert_eq!(rec.messages.len(), before);
    }
}

#[test]
fn flushes_happen_every_second_of_log_time() {
    // 1 kHz samples for 5.5 s: flushes at 1, 2, 3, 4, 5 s.
    let mut rec = Recorder::new(
        Cursor::new(Vec::new()),
        "mem",
        &evdp_metadata(),
        deterministic_options(),
    )
    .unwrap();
    let mut points = Vec::new();
    for i in 0..5500u64 {
        let before = rec.stats().flushes;
        rec.write(topics::RIG_SAMPLE, T0 + i * 1_000_000, T0, &rig_sample(i))
            .unwrap();
        if rec.stats().flushes != before {
            points.push((i, rec.stats()));
        }
    }
    let steps: Vec<u64> = points.iter().map(|(i, _)| *i).collect();
    assert_eq!(steps, [1000, 2000, 3000, 4000, 5000]);
    let (_, cursor) = rec.finish_into_inner().unwrap();
    let bytes = cursor.into_inner();
    for (i, stats) in &points {
        assert_eq!(stats.messages_flushed, *i);
        let got = recover(&bytes[..stats.bytes_flushed as usize]);
        assert_eq!(got.messages.len() as u64, *i);
        // A crash 1 ms of data later (mid-chunk) loses at most that last second.
        let got = recover(&bytes[..stats.bytes_flushed as usize + 1000]);
        assert!(got.messages.len() as u64 >= *i);
    }
}

#[test]
fn wall_time_flushes_even_when_log_time_stands_still() {
    let options = RecorderOptions {
        flush_log_interval: None,
        flush_wall_interval: Some(Duration::from_millis(30)),
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::new(Cursor::new(Vec::new()), "mem", &evdp_metadata(), options).unwrap();
    let start = rec.stats().flushes;
    rec.write(topics::RIG_SAMPLE, T0, T0, &rig_sample(0))
        .unwrap();
    assert_eq!(rec.stats().flushes, start);
    std::thread::sleep(Duration::from_millis(40));
    rec.tick().unwrap();
    assert_eq!(
        rec.stats().flushes,
        start + 1,
        "tick flushes buffered messages"
    );
    assert_eq!(rec.stats().messages_flushed, 1);
    rec.tick().unwrap();
    assert_eq!(
        rec.stats().flushes,
        start + 1,
        "nothing buffered, nothing to flush"
    );
    rec.write(topics::RIG_SAMPLE, T0, T0, &rig_sample(1))
        .unwrap();
    std::thread::sleep(Duration::from_millis(40));
    rec.write(topics::RIG_SAMPLE, T0, T0, &rig_sample(2))
        .unwrap();
    assert_eq!(
        rec.stats().flushes,
        start + 2,
        "a write after the interval flushes"
    );
    rec.finish().unwrap();
}

#[test]
fn a_file_cut_right_after_creation_still_has_its_metadata() {
    let mut buf = Vec::new();
    let mut rec = Recorder::new(
        Cursor::new(&mut buf),
        "mem",
        &evdp_metadata(),
        deterministic_options(),
    )
    .unwrap();
    let flushed = rec.stats().bytes_flushed as usize;
    rec.write(topics::RIG_SAMPLE, T0, T0, &rig_sample(0))
        .unwrap();
    rec.finish().unwrap();
    let got = recover(&buf[..flushed]);
    assert!(got.messages.is_empty());
    assert_eq!(
        got.metadata_named("evdp").unwrap()["integrator"],
        "rosenbrock-euler"
    );
    assert!(
        got.metadata_named("rosbag2").unwrap()["serialized_metadata"].starts_with("version: 9\n")
    );
}

#[test]
fn strict_mode_reports_damage_as_an_error() {
    let fx = small_fixture();
    let cut = &fx.bytes[..fx.bytes.len() - 20];
    let mut reader =
        Reader::from_stream(cut, "cut.mcap", ReadOptions::default().strict(true)).unwrap();
    let mut last = None;
    for item in &mut reader {
        last = Some(item);
    }
    let err = last.unwrap().unwrap_err();
    assert!(
        err.to_string()
            .starts_with("cut.mcap: file ends in the middle of a record"),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains(&format!("(at byte offset {})", cut.len())),
        "{err}"
    );
    assert!(reader.is_damaged());
    // All messages are in the chunks before the summary, so none is lost.
    if let ReadStatus::Damaged(d) = reader.status() {
        assert_eq!(d.messages_before, fx.written.len() as u64);
    }
}

#[test]
fn a_flipped_byte_in_a_chunk_is_corruption_and_yields_no_garbage() {
    let fx = small_fixture();
    let last = fx.flush_points.last().unwrap();
    // A byte inside the last chunk (after the last flush point, well before the summary).
    let mut bytes = fx.bytes.clone();
    let at = last.bytes_flushed as usize + 200;
    bytes[at] ^= 0x5A;
    let rec = recover(&bytes);
    assert_prefix(&rec, &fx.written);
    assert_eq!(rec.messages.len() as u64, last.messages_flushed);
    match &rec.status {
        ReadStatus::Damaged(d) => assert_eq!(d.kind, DamageKind::Corrupt, "{d:?}"),
        other => panic!("{other:?}"),
    }
}

fn fixture_bytes() -> &'static Fixture {
    use std::sync::OnceLock;
    static FX: OnceLock<Fixture> = OnceLock::new();
    FX.get_or_init(small_fixture)
}

fn uncompressed_fixture() -> &'static Fixture {
    use std::sync::OnceLock;
    static FX: OnceLock<Fixture> = OnceLock::new();
    FX.get_or_init(|| {
        all_types(
            50,
            50_000_000,
            RecorderOptions {
                compression: None,
                ..deterministic_options()
            },
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn truncation_anywhere_recovers_a_prefix(frac in 0.0f64..=1.0, uncompressed in any::<bool>()) {
        let fx = if uncompressed { uncompressed_fixture() } else { fixture_bytes() };
        let cut = ((fx.bytes.len() as f64) * frac) as usize;
        let rec = recover(&fx.bytes[..cut]);
        assert_prefix(&rec, &fx.written);
        // Everything flushed before the cut is recovered.
        let flushed = fx.flush_points.iter().filter(|p| p.bytes_flushed as usize <= cut)
            .map(|p| p.messages_flushed).max().unwrap_or(0);
        prop_assert!(rec.messages.len() as u64 >= flushed);
        if cut == fx.bytes.len() {
            prop_assert_eq!(&rec.status, &ReadStatus::Complete);
        } else {
            prop_assert!(matches!(rec.status, ReadStatus::Damaged(_)), "{:?}", rec.status);
        }
        for m in &rec.messages { decode_any(m); }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096), with_magic in any::<bool>()) {
        let mut input = Vec::new();
        if with_magic {
            input.extend_from_slice(&[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n']);
        }
        input.extend_from_slice(&bytes);
        if let Ok(rec) = reader::read_all_from_bytes(&input, "fuzz.mcap", ReadOptions::default()) {
            for m in &rec.messages { decode_any(m); }
        }
        let _ = reader::inspect_stream(&input[..], "fuzz.mcap", ReadOptions::default());
    }

    #[test]
    fn mutated_files_never_panic(
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        uncompressed in any::<bool>(),
    ) {
        let fx = if uncompressed { uncompressed_fixture() } else { fixture_bytes() };
        let mut bytes = fx.bytes.clone();
        for (at, value) in &flips {
            let i = at.index(bytes.len());
            bytes[i] = *value;
        }
        let len = cut.index(bytes.len() + 1);
        bytes.truncate(len);
        if let Ok(rec) = reader::read_all_from_bytes(&bytes, "fuzz.mcap", ReadOptions::default()) {
            // Chunk CRCs are checked before a chunk's messages are handed out, so damage
            // never turns into wrong messages; damaged chunks are skipped.
            assert_subsequence(&rec, &fx.written);
            for m in &rec.messages { decode_any(m); }
        }
        let _ = reader::inspect_stream(&bytes[..], "fuzz.mcap", ReadOptions::default());
    }
}
