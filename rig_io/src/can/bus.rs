//! The SocketCAN source and sink (the `socketcan` crate): [`SyncBus`], blocking, used by
//! `evdp live` on a dedicated thread (one `recvmsg` per frame, the lowest latency) and by the
//! emulator; [`AsyncBus`], the same on tokio, for embedding the twin in an async program.
//!
//! - Receive timestamps: the kernel's, via `SO_TIMESTAMPNS` (`SocketOptions::set_recv_timestamp`
//!   and `read_frame_with_timestamp`, which reads the `SCM_TIMESTAMPNS` control message with
//!   the frame, atomically, through `recvmsg`): `CLOCK_REALTIME` at the moment the frame
//!   entered the socket layer, in ns since the Unix epoch. Where the kernel gives none, the
//!   read's wall clock time is used and [`TimestampSource::UserSpace`] says so.
//! - Error frames are received (`CAN_RAW_ERR_FILTER` = all classes) and reported as
//!   [`BusEvent::Error`] with the class bits decoded ([`ErrorClass`]); never an `Err`.
//! - `Err` from [`AsyncBus::recv`] means the link itself has a problem; [`link_problem`] sorts
//!   it: interface down (`ENETDOWN`, the socket stays bound and frames resume when the link is
//!   up again) or gone (`ENODEV`: reopen).
//! - Sending never blocks: a full socket buffer or a down link is an `Err` for the caller to
//!   count.

use super::rig::RawFrame;
use socketcan::{
    CanFilter, CanFrame, EmbeddedFrame, ExtendedId, Frame, Id, Socket, SocketOptions, StandardId,
};
use std::io;
use std::time::Duration;

pub use crate::clock::{now_ns, unix_ns};

/// Where receive timestamps come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimestampSource {
    /// The kernel's `SO_TIMESTAMPNS` receive time.
    Kernel,
    /// The wall clock when the frame was read (the kernel gave none).
    UserSpace,
}

impl TimestampSource {
    /// Short description (for metadata).
    pub fn describe(self) -> &'static str {
        match self {
            TimestampSource::Kernel => "kernel SO_TIMESTAMPNS receive time (CLOCK_REALTIME)",
            TimestampSource::UserSpace => "user-space read time (the kernel gave no timestamp)",
        }
    }
}

/// Error-frame classes (linux/can/error.h), decoded from the identifier bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ErrorClass {
    pub bits: u32,
}

impl ErrorClass {
    const TX_TIMEOUT: u32 = 0x001;
    const LOST_ARBITRATION: u32 = 0x002;
    const CONTROLLER: u32 = 0x004;
    const PROTOCOL: u32 = 0x008;
    const TRANSCEIVER: u32 = 0x010;
    const NO_ACK: u32 = 0x020;
    const BUS_OFF: u32 = 0x040;
    const BUS_ERROR: u32 = 0x080;
    const RESTARTED: u32 = 0x100;

    /// The controller went bus-off.
    pub fn bus_off(self) -> bool {
        self.bits & Self::BUS_OFF != 0
    }
    /// The controller was restarted (bus-off recovery).
    pub fn restarted(self) -> bool {
        self.bits & Self::RESTARTED != 0
    }
    /// Human description.
    pub fn describe(self) -> String {
        let names = [
            (Self::TX_TIMEOUT, "tx-timeout"),
            (Self::LOST_ARBITRATION, "lost-arbitration"),
            (Self::CONTROLLER, "controller-problem"),
            (Self::PROTOCOL, "protocol-violation"),
            (Self::TRANSCEIVER, "transceiver"),
            (Self::NO_ACK, "no-ack"),
            (Self::BUS_OFF, "bus-off"),
            (Self::BUS_ERROR, "bus-error"),
            (Self::RESTARTED, "restarted"),
        ];
        let v: Vec<&str> = names
            .iter()
            .filter(|(b, _)| self.bits & b != 0)
            .map(|(_, n)| *n)
            .collect();
        if v.is_empty() {
            format!("error class {:#x}", self.bits)
        } else {
            v.join("+")
        }
    }
}

/// One thing received from the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusEvent {
    /// A data frame.
    Data { frame: RawFrame, rx_ns: u64 },
    /// A remote (RTR) frame.
    Remote { frame: RawFrame, rx_ns: u64 },
    /// An error frame.
    Error {
        class: ErrorClass,
        frame: RawFrame,
        rx_ns: u64,
    },
}

impl BusEvent {
    /// Receive time, ns since the Unix epoch.
    pub fn rx_ns(&self) -> u64 {
        match self {
            BusEvent::Data { rx_ns, .. }
            | BusEvent::Remote { rx_ns, .. }
            | BusEvent::Error { rx_ns, .. } => *rx_ns,
        }
    }
}

/// What a receive or send error means for the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkProblem {
    /// `ENETDOWN`: the interface is down; the socket stays usable.
    Down,
    /// `ENODEV`/`ENXIO`/`EBADF`: the interface disappeared; reopen the socket.
    Gone,
    /// `ENOBUFS`/`EAGAIN`: the queue is full (send only); the frame was not sent.
    QueueFull,
    /// Anything else.
    Other,
}

/// Sorts an I/O error from the socket.
pub fn link_problem(e: &io::Error) -> LinkProblem {
    match e.raw_os_error() {
        Some(100) => LinkProblem::Down,                    // ENETDOWN
        Some(19) | Some(6) | Some(9) => LinkProblem::Gone, // ENODEV, ENXIO, EBADF
        Some(105) | Some(11) => LinkProblem::QueueFull,    // ENOBUFS, EAGAIN
        _ if e.kind() == io::ErrorKind::WouldBlock => LinkProblem::QueueFull,
        _ => LinkProblem::Other,
    }
}

fn raw_of(f: &CanFrame) -> RawFrame {
    let mut d = [0u8; 8];
    let data = f.data();
    let n = data.len().min(8);
    d[..n].copy_from_slice(&data[..n]);
    RawFrame {
        id: f.raw_id(),
        extended: f.is_extended(),
        len: f.dlc().min(8) as u8,
        data: d,
    }
}

fn event_of(f: CanFrame, rx_ns: u64) -> BusEvent {
    match &f {
        CanFrame::Data(_) => BusEvent::Data {
            frame: raw_of(&f),
            rx_ns,
        },
        CanFrame::Remote(_) => BusEvent::Remote {
            frame: raw_of(&f),
            rx_ns,
        },
        CanFrame::Error(e) => {
            let mut d = [0u8; 8];
            let n = e.data().len().min(8);
            d[..n].copy_from_slice(&e.data()[..n]);
            BusEvent::Error {
                class: ErrorClass {
                    bits: e.error_bits(),
                },
                frame: RawFrame {
                    id: e.error_bits(),
                    extended: true,
                    len: 8,
                    data: d,
                },
                rx_ns,
            }
        }
    }
}

/// A socketcan frame for a raw frame (None for an identifier out of range).
pub fn to_socketcan(f: &RawFrame) -> Option<CanFrame> {
    let id: Id = if f.extended {
        ExtendedId::new(f.id)?.into()
    } else {
        StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    CanFrame::new(id, f.bytes())
}

fn invalid(f: &RawFrame) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!("identifier {:#x} out of range", f.id),
    )
}

/// Receive buffer asked for, bytes: about 5,000 classic frames (a quarter of a second of a
/// 20,000 frames/s burst) before the kernel drops (the drops then show as sample-counter gaps).
pub const RECEIVE_BUFFER_BYTES: i32 = 4 << 20;

fn configure<S: SocketOptions>(s: &S) -> io::Result<TimestampSource> {
    s.set_error_filter_accept_all()?;
    // SOL_SOCKET / SO_RCVBUFFORCE (needs CAP_NET_ADMIN), else SO_RCVBUF (capped by rmem_max)
    const SOL_SOCKET: i32 = 1;
    const SO_RCVBUF: i32 = 8;
    const SO_RCVBUFFORCE: i32 = 33;
    if s.set_socket_option_int(SOL_SOCKET, SO_RCVBUFFORCE, RECEIVE_BUFFER_BYTES)
        .is_err()
    {
        let _ = s.set_socket_option_int(SOL_SOCKET, SO_RCVBUF, RECEIVE_BUFFER_BYTES);
    }
    Ok(match s.set_recv_timestamp(true) {
        Ok(()) => TimestampSource::Kernel,
        Err(_) => TimestampSource::UserSpace,
    })
}

/// The async socket of `evdp live` (open it inside a tokio runtime).
pub struct AsyncBus {
    iface: String,
    sock: socketcan::tokio::CanSocket,
    ts: TimestampSource,
}

impl AsyncBus {
    /// Opens `iface` (e.g. `vcan0`) with kernel receive timestamps and error frames.
    pub fn open(iface: &str) -> io::Result<Self> {
        let sock = socketcan::tokio::CanSocket::open(iface)?;
        let ts = configure(&sock)?;
        Ok(AsyncBus {
            iface: iface.to_string(),
            sock,
            ts,
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Where receive timestamps come from.
    pub fn timestamps(&self) -> TimestampSource {
        self.ts
    }

    /// The next frame (data, remote or error frame) with its receive time.
    pub async fn recv(&self) -> io::Result<BusEvent> {
        match self.ts {
            TimestampSource::Kernel => match self.sock.read_frame_with_timestamp().await {
                Ok((f, t)) => Ok(event_of(f, unix_ns(t))),
                // a frame without the control message (should not happen once enabled)
                Err(e) if e.kind() == io::ErrorKind::Other && e.raw_os_error().is_none() => Err(e),
                Err(e) => Err(e),
            },
            TimestampSource::UserSpace => {
                let f = self.sock.read_frame().await?;
                Ok(event_of(f, now_ns()))
            }
        }
    }

    /// Sends without blocking; `Err` when the frame could not be queued (see [`link_problem`]).
    pub fn try_send(&self, f: &RawFrame) -> io::Result<()> {
        let frame = to_socketcan(f).ok_or_else(|| invalid(f))?;
        self.sock.try_write_frame(frame)
    }
}

/// A blocking socket: the receive loop of `evdp live` (on its own thread: one `recvmsg` per
/// frame, where tokio's readiness model costs three system calls, which matters under
/// emulation), the emulator's paced sender and its command listener.
pub struct SyncBus {
    iface: String,
    sock: socketcan::CanSocket,
    ts: TimestampSource,
}

impl SyncBus {
    /// Opens `iface` for receiving: kernel receive timestamps, error frames, a large receive
    /// buffer, reads returning `Ok(None)` after `timeout` without a frame.
    pub fn open(iface: &str, timeout: Duration) -> io::Result<Self> {
        let sock = socketcan::CanSocket::open(iface)?;
        let ts = configure(&sock)?;
        sock.set_read_timeout(timeout)?;
        // a full send queue fails the write (counted by the caller) instead of stalling reads
        sock.set_write_timeout(Duration::from_micros(100))?;
        Ok(SyncBus {
            iface: iface.to_string(),
            sock,
            ts,
        })
    }

    /// Opens `iface` for sending only (receives nothing, so no queue fills up unread).
    pub fn open_sender(iface: &str) -> io::Result<Self> {
        let sock = socketcan::CanSocket::open(iface)?;
        sock.set_filter_drop_all()?;
        sock.set_error_filter_drop_all()?;
        sock.set_write_timeout(Duration::from_millis(1))?;
        Ok(SyncBus {
            iface: iface.to_string(),
            sock,
            ts: TimestampSource::UserSpace,
        })
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Where receive timestamps come from.
    pub fn timestamps(&self) -> TimestampSource {
        self.ts
    }

    /// Receive only these identifiers (11-bit data frames, exact match).
    pub fn only(&self, ids: &[u32]) -> io::Result<()> {
        let f: Vec<CanFilter> = ids
            .iter()
            .map(|&id| CanFilter::new(id, 0x7ff | 0x8000_0000 | 0x4000_0000))
            .collect();
        self.sock.set_filters(&f)
    }

    /// Sends one frame without waiting: `Err` when it could not be queued (see
    /// [`link_problem`]).
    pub fn send(&self, f: &RawFrame) -> io::Result<()> {
        let frame = to_socketcan(f).ok_or_else(|| invalid(f))?;
        self.sock.write_frame(&frame)
    }

    /// The next frame with its receive time, or `Ok(None)` after the read timeout.
    pub fn recv(&self) -> io::Result<Option<BusEvent>> {
        let r = match self.ts {
            TimestampSource::Kernel => self
                .sock
                .read_frame_with_timestamp()
                .map(|(f, t)| event_of(f, unix_ns(t))),
            TimestampSource::UserSpace => self.sock.read_frame().map(|f| event_of(f, now_ns())),
        };
        match r {
            Ok(ev) => Ok(Some(ev)),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}

/// Whether `iface` is administratively up (`IFF_UP` in /sys/class/net/IFACE/flags); `None`
/// when it does not exist.
pub fn iface_up(iface: &str) -> Option<bool> {
    let text = std::fs::read_to_string(format!("/sys/class/net/{iface}/flags")).ok()?;
    let v = u32::from_str_radix(text.trim().trim_start_matches("0x"), 16).ok()?;
    Some(v & 1 == 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_classes_describe_themselves() {
        let c = ErrorClass {
            bits: 0x040 | 0x004,
        };
        assert!(c.bus_off() && !c.restarted());
        assert_eq!(c.describe(), "controller-problem+bus-off");
        assert_eq!(ErrorClass { bits: 0x100 }.describe(), "restarted");
    }

    #[test]
    fn raw_frames_convert_to_socketcan_and_back() {
        let f = RawFrame::new(0x123, false, &[1, 2, 3]);
        let s = to_socketcan(&f).expect("frame");
        assert_eq!(raw_of(&s), f);
        let x = RawFrame::new(0x18FF_0001, true, &[9; 8]);
        assert_eq!(raw_of(&to_socketcan(&x).expect("ext")), x);
        assert!(
            to_socketcan(&RawFrame::new(0x800, false, &[])).is_none(),
            "11-bit id out of range"
        );
    }

    #[test]
    fn link_problems_are_sorted() {
        assert_eq!(
            link_problem(&io::Error::from_raw_os_error(100)),
            LinkProblem::Down
        );
        assert_eq!(
            link_problem(&io::Error::from_raw_os_error(19)),
            LinkProblem::Gone
        );
        assert_eq!(
            link_problem(&io::Error::from_raw_os_error(105)),
            LinkProblem::QueueFull
        );
        assert_eq!(
            link_problem(&io::Error::from_raw_os_error(1)),
            LinkProblem::Other
        );
    }

    #[test]
    fn opening_a_missing_interface_is_an_error_not_a_panic() {
        // on a host without CAN support this is EAFNOSUPPORT; with CAN, ENODEV
        assert!(SyncBus::open("evdp-nonexistent0", Duration::from_millis(10)).is_err());
        assert!(SyncBus::open_sender("evdp-nonexistent0").is_err());
        assert_eq!(iface_up("evdp-nonexistent0"), None);
        assert_eq!(iface_up("lo"), Some(true));
    }
}
