//! The live loop's SocketCAN end: frames decoded and encoded only through the rig's DBC
//! (`rig_io/dbc/evdp_rig.dbc`; see [`crate::can`] for the sample-assembly and timestamp
//! rules).
//!
//! One blocking `recvmsg` per frame with its kernel receive timestamp (the socket's read
//! timeout bounds each wait); samples are assembled from their group frames and handed to the
//! loop as soon as the last frame is in; the twin's `TwinPrediction` + `TwinResidual` frames go
//! out at once (`*Slow` every 10 ms of sample time, `TwinStatus` every 100 ms of wall time).
//! Passive by default: `RigCommand` frames only when commands are allowed
//! ([`CanLink::send_command`], the loop's stop on alarm). Every raw frame, unknown and
//! wrong-length ones included, is offered to the taps on `/can/rx` and `/can/tx`
//! (`can_msgs/msg/Frame`).
//!
//! Never fatal: unknown identifiers, wrong data lengths, remote and error frames (counted, a
//! few said); the interface going down (`ENETDOWN`), disappearing (`ENODEV`: reopened every
//! tick) or the bus going off (bus-off error frame) are gaps ([`LinkEvent::Gap`]).

use super::{Ctx, Extra, Incoming, Link, LinkEvent, LinkStatus, LoopStatus, Tapped};
use crate::can::bus::{iface_up, link_problem, now_ns, LinkProblem};
use crate::can::rig::RigCodecError;
use crate::can::{
    BusEvent, Command, CommandKind, FrameClass, RawFrame, RigCodec, Role, SampleAssembler, SyncBus,
    TimestampSource, TwinStatusValues, DBC_FILE_NAME,
};
use recordings::msgs::{topics, CanFrame, Header, Residual, TwinPrediction};
use std::collections::BTreeMap;
use std::time::Duration;

/// Read timeout of the socket: the longest one receive waits.
pub const POLL: Duration = Duration::from_millis(20);

/// A frame as the recordings hold it (`can_msgs/msg/Frame`).
pub fn ros_frame(f: &RawFrame, stamp_ns: u64, is_error: bool, is_rtr: bool) -> CanFrame {
    CanFrame {
        header: Header::new(stamp_ns, "can"),
        id: f.id,
        is_rtr,
        is_extended: f.extended,
        is_error,
        dlc: f.len,
        data: f.data,
    }
}

/// Strictly increasing wall clock (ns since the epoch) for log times.
#[derive(Debug, Default)]
pub struct LogClock(u64);

impl LogClock {
    pub fn now(&mut self) -> u64 {
        let t = now_ns().max(self.0 + 1);
        self.0 = t;
        t
    }
}

/// See the [module docs](self).
pub struct CanLink {
    iface: String,
    bus: Option<SyncBus>,
    codec: RigCodec,
    asm: SampleAssembler,
    clock: LogClock,
    allow_commands: bool,
    command_counter: u8,
    commands_sent: u64,
    frames_rx: u64,
    frames_tx: u64,
    unknown: u64,
    malformed: u64,
    remote: u64,
    error_frames: u64,
    bus_off_events: u64,
    foreign_twin_frames: u64,
    foreign_commands: u64,
    read_errors: u64,
    tx_errors: u64,
    next_slow_ns: u64,
    tx_buf: Vec<RawFrame>,
}

impl CanLink {
    /// Opens `iface` (the error is the socket's: the caller names the interface).
    pub fn open(iface: &str, codec: RigCodec, allow_commands: bool) -> std::io::Result<Self> {
        let bus = SyncBus::open(iface, POLL)?;
        let asm = SampleAssembler::new(&codec);
        Ok(CanLink {
            iface: iface.to_string(),
            bus: Some(bus),
            codec,
            asm,
            clock: LogClock::default(),
            allow_commands,
            command_counter: 0,
            commands_sent: 0,
            frames_rx: 0,
            frames_tx: 0,
            unknown: 0,
            malformed: 0,
            remote: 0,
            error_frames: 0,
            bus_off_events: 0,
            foreign_twin_frames: 0,
            foreign_commands: 0,
            read_errors: 0,
            tx_errors: 0,
            next_slow_ns: 0,
            tx_buf: Vec::with_capacity(8),
        })
    }

    /// Where the receive times come from.
    pub fn timestamps(&self) -> TimestampSource {
        self.bus
            .as_ref()
            .map_or(TimestampSource::UserSpace, |b| b.timestamps())
    }

    fn record_frame(
        &mut self,
        cx: &mut Ctx,
        topic: &'static str,
        f: &RawFrame,
        stamp_ns: u64,
        is_error: bool,
        is_rtr: bool,
    ) {
        if cx.taps.active() {
            let log = self.clock.now();
            let m = ros_frame(f, stamp_ns, is_error, is_rtr);
            cx.taps
                .offer(topic, log, stamp_ns, Tapped::Frame(&m), false);
        }
    }

    fn send(&mut self, f: &RawFrame, cx: &mut Ctx) {
        let Some(bus) = self.bus.as_ref() else {
            self.tx_errors += 1;
            return;
        };
        match bus.send(f) {
            Ok(()) => {
                self.frames_tx += 1;
                let t = now_ns();
                self.record_frame(cx, topics::CAN_TX, f, t, false, false);
            }
            Err(e) => {
                self.tx_errors += 1;
                if self.tx_errors <= 3 {
                    let what = match link_problem(&e) {
                        LinkProblem::Down => "interface down",
                        LinkProblem::QueueFull => "transmit queue full",
                        _ => "send failed",
                    };
                    cx.log
                        .warn(format!("{what}: frame {:#x} not sent ({e}); counted", f.id));
                }
            }
        }
    }

    /// Sends a `RigCommand` frame (only when commands are allowed: the twin is passive
    /// otherwise, and this returns `Ok(false)`).
    pub fn send_command(
        &mut self,
        kind: CommandKind,
        protocol: Option<String>,
        duration_s: Option<f64>,
        cx: &mut Ctx,
    ) -> Result<bool, RigCodecError> {
        if !self.allow_commands {
            return Ok(false);
        }
        self.command_counter = self.command_counter.wrapping_add(1);
        let c = Command {
            counter: self.command_counter,
            kind,
            protocol,
            duration_s,
        };
        let f = self.codec.command_frame(&c)?;
        self.send(&f, cx);
        self.commands_sent += 1;
        cx.log.note(format!(
            "sent command {:?}{} (counter {})",
            c.kind,
            c.protocol
                .as_deref()
                .map_or(String::new(), |p| format!(" {p}")),
            c.counter
        ));
        Ok(true)
    }

    fn on_error(&mut self, e: std::io::Error, cx: &mut Ctx) -> Option<LinkEvent> {
        let p = link_problem(&e);
        if matches!(p, LinkProblem::Down | LinkProblem::Gone) {
            self.asm.mark_boundary(now_ns());
        }
        match p {
            LinkProblem::Down => Some(LinkEvent::Gap(format!(
                "interface {} down ({e})",
                self.iface
            ))),
            LinkProblem::Gone => {
                self.bus = None;
                Some(LinkEvent::Gap(format!(
                    "interface {} gone ({e}); reopening",
                    self.iface
                )))
            }
            _ => {
                self.read_errors += 1;
                cx.log.warn(format!("read error: {e}; counted"));
                std::thread::sleep(Duration::from_millis(10));
                None
            }
        }
    }

    fn on_frame(&mut self, ev: BusEvent, cx: &mut Ctx) -> Option<LinkEvent> {
        self.frames_rx += 1;
        match ev {
            BusEvent::Data { frame, rx_ns } => {
                self.record_frame(cx, topics::CAN_RX, &frame, rx_ns, false, false);
                match self.codec.classify(&frame) {
                    FrameClass::Unknown => {
                        self.unknown += 1;
                        if self.unknown <= 5 {
                            cx.log.warn(format!("unknown frame id {:#x}{} (dlc {}): not in {DBC_FILE_NAME}; counted and logged", frame.id, if frame.extended { " (extended)" } else { "" }, frame.len));
                        }
                    }
                    FrameClass::WrongLength { message, expected } => {
                        self.malformed += 1;
                        if self.malformed <= 5 {
                            let name = self
                                .codec
                                .database()
                                .messages
                                .get(message)
                                .map_or("?", |m| m.name.as_str())
                                .to_string();
                            cx.log.warn(format!("frame {name} ({:#x}) with {} data bytes, the DBC says {expected}: not decoded; counted and logged", frame.id, frame.len));
                        }
                    }
                    FrameClass::Known { message, role } => match role {
                        Role::RigGroup(_) | Role::RigLatest(_) => {
                            if let Some(a) = self.asm.feed(&self.codec, message, &frame, rx_ns) {
                                return Some(LinkEvent::Sample(Incoming {
                                    sample: a.sample,
                                    rx_ns: a.completed_rx_ns,
                                    missing_before: a.missing_before,
                                    counter: a.counter,
                                }));
                            }
                        }
                        Role::Command => self.foreign_commands += 1,
                        Role::TwinSample | Role::TwinSlow | Role::TwinStatus => {
                            self.foreign_twin_frames += 1;
                            if self.foreign_twin_frames == 1 {
                                cx.log.warn(format!("another node sends twin frames ({:#x}): is a second twin on the bus?", frame.id));
                            }
                        }
                        Role::Other => {}
                    },
                }
            }
            BusEvent::Remote { frame, rx_ns } => {
                self.remote += 1;
                self.record_frame(cx, topics::CAN_RX, &frame, rx_ns, false, true);
            }
            BusEvent::Error {
                class,
                frame,
                rx_ns,
            } => {
                self.error_frames += 1;
                self.record_frame(cx, topics::CAN_RX, &frame, rx_ns, true, false);
                if class.bus_off() {
                    self.asm.mark_boundary(rx_ns);
                    self.bus_off_events += 1;
                    return Some(LinkEvent::Gap(format!("bus-off ({})", class.describe())));
                } else if self.error_frames <= 5 {
                    cx.log
                        .warn(format!("error frame: {}; counted", class.describe()));
                }
            }
        }
        None
    }

    fn status_frame(&mut self, st: &LoopStatus, cx: &mut Ctx) {
        if let Some(f) = self.codec.twin_status_frame(&TwinStatusValues {
            state: st.state,
            alarm_count: st.alarm_count,
            overruns: st.overruns,
            samples_dropped: st.samples_dropped,
            step_time_max_s: st.step_time_max_s,
        }) {
            self.send(&f, cx);
        }
    }
}

impl Link for CanLink {
    fn name(&self) -> String {
        format!("can:{}", self.iface)
    }

    fn recv(&mut self, _timeout: Duration, cx: &mut Ctx) -> Option<LinkEvent> {
        let r = match self.bus.as_ref() {
            Some(b) => b.recv(),
            None => {
                std::thread::sleep(POLL);
                return None;
            }
        };
        match r {
            Ok(None) => None,
            Ok(Some(ev)) => self.on_frame(ev, cx),
            Err(e) => self.on_error(e, cx),
        }
    }

    fn drain(&mut self, stop_ns: u64, cx: &mut Ctx) -> Option<LinkEvent> {
        loop {
            let ev = match self.bus.as_ref()?.recv() {
                Ok(Some(ev)) if ev.rx_ns() <= stop_ns => ev,
                _ => return None,
            };
            if let Some(e) = self.on_frame(ev, cx) {
                return Some(e);
            }
        }
    }

    fn publish(&mut self, inc: &Incoming, pred: &TwinPrediction, res: &Residual, cx: &mut Ctx) {
        let mut buf = std::mem::take(&mut self.tx_buf);
        buf.clear();
        self.codec
            .twin_sample_frames(inc.counter, pred, res, &mut buf);
        let stamp = inc.sample.header.stamp.to_nanos();
        if stamp >= self.next_slow_ns {
            self.codec.twin_slow_frames(pred, res, &mut buf);
            self.next_slow_ns = stamp + (self.codec.twin_slow_period_s() * 1e9) as u64;
        }
        for f in &buf {
            self.send(f, cx);
        }
        self.tx_buf = buf;
    }

    fn tick(&mut self, st: &LoopStatus, cx: &mut Ctx) {
        if self.bus.is_none() {
            if let Ok(b) = SyncBus::open(&self.iface, POLL) {
                cx.log.note("interface back: socket reopened".into());
                self.bus = Some(b);
            }
        }
        self.status_frame(st, cx);
    }

    fn tick_period(&self) -> Duration {
        Duration::from_secs_f64(self.codec.twin_status_period_s())
    }

    fn idle_cause(&mut self, idle: Duration) -> String {
        let link = iface_up(&self.iface);
        if link != Some(true) {
            self.asm.mark_boundary(now_ns());
        }
        match link {
            Some(false) => format!("interface {} down", self.iface),
            None => format!("interface {} gone", self.iface),
            Some(true) => format!("no rig samples for {:.0} ms", idle.as_secs_f64() * 1e3),
        }
    }

    fn period_s(&self) -> Option<f64> {
        self.asm.period_s()
    }

    fn stop_rig(&mut self, cx: &mut Ctx) -> bool {
        match self.send_command(CommandKind::Stop, None, None, cx) {
            Ok(sent) => sent,
            Err(e) => {
                cx.log
                    .warn(format!("the Stop command does not encode: {e}"));
                false
            }
        }
    }

    fn stopping(&mut self, st: &LoopStatus, cx: &mut Ctx) {
        self.status_frame(st, cx);
    }

    fn status(&self) -> LinkStatus {
        let a = self.asm.stats();
        LinkStatus {
            lost: a.missing,
            unknown_frames: self.unknown + self.malformed,
            error_frames: self.error_frames,
            problems: self.tx_errors + self.read_errors,
            text: format!(
                "frames rx {} tx {}, unknown {}, malformed {}, remote {}, error {}, out of order {}, incomplete groups {}, tx errors {}",
                self.frames_rx,
                self.frames_tx,
                self.unknown,
                self.malformed,
                self.remote,
                self.error_frames,
                a.late,
                a.incomplete_groups,
                self.tx_errors
            ),
        }
    }

    fn summary(&self) -> BTreeMap<&'static str, Extra> {
        let a = self.asm.stats();
        BTreeMap::from([
            ("frames_received", Extra::U64(self.frames_rx)),
            ("frames_sent", Extra::U64(self.frames_tx)),
            ("incomplete_groups", Extra::U64(a.incomplete_groups)),
            ("duplicate_frames", Extra::U64(a.duplicates)),
            ("samples_waiting_for_slow_frames", Extra::U64(a.waiting)),
            ("samples_late", Extra::U64(a.late)),
            ("unknown_frames", Extra::U64(self.unknown)),
            ("malformed_frames", Extra::U64(self.malformed)),
            ("remote_frames", Extra::U64(self.remote)),
            ("error_frames", Extra::U64(self.error_frames)),
            ("bus_off_events", Extra::U64(self.bus_off_events)),
            ("foreign_twin_frames", Extra::U64(self.foreign_twin_frames)),
            ("foreign_commands", Extra::U64(self.foreign_commands)),
            ("read_errors", Extra::U64(self.read_errors)),
            ("tx_errors", Extra::U64(self.tx_errors)),
            ("commands_sent", Extra::U64(self.commands_sent)),
        ])
    }
}
