//! CAN traces written by other tools, read as a stream of timestamped frames (issue 16 item 1):
//! candump `-l` logs ([`candump`], through the `socketcan` crate's `dump` reader), Vector ASC
//! ([`asc`]) and BLF ([`blf`]), PEAK TRC ([`trc`]). No sockets, no files held whole in memory:
//! every reader streams (a BLF log container, at most a few hundred kB decompressed, is the
//! largest unit held).
//!
//! # Timestamps
//! Every frame's time is absolute, in ns since the Unix epoch:
//! - candump: the log's own (absolute, microseconds);
//! - ASC: the `Begin Triggerblock` date (else the `date` line) plus the event's time (relative
//!   to the measurement start; `timestamps relative` = each time is the delta to the previous
//!   event); ASC dates carry no time zone and are read as UTC (python-can writes local time:
//!   write with `TZ=UTC`, or give the origin with `time_origin_ns`);
//! - BLF: the header's measurement start (`SYSTEMTIME`, read as UTC as python-can writes it)
//!   plus each object's offset (10 us or 1 ns units by its flags);
//! - TRC: `$STARTTIME` (days since 1899-12-30, versions 1.1 to 2.1) plus the message's time
//!   offset (ms); version 1.0 has no start time: the origin is `time_origin_ns`, else 0 (the
//!   Unix epoch), said in [`TraceSource::time_origin`].
//!
//! A caller-given `time_origin_ns` replaces the header's start for ASC, BLF and TRC.
//!
//! # Errors
//! A line (text formats) or a byte offset (BLF) that cannot be decoded is an error naming it;
//! the frames before it have been handed out. A file that is not a trace of the format at all
//! (no header, wrong magic) is [`TraceError::NotATrace`].

pub mod asc;
pub mod blf;
pub mod candump;
pub mod trc;

use crate::can::RawFrame;
use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

/// What a trace record is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// A classic data frame.
    Data,
    /// A remote (RTR) frame; `frame.len` is its DLC, no data.
    Remote,
    /// An error frame (`frame` holds what the trace gives: SocketCAN's error class bytes for
    /// candump, the id and data for BLF, nothing for ASC).
    Error,
    /// A CAN FD frame: not supported by the rig's classic-CAN DBC, counted and not kept
    /// (`frame` has its identifier, no data).
    Fd,
}

/// One frame of a trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceRecord {
    /// Absolute time, ns since the Unix epoch.
    pub time_ns: u64,
    pub frame: RawFrame,
    pub kind: FrameKind,
}

/// The trace formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraceFormat {
    Candump,
    Asc,
    Blf,
    Trc,
}

impl TraceFormat {
    pub fn name(self) -> &'static str {
        match self {
            TraceFormat::Candump => "candump",
            TraceFormat::Asc => "asc",
            TraceFormat::Blf => "blf",
            TraceFormat::Trc => "trc",
        }
    }
}

/// Errors of reading a trace.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: not a {format} trace: {problem}")]
    NotATrace {
        file: String,
        format: &'static str,
        problem: String,
    },
    #[error("{file}: line {line}: {problem}")]
    Line {
        file: String,
        line: u64,
        problem: String,
    },
    #[error("{file}: byte offset {offset}: {problem}")]
    Offset {
        file: String,
        offset: u64,
        problem: String,
    },
}

impl TraceError {
    /// True for a file that is not a trace at all (nothing decoded).
    pub fn is_not_a_trace(&self) -> bool {
        matches!(self, TraceError::NotATrace { .. })
    }
}

/// A streaming trace reader.
pub trait TraceSource {
    /// The next frame, `None` at the end.
    fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError>;
    /// Bytes of the file consumed so far (for progress).
    fn bytes_read(&self) -> u64;
    /// How the absolute times were made (for the recording's metadata).
    fn time_origin(&self) -> String;
    /// Records of the trace that are not CAN frames (ASC/TRC events, BLF objects of other
    /// types), skipped.
    fn other_records(&self) -> u64 {
        0
    }
}

/// A reader that counts the bytes read through it (for progress).
pub struct Counting<R> {
    inner: R,
    count: u64,
}

impl<R> Counting<R> {
    pub fn new(inner: R) -> Self {
        Counting { inner, count: 0 }
    }
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count += n as u64;
        Ok(n)
    }
}

pub(crate) fn io_error(file: &str, source: std::io::Error) -> TraceError {
    TraceError::Io {
        file: file.to_string(),
        source,
    }
}

/// The format of `path` from its first bytes (`LOGG` magic: BLF; a first non-comment line
/// starting `(`: candump; `date`/`base`/`Begin Triggerblock`: ASC; `;`: TRC), else from its
/// extension.
pub fn detect(path: &Path) -> Result<TraceFormat, TraceError> {
    let file = path.display().to_string();
    let mut f = File::open(path).map_err(|e| io_error(&file, e))?;
    let mut head = vec![0u8; 4096];
    let mut n = 0;
    while n < head.len() {
        let k = f.read(&mut head[n..]).map_err(|e| io_error(&file, e))?;
        if k == 0 {
            break;
        }
        n += k;
    }
    head.truncate(n);
    if head.starts_with(b"LOGG") {
        return Ok(TraceFormat::Blf);
    }
    let text = String::from_utf8_lossy(&head);
    let text = text.trim_start_matches('\u{feff}');
    for line in text.lines() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        if l.starts_with('(') {
            return Ok(TraceFormat::Candump);
        }
        if l.starts_with(';') {
            return Ok(TraceFormat::Trc);
        }
        let lower = l.to_ascii_lowercase();
        if lower.starts_with("date ")
            || lower.starts_with("base ")
            || lower.starts_with("begin triggerblock")
            || l.starts_with("//")
        {
            return Ok(TraceFormat::Asc);
        }
        break;
    }
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .as_deref()
    {
        Some("blf") => Ok(TraceFormat::Blf),
        Some("asc") => Ok(TraceFormat::Asc),
        Some("trc") => Ok(TraceFormat::Trc),
        Some("log") => Ok(TraceFormat::Candump),
        _ => Err(TraceError::NotATrace {
            file,
            format: "candump, ASC, BLF or TRC",
            problem:
                "neither its first bytes nor its extension name a trace format (give --format)"
                    .into(),
        }),
    }
}

/// Opens `path` as a trace of `format`; `time_origin_ns` replaces the header's start time of
/// the relative formats (ASC, BLF, TRC).
pub fn open(
    path: &Path,
    format: TraceFormat,
    time_origin_ns: Option<u64>,
) -> Result<Box<dyn TraceSource>, TraceError> {
    let file = path.display().to_string();
    let f = File::open(path).map_err(|e| io_error(&file, e))?;
    let buffered = |f: File| BufReader::with_capacity(256 * 1024, Counting { inner: f, count: 0 });
    Ok(match format {
        TraceFormat::Candump => Box::new(candump::CandumpReader::new(f, file)),
        TraceFormat::Asc => Box::new(asc::AscReader::new(buffered(f), file, time_origin_ns)?),
        TraceFormat::Trc => Box::new(trc::TrcReader::new(buffered(f), file, time_origin_ns)?),
        TraceFormat::Blf => Box::new(blf::BlfReader::new(buffered(f), file, time_origin_ns)?),
    })
}

/// Bytes consumed of a counting buffered reader (read minus still buffered).
pub(crate) fn consumed<R: Read>(r: &BufReader<Counting<R>>) -> u64 {
    r.get_ref().count - r.buffer().len() as u64
}

/// Reads one line (without its end) into `buf`; false at the end of the file. Not UTF-8 is
/// replaced, not an error (the parsers then report what they cannot read).
pub(crate) fn read_line<R: BufRead>(r: &mut R, buf: &mut Vec<u8>) -> std::io::Result<bool> {
    buf.clear();
    let n = r.read_until(b'\n', buf)?;
    if n == 0 {
        return Ok(false);
    }
    while buf.last().is_some_and(|&b| b == b'\n' || b == b'\r') {
        buf.pop();
    }
    Ok(true)
}

/// Unix ns of a civil UTC date and time (None when out of range or before 1970).
pub(crate) fn civil_ns(
    year: i32,
    month: u32,
    day: u32,
    hour: u32,
    min: u32,
    sec: u32,
    nanos: u32,
) -> Option<u64> {
    let d = chrono::NaiveDate::from_ymd_opt(year, month, day)?;
    let t = d.and_hms_nano_opt(hour, min, sec, nanos)?;
    let ns = t.and_utc().timestamp_nanos_opt()?;
    u64::try_from(ns).ok()
}

/// Parses hex bytes separated by spaces (`01 A2 ...`), at most 8 kept; None on a bad token.
pub(crate) fn hex_byte(s: &str) -> Option<u8> {
    if s.is_empty() || s.len() > 2 {
        return None;
    }
    u8::from_str_radix(s, 16).ok()
}

/// Seconds (decimal text, e.g. `12.345678`) to ns, exactly for up to 9 decimals.
pub(crate) fn decimal_to_ns(s: &str, unit_ns: u64) -> Option<u64> {
    let (int, frac) = match s.split_once('.') {
        Some((i, f)) => (i, f),
        None => (s, ""),
    };
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let i: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    if !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    // unit_ns per unit: fraction digits scaled exactly
    let mut f_ns: u64 = 0;
    let mut scale = unit_ns;
    for b in frac.bytes() {
        scale /= 10;
        if scale == 0 {
            break; // beyond ns resolution
        }
        f_ns += u64::from(b - b'0') * scale;
    }
    i.checked_mul(unit_ns)?.checked_add(f_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimals_to_ns_exactly() {
        assert_eq!(
            decimal_to_ns("1.000001", 1_000_000_000),
            Some(1_000_001_000)
        );
        assert_eq!(decimal_to_ns("0.5", 1_000_000), Some(500_000));
        assert_eq!(decimal_to_ns("12", 1_000_000), Some(12_000_000));
        assert_eq!(decimal_to_ns("1.2.3", 1_000_000), None);
        assert_eq!(decimal_to_ns("-1", 1_000_000), None);
        assert_eq!(decimal_to_ns("", 1_000_000), None);
    }

    #[test]
    fn civil_dates() {
        assert_eq!(civil_ns(1970, 1, 1, 0, 0, 0, 0), Some(0));
        assert_eq!(
            civil_ns(2026, 12, 17, 3, 29, 25, 123_000_000),
            Some(1_797_478_165_123_000_000)
        );
        assert_eq!(civil_ns(2026, 2, 30, 0, 0, 0, 0), None);
    }
}

#[cfg(test)]
mod reader_tests {
    use super::*;
    use std::io::Cursor;

    fn all(mut src: Box<dyn TraceSource>) -> (Vec<TraceRecord>, Option<TraceError>) {
        let mut v = Vec::new();
        loop {
            match src.next_record() {
                Ok(Some(r)) => v.push(r),
                Ok(None) => return (v, None),
                Err(e) => return (v, Some(e)),
            }
        }
    }

    fn buffered(text: &str) -> BufReader<Counting<Cursor<Vec<u8>>>> {
        BufReader::new(Counting::new(Cursor::new(text.as_bytes().to_vec())))
    }

    const T0: u64 = 1_797_478_165_000_000_000; // Thu Dec 17 03:29:25 2026 UTC

    #[test]
    fn asc_relative_decimal_fd_and_error_lines() {
        let text = "date Thu Dec 17 03:29:25.000 2026\nbase dec  timestamps relative\n\
no internal events logged\n// version 13.0.0\nBegin Triggerblock Thu Dec 17 03:29:25.000 2026\n\
   0.000000 Start of measurement\n   0.001000 1  256             Rx   d 2 1 255  Length = 1 BitCount = 2 ID = 256\n\
   0.000500 1  ErrorFrame\n   0.000500 CANFD   1 Rx        100                                   1 0 8  8 01 02 03 04 05 06 07 08\n\
   0.001000 2  4660x           Tx   r 4\n   0.000010 1  Statistic: D 0 R 0\nEnd TriggerBlock\n";
        let src = asc::AscReader::new(buffered(text), "t.asc".into(), None).expect("header");
        let (v, e) = all(Box::new(src));
        assert!(e.is_none(), "{e:?}");
        assert_eq!(v.len(), 4);
        assert_eq!(v[0].time_ns, T0 + 1_000_000);
        assert_eq!(
            (v[0].frame.id, v[0].frame.len, v[0].frame.bytes()),
            (256, 2, &[1u8, 255][..])
        );
        assert_eq!(
            (v[1].kind, v[1].time_ns),
            (FrameKind::Error, T0 + 1_500_000)
        );
        assert_eq!(v[2].kind, FrameKind::Fd);
        assert_eq!(
            (
                v[3].kind,
                v[3].frame.id,
                v[3].frame.extended,
                v[3].frame.len
            ),
            (FrameKind::Remote, 4660, true, 4)
        );
        assert_eq!(v[3].time_ns, T0 + 3_000_000);
        // a broken frame line names its line
        let bad = text.replace("d 2 1 255", "d 2 1 2x5");
        let src = asc::AscReader::new(buffered(&bad), "t.asc".into(), None).expect("header");
        let (v, e) = all(Box::new(src));
        assert!(v.is_empty());
        let e = e.expect("error").to_string();
        assert!(
            e.contains("t.asc: line 7") && e.contains("data byte 2"),
            "{e}"
        );
        // not ASC
        assert!(asc::AscReader::new(buffered("hello\n"), "x".into(), None)
            .err()
            .is_some_and(|e| e.is_not_a_trace()));
    }

    #[test]
    fn trc_versions_1_1_and_1_3() {
        let days = 25_569.0 + T0 as f64 / 1e9 / 86_400.0;
        let v11 = format!(";$FILEVERSION=1.1\n;$STARTTIME={days}\n;\n     1)         1.5  Rx         0100  8  00 11 22 33 44 55 66 77\n     2)         2.0  Warng  FFFFFFFF  4  00 00 00 08  BUSHEAVY\n     3)         3.0  Rx     00012345  2  AB CD\n");
        let (v, e) = all(Box::new(
            trc::TrcReader::new(buffered(&v11), "a.trc".into(), None).expect("h"),
        ));
        assert!(e.is_none(), "{e:?}");
        assert_eq!(v.len(), 2);
        assert_eq!(
            (v[0].frame.id, v[0].frame.extended, v[0].frame.len),
            (0x100, false, 8)
        );
        assert!(
            v[0].time_ns.abs_diff(T0 + 1_500_000) <= 1000,
            "{}",
            v[0].time_ns
        );
        assert_eq!(
            (v[1].frame.id, v[1].frame.extended, v[1].frame.bytes()),
            (0x12345, true, &[0xAB, 0xCD][..])
        );
        let v13 = format!(";$FILEVERSION=1.3\n;$STARTTIME={days}\n     1)         1.250 1  Rx         0101 -  2    0A 0B\n     2)         1.5 1  Tx         0102 -  3    RTR\n");
        let (v, e) = all(Box::new(
            trc::TrcReader::new(buffered(&v13), "b.trc".into(), None).expect("h"),
        ));
        assert!(e.is_none(), "{e:?}");
        assert_eq!(
            (v[0].frame.id, v[0].frame.bytes()),
            (0x101, &[10u8, 11][..])
        );
        assert_eq!((v[1].kind, v[1].frame.len), (FrameKind::Remote, 3));
        // 2.0 with an error line, an FD frame and a broken line
        let v20 = format!(";$FILEVERSION=2.0\n;$STARTTIME={days}\n;$COLUMNS=N,O,T,I,d,l,D\n      1         0.100 DT     0100 Rx 1  FF\n      2         0.200 ER     0000 Rx 0\n      3         0.300 FD     0100 Rx 12 00 01 02 03 04 05 06 07 08 09 0A 0B\n      4         0.400 DT     0100 Rx 2  FF\n");
        let (v, e) = all(Box::new(
            trc::TrcReader::new(buffered(&v20), "c.trc".into(), None).expect("h"),
        ));
        assert_eq!(
            v.iter().map(|r| r.kind).collect::<Vec<_>>(),
            [FrameKind::Data, FrameKind::Error, FrameKind::Fd]
        );
        let e = e.expect("broken line").to_string();
        assert!(
            e.contains("c.trc: line 7") && e.contains("data byte 2"),
            "{e}"
        );
        assert!(
            trc::TrcReader::new(buffered(";$FILEVERSION=3.0\n"), "d".into(), None)
                .err()
                .is_some_and(|e| e.is_not_a_trace())
        );
    }

    #[test]
    fn blf_errors_name_the_byte_offset() {
        // header only, then a container whose zlib stream is garbage
        let mut b = vec![0u8; 144];
        b[..4].copy_from_slice(b"LOGG");
        b[4..8].copy_from_slice(&144u32.to_le_bytes());
        let mut obj = Vec::new();
        obj.extend_from_slice(b"LOBJ");
        obj.extend_from_slice(&16u16.to_le_bytes());
        obj.extend_from_slice(&1u16.to_le_bytes());
        obj.extend_from_slice(&(32u32 + 8).to_le_bytes());
        obj.extend_from_slice(&10u32.to_le_bytes());
        obj.extend_from_slice(&2u16.to_le_bytes()); // zlib
        obj.extend_from_slice(&[0; 6]);
        obj.extend_from_slice(&100u32.to_le_bytes());
        obj.extend_from_slice(&[0; 4]);
        obj.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        b.extend_from_slice(&obj);
        let src =
            blf::BlfReader::new(buffered_bytes(b.clone()), "x.blf".into(), None).expect("header");
        let (v, e) = all(Box::new(src));
        assert!(v.is_empty());
        let e = e.expect("zlib").to_string();
        assert!(
            e.contains("x.blf: byte offset 144") && e.contains("zlib"),
            "{e}"
        );
        // cut inside the object
        let cut = b[..150].to_vec();
        let (_, e) = all(Box::new(
            blf::BlfReader::new(buffered_bytes(cut), "y.blf".into(), None).expect("h"),
        ));
        assert!(e
            .expect("cut")
            .to_string()
            .contains("y.blf: byte offset 144"));
        assert!(
            blf::BlfReader::new(buffered_bytes(b"LOGX".to_vec()), "z".into(), None)
                .err()
                .is_some_and(|e| e.is_not_a_trace())
        );
    }

    fn buffered_bytes(b: Vec<u8>) -> BufReader<Counting<Cursor<Vec<u8>>>> {
        BufReader::new(Counting::new(Cursor::new(b)))
    }
}
