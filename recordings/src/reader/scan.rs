//! The byte level of the reader: a forward-only window over the source, record headers that
//! are checked before anything is allocated for them, chunk decompression with the CRC check,
//! and the forward scan for the next valid record after damage.
//!
//! Every allocation is bounded by bytes the source really delivered: the window grows only by
//! what was read (64 KiB at a time), so a record length of 2^60 in a 1 MB file costs at most
//! the file's size; a chunk's decompressed buffer grows only by what the decompressor yields,
//! and never beyond the chunk's declared uncompressed size or the record length limit.

use std::io::{ErrorKind, Read};

use mcap::records::op;

/// Largest slice read from the source per read call.
pub(super) const READ_SLICE: usize = 64 * 1024;
/// Opcode (1 byte) and length (8 bytes) of every record.
pub(super) const HEADER_LEN: usize = 9;

/// A forward-only window over the source.
pub(super) struct Window<R> {
    source: R,
    buf: Vec<u8>,
    /// Index in `buf` of the current position.
    pos: usize,
    /// File offset of `buf[0]`.
    base: u64,
    eof: bool,
}

impl<R: Read> Window<R> {
    pub(super) fn new(source: R, offset: u64) -> Self {
        Window {
            source,
            buf: Vec::new(),
            pos: 0,
            base: offset,
            eof: false,
        }
    }

    /// File offset of the current position.
    pub(super) fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// Bytes delivered by the source so far (the file offset of the end of what was read).
    pub(super) fn bytes_read(&self) -> u64 {
        self.base + self.buf.len() as u64
    }

    pub(super) fn available(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Makes at least `n` bytes available from the current position; false at end of file
    /// with fewer.
    pub(super) fn fill(&mut self, n: usize) -> std::io::Result<bool> {
        while self.available() < n && !self.eof {
            if self.pos > 0 {
                self.buf.drain(..self.pos);
                self.base += self.pos as u64;
                self.pos = 0;
            }
            let old = self.buf.len();
            let want = (n - self.available()).clamp(READ_SLICE, 16 * READ_SLICE);
            self.buf.resize(old + want, 0);
            let got = loop {
                match self.source.read(&mut self.buf[old..]) {
                    Ok(k) => break Ok(k),
                    Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                    Err(e) => break Err(e),
                }
            };
            match got {
                Ok(k) => {
                    self.buf.truncate(old + k);
                    if k == 0 {
                        self.eof = true;
                    }
                }
                Err(e) => {
                    self.buf.truncate(old);
                    return Err(e);
                }
            }
        }
        Ok(self.available() >= n)
    }

    /// The `n` bytes from the current position (after a successful `fill(n)`).
    pub(super) fn bytes(&self, n: usize) -> &[u8] {
        &self.buf[self.pos..self.pos + n]
    }

    pub(super) fn advance(&mut self, n: usize) {
        self.pos = (self.pos + n).min(self.buf.len());
    }
}

/// Opcode and length of the record header at the start of `b` (9 bytes).
pub(super) fn header(b: &[u8]) -> (u8, u64) {
    let mut len = [0u8; 8];
    len.copy_from_slice(&b[1..9]);
    (b[0], u64::from_le_bytes(len))
}

/// Whether an opcode is one the format defines (0x01 to 0x0F).
pub(super) fn known_opcode(opcode: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&opcode)
}

/// Smallest body of each record type, bytes (a shorter one cannot be valid).
pub(super) fn min_body(opcode: u8) -> u64 {
    match opcode {
        op::HEADER => 8,
        op::FOOTER => 20,
        op::SCHEMA => 2 + 4 + 4 + 4,
        op::CHANNEL => 2 + 2 + 4 + 4 + 4,
        op::MESSAGE => 2 + 4 + 8 + 8,
        op::CHUNK => 8 + 8 + 8 + 4 + 4 + 8,
        op::MESSAGE_INDEX => 2 + 4,
        op::CHUNK_INDEX => 8 * 4 + 4 + 8 + 4 + 8 + 8,
        op::ATTACHMENT => 8 + 8 + 4 + 4 + 8 + 4,
        op::ATTACHMENT_INDEX => 8 * 5 + 4 + 4,
        op::STATISTICS => 8 + 2 + 4 * 4 + 8 + 8 + 4,
        op::METADATA => 4 + 4,
        op::METADATA_INDEX => 8 + 8 + 4,
        op::SUMMARY_OFFSET => 1 + 8 + 8,
        op::DATA_END => 4,
        _ => 0,
    }
}

/// A chunk record's fields.
pub(super) struct ChunkHeader<'a> {
    pub(super) uncompressed_size: u64,
    pub(super) uncompressed_crc: u32,
    pub(super) compression: String,
    pub(super) records: &'a [u8],
}

/// Parses a chunk record body without trusting any length in it.
pub(super) fn chunk_header(body: &[u8]) -> Result<ChunkHeader<'_>, String> {
    let mut cur = super::records::Cursor::new(body);
    let bad = |what: &str| format!("bad chunk record: {what}");
    cur.u64().ok_or_else(|| bad("no start time"))?;
    cur.u64().ok_or_else(|| bad("no end time"))?;
    let uncompressed_size = cur.u64().ok_or_else(|| bad("no uncompressed size"))?;
    let uncompressed_crc = cur.u32().ok_or_else(|| bad("no CRC"))?;
    let compression = cur.string().ok_or_else(|| bad("bad compression name"))?;
    let len = cur.u64().ok_or_else(|| bad("no records length"))?;
    let records = cur
        .take(len)
        .ok_or_else(|| bad("records longer than the chunk record"))?;
    Ok(ChunkHeader {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records,
    })
}

/// Decompresses a chunk's records into `out` (cleared first) and checks size and CRC.
/// `limit` bounds the output whatever the chunk declares.
pub(super) fn decompress(
    chunk: &ChunkHeader<'_>,
    limit: usize,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    out.clear();
    let declared = chunk.uncompressed_size;
    if declared > limit as u64 {
        return Err(format!(
            "chunk declares {declared} bytes uncompressed, more than the limit of {limit} bytes"
        ));
    }
    match chunk.compression.as_str() {
        "" => out.extend_from_slice(chunk.records),
        "zstd" => {
            let decoder = zstd::stream::read::Decoder::with_buffer(chunk.records)
                .map_err(|e| format!("zstd chunk: {e}"))?;
            read_bounded(decoder, declared, chunk.records.len(), out)
                .map_err(|e| format!("zstd chunk: {e}"))?;
        }
        "lz4" => {
            let decoder =
                lz4::Decoder::new(chunk.records).map_err(|e| format!("lz4 chunk: {e}"))?;
            read_bounded(decoder, declared, chunk.records.len(), out)
                .map_err(|e| format!("lz4 chunk: {e}"))?;
        }
        other => return Err(format!("chunk compression {other:?} is not supported")),
    }
    if out.len() as u64 != declared {
        return Err(format!(
            "chunk decompresses to {} bytes, its header says {declared}",
            out.len()
        ));
    }
    if chunk.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(out);
        if calculated != chunk.uncompressed_crc {
            return Err(format!(
                "chunk CRC mismatch (saved {:08X}, calculated {calculated:08X})",
                chunk.uncompressed_crc
            ));
        }
    }
    Ok(())
}

/// Reads at most `declared` bytes (one more to detect an overrun) from `r` into `out`.
/// `out` is reserved up front only up to 16 times the compressed size (a false declared size
/// costs nothing); beyond that it grows by what the decompressor really produces.
fn read_bounded<D: Read>(
    r: D,
    declared: u64,
    compressed: usize,
    out: &mut Vec<u8>,
) -> std::io::Result<()> {
    let guess = (compressed as u64)
        .saturating_mul(16)
        .saturating_add(64 * 1024);
    out.reserve(declared.min(guess).min(4 << 20) as usize);
    r.take(declared.saturating_add(1))
        .read_to_end(out)
        .map(|_| ())
}

/// Records inside a decompressed chunk, in order.
pub(super) struct Inner {
    pub(super) data: Vec<u8>,
    pub(super) pos: usize,
    /// File offset of the chunk record.
    pub(super) chunk_offset: u64,
    /// Number of the chunk in the file (0-based).
    pub(super) chunk_no: u64,
    /// Messages of this chunk read so far.
    pub(super) messages: u64,
}

/// One inner record: `Ok(Some((opcode, body)))`, `Ok(None)` at the end of the chunk, `Err`
/// when the next record header does not fit in the chunk.
pub(super) fn next_inner(
    data: &[u8],
    pos: &mut usize,
) -> Result<Option<(u8, usize, usize)>, String> {
    if *pos >= data.len() {
        return Ok(None);
    }
    let rest = data.len() - *pos;
    if rest < HEADER_LEN {
        return Err(format!(
            "chunk ends {rest} bytes into a record header at chunk byte {}",
            *pos
        ));
    }
    let (opcode, len) = header(&data[*pos..]);
    if len > (rest - HEADER_LEN) as u64 {
        return Err(format!(
            "record (opcode {opcode:#04x}) at chunk byte {} claims {len} bytes, the chunk has {} left",
            *pos,
            rest - HEADER_LEN
        ));
    }
    let start = *pos + HEADER_LEN;
    let end = start + len as usize;
    *pos = end;
    Ok(Some((opcode, start, end)))
}

/// Counts the entries of a message index record body (channel id, then an array of
/// (log time, offset) pairs with its byte length).
pub(super) fn message_index_entries(body: &[u8]) -> u64 {
    body.get(2..6)
        .and_then(|b| b.try_into().ok())
        .map(u32::from_le_bytes)
        .map(|n| u64::from(n) / 16)
        .unwrap_or(0)
}
