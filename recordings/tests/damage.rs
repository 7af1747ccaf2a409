//! Damage (issue 19 items 3 and 10), on the bundled sample `flow-angle.mcap` (21 chunks,
//! 21 000 RigSamples, params.toml attached): a damaged chunk is skipped and reading goes on, a
//! bad attachment CRC loses only the attachment, a flipped bit in a file without chunk CRCs is
//! caught by the plausibility limits, and a false length allocates nothing beyond the file.
//!
//! A counting global allocator measures the peak heap of each read (this binary only).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use recordings::msgs::RigSample;
use recordings::reader::{read_all_from_bytes, DamageKind, ReadOptions, Recording};
use recordings::RosMessage;

struct Counting;
static NOW: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let n = NOW.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        PEAK.fetch_max(n, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        NOW.fetch_sub(l.size(), Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        if new > l.size() {
            let n = NOW.fetch_add(new - l.size(), Ordering::Relaxed) + new - l.size();
            PEAK.fetch_max(n, Ordering::Relaxed);
        } else {
            NOW.fetch_sub(l.size() - new, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static A: Counting = Counting;
/// Tests measuring the peak run one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn sample() -> Vec<u8> {
    std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/samples/flow-angle.mcap"
    ))
    .unwrap()
}

/// (opcode, offset) of every top-level record.
fn records(b: &[u8]) -> Vec<(u8, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= b.len() {
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((b[at], at));
        if b[at] == 0x02 {
            break;
        }
        at += 9 + len;
    }
    out
}

fn chunk_offsets(b: &[u8]) -> Vec<usize> {
    records(b)
        .into_iter()
        .filter(|r| r.0 == 0x06)
        .map(|r| r.1)
        .collect()
}

/// Reads `bytes`, returning the recording and the peak heap above the start, bytes.
fn read_measured(bytes: &[u8]) -> (Recording, usize) {
    let base = NOW.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let rec = read_all_from_bytes(bytes, "damaged.mcap", ReadOptions::default()).unwrap();
    let peak = PEAK.load(Ordering::Relaxed) - base;
    (rec, peak)
}

#[test]
fn one_bad_byte_in_chunk_3_loses_only_that_chunk() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut b = sample();
    let chunks = chunk_offsets(&b);
    assert_eq!(chunks.len(), 21);
    b[chunks[3] + 500] ^= 0x01;
    let (rec, _) = read_measured(&b);
    assert_eq!(
        rec.messages.len(),
        20_000,
        "every message of the 20 intact chunks"
    );
    assert_eq!(rec.damages.len(), 1, "{:?}", rec.damages);
    let d = &rec.damages[0];
    assert_eq!(d.kind, DamageKind::Corrupt);
    assert_eq!(d.chunk, Some(3));
    assert_eq!(d.offset, chunks[3] as u64);
    assert_eq!(
        d.messages_lost,
        Some(1000),
        "from the chunk's message index"
    );
    assert!(d.detail.starts_with("chunk 3: "), "{}", d.detail);
    assert!(
        !d.detail.contains("{") && !d.detail.contains('\n'),
        "one readable line"
    );
    // Nothing after the damage is lost: the summary, metadata and attachments are there.
    assert!(rec.attachment("params.toml").is_some());
}

#[test]
fn a_bad_crc_on_params_toml_loses_the_attachment_not_the_messages() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut b = sample();
    let (_, at) = records(&b).into_iter().find(|r| r.0 == 0x09).unwrap();
    b[at + 200] ^= 0x20; // inside the attachment's data
    let (rec, _) = read_measured(&b);
    assert_eq!(rec.messages.len(), 21_000);
    assert!(rec.attachment("params.toml").is_none());
    assert_eq!(rec.damages.len(), 1, "{:?}", rec.damages);
    assert!(rec.damages[0]
        .detail
        .contains("attachment params.toml: CRC mismatch"));
    assert_eq!(rec.damages[0].messages_lost, Some(0));
}

#[test]
fn a_flipped_bit_without_chunk_crc_is_caught_by_the_plausibility_limits() {
    use recordings::writer::{Recorder, RecorderOptions};
    // An uncompressed recording, then chunk CRCs zeroed (a writer that writes none).
    let mut rec = Recorder::new(
        std::io::Cursor::new(Vec::new()),
        "nocrc.mcap",
        &Default::default(),
        RecorderOptions {
            compression: None,
            flush_wall_interval: None,
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let s = RigSample {
        pressure_a: 28e6,
        case_temperature: 320.0,
        ..Default::default()
    };
    for i in 0..10u64 {
        rec.write("/evdp/rig/sample", i * 1_000_000, 0, &s).unwrap();
    }
    let (_, cur) = rec.finish_into_inner().unwrap();
    let mut b = cur.into_inner();
    for at in chunk_offsets(&b) {
        b[at + 9 + 24..at + 9 + 28].fill(0); // uncompressed_crc = 0
    }
    // pressure_a of the fifth message: find its bytes and flip the exponent's top bit.
    let needle = 28e6f64.to_le_bytes();
    let hits: Vec<usize> = (0..b.len() - 8)
        .filter(|&i| b[i..i + 8] == needle)
        .collect();
    assert_eq!(hits.len(), 10);
    b[hits[4] + 7] ^= 0x08; // exponent + 128: 28e6 Pa becomes 9.5e45 Pa
    let got: Vec<RigSample> = read_all_from_bytes(&b, "nocrc.mcap", ReadOptions::default())
        .unwrap()
        .decode_topic("/evdp/rig/sample")
        .unwrap();
    assert_eq!(got.len(), 10, "no CRC: the reader cannot tell");
    let bad: Vec<String> = got
        .iter()
        .filter_map(|s| s.implausible(&|_| false))
        .collect();
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(
        bad[0].starts_with("pressure_a = ") && bad[0].contains("outside the plausible range"),
        "{}",
        bad[0]
    );
}

#[test]
fn a_false_chunk_length_or_size_allocates_nothing_beyond_the_file() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let clean = sample();
    let (_, clean_peak) = read_measured(&clean);
    let chunks = chunk_offsets(&clean);
    type Damage<'a> = Box<dyn Fn(&mut Vec<u8>) + 'a>;
    let cases: Vec<(&str, Damage)> = vec![
        (
            "record length 200 MB",
            Box::new(|b: &mut Vec<u8>| {
                b[chunks[5] + 1..chunks[5] + 9].copy_from_slice(&200_000_000u64.to_le_bytes())
            }),
        ),
        (
            "uncompressed size 250 MB",
            Box::new(|b: &mut Vec<u8>| {
                let at = chunks[5] + 9 + 16;
                b[at..at + 8].copy_from_slice(&250_000_000u64.to_le_bytes())
            }),
        ),
        (
            "record length 2^62",
            Box::new(|b: &mut Vec<u8>| {
                b[chunks[2] + 1..chunks[2] + 9].copy_from_slice(&(1u64 << 62).to_le_bytes())
            }),
        ),
    ];
    for (name, damage) in cases {
        let mut b = clean.clone();
        damage(&mut b);
        let (rec, peak) = read_measured(&b);
        // The recording itself (20 000+ messages, ~1.1 MB of payloads and Arcs) is most of
        // it; the bound is the clean read's peak plus the file's size.
        assert!(
            peak <= clean_peak + b.len() + (1 << 20),
            "{name}: peak {peak} bytes, clean read {clean_peak}, file {}",
            b.len()
        );
        assert!(!rec.damages.is_empty(), "{name}");
        assert!(
            rec.messages.len() >= 19_000,
            "{name}: {}",
            rec.messages.len()
        );
    }
}

mod fuzz {
    //! Bounded fuzzing that runs in CI (a fixed number of proptest cases): mutated real
    //! recordings through the reader, the CDR decoder of every type, the schema transcoder
    //! and the plausibility check. No panic, heap at most the clean read's peak + the input's
    //! size + 1 MiB, and a bounded time per input (a hang guard, not a speed goal).

    use super::*;
    use proptest::prelude::*;
    use recordings::msgs::{CanFrame, Diagnostics, Residual, TwinPrediction};
    use std::sync::OnceLock;
    use std::time::{Duration, Instant};

    fn clean() -> &'static (Vec<u8>, usize) {
        static C: OnceLock<(Vec<u8>, usize)> = OnceLock::new();
        C.get_or_init(|| {
            let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
            let b = sample();
            let (_, peak) = read_measured(&b);
            (b, peak)
        })
    }

    #[derive(Debug, Clone)]
    enum Mutation {
        Flip(prop::sample::Index, u8),
        Insert(prop::sample::Index, Vec<u8>),
        Length(prop::sample::Index, u64),
        Truncate(prop::sample::Index),
    }

    fn mutation() -> impl Strategy<Value = Mutation> {
        prop_oneof![
            (any::<prop::sample::Index>(), 1u8..=255).prop_map(|(i, x)| Mutation::Flip(i, x)),
            (
                any::<prop::sample::Index>(),
                proptest::collection::vec(any::<u8>(), 1..16)
            )
                .prop_map(|(i, v)| Mutation::Insert(i, v)),
            (any::<prop::sample::Index>(), any::<u64>()).prop_map(|(i, v)| Mutation::Length(i, v)),
            any::<prop::sample::Index>().prop_map(Mutation::Truncate),
        ]
    }

    fn apply(b: &mut Vec<u8>, m: &Mutation) {
        match m {
            Mutation::Flip(i, x) => {
                let i = i.index(b.len());
                b[i] ^= x;
            }
            Mutation::Insert(i, v) => {
                let i = i.index(b.len());
                b.splice(i..i, v.iter().copied());
            }
            Mutation::Length(i, v) => {
                // Overwrite the length field of a top-level record.
                let recs = records(b);
                if !recs.is_empty() {
                    let at = recs[i.index(recs.len())].1;
                    b[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
                }
            }
            Mutation::Truncate(i) => {
                let n = i.index(b.len() + 1);
                b.truncate(n);
            }
        }
    }

    fn decode_all(rec: &Recording) {
        for m in &rec.messages {
            if let Ok(s) = m.decode::<RigSample>() {
                let _ = s.implausible(&|_| false);
            }
            let _ = m.decode::<TwinPrediction>();
            let _ = m.decode::<Residual>();
            let _ = m.decode::<Diagnostics>();
            let _ = m.decode::<CanFrame>();
            let _ = RigSample::decode(&m.data);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn mutated_recordings_never_panic_stay_bounded_and_finish(
            mutations in proptest::collection::vec(mutation(), 1..6),
        ) {
            let (clean, clean_peak) = clean();
            let mut b = clean.clone();
            for m in &mutations {
                apply(&mut b, m);
            }
            let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
            let t0 = Instant::now();
            let base = NOW.load(Ordering::Relaxed);
            PEAK.store(base, Ordering::Relaxed);
            // Err only for a file whose magic was damaged (NotMcap).
            let rec = read_all_from_bytes(&b, "fuzz.mcap", ReadOptions::default());
            let peak = PEAK.load(Ordering::Relaxed) - base;
            let Ok(rec) = rec else { return Ok(()) };
            decode_all(&rec);
            let took = t0.elapsed();
            prop_assert!(peak <= clean_peak + b.len() + (1 << 20), "peak {} bytes, {} messages, len {}, {:?}", peak, rec.messages.len(), b.len(), rec.damages);
            prop_assert!(took < Duration::from_secs(20), "took {:?}", took);
            prop_assert!(rec.messages.len() <= 21_000 + 16);
        }

        #[test]
        fn mutated_payloads_decode_or_fail_cleanly_also_through_a_foreign_schema(
            flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            cut in any::<prop::sample::Index>(),
        ) {
            let s = RigSample { pressure_a: 28e6, ..Default::default() };
            let mut p = recordings::RosMessage::encode(&s).unwrap();
            for (i, x) in &flips {
                let i = i.index(p.len());
                p[i] ^= x;
            }
            let n = cut.index(p.len() + 1);
            p.truncate(n);
            let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
            let base = NOW.load(Ordering::Relaxed);
            PEAK.store(base, Ordering::Relaxed);
            let _ = RigSample::decode(&p);
            let _ = Residual::decode(&p);
            let _ = CanFrame::decode(&p);
            let _ = Diagnostics::decode(&p);
            let peak = PEAK.load(Ordering::Relaxed) - base;
            prop_assert!(peak <= 64 * 1024 + 16 * p.len(), "CDR decode peak {} bytes", peak);
        }
    }
}
