//! SIGINT/SIGTERM as a stop request (one mechanism for `live`, `replay` and `rig emulate` on
//! every bus; issue 19, item 4).
//!
//! [`StopSignal`] is the flag a run loop polls (or, async, awaits); [`SignalWatch::start`]
//! installs the handlers (tokio's, on a helper thread with its own current-thread runtime)
//! before it returns, so a signal from then on means "stop, drain, finish the files" and never
//! kills the process half-way. [`watch_on`] installs the same handlers on a runtime a caller
//! already has (the ROS 2 nodes). The first SIGINT or SIGTERM sets the flag; the run loop
//! decides how to finish.

pub use crate::stop::StopSignal;
#[cfg(test)]
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

/// Installs SIGINT/SIGTERM handlers on `rt` that set `stop`. Returns once they are installed.
pub fn watch_on(rt: &tokio::runtime::Runtime, stop: &StopSignal) -> std::io::Result<()> {
    let (mut sigint, mut sigterm) = rt.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        Ok::<_, std::io::Error>((
            signal(SignalKind::interrupt())?,
            signal(SignalKind::terminate())?,
        ))
    })?;
    let s = stop.clone();
    rt.spawn(async move {
        tokio::select! {
            _ = sigint.recv() => s.set_reason(1),
            _ = sigterm.recv() => s.set_reason(2),
            _ = s.notified() => {}
        }
    });
    Ok(())
}

/// SIGINT/SIGTERM handlers on a helper thread; see the [module docs](self).
#[derive(Debug)]
pub struct SignalWatch {
    stop: StopSignal,
    /// Ends the helper thread without a signal.
    quit: StopSignal,
    handle: Option<JoinHandle<()>>,
}

impl SignalWatch {
    /// Starts the helper thread and returns once the handlers are installed.
    pub fn start() -> std::io::Result<SignalWatch> {
        let stop = StopSignal::new();
        let quit = StopSignal::new();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<std::io::Result<()>>();
        let handle = {
            let stop = stop.clone();
            let quit = quit.clone();
            std::thread::Builder::new()
                .name("evdp-signals".into())
                .spawn(move || {
                    let rt = match tokio::runtime::Builder::new_current_thread()
                        .enable_all()
                        .build()
                    {
                        Ok(rt) => rt,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    rt.block_on(async move {
                        use tokio::signal::unix::{signal, SignalKind};
                        let (mut i, mut t) = match (
                            signal(SignalKind::interrupt()),
                            signal(SignalKind::terminate()),
                        ) {
                            (Ok(i), Ok(t)) => (i, t),
                            (Err(e), _) | (_, Err(e)) => {
                                let _ = ready_tx.send(Err(e));
                                return;
                            }
                        };
                        let _ = ready_tx.send(Ok(()));
                        tokio::select! {
                            _ = i.recv() => stop.set_reason(1),
                            _ = t.recv() => stop.set_reason(2),
                            _ = quit.notified() => {}
                        }
                    });
                })?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(SignalWatch {
                stop,
                quit,
                handle: Some(handle),
            }),
            Ok(Err(e)) => {
                let _ = handle.join();
                Err(e)
            }
            Err(_) => Err(std::io::Error::other("the signal thread ended early")),
        }
    }

    /// The stop request the handlers set.
    pub fn stop_signal(&self) -> StopSignal {
        self.stop.clone()
    }

    /// The signal received (or `stop requested`), if any.
    pub fn received(&self) -> Option<&'static str> {
        self.stop.reason()
    }

    /// Ends the helper thread (the handlers stay installed for the rest of the process, so a
    /// late signal still only sets a flag nobody reads, and the program ends normally).
    pub fn finish(mut self) {
        self.quit.set();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for SignalWatch {
    fn drop(&mut self) {
        self.quit.set();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_signal_keeps_the_first_reason_and_wakes_waiters() {
        let s = StopSignal::new();
        assert!(!s.is_set());
        assert_eq!(s.reason(), None);
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("runtime");
        let waiter = {
            let s = s.clone();
            std::thread::spawn(move || rt.block_on(s.notified()))
        };
        std::thread::sleep(std::time::Duration::from_millis(20));
        s.set_reason(2);
        s.set_reason(1);
        waiter.join().expect("waiter woke");
        assert!(s.is_set());
        assert_eq!(s.reason(), Some("SIGTERM"));
        assert!(s.flag().load(Ordering::SeqCst));
    }

    #[test]
    fn signal_watch_starts_and_finishes_without_a_signal() {
        let w = SignalWatch::start().expect("handlers");
        assert_eq!(w.received(), None);
        w.finish();
    }
}
