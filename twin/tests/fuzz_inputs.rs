//! Bounded fuzzing (issue 19): mutated configuration and duty TOML texts through the loaders,
//! the parameter generation and the model's construction. Wanted: no panic, no hang, and no
//! allocation beyond [`PEAK_BOUND_BYTES`] above the start (a counting global allocator measures
//! the peak). Fixed case counts and seeds (proptest's defaults are overridden below), so a CI
//! run is bounded and repeatable; see BENCHMARKS.md for what it found.

use proptest::prelude::*;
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

/// Largest allocation peak one case may reach above where it started.
const PEAK_BOUND_BYTES: usize = 64 << 20;
/// Longest one case may take (a hang detector, not a speed goal).
const CASE_LIMIT: std::time::Duration = std::time::Duration::from_secs(20);

const TOKENS: [&str; 22] = [
    "1e300",
    "-1",
    "0",
    "nan",
    "inf",
    "-inf",
    "1e-300",
    "[",
    "]",
    "=",
    "\"",
    "\n",
    "{",
    "}",
    ",",
    "99999999999999999999",
    "-0",
    "1e12",
    "[[angle]]",
    "true",
    "#",
    "0.5",
];

/// `base` with up to 6 edits: a token inserted or written over the text at a position.
fn mutated(base: &'static str) -> impl Strategy<Value = String> {
    prop::collection::vec(
        (0.0f64..1.0, 0usize..TOKENS.len(), 0usize..8, any::<bool>()),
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

fn measured(what: &str, text: &str, f: impl FnOnce()) {
    // one case at a time (the counters are global; the tests of this file run in parallel)
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _g = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let start = NOW.load(Ordering::SeqCst);
    PEAK.store(start, Ordering::SeqCst);
    let t0 = std::time::Instant::now();
    f();
    let peak = PEAK.load(Ordering::SeqCst).saturating_sub(start);
    assert!(
        peak <= PEAK_BOUND_BYTES,
        "{what}: allocated {peak} bytes above the start (bound {PEAK_BOUND_BYTES}) for:\n{text}"
    );
    assert!(
        t0.elapsed() <= CASE_LIMIT,
        "{what}: {:?} for:\n{text}",
        t0.elapsed()
    );
}

const DUTY: &str = include_str!("../data/duty/flow-angle.toml");
const SWEEP: &str = include_str!("../data/duty/frequency-sweep.toml");

fn config_text() -> &'static str {
    static T: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        let cfg = twin::params::Config::preset("prototype").expect("preset");
        let mp = twin::params::estimate(&cfg).expect("estimate");
        twin::params::config_toml(&cfg, &mp)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_duty_toml_never_panics_hangs_or_overallocates(text in prop_oneof![mutated(DUTY), mutated(SWEEP)]) {
        measured("duty", &text, || {
            if let Ok(d) = twin::duty::DutyCycle::from_toml_str(&text, "fuzz.toml") {
                let end = d.duration_s();
                for k in 0..=16 {
                    let _ = d.sample(end * f64::from(k) / 16.0);
                }
                let _ = d.validate_against(18f64.to_radians());
            }
        });
    }

    #[test]
    fn mutated_configuration_toml_never_panics_hangs_or_overallocates(text in mutated(config_text())) {
        measured("config", &text, || {
            if let Ok(cfg) = twin::params::Config::from_toml_str(&text, "fuzz.toml") {
                if let Ok(mp) = twin::params::estimate(&cfg) {
                    let _ = twin::model::Evdp::new(&mp);
                }
            }
        });
    }
}
