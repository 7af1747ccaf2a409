//! candump `-l` logs (`(1700000000.123456) can0 123#0102...`), read by the `socketcan` crate's
//! `dump` reader (classic, remote, error and FD frames; times in microseconds since the Unix
//! epoch). This module adds only the line count for errors and the conversion to [`RawFrame`].

use super::{FrameKind, TraceError, TraceRecord, TraceSource};
use crate::can::RawFrame;
use socketcan::dump::{ParseError, Reader};
use socketcan::{CanAnyFrame, Frame};
use std::io::{BufReader, Read};

/// A candump `-l` log.
pub struct CandumpReader<R: Read> {
    r: Reader<BufReader<Probe<R>>>,
    file: String,
    line: u64,
    count_probe: std::rc::Rc<std::cell::Cell<u64>>,
}

/// Shares the byte count of the reader inside `socketcan`'s `Reader` (which owns it).
struct Probe<R> {
    inner: R,
    count: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<R: Read> Read for Probe<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.set(self.count.get() + n as u64);
        Ok(n)
    }
}

impl<R: Read> CandumpReader<R> {
    /// Reads the log from `r` (unbuffered: the `dump` reader buffers); `file` names it in
    /// errors.
    pub fn new(r: R, file: String) -> Self {
        let count_probe = std::rc::Rc::new(std::cell::Cell::new(0));
        CandumpReader {
            r: Reader::from_reader(Probe {
                inner: r,
                count: std::rc::Rc::clone(&count_probe),
            }),
            file,
            line: 0,
            count_probe,
        }
    }
}

fn raw(f: &impl Frame) -> RawFrame {
    let data = f.data();
    let mut d = [0u8; 8];
    let n = data.len().min(8);
    d[..n].copy_from_slice(&data[..n]);
    RawFrame {
        id: f.raw_id(),
        extended: f.is_extended(),
        len: f.dlc().min(8) as u8,
        data: d,
    }
}

fn problem(e: &ParseError) -> String {
    match e {
        ParseError::UnexpectedEndOfLine => {
            "unexpected end of line (expected `(SECONDS.MICROS) IFACE ID#DATA`)".into()
        }
        ParseError::InvalidTimestamp => {
            "invalid timestamp (expected `(SECONDS.MICROS)` with six decimals)".into()
        }
        ParseError::InvalidDeviceName => "invalid interface name".into(),
        ParseError::InvalidCanFrame => {
            "invalid CAN frame (expected ID#DATA: 3 or 8 hex digits, then hex bytes, R for remote, ## for FD)".into()
        }
        ParseError::InvalidFrameDirection => "invalid frame direction (expected R or T)".into(),
        other => other.to_string(),
    }
}

impl<R: Read> TraceSource for CandumpReader<R> {
    fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError> {
        self.line += 1;
        let rec = match self.r.next_record() {
            Ok(None) => return Ok(None),
            Ok(Some(r)) => r,
            Err(ParseError::Io(e)) => return Err(super::io_error(&self.file, e)),
            Err(e) => {
                return Err(TraceError::Line {
                    file: self.file.clone(),
                    line: self.line,
                    problem: problem(&e),
                })
            }
        };
        let time_ns = rec.t_us.checked_mul(1000).ok_or_else(|| TraceError::Line {
            file: self.file.clone(),
            line: self.line,
            problem: format!("timestamp {} us out of range", rec.t_us),
        })?;
        let (frame, kind) = match &rec.frame {
            CanAnyFrame::Normal(f) => (raw(f), FrameKind::Data),
            CanAnyFrame::Remote(f) => (raw(f), FrameKind::Remote),
            CanAnyFrame::Error(f) => {
                let mut r = raw(f);
                r.id = f.error_bits();
                r.extended = true;
                r.len = 8;
                (r, FrameKind::Error)
            }
            CanAnyFrame::Fd(f) => {
                let mut r = raw(f);
                r.len = 0;
                r.data = [0; 8];
                (r, FrameKind::Fd)
            }
        };
        Ok(Some(TraceRecord {
            time_ns,
            frame,
            kind,
        }))
    }

    fn bytes_read(&self) -> u64 {
        self.count_probe.get()
    }

    fn time_origin(&self) -> String {
        "candump log times (absolute, microseconds since the Unix epoch)".into()
    }
}
