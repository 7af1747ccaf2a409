//! The in-process link: rig samples (and link events) from a Vec, e.g. a recording's, handed
//! to the loop at the times they are due on the link's [`Clock`]. With a [`ManualClock`]
//! (tests) the clock jumps to each event, so a run of minutes takes milliseconds and is
//! exactly repeatable; with a [`SystemClock`](super::SystemClock) (the `mcap:` bus, the latency
//! bench) the samples arrive in real time. The answers the twin publishes are kept (or only
//! counted) for the test to look at.
//!
//! [`ManualClock`]: super::ManualClock

use super::{Clock, Ctx, Extra, Incoming, Link, LinkEvent, LinkStatus};
use crate::stop::StopSignal;
use recordings::msgs::{Diagnostics, Residual, RigSample, TwinPrediction};
use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

/// One scripted event: due at wall time `at_ns` (ns since the Unix epoch).
#[derive(Debug, Clone)]
pub struct Scripted {
    pub at_ns: u64,
    pub event: LinkEvent,
}

/// One answer the twin published.
#[derive(Debug, Clone)]
pub struct Answer {
    pub stamp_ns: u64,
    pub rx_ns: u64,
    /// When it was published (the link's clock), ns since the Unix epoch.
    pub published_ns: u64,
    pub prediction: TwinPrediction,
    pub residual: Residual,
}

/// See the [module docs](self).
pub struct MemoryLink<C: Clock> {
    clock: C,
    events: VecDeque<Scripted>,
    keep_answers: bool,
    answers: Vec<Answer>,
    answered: u64,
    diagnostics: Vec<Diagnostics>,
    stop_requests: u64,
    stop_at_end: Option<StopSignal>,
    stop_after: Option<(usize, StopSignal)>,
    handed: usize,
    lost: u64,
    name: String,
}

impl<C: Clock> MemoryLink<C> {
    /// Events in time order (later ones due before earlier ones are handed out in list order).
    pub fn new(events: Vec<Scripted>, clock: C) -> Self {
        MemoryLink {
            clock,
            events: events.into(),
            keep_answers: true,
            answers: Vec::new(),
            answered: 0,
            diagnostics: Vec::new(),
            stop_requests: 0,
            stop_at_end: None,
            stop_after: None,
            handed: 0,
            lost: 0,
            name: "memory".into(),
        }
    }

    /// Samples due at their own stamps plus `offset_ns` (a sample stamped `t` arrives at
    /// wall time `t + offset_ns`; with a manual clock started at the first stamp, offset 0).
    pub fn from_samples(samples: Vec<RigSample>, offset_ns: i128, clock: C) -> Self {
        let events = samples
            .into_iter()
            .map(|s| {
                let t = i128::from(s.header.stamp.to_nanos()) + offset_ns;
                let at_ns = u64::try_from(t.max(0)).unwrap_or(u64::MAX);
                Scripted {
                    at_ns,
                    event: LinkEvent::Sample(Incoming {
                        sample: s,
                        rx_ns: at_ns,
                        missing_before: 0,
                        counter: 0,
                    }),
                }
            })
            .collect();
        Self::new(events, clock)
    }

    /// Samples in real time from now on the link's clock: the first due at once, each later
    /// one at its stamp's distance from the first (the latency bench, `--bus mcap:FILE`).
    pub fn paced(samples: Vec<RigSample>, clock: C) -> Self {
        let first = samples.first().map_or(0, |s| s.header.stamp.to_nanos());
        let offset = i128::from(clock.wall_ns()) - i128::from(first);
        Self::from_samples(samples, offset, clock)
    }

    /// Named `name` in logs and the summary (default `memory`).
    pub fn named(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }

    /// Only count the answers (long runs).
    pub fn counting_only(mut self) -> Self {
        self.keep_answers = false;
        self
    }

    /// Sets `stop` once every event was handed out (the end of a recording).
    pub fn stop_at_end(mut self, stop: StopSignal) -> Self {
        self.stop_at_end = Some(stop);
        self
    }

    /// Sets `stop` once `n` events were handed out (a SIGINT while the rest are queued).
    pub fn stop_after(mut self, n: usize, stop: StopSignal) -> Self {
        self.stop_after = Some((n, stop));
        self
    }

    /// Samples the link reports lost on the bus (as a CAN counter gap would).
    pub fn with_lost(mut self, lost: u64) -> Self {
        self.lost = lost;
        self
    }

    pub fn answers(&self) -> &[Answer] {
        &self.answers
    }

    pub fn answered(&self) -> u64 {
        self.answered
    }

    pub fn diagnostics(&self) -> &[Diagnostics] {
        &self.diagnostics
    }

    /// How often the loop asked this link to stop the rig.
    pub fn stop_requests(&self) -> u64 {
        self.stop_requests
    }

    /// Events not handed out (a stop came first).
    pub fn pending(&self) -> usize {
        self.events.len()
    }

    fn pop_due(&mut self, by_ns: u64) -> Option<LinkEvent> {
        if self.events.front().is_some_and(|e| e.at_ns <= by_ns) {
            let e = self.events.pop_front()?;
            self.handed += 1;
            if let Some((n, s)) = &self.stop_after {
                if self.handed >= *n {
                    s.set();
                }
            }
            if self.events.is_empty() {
                if let Some(s) = &self.stop_at_end {
                    s.set();
                }
            }
            return Some(e.event);
        }
        None
    }
}

impl<C: Clock> Link for MemoryLink<C> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn recv(&mut self, timeout: Duration, _cx: &mut Ctx) -> Option<LinkEvent> {
        let now = self.clock.wall_ns();
        if let Some(e) = self.pop_due(now) {
            return Some(e);
        }
        let wait = match self.events.front() {
            Some(e) => Duration::from_nanos(e.at_ns - now).min(timeout),
            None => timeout,
        };
        self.clock.sleep(wait);
        let now = self.clock.wall_ns();
        self.pop_due(now)
    }

    fn drain(&mut self, stop_ns: u64, _cx: &mut Ctx) -> Option<LinkEvent> {
        self.pop_due(stop_ns)
    }

    fn publish(&mut self, inc: &Incoming, pred: &TwinPrediction, res: &Residual, _cx: &mut Ctx) {
        self.answered += 1;
        if self.keep_answers {
            self.answers.push(Answer {
                stamp_ns: inc.sample.header.stamp.to_nanos(),
                rx_ns: inc.rx_ns,
                published_ns: self.clock.wall_ns(),
                prediction: pred.clone(),
                residual: res.clone(),
            });
        }
    }

    fn publish_diagnostics(&mut self, d: &Diagnostics, _cx: &mut Ctx) {
        if self.keep_answers {
            self.diagnostics.push(d.clone());
        }
    }

    fn stop_rig(&mut self, cx: &mut Ctx) -> bool {
        self.stop_requests += 1;
        cx.log.note("sent command Stop".into());
        true
    }

    fn status(&self) -> LinkStatus {
        LinkStatus {
            lost: self.lost,
            ..LinkStatus::default()
        }
    }

    fn summary(&self) -> BTreeMap<&'static str, Extra> {
        BTreeMap::from([("events_pending", Extra::U64(self.events.len() as u64))])
    }
}
