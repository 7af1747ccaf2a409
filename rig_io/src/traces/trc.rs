//! PEAK TRC traces (PCAN-View, PCAN-Explorer, python-can's `TRCWriter`): file versions 1.0,
//! 1.1, 1.3, 2.0 and 2.1 (python-can writes 1.0 and 2.1 and reads all five; 1.2 is not
//! documented by PEAK and not read). Written by hand: no Rust crate reads TRC.
//!
//! Read: `;$FILEVERSION`, `;$STARTTIME` (days since 1899-12-30, a fraction of a day), and for
//! 2.x `;$COLUMNS`; message lines by version: 1.0 `N) OFFSET_MS ID DLC BYTES`, 1.1 `N) OFFSET_MS
//! Rx|Tx ID DLC BYTES`, 1.3 `N) OFFSET_MS BUS Rx|Tx ID - DLC BYTES`, 2.x by its columns (types
//! `DT` data, `RR` remote, `ER` error, `FD`/`FB`/`FE`/`BI` CAN FD: counted, not kept; other
//! types skipped and counted). Identifiers of more than 4 hex digits are 29-bit (as PEAK and
//! python-can write them).

use super::{
    consumed, decimal_to_ns, read_line, Counting, FrameKind, TraceError, TraceRecord, TraceSource,
};
use crate::can::RawFrame;
use std::io::{BufReader, Read};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Version {
    V1_0,
    V1_1,
    V1_3,
    V2,
}

/// Column positions of a 2.x file.
#[derive(Debug, Clone, Default)]
struct Columns {
    o: Option<usize>,
    t: Option<usize>,
    i: Option<usize>,
    l_dlc: Option<usize>,
    l_len: Option<usize>,
    d: Option<usize>,
}

/// A PEAK TRC trace.
pub struct TrcReader<R: Read> {
    r: BufReader<Counting<R>>,
    file: String,
    line: u64,
    buf: Vec<u8>,
    version: Version,
    cols: Columns,
    origin_ns: u64,
    origin_what: String,
    other: u64,
    pending: Option<Vec<u8>>,
}

/// `$STARTTIME` (days since 1899-12-30 00:00 UTC) -> Unix ns.
fn start_time_ns(s: &str) -> Option<u64> {
    let days: f64 = s.trim().parse().ok()?;
    if !(days.is_finite() && days >= 25_569.0) {
        return None; // before the Unix epoch
    }
    // 25569 days from 1899-12-30 to 1970-01-01; ms resolution is what the writers keep
    let s = (days - 25_569.0) * 86_400.0;
    Some((s * 1e6).round() as u64 * 1000)
}

impl<R: Read> TrcReader<R> {
    /// Reads the header; `time_origin_ns` replaces `$STARTTIME` (and gives version 1.0 files
    /// their origin).
    pub fn new(
        mut r: BufReader<Counting<R>>,
        file: String,
        time_origin_ns: Option<u64>,
    ) -> Result<Self, TraceError> {
        let mut buf = Vec::new();
        let mut line = 0u64;
        let mut version = None;
        let mut start = None;
        let mut columns: Option<Vec<String>> = None;
        let mut pending = None;
        let mut saw_comment = false;
        let not = |problem: String| TraceError::NotATrace {
            file: file.clone(),
            format: "PEAK TRC",
            problem,
        };
        loop {
            if !read_line(&mut r, &mut buf).map_err(|e| super::io_error(&file, e))? {
                break;
            }
            line += 1;
            let text = String::from_utf8_lossy(&buf);
            let l = text.trim().trim_start_matches('\u{feff}');
            if l.is_empty() {
                continue;
            }
            if let Some(c) = l.strip_prefix(';') {
                saw_comment = true;
                if let Some(v) = c.strip_prefix("$FILEVERSION=") {
                    version = Some(match v.trim() {
                        "1.1" => Version::V1_1,
                        "1.3" => Version::V1_3,
                        "2.0" | "2.1" => Version::V2,
                        "1.0" => Version::V1_0,
                        other => {
                            return Err(not(format!(
                                "line {line}: file version {other}: versions 1.0, 1.1, 1.3, 2.0 and 2.1 are read"
                            )))
                        }
                    });
                } else if let Some(v) = c.strip_prefix("$STARTTIME=") {
                    start = start_time_ns(v);
                    if start.is_none() {
                        return Err(TraceError::Line {
                            file: file.clone(),
                            line,
                            problem: format!(
                                "$STARTTIME={v}: expected days since 1899-12-30 (after 1970)"
                            ),
                        });
                    }
                } else if let Some(v) = c.strip_prefix("$COLUMNS=") {
                    columns = Some(v.trim().split(',').map(|s| s.trim().to_string()).collect());
                }
                continue;
            }
            pending = Some(buf.clone());
            line -= 1;
            break;
        }
        if !saw_comment {
            return Err(not(
                "no TRC header (`;` comment lines, `;$FILEVERSION=...`)".into(),
            ));
        }
        let version = version.unwrap_or(Version::V1_0);
        let mut cols = Columns::default();
        if version == Version::V2 {
            let c = columns.ok_or_else(|| not("version 2.x without `;$COLUMNS=`".into()))?;
            let at = |n: &str| c.iter().position(|x| x == n);
            cols = Columns {
                o: at("O"),
                t: at("T"),
                i: at("I"),
                l_dlc: at("L"),
                l_len: at("l"),
                d: at("D"),
            };
            if cols.o.is_none()
                || cols.t.is_none()
                || cols.i.is_none()
                || cols.d.is_none()
                || (cols.l_dlc.is_none() && cols.l_len.is_none())
            {
                return Err(not(format!(
                    "$COLUMNS={}: needs O, T, I, L (or l) and D",
                    c.join(",")
                )));
            }
        }
        let (origin_ns, origin_what) = match (time_origin_ns, start) {
            (Some(t), _) => (t, "the given time origin plus the TRC time offsets".to_string()),
            (None, Some(t)) => (t, "the TRC $STARTTIME plus the message time offsets".into()),
            (None, None) => (
                0,
                "no start time in the TRC file (version 1.0): the time offsets from the Unix epoch (give --time-origin)".into(),
            ),
        };
        Ok(TrcReader {
            r,
            file,
            line,
            buf,
            version,
            cols,
            origin_ns,
            origin_what,
            other: 0,
            pending,
        })
    }

    fn err(&self, l: &str, what: &str) -> TraceError {
        TraceError::Line {
            file: self.file.clone(),
            line: self.line,
            problem: format!("`{}`: {what}", l.chars().take(80).collect::<String>()),
        }
    }

    fn parse(&mut self, l: &str) -> Result<Option<TraceRecord>, TraceError> {
        let f: Vec<&str> = l.split_ascii_whitespace().collect();
        // (offset, type, id, dlc, first data index)
        let (o, kind, id, dlc_s, data_at): (usize, FrameKind, usize, usize, usize) =
            match self.version {
                Version::V1_0 => {
                    if f.get(2) == Some(&"FFFFFFFF") {
                        self.other += 1;
                        return Ok(None);
                    }
                    let remote = f.get(4) == Some(&"RTR");
                    (
                        1,
                        if remote {
                            FrameKind::Remote
                        } else {
                            FrameKind::Data
                        },
                        2,
                        3,
                        4,
                    )
                }
                Version::V1_1 | Version::V1_3 => {
                    let (dir_at, id_at, dlc_at) = if self.version == Version::V1_1 {
                        (2, 3, 4)
                    } else {
                        (3, 4, 6)
                    };
                    match f.get(dir_at).copied() {
                        Some("Rx" | "Tx") => {}
                        Some(_) => {
                            self.other += 1; // Warng, Error, ... events
                            return Ok(None);
                        }
                        None => return Err(self.err(l, "too few fields")),
                    }
                    let remote = f.get(dlc_at + 1) == Some(&"RTR");
                    (
                        1,
                        if remote {
                            FrameKind::Remote
                        } else {
                            FrameKind::Data
                        },
                        id_at,
                        dlc_at,
                        dlc_at + 1,
                    )
                }
                Version::V2 => {
                    let c = &self.cols;
                    let t = c.t.and_then(|i| f.get(i)).copied().unwrap_or("");
                    let kind = match t {
                        "DT" => FrameKind::Data,
                        "RR" => FrameKind::Remote,
                        "ER" => FrameKind::Error,
                        "FD" | "FB" | "FE" | "BI" => FrameKind::Fd,
                        "" => return Err(self.err(l, "too few fields")),
                        _ => {
                            self.other += 1;
                            return Ok(None);
                        }
                    };
                    (
                        c.o.unwrap_or(1),
                        kind,
                        c.i.unwrap_or(0),
                        c.l_dlc.or(c.l_len).unwrap_or(0),
                        c.d.unwrap_or(0),
                    )
                }
            };
        let off = f
            .get(o)
            .and_then(|s| decimal_to_ns(s, 1_000_000))
            .ok_or_else(|| self.err(l, "expected the time offset in ms"))?;
        let time_ns = self.origin_ns.saturating_add(off);
        if kind == FrameKind::Error {
            return Ok(Some(TraceRecord {
                time_ns,
                frame: RawFrame::default(),
                kind,
            }));
        }
        let id_s = f.get(id).copied().unwrap_or("");
        let extended = id_s.len() > 4;
        let idv = u32::from_str_radix(id_s, 16)
            .ok()
            .filter(|&v| {
                if extended {
                    v < (1 << 29)
                } else {
                    v < (1 << 11)
                }
            })
            .ok_or_else(|| self.err(l, "bad identifier (hex)"))?;
        if kind == FrameKind::Fd {
            return Ok(Some(TraceRecord {
                time_ns,
                frame: RawFrame {
                    id: idv,
                    extended,
                    len: 0,
                    data: [0; 8],
                },
                kind,
            }));
        }
        let dlc = f
            .get(dlc_s)
            .and_then(|s| s.parse::<u8>().ok())
            .filter(|&d| d <= 8)
            .ok_or_else(|| self.err(l, "bad data length (0..=8)"))?;
        let mut frame = RawFrame {
            id: idv,
            extended,
            len: dlc,
            data: [0; 8],
        };
        if kind == FrameKind::Data {
            for i in 0..usize::from(dlc) {
                frame.data[i] = f
                    .get(data_at + i)
                    .and_then(|s| super::hex_byte(s))
                    .ok_or_else(|| {
                        self.err(l, &format!("data byte {} missing or not a hex byte", i + 1))
                    })?;
            }
        }
        Ok(Some(TraceRecord {
            time_ns,
            frame,
            kind,
        }))
    }
}

impl<R: Read> TraceSource for TrcReader<R> {
    fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError> {
        loop {
            let line = match self.pending.take() {
                Some(p) => p,
                None => {
                    let mut buf = std::mem::take(&mut self.buf);
                    let more = read_line(&mut self.r, &mut buf)
                        .map_err(|e| super::io_error(&self.file, e))?;
                    if !more {
                        self.buf = buf;
                        return Ok(None);
                    }
                    buf
                }
            };
            self.line += 1;
            let text = String::from_utf8_lossy(&line).into_owned();
            self.buf = line;
            let l = text.trim();
            if l.is_empty() || l.starts_with(';') {
                continue;
            }
            if let Some(r) = self.parse(l)? {
                return Ok(Some(r));
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        consumed(&self.r)
    }

    fn time_origin(&self) -> String {
        self.origin_what.clone()
    }

    fn other_records(&self) -> u64 {
        self.other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_time() {
        // 2026-12-17 03:29:25.123 UTC
        let days = 25_569.0 + 1_797_478_165.123 / 86_400.0;
        assert_eq!(
            start_time_ns(&format!("{days}")),
            Some(1_797_478_165_123_000_000)
        );
        assert_eq!(start_time_ns("x"), None);
    }
}
