//! Vector ASC (ASCII log) traces, as CANalyzer/CANoe and python-can's `ASCWriter` write them.
//! Written by hand: no maintained Rust crate reads ASC (the `blf_asc` crate is unmaintained and
//! undocumented).
//!
//! Read: the header (`date ...`, `base hex|dec  timestamps absolute|relative`, `Begin
//! Triggerblock DATE`), classic CAN frames `TIME CHANNEL ID[x] Rx|Tx d|r DLC BYTES...` (trailing
//! `Length = ...` fields ignored), `ErrorFrame` events, `CANFD` frames (counted, not kept); other
//! events (`Start of measurement`, statistics, comments) are skipped and counted. A line that
//! is neither is an error naming it.

use super::{
    civil_ns, consumed, decimal_to_ns, read_line, Counting, FrameKind, TraceError, TraceRecord,
    TraceSource,
};
use crate::can::RawFrame;
use std::io::{BufReader, Read};

/// A Vector ASC trace.
pub struct AscReader<R: Read> {
    r: BufReader<Counting<R>>,
    file: String,
    line: u64,
    buf: Vec<u8>,
    hex: bool,
    relative: bool,
    origin_ns: u64,
    origin_what: String,
    last_ns: u64,
    other: u64,
    pending: Option<Vec<u8>>,
}

fn month(s: &str) -> Option<u32> {
    const M: [(&str, u32); 16] = [
        ("jan", 1),
        ("feb", 2),
        ("mar", 3),
        ("mär", 3),
        ("apr", 4),
        ("may", 5),
        ("mai", 5),
        ("jun", 6),
        ("jul", 7),
        ("aug", 8),
        ("sep", 9),
        ("oct", 10),
        ("okt", 10),
        ("nov", 11),
        ("dec", 12),
        ("dez", 12),
    ];
    let l = s.to_lowercase();
    M.iter().find(|(n, _)| l.starts_with(n)).map(|(_, v)| *v)
}

/// `Thu Dec 17 03:29:25.123 [am|pm] 2026` (weekday optional) -> Unix ns, read as UTC.
pub fn parse_asc_date(s: &str) -> Option<u64> {
    let mut t: Vec<&str> = s.split_whitespace().collect();
    if t.first().is_some_and(|w| month(w).is_none()) {
        t.remove(0); // weekday
    }
    let mon = month(t.first()?)?;
    let day: u32 = t.get(1)?.parse().ok()?;
    let time = t.get(2)?;
    let (mut ampm, year) = match t.len() {
        4 => (None, t.get(3)?),
        5 => (Some(t.get(3)?.to_ascii_lowercase()), t.get(4)?),
        _ => return None,
    };
    let year: i32 = year.parse().ok()?;
    let (hms, frac) = match time.split_once('.') {
        Some((a, b)) => (a, b),
        None => (*time, ""),
    };
    let mut it = hms.split(':');
    let mut h: u32 = it.next()?.parse().ok()?;
    let m: u32 = it.next()?.parse().ok()?;
    let sec: u32 = it.next()?.parse().ok()?;
    let nanos = if frac.is_empty() {
        0
    } else {
        u32::try_from(decimal_to_ns(&format!("0.{frac}"), 1_000_000_000)?).ok()?
    };
    match ampm.take().as_deref() {
        Some("pm") if h < 12 => h += 12,
        Some("am") if h == 12 => h = 0,
        Some("am" | "pm") | None => {}
        Some(_) => return None,
    }
    civil_ns(year, mon, day, h, m, sec, nanos)
}

impl<R: Read> AscReader<R> {
    /// Reads the header; `time_origin_ns` replaces its start date.
    pub fn new(
        mut r: BufReader<Counting<R>>,
        file: String,
        time_origin_ns: Option<u64>,
    ) -> Result<Self, TraceError> {
        let mut buf = Vec::new();
        let (mut hex, mut relative) = (true, false);
        let (mut date, mut trigger) = (None, None);
        let mut line = 0u64;
        let mut pending = None;
        let mut header_lines = 0;
        let not = |problem: String| TraceError::NotATrace {
            file: file.clone(),
            format: "Vector ASC",
            problem,
        };
        loop {
            if !read_line(&mut r, &mut buf).map_err(|e| super::io_error(&file, e))? {
                break;
            }
            line += 1;
            let text = String::from_utf8_lossy(&buf);
            let l = text.trim().trim_start_matches('\u{feff}');
            let lower = l.to_ascii_lowercase();
            if l.is_empty() || l.starts_with("//") {
                continue;
            } else if let Some(d) = lower.strip_prefix("date ") {
                let _ = d;
                date = parse_asc_date(&l[5..]);
                header_lines += 1;
            } else if lower.starts_with("base ") {
                let w: Vec<&str> = lower.split_whitespace().collect();
                hex = w.get(1).is_none_or(|b| *b != "dec");
                relative = w.contains(&"relative");
                header_lines += 1;
            } else if lower.starts_with("begin triggerblock") {
                trigger = parse_asc_date(&l[18..]);
                header_lines += 1;
                break;
            } else if lower.contains("internal events logged") {
                header_lines += 1;
            } else if header_lines > 0 {
                // a first event without Begin Triggerblock: keep it for the body
                pending = Some(buf.clone());
                line -= 1;
                break;
            } else {
                return Err(not(format!(
                    "line {line}: `{}`: expected the ASC header (`date ...`, `base hex|dec ...`)",
                    l.chars().take(60).collect::<String>()
                )));
            }
        }
        if header_lines == 0 {
            return Err(not("no ASC header (`date ...`, `base ...`)".into()));
        }
        let (origin_ns, origin_what) = match (time_origin_ns, trigger, date) {
            (Some(t), _, _) => (t, "the given time origin plus the ASC times".to_string()),
            (None, Some(t), _) => (
                t,
                "the ASC `Begin Triggerblock` date (read as UTC) plus the event times".into(),
            ),
            (None, None, Some(t)) => (
                t,
                "the ASC `date` line (read as UTC) plus the event times".into(),
            ),
            (None, None, None) => (
                0,
                "no readable ASC start date: the event times from the Unix epoch".into(),
            ),
        };
        Ok(AscReader {
            r,
            file,
            line,
            buf,
            hex,
            relative,
            origin_ns,
            origin_what,
            last_ns: 0,
            other: 0,
            pending,
        })
    }

    fn err(&self, problem: String) -> TraceError {
        TraceError::Line {
            file: self.file.clone(),
            line: self.line,
            problem,
        }
    }

    fn int(&self, s: &str) -> Option<u32> {
        if self.hex {
            u32::from_str_radix(s, 16).ok()
        } else {
            s.parse().ok()
        }
    }

    /// One body line: a record, `Ok(None)` for a skipped event.
    fn parse(&mut self, l: &str) -> Result<Option<TraceRecord>, TraceError> {
        let mut t = l.split_ascii_whitespace();
        let Some(ts) = t.next() else {
            return Ok(None);
        };
        let Some(rel_ns) = decimal_to_ns(ts, 1_000_000_000) else {
            return Err(self.err(format!(
                "`{}`: expected an event time in seconds",
                l.chars().take(60).collect::<String>()
            )));
        };
        let time_ns = if self.relative {
            // each time is the delta to the previous event
            let base = if self.last_ns == 0 {
                self.origin_ns
            } else {
                self.last_ns
            };
            self.last_ns = base.saturating_add(rel_ns).max(1);
            self.last_ns
        } else {
            self.origin_ns.saturating_add(rel_ns)
        };
        let fields: Vec<&str> = t.collect();
        let (Some(ch), Some(second)) = (fields.first(), fields.get(1)) else {
            self.other += 1;
            return Ok(None);
        };
        if *ch == "CANFD" {
            // CANFD CH DIR ID ...
            let id = fields.get(3).and_then(|s| self.id_of(s));
            return Ok(Some(TraceRecord {
                time_ns,
                frame: RawFrame {
                    id: id.map_or(0, |x| x.0),
                    extended: id.is_some_and(|x| x.1),
                    len: 0,
                    data: [0; 8],
                },
                kind: FrameKind::Fd,
            }));
        }
        if !ch.bytes().all(|b| b.is_ascii_digit()) {
            self.other += 1;
            return Ok(None);
        }
        if second.eq_ignore_ascii_case("ErrorFrame") {
            return Ok(Some(TraceRecord {
                time_ns,
                frame: RawFrame::default(),
                kind: FrameKind::Error,
            }));
        }
        let dir = fields.get(2).copied().unwrap_or("");
        if !(dir == "Rx" || dir == "Tx" || dir == "TxRq") {
            self.other += 1; // statistics and other events on a channel
            return Ok(None);
        }
        let bad = |what: &str| {
            self.err(format!(
                "CAN frame `{}`: {what}",
                l.chars().take(80).collect::<String>()
            ))
        };
        let (id, extended) = self
            .id_of(second)
            .ok_or_else(|| bad("bad identifier (hex, `x` suffix for 29-bit)"))?;
        let kind = match fields.get(3).copied() {
            Some("d") => FrameKind::Data,
            Some("r") | Some("R") => FrameKind::Remote,
            _ => {
                return Err(bad(
                    "expected `d` (data) or `r` (remote) after the direction",
                ))
            }
        };
        let dlc = fields
            .get(4)
            .and_then(|s| u8::from_str_radix(s, 16).ok())
            .filter(|&d| d <= 15)
            .ok_or_else(|| bad("bad DLC"))?;
        let mut frame = RawFrame {
            id,
            extended,
            len: dlc.min(8),
            data: [0; 8],
        };
        if kind == FrameKind::Data {
            let n = usize::from(dlc.min(8));
            for i in 0..n {
                let b = fields
                    .get(5 + i)
                    .and_then(|s| {
                        if self.hex {
                            super::hex_byte(s)
                        } else {
                            s.parse::<u8>().ok()
                        }
                    })
                    .ok_or_else(|| bad(&format!("data byte {} missing or not a byte", i + 1)))?;
                frame.data[i] = b;
            }
        }
        Ok(Some(TraceRecord {
            time_ns,
            frame,
            kind,
        }))
    }

    fn id_of(&self, s: &str) -> Option<(u32, bool)> {
        let (num, ext) = match s.strip_suffix(['x', 'X']) {
            Some(n) => (n, true),
            None => (s, false),
        };
        let id = self.int(num)?;
        let ok = if ext { id < (1 << 29) } else { id < (1 << 11) };
        ok.then_some((id, ext))
    }
}

impl<R: Read> TraceSource for AscReader<R> {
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
            let lower = l.get(..4).map(str::to_ascii_lowercase);
            if l.is_empty() || l.starts_with("//") {
                continue;
            }
            if matches!(lower.as_deref(), Some("end " | "begi")) {
                continue; // End TriggerBlock / a further Begin Triggerblock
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
    fn dates() {
        let t = parse_asc_date("Thu Dec 17 03:29:25.123 2026").expect("date");
        assert_eq!(t, 1_797_478_165_123_000_000);
        assert_eq!(parse_asc_date("Thu Dec 17 03:29:25.123 am 2026"), Some(t));
        assert_eq!(
            parse_asc_date("Thu Dec 17 03:29:25.123 pm 2026"),
            Some(t + 12 * 3600 * 1_000_000_000)
        );
        assert_eq!(parse_asc_date("Do Dez 17 03:29:25.123 2026"), Some(t));
        assert_eq!(parse_asc_date("yesterday"), None);
    }
}
