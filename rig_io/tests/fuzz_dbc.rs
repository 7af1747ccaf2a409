//! Bounded fuzzing (issue 19) of the DBC codec: mutated copies of the rig's DBC through
//! `Database::parse`, then every signal of every message decoded from random frame bytes and
//! encoded from extreme physical values. Wanted: no panic, no hang, no allocation beyond
//! [`PEAK_BOUND_BYTES`] above the start (a counting global allocator measures the peak). Fixed
//! case counts (a CI run is bounded); see BENCHMARKS.md for what it found.

use proptest::prelude::*;
use rig_io::can::dbc::Database;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Peak;
static NOW: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let n = NOW.fetch_add(layout.size(), Ordering::SeqCst) + layout.size();
        PEAK.fetch_max(n, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        NOW.fetch_sub(layout.size(), Ordering::SeqCst);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size >= layout.size() {
            let n = NOW.fetch_add(new_size - layout.size(), Ordering::SeqCst) + new_size
                - layout.size();
            PEAK.fetch_max(n, Ordering::SeqCst);
        } else {
            NOW.fetch_sub(layout.size() - new_size, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

/// Largest allocation peak one case may reach above where it started (the DBC is 10 kB).
const PEAK_BOUND_BYTES: usize = 16 << 20;
const CASE_LIMIT: std::time::Duration = std::time::Duration::from_secs(20);

const TOKENS: [&str; 20] = [
    "0",
    "63",
    "64",
    "65",
    "-1",
    "4294967295",
    "99999999999999999999",
    "1e308",
    "-1e308",
    "@0",
    "@1",
    "+",
    "-",
    "|",
    "[",
    "]",
    " ",
    "\n",
    "\"",
    "m0",
];

fn mutated() -> impl Strategy<Value = String> {
    let base = rig_io::can::DBC_TEXT;
    prop::collection::vec(
        (0.0f64..1.0, 0usize..TOKENS.len(), 0usize..6, any::<bool>()),
        1..6,
    )
    .prop_map(move |edits| {
        let mut s = base.to_string();
        for (pos, tok, cut, replace) in edits {
            let mut at = ((s.len() as f64) * pos) as usize;
            while at > 0 && !s.is_char_boundary(at) {
                at -= 1;
            }
            let mut end = if replace { (at + cut).min(s.len()) } else { at };
            while end < s.len() && !s.is_char_boundary(end) {
                end += 1;
            }
            s.replace_range(at..end, TOKENS[tok]);
        }
        s
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_dbc_and_random_frames_never_panic_hang_or_overallocate(
        text in mutated(),
        frame in prop::collection::vec(any::<u8>(), 0..=8),
        phys in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-f64::INFINITY), Just(1e308), Just(-1e308), any::<f64>()],
    ) {
        let start = NOW.load(Ordering::SeqCst);
        PEAK.store(start, Ordering::SeqCst);
        let t0 = std::time::Instant::now();
        if let Ok(db) = Database::parse(&text, "fuzz.dbc") {
            for m in &db.messages {
                let mut data = frame.clone();
                data.resize(m.size, 0);
                for s in &m.signals {
                    let _ = s.decode(&data);
                    let _ = s.raw(&data);
                    s.encode(&mut data, phys);
                    let _ = s.raw_for(phys);
                }
            }
        }
        let peak = PEAK.load(Ordering::SeqCst).saturating_sub(start);
        prop_assert!(peak <= PEAK_BOUND_BYTES, "allocated {} bytes above the start for:\n{}", peak, text);
        prop_assert!(t0.elapsed() <= CASE_LIMIT, "{:?} for:\n{}", t0.elapsed(), text);
    }
}
