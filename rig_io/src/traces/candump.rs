//! candump `-l` logs (`(1700000000.123456) can0 123#0102...`): classic, remote, error and FD
//! frames, times in microseconds since the Unix epoch.
//!
//! Two parsers, one grammar: the `socketcan` crate's `dump` reader defines what a line means;
//! this module adds a fast path for the line nearly every log consists of, a classic data frame
//! `(DIGITS.6DIGITS) IFACE HHH#HEX` (or an 8-digit extended id without the error flag), parsed
//! on the bytes of the read buffer without allocating. Every other line (remote, error and FD
//! frames, `candump -x` directions, odd spacing, `+` signs, anything malformed) is handed to
//! `socketcan`'s reader, which decides what it is and names what is wrong. Why by hand: the
//! crate's reader makes a `String` per line, a `String` for the interface and a `Vec` for the
//! data, and splits with `str` patterns: it took about a third of the import's parse thread
//! (BENCHMARKS.md, "evdp import speed"). The fast path accepts only lines the crate reads the
//! same way (property test `fast_path_agrees_with_socketcan`).
//!
//! Lines are read from the buffer in place (a line split across two reads is put together in a
//! scratch buffer); a line longer than 64 KiB is an error, as in the crate, so memory stays
//! bounded whatever the file holds.

use super::{FrameKind, TraceError, TraceRecord, TraceSource};
use crate::can::RawFrame;
use socketcan::dump::{ParseError, Reader};
use socketcan::{CanAnyFrame, Frame};
use std::io::{BufRead, BufReader, Read};

/// Longest line read (bytes, without its end), as in `socketcan`'s reader.
const MAX_LINE: usize = 64 * 1024;

/// Read buffer, bytes.
const BUFFER: usize = 1 << 20;

/// A candump `-l` log.
pub struct CandumpReader<R: Read> {
    r: BufReader<R>,
    file: String,
    line: u64,
    /// Bytes of the file consumed (whole lines).
    consumed: u64,
    /// A line that straddles two reads of the buffer.
    scratch: Vec<u8>,
}

/// One parsed line: (time ns, frame, kind), or what was wrong with it.
type LineResult = Result<(u64, RawFrame, FrameKind), ParseError>;

impl<R: Read> CandumpReader<R> {
    /// Reads the log from `r` (unbuffered: this reader buffers); `file` names it in errors.
    pub fn new(r: R, file: String) -> Self {
        CandumpReader {
            r: BufReader::with_capacity(BUFFER, r),
            file,
            line: 0,
            consumed: 0,
            scratch: Vec::new(),
        }
    }

    fn line_error(&self, problem: String) -> TraceError {
        TraceError::Line {
            file: self.file.clone(),
            line: self.line,
            problem,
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

#[inline]
fn hex(b: u8) -> Option<u32> {
    match b {
        b'0'..=b'9' => Some(u32::from(b - b'0')),
        b'a'..=b'f' => Some(u32::from(b - b'a' + 10)),
        b'A'..=b'F' => Some(u32::from(b - b'A' + 10)),
        _ => None,
    }
}

/// Decimal digits to a number; None when not all digits, empty, or out of range.
#[inline]
fn decimal(s: &[u8]) -> Option<u64> {
    if s.is_empty() {
        return None;
    }
    let mut v: u64 = 0;
    for &b in s {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
    }
    Some(v)
}

/// The fast path: `(S.UUUUUU) IFACE ID#HEX` with single spaces, a 3-digit id up to 0x7FF or an
/// 8-digit id up to 0x1FFFFFFF, 0 to 8 data bytes, nothing after. Returns the time in us and
/// the frame; None for any other line (the crate's reader then decides).
fn fast(line: &[u8]) -> Option<(u64, RawFrame)> {
    let rest = line.strip_prefix(b"(")?;
    let close = rest.iter().position(|&b| b == b')')?;
    let (ts, rest) = rest.split_at(close);
    let dot = ts.iter().position(|&b| b == b'.')?;
    let (sec, frac) = (&ts[..dot], &ts[dot + 1..]);
    if frac.len() != 6 {
        return None;
    }
    let t_us = decimal(sec)?
        .checked_mul(1_000_000)?
        .checked_add(decimal(frac)?)?;
    let rest = rest.strip_prefix(b") ")?;
    let sp = rest.iter().position(|&b| b == b' ')?;
    if sp == 0 || !rest[..sp].iter().all(|b| (0x21..=0x7E).contains(b)) {
        return None; // empty or not plain ASCII: the crate's reader decides
    }
    let frame = &rest[sp + 1..];
    let hash = frame.iter().position(|&b| b == b'#')?;
    let (id_text, data) = (&frame[..hash], &frame[hash + 1..]);
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => return None,
    };
    let mut id: u32 = 0;
    for &b in id_text {
        id = (id << 4) | hex(b)?;
    }
    if id > if extended { 0x1FFF_FFFF } else { 0x7FF } {
        return None; // error flag, out of range: the crate's reader decides
    }
    if data.len() % 2 != 0 || data.len() > 16 {
        return None;
    }
    let mut d = [0u8; 8];
    for (k, pair) in data.chunks_exact(2).enumerate() {
        d[k] = ((hex(pair[0])? << 4) | hex(pair[1])?) as u8;
    }
    Some((
        t_us,
        RawFrame {
            id,
            extended,
            len: (data.len() / 2) as u8,
            data: d,
        },
    ))
}

/// Any line through the `socketcan` crate's reader: time in us, frame and kind.
fn slow(line: &[u8]) -> Result<(u64, RawFrame, FrameKind), ParseError> {
    // with its line end, as the crate reads it from a file (an empty line is then a line)
    let mut r = Reader::from_reader(line.chain(&b"\n"[..]));
    let rec = r.next_record()?.ok_or(ParseError::UnexpectedEndOfLine)?;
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
    Ok((rec.t_us, frame, kind))
}

/// One line (without `\n`) parsed: the fast path, else the crate's reader.
fn parse(line: &[u8]) -> Result<(u64, RawFrame, FrameKind), ParseError> {
    match fast(line) {
        Some((t, f)) => Ok((t, f, FrameKind::Data)),
        None => slow(line),
    }
}

impl<R: Read> CandumpReader<R> {
    /// The next line's parse (None at the end of the file).
    fn next_line(&mut self) -> Result<Option<LineResult>, TraceError> {
        self.scratch.clear();
        loop {
            let buf = match self.r.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(super::io_error(&self.file, e)),
            };
            if buf.is_empty() {
                // the end: a last line without `\n`
                if self.scratch.is_empty() {
                    return Ok(None);
                }
                return Ok(Some(parse(&self.scratch)));
            }
            match memchr(buf) {
                Some(n) if self.scratch.is_empty() => {
                    if n >= MAX_LINE {
                        return Err(self.line_error(format!(
                            "line longer than {MAX_LINE} bytes (not a candump log line)"
                        )));
                    }
                    let parsed = parse(&buf[..n]);
                    self.r.consume(n + 1);
                    self.consumed += n as u64 + 1;
                    return Ok(Some(parsed));
                }
                Some(n) => {
                    self.scratch.extend_from_slice(&buf[..n]);
                    self.r.consume(n + 1);
                    self.consumed += n as u64 + 1;
                    if self.scratch.len() >= MAX_LINE {
                        return Err(self.line_error(format!(
                            "line longer than {MAX_LINE} bytes (not a candump log line)"
                        )));
                    }
                    return Ok(Some(parse(&self.scratch)));
                }
                None => {
                    let n = buf.len();
                    self.scratch.extend_from_slice(buf);
                    self.r.consume(n);
                    self.consumed += n as u64;
                    if self.scratch.len() >= MAX_LINE {
                        return Err(self.line_error(format!(
                            "line longer than {MAX_LINE} bytes (not a candump log line)"
                        )));
                    }
                }
            }
        }
    }
}

#[inline]
fn memchr(b: &[u8]) -> Option<usize> {
    memchr::memchr(b'\n', b)
}

impl<R: Read> TraceSource for CandumpReader<R> {
    fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError> {
        self.line += 1;
        let (t_us, frame, kind) = match self.next_line()? {
            None => return Ok(None),
            Some(Ok(r)) => r,
            // the crate's reader reads the line from memory: its only I/O error is text that
            // is not UTF-8
            Some(Err(ParseError::Io(e))) => {
                return Err(self.line_error(format!("not a text line ({e})")))
            }
            Some(Err(e)) => return Err(self.line_error(problem(&e))),
        };
        let time_ns = t_us
            .checked_mul(1000)
            .ok_or_else(|| self.line_error(format!("timestamp {t_us} us out of range")))?;
        Ok(Some(TraceRecord {
            time_ns,
            frame,
            kind,
        }))
    }

    fn bytes_read(&self) -> u64 {
        self.consumed
    }

    fn time_origin(&self) -> String {
        "candump log times (absolute, microseconds since the Unix epoch)".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// What the crate's reader alone makes of a line (the reference).
    fn reference(line: &str) -> Option<(u64, RawFrame, FrameKind)> {
        slow(line.as_bytes()).ok()
    }

    fn all(text: &[u8]) -> (Vec<TraceRecord>, Option<TraceError>) {
        let mut r = CandumpReader::new(text, "t.log".into());
        let mut v = Vec::new();
        loop {
            match r.next_record() {
                Ok(Some(x)) => v.push(x),
                Ok(None) => return (v, None),
                Err(e) => return (v, Some(e)),
            }
        }
    }

    #[test]
    fn frames_of_every_kind_as_the_crate_reads_them() {
        let text = "(1469439874.299591) can1 080#\n\
(1469439874.299654) can1 701#7F\n\
(1469439874.300000) can0 12345678#DEADBEEF01020304\n\
(1469439874.300001) can0 123#R\n\
(1469439874.300002) can0 123#R5\n\
(1469439874.300003) can0 20000004#0004000000000000\n\
(1469439874.300004) can0 123##1AABB\n\
(1469439874.300005) can0 1a2#aAbB R\n\
(1469439874.300006) can0 7FF#0102";
        let (v, e) = all(text.as_bytes());
        assert!(e.is_none(), "{e:?}");
        let kinds: Vec<_> = v.iter().map(|r| r.kind).collect();
        use FrameKind::*;
        assert_eq!(
            kinds,
            [Data, Data, Data, Remote, Remote, Error, Fd, Data, Data]
        );
        assert_eq!(v[0].time_ns, 1_469_439_874_299_591_000);
        assert_eq!((v[1].frame.id, v[1].frame.bytes()), (0x701, &[0x7F][..]));
        assert_eq!(
            (v[2].frame.id, v[2].frame.extended, v[2].frame.len),
            (0x1234_5678, true, 8)
        );
        assert_eq!(v[4].frame.len, 5);
        assert_eq!((v[5].frame.id, v[5].frame.extended), (4, true));
        assert_eq!(
            (v[7].frame.id, v[7].frame.bytes()),
            (0x1A2, &[0xAA, 0xBB][..])
        );
        // each line as the crate alone reads it
        for (line, rec) in text.lines().zip(&v) {
            let (t, f, k) = reference(line).expect("crate reads it");
            assert_eq!(
                (t * 1000, f, k),
                (rec.time_ns, rec.frame, rec.kind),
                "{line}"
            );
        }
    }

    #[test]
    fn bad_lines_name_their_line_and_keep_what_came_before() {
        for (bad, what) in [
            ("(1.000002) can0 800#01", "invalid CAN frame"),
            ("(1.00002) can0 100#01", "invalid timestamp"),
            ("(1.000002) can0", "unexpected end of line"),
            ("", "invalid timestamp"),
            ("(1.000002) can0 100#010", "invalid CAN frame"),
            ("(1.000002) can0 100#01 X", "invalid frame direction"),
        ] {
            let text = format!("(1.000001) can0 100#01\n{bad}\n(1.000003) can0 100#02\n");
            let (v, e) = all(text.as_bytes());
            assert_eq!(v.len(), 1, "{bad}");
            let e = e.expect("error").to_string();
            assert!(
                e.contains("t.log: line 2") && e.contains(what),
                "{bad}: {e}"
            );
        }
        // a line without an end longer than the limit: an error, not a buffer that grows
        let mut text = b"(1.000001) can0 100#01\n".to_vec();
        text.extend(std::iter::repeat_n(b'x', 3 * MAX_LINE));
        let (v, e) = all(&text);
        assert_eq!(v.len(), 1);
        assert!(e.expect("long").to_string().contains("line 2"));
    }

    #[test]
    fn lines_across_buffer_reads_and_crlf() {
        // a reader that hands out 7 bytes at a time
        struct Drip<'a>(&'a [u8]);
        impl Read for Drip<'_> {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.len().min(7).min(b.len());
                b[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let text = b"(1.000001) can0 100#0102030405060708\r\n(2.000000) vcan10 1FFFFFFF#\n";
        let mut r = CandumpReader::new(Drip(text), "d.log".into());
        let a = r.next_record().expect("1").expect("some");
        let b = r.next_record().expect("2").expect("some");
        assert!(r.next_record().expect("end").is_none());
        assert_eq!((a.time_ns, a.frame.len), (1_000_001_000, 8));
        assert_eq!(
            (b.frame.id, b.frame.extended, b.frame.len),
            (0x1FFF_FFFF, true, 0)
        );
        assert_eq!(r.bytes_read(), text.len() as u64);
    }

    fn line_strategy() -> impl Strategy<Value = String> {
        let ts = prop_oneof![
            (0u64..2_000_000_000, 0u32..1_000_000).prop_map(|(s, u)| format!("({s}.{u:06})")),
            "\\(\\+?[0-9]{0,21}\\.\\+?[0-9]{4,7}\\)",
            "[( ]?[0-9.]{0,12}\\)?",
        ];
        let iface = prop_oneof![Just("can0".to_string()), "[a-z0-9]{0,6}"];
        let id = prop_oneof![
            "[0-7][0-9A-Fa-f]{2}",
            "[0-9A-Fa-f]{3}",
            "[0-9A-Fa-f]{8}",
            "[01][0-9A-Fa-f]{7}",
            "\\+?[0-9A-Fa-f]{1,9}",
        ];
        let data = prop_oneof![
            "([0-9A-Fa-f]{2}){0,8}",
            "[0-9A-Fa-fgxR#._ ]{0,18}",
            "R[0-9A-F]?",
            "#[0-9A-F]([0-9A-F]{2}){0,12}",
        ];
        let tail = prop_oneof![
            Just(String::new()),
            Just(" R".into()),
            Just(" T".into()),
            " ?[ a-z]{0,3}"
        ];
        let sep = prop_oneof![Just(" ".to_string()), Just("  ".into()), Just("\t".into())];
        (ts, sep, iface, Just(" "), id, data, tail)
            .prop_map(|(ts, s, i, s2, id, d, t)| format!("{ts}{s}{i}{s2}{id}#{d}{t}"))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// The fast path accepts only lines the crate reads, and reads them the same way.
        #[test]
        fn fast_path_agrees_with_socketcan(line in line_strategy()) {
            if let Some((t, f)) = fast(line.as_bytes()) {
                let want = reference(&line);
                prop_assert_eq!(Some((t, f, FrameKind::Data)), want, "{}", line);
            }
            // and the whole reader (fast path or not) gives the crate's answer
            let (v, e) = all(format!("{line}\n").as_bytes());
            match reference(&line) {
                Some((t, f, k)) => {
                    if let Some(ns) = t.checked_mul(1000) {
                        prop_assert!(e.is_none(), "{}: {:?}", line, e);
                        prop_assert_eq!((v[0].time_ns, v[0].frame, v[0].kind), (ns, f, k));
                    }
                }
                None => prop_assert!(v.is_empty() && e.is_some(), "{}", line),
            }
        }
    }
}
