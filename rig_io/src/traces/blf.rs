//! Vector BLF (binary logging format) traces, as CANalyzer/CANoe and python-can's `BLFWriter`
//! write them. Written by hand on `flate2` (zlib): the `ablf` crate decodes only
//! `CAN_MESSAGE2` objects (python-can and CANalyzer write `CAN_MESSAGE`), panics on a damaged
//! log container and reports no positions, so it cannot tell the user where a file is broken.
//!
//! Layout (from python-can's reader and Toby Lorenz' `vector_blf`): a `LOGG` file header
//! (its size in the header, 144 bytes; measurement start as a `SYSTEMTIME` at byte 40), then
//! `LOBJ` objects; `LOG_CONTAINER` (type 10) objects hold a zlib-compressed (method 2) or
//! stored (method 0) stream of further `LOBJ` objects, which may continue across containers.
//! Inner objects: `CAN_MESSAGE` (1) and `CAN_MESSAGE2` (86) classic frames, `CAN_ERROR_EXT`
//! (73) error frames, `CAN_FD_MESSAGE` (100) and `CAN_FD_MESSAGE_64` (101): classic frames sent
//! as FD objects are kept, FD frames are counted and not kept; other object types are skipped
//! and counted. Object headers version 1 and 2; times in 10 us (flag 1) or 1 ns (flag 2) units
//! from the measurement start.
//!
//! Streams: one container (at most `MAX_CONTAINER` bytes decompressed) at a time.

use super::{civil_ns, Counting, FrameKind, TraceError, TraceRecord, TraceSource};
use crate::can::RawFrame;
use std::io::{BufReader, Read};

const CAN_MESSAGE: u32 = 1;
const LOG_CONTAINER: u32 = 10;
const CAN_ERROR_EXT: u32 = 73;
const CAN_MESSAGE2: u32 = 86;
const CAN_FD_MESSAGE: u32 = 100;
const CAN_FD_MESSAGE_64: u32 = 101;
/// Largest decompressed container accepted (the writers use 128 kB).
const MAX_CONTAINER: usize = 64 << 20;
const CAN_MSG_EXT: u32 = 0x8000_0000;

/// A Vector BLF trace.
pub struct BlfReader<R: Read> {
    r: BufReader<Counting<R>>,
    file: String,
    /// File offset of the next outer object.
    offset: u64,
    /// Decompressed inner stream not yet parsed.
    buf: Vec<u8>,
    pos: usize,
    /// File offset of the container the parse position is in.
    container_offset: u64,
    origin_ns: u64,
    origin_what: String,
    other: u64,
    eof: bool,
    scratch: Vec<u8>,
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    b.get(i..i + 2)
        .map_or(0, |s| u16::from_le_bytes([s[0], s[1]]))
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    b.get(i..i + 4)
        .map_or(0, |s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    b.get(i..i + 8).map_or(0, |s| {
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        u64::from_le_bytes(a)
    })
}

/// Reads exactly `buf.len()` bytes; Ok(false) at a clean end (nothing read), an error when
/// the file ends part-way.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl<R: Read> BlfReader<R> {
    /// Reads the file header; `time_origin_ns` replaces its measurement start.
    pub fn new(
        mut r: BufReader<Counting<R>>,
        file: String,
        time_origin_ns: Option<u64>,
    ) -> Result<Self, TraceError> {
        let mut h = [0u8; 72];
        let n = read_full(&mut r, &mut h).map_err(|e| super::io_error(&file, e))?;
        if n < 8 || &h[..4] != b"LOGG" {
            return Err(TraceError::NotATrace {
                file,
                format: "Vector BLF",
                problem: "no `LOGG` signature at byte 0".into(),
            });
        }
        let header_size = u32_at(&h, 4) as usize;
        if n < 72 || !(72..=1 << 20).contains(&header_size) {
            return Err(TraceError::Offset {
                file,
                offset: 4,
                problem: format!("file header of {header_size} bytes ({n} read): expected 144"),
            });
        }
        let mut rest = vec![0u8; header_size - 72];
        let k = read_full(&mut r, &mut rest).map_err(|e| super::io_error(&file, e))?;
        if k < rest.len() {
            return Err(TraceError::Offset {
                file,
                offset: 72 + k as u64,
                problem: "the file ends inside its header".into(),
            });
        }
        let st: Vec<u32> = (0..8).map(|i| u32::from(u16_at(&h, 40 + 2 * i))).collect();
        let start = if st[0] >= 1970 {
            civil_ns(
                st[0] as i32,
                st[1],
                st[3],
                st[4],
                st[5],
                st[6],
                st[7] * 1_000_000,
            )
        } else {
            None
        };
        let (origin_ns, origin_what) = match (time_origin_ns, start) {
            (Some(t), _) => (t, "the given time origin plus the BLF object times".to_string()),
            (None, Some(t)) => (
                t,
                "the BLF header's measurement start (SYSTEMTIME, read as UTC) plus the object times".into(),
            ),
            (None, None) => (
                0,
                "no measurement start in the BLF header: the object times from the Unix epoch (give --time-origin)".into(),
            ),
        };
        Ok(BlfReader {
            r,
            file,
            offset: header_size as u64,
            buf: Vec::new(),
            pos: 0,
            container_offset: header_size as u64,
            origin_ns,
            origin_what,
            other: 0,
            eof: false,
            scratch: Vec::new(),
        })
    }

    fn at(&self, offset: u64, problem: String) -> TraceError {
        TraceError::Offset {
            file: self.file.clone(),
            offset,
            problem,
        }
    }

    /// Reads the next outer object into the inner stream; false at the end of the file.
    fn fill(&mut self) -> Result<bool, TraceError> {
        let mut base = [0u8; 16];
        let start = self.offset;
        let n = read_full(&mut self.r, &mut base).map_err(|e| super::io_error(&self.file, e))?;
        if n == 0 {
            return Ok(false);
        }
        if n < 16 {
            return Err(self.at(
                start,
                format!("the file ends inside an object header ({n} of 16 bytes)"),
            ));
        }
        if &base[..4] != b"LOBJ" {
            return Err(self.at(start, "expected an object (`LOBJ` signature)".into()));
        }
        let size = u32_at(&base, 8) as usize;
        let kind = u32_at(&base, 12);
        if !(16..=MAX_CONTAINER).contains(&size) {
            return Err(self.at(
                start,
                format!("object of {size} bytes: expected 16 to {MAX_CONTAINER}"),
            ));
        }
        let mut body = std::mem::take(&mut self.scratch);
        body.resize(size - 16 + size % 4, 0);
        let k = read_full(&mut self.r, &mut body).map_err(|e| super::io_error(&self.file, e))?;
        let padded = k == body.len();
        if k < size - 16 {
            self.scratch = body;
            return Err(self.at(
                start,
                format!(
                    "the file ends inside an object of {size} bytes ({} read)",
                    16 + k
                ),
            ));
        }
        // the padding may be missing at the very end of the file
        self.offset += (16 + k) as u64;
        let _ = padded;
        // compact the inner stream
        if self.pos > 0 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.container_offset = start;
        if kind == LOG_CONTAINER {
            if size < 32 {
                self.scratch = body;
                return Err(self.at(start, "log container shorter than its header".into()));
            }
            let method = u16_at(&body, 0);
            let unc = u32_at(&body, 8) as usize;
            let data = &body[16..size - 16];
            match method {
                0 => self.buf.extend_from_slice(data),
                2 => {
                    if unc > MAX_CONTAINER {
                        let e = self.at(start, format!("log container of {unc} bytes uncompressed: at most {MAX_CONTAINER} are read"));
                        self.scratch = body;
                        return Err(e);
                    }
                    let before = self.buf.len();
                    let mut z = flate2::read::ZlibDecoder::new(data).take(MAX_CONTAINER as u64);
                    if let Err(e) = z.read_to_end(&mut self.buf) {
                        self.buf.truncate(before);
                        let e = self.at(
                            start,
                            format!("log container does not decompress (zlib): {e}"),
                        );
                        self.scratch = body;
                        return Err(e);
                    }
                }
                m => {
                    self.scratch = body;
                    return Err(self.at(
                        start,
                        format!(
                            "log container compression method {m}: 0 (none) and 2 (zlib) are read"
                        ),
                    ));
                }
            }
            self.scratch = body;
            return Ok(true);
        }
        // an object outside a container: part of the stream as it is
        self.buf.extend_from_slice(&base);
        self.buf.extend_from_slice(&body[..size - 16]);
        self.scratch = body;
        Ok(true)
    }
}

impl<R: Read> TraceSource for BlfReader<R> {
    fn next_record(&mut self) -> Result<Option<TraceRecord>, TraceError> {
        loop {
            // the next object in the inner stream (after up to 7 padding bytes)
            let avail = self.buf.len() - self.pos;
            let found = self.buf[self.pos..]
                .windows(4)
                .take(8)
                .position(|w| w == b"LOBJ");
            let complete = match found {
                Some(skip) if avail >= skip + 16 => {
                    let p = self.pos + skip;
                    let size = u32_at(&self.buf, p + 8) as usize;
                    if size < 16 {
                        return Err(self.at(
                            self.container_offset,
                            format!("inner object of {size} bytes at decompressed offset {p}"),
                        ));
                    }
                    if avail >= skip + size {
                        Some((p, size))
                    } else {
                        None
                    }
                }
                None if avail >= 12 => {
                    return Err(self.at(
                        self.container_offset,
                        format!("no object (`LOBJ`) in the log container stream at decompressed offset {}", self.pos),
                    ));
                }
                _ => None,
            };
            let Some((p, size)) = complete else {
                if self.eof || !self.fill()? {
                    self.eof = true;
                    let left = self.buf.len() - self.pos;
                    if left > 0 && self.buf[self.pos..].iter().any(|&b| b != 0) {
                        self.pos = self.buf.len();
                        return Err(self.at(
                            self.offset,
                            format!("the file ends inside an object ({left} bytes of it)"),
                        ));
                    }
                    return Ok(None);
                }
                continue;
            };
            self.pos = p + size;
            let o = &self.buf[p..p + size];
            let header_size = usize::from(u16_at(o, 4));
            let header_version = u16_at(o, 6);
            let kind = u32_at(o, 12);
            if !matches!(header_version, 1 | 2) || header_size < 32 || header_size > size {
                self.other += 1;
                continue;
            }
            let flags = u32_at(o, 16);
            // header version 1 (client index, object version) and 2 (timestamp status,
            // object version) keep the timestamp at the same place
            let ts = u64_at(o, 24);
            let off_ns = if flags == 1 {
                ts.saturating_mul(10_000)
            } else {
                ts
            };
            let time_ns = self.origin_ns.saturating_add(off_ns);
            let d = &o[header_size..];
            let frame_of = |id_word: u32, dlc: u8, data: &[u8]| {
                let mut f = RawFrame {
                    id: id_word & 0x1FFF_FFFF,
                    extended: id_word & CAN_MSG_EXT != 0,
                    len: dlc.min(8),
                    data: [0; 8],
                };
                let n = usize::from(f.len).min(data.len());
                f.data[..n].copy_from_slice(&data[..n]);
                f
            };
            let rec = match kind {
                CAN_MESSAGE | CAN_MESSAGE2 if d.len() >= 16 => {
                    let fl = d[2];
                    let remote = fl & 0x80 != 0;
                    let mut f = frame_of(u32_at(d, 4), d[3], &d[8..16]);
                    if remote {
                        f.data = [0; 8];
                    }
                    Some((
                        f,
                        if remote {
                            FrameKind::Remote
                        } else {
                            FrameKind::Data
                        },
                    ))
                }
                CAN_ERROR_EXT if d.len() >= 32 => {
                    let f = frame_of(u32_at(d, 16), d[10], &d[24..32]);
                    Some((f, FrameKind::Error))
                }
                CAN_FD_MESSAGE if d.len() >= 20 => {
                    let fl = d[2];
                    let fd_flags = d[13];
                    let valid = d[14];
                    let id = u32_at(d, 4);
                    if fd_flags & 1 == 0 && valid <= 8 && d.len() >= 20 + usize::from(valid) {
                        let remote = fl & 0x80 != 0;
                        let mut f = frame_of(id, valid, &d[20..20 + usize::from(valid)]);
                        if remote {
                            f.len = d[3].min(8);
                            f.data = [0; 8];
                        }
                        Some((
                            f,
                            if remote {
                                FrameKind::Remote
                            } else {
                                FrameKind::Data
                            },
                        ))
                    } else {
                        Some((frame_of(id, 0, &[]), FrameKind::Fd))
                    }
                }
                CAN_FD_MESSAGE_64 if d.len() >= 40 => {
                    let valid = d[2];
                    let id = u32_at(d, 4);
                    let fd_flags = u32_at(d, 12);
                    if fd_flags & 0x1000 == 0 && valid <= 8 && d.len() >= 40 + usize::from(valid) {
                        let remote = fd_flags & 0x10 != 0;
                        let mut f = frame_of(id, valid, &d[40..40 + usize::from(valid)]);
                        if remote {
                            f.len = d[1].min(8);
                            f.data = [0; 8];
                        }
                        Some((
                            f,
                            if remote {
                                FrameKind::Remote
                            } else {
                                FrameKind::Data
                            },
                        ))
                    } else {
                        Some((frame_of(id, 0, &[]), FrameKind::Fd))
                    }
                }
                CAN_MESSAGE | CAN_MESSAGE2 | CAN_ERROR_EXT | CAN_FD_MESSAGE | CAN_FD_MESSAGE_64 => {
                    return Err(self.at(
                        self.container_offset,
                        format!(
                            "CAN object of type {kind} with {} bytes after its header: too short",
                            d.len()
                        ),
                    ));
                }
                _ => None,
            };
            match rec {
                Some((frame, kind)) => {
                    return Ok(Some(TraceRecord {
                        time_ns,
                        frame,
                        kind,
                    }))
                }
                None => self.other += 1,
            }
        }
    }

    fn bytes_read(&self) -> u64 {
        self.offset
    }

    fn time_origin(&self) -> String {
        self.origin_what.clone()
    }

    fn other_records(&self) -> u64 {
        self.other
    }
}
