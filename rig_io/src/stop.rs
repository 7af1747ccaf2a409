//! The stop request of every run loop (`live` on every link, `replay`, `rig emulate`): one
//! type, in the pure layer. SIGINT/SIGTERM set it once watched (`crate::signals`, behind the
//! `bus` feature); the program sets it too (`--duration`, tests).

use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::Arc;

/// A stop request: set by SIGINT or SIGTERM once watched, or by the program itself.
#[derive(Clone, Debug, Default)]
pub struct StopSignal {
    flag: Arc<AtomicBool>,
    /// 0 none, 1 SIGINT, 2 SIGTERM, 3 requested by the program.
    reason: Arc<AtomicU8>,
    #[cfg(feature = "bus")]
    notify: Arc<tokio::sync::Notify>,
}

const REASONS: [&str; 4] = ["", "SIGINT", "SIGTERM", "stop requested"];

impl StopSignal {
    /// A stop signal nobody has set yet (no handlers: see `crate::signals::SignalWatch`).
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a stop was requested.
    pub fn is_set(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// Requests a stop (as a signal would).
    pub fn set(&self) {
        self.set_reason(3);
    }

    /// Sets the flag with reason `r` (1 SIGINT, 2 SIGTERM, 3 the program); the first reason
    /// stays.
    pub(crate) fn set_reason(&self, r: u8) {
        let _ = self
            .reason
            .compare_exchange(0, r, Ordering::SeqCst, Ordering::SeqCst);
        self.flag.store(true, Ordering::SeqCst);
        #[cfg(feature = "bus")]
        {
            self.notify.notify_waiters();
            self.notify.notify_one();
        }
    }

    /// What stopped the run: `SIGINT`, `SIGTERM` or `stop requested`; `None` while running.
    pub fn reason(&self) -> Option<&'static str> {
        if !self.is_set() {
            return None;
        }
        let r = usize::from(self.reason.load(Ordering::SeqCst)).min(3);
        Some(if r == 0 { REASONS[3] } else { REASONS[r] })
    }

    /// The flag itself, for loops that take an `Arc<AtomicBool>`.
    pub fn flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.flag)
    }

    /// Completes when a stop is requested (for `tokio::select!`).
    #[cfg(feature = "bus")]
    pub async fn notified(&self) {
        while !self.is_set() {
            let n = self.notify.notified();
            if self.is_set() {
                break;
            }
            n.await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_reason_stays() {
        let s = StopSignal::new();
        assert_eq!(s.reason(), None);
        s.set_reason(1);
        s.set();
        assert_eq!(s.reason(), Some("SIGINT"));
        assert!(s.flag().load(Ordering::SeqCst));
    }
}
