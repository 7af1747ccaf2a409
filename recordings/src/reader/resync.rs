//! Chunk recovery: after damage, the forward scan for the next valid record (chunk CRCs
//! verified where present), and the truncated-or-damaged-length decision at the end of a file.

use std::io::Read;

use mcap::records::op;

use super::scan::{self, HEADER_LEN};
use super::{records, DamageKind, Reader, Result, Step};

impl<R: Read> Reader<R> {
    pub(super) fn resync_or_truncated(&mut self, at: u64, opcode: u8, len: u64) -> Result<Step> {
        let detail = format!(
            "record (opcode {opcode:#04x}) at byte {at} claims {len} bytes, more than the file holds"
        );
        // A valid record further on means the length was damaged; none means truncation.
        self.window.advance(1);
        match self.find_next_record() {
            Err(e) => Err(self.io_error(e)),
            Ok(true) => {
                let skipped = self.window.offset() - at;
                self.damage(
                    DamageKind::Corrupt,
                    at,
                    None,
                    format!("{detail}; skipped {skipped} bytes to the next valid record"),
                );
                if let Some(d) = self.damages.last_mut() {
                    d.bytes_skipped = skipped;
                    d.messages_lost = None;
                }
                Ok(Step::Continue)
            }
            Ok(false) => {
                let end = self.window.bytes_read();
                self.damage(
                    DamageKind::Truncated,
                    end,
                    None,
                    "file ends in the middle of a record (truncated)".into(),
                );
                Ok(Step::Stop)
            }
        }
    }

    /// A record header that cannot be right at `at`: scan forward for the next valid record.
    pub(super) fn resync(&mut self, at: u64, detail: String) -> Result<Step> {
        self.window.advance(1);
        let found = match self.find_next_record() {
            Ok(f) => f,
            Err(e) => return Err(self.io_error(e)),
        };
        let skipped = self.window.offset() - at;
        let tail = if found {
            format!("; skipped {skipped} bytes to the next valid record")
        } else {
            format!("; no valid record in the remaining {skipped} bytes")
        };
        self.damage(
            DamageKind::Corrupt,
            at,
            None,
            format!("{detail} at byte {at}{tail}"),
        );
        if let Some(d) = self.damages.last_mut() {
            d.bytes_skipped = skipped;
            d.messages_lost = None;
        }
        Ok(if found { Step::Continue } else { Step::Stop })
    }

    /// Advances byte by byte to the next position that holds a plausible record followed by
    /// a plausible record header (or the end of the file). Message, schema and channel
    /// records are accepted only in a file that has shown unchunked messages and no chunk, so
    /// that the scan does not pick records out of a damaged chunk whose CRC cannot vouch for
    /// them. False at the end of the file.
    fn find_next_record(&mut self) -> std::io::Result<bool> {
        let limit = self.state.options.record_length_limit as u64;
        let chunked = self.chunks > 0 || self.loose_messages == 0;
        loop {
            if !self.window.fill(HEADER_LEN)? {
                self.window.advance(self.window.available());
                return Ok(false);
            }
            let (opcode, len) = scan::header(self.window.bytes(HEADER_LEN));
            let allowed = match opcode {
                op::MESSAGE | op::SCHEMA | op::CHANNEL => !chunked,
                op::HEADER => false,
                o => scan::known_opcode(o),
            };
            if allowed && len >= scan::min_body(opcode) && len <= limit {
                let need = HEADER_LEN + len as usize;
                if self.window.fill(need)? && self.plausible(opcode, need)? {
                    return Ok(true);
                }
            }
            self.window.advance(1);
        }
    }

    /// Whether the complete record of `need` bytes at the window position looks valid.
    fn plausible(&mut self, opcode: u8, need: usize) -> std::io::Result<bool> {
        let body = &self.window.bytes(need)[HEADER_LEN..];
        let ok = match opcode {
            op::CHUNK => {
                let limit = self.state.options.record_length_limit;
                let mut out = std::mem::take(&mut self.spare);
                let r =
                    scan::chunk_header(body).and_then(|c| scan::decompress(&c, limit, &mut out));
                self.spare = out;
                r.is_ok()
            }
            op::ATTACHMENT => records::parse_attachment(body, false).is_ok(),
            op::MESSAGE => {
                // The channel must be known.
                body.get(..2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .is_some_and(|id| self.state.channels.contains_key(&id))
            }
            op::SCHEMA | op::CHANNEL | op::METADATA => records::parse(opcode, body).is_ok(),
            op::MESSAGE_INDEX => {
                // channel id, then (log time, offset) pairs filling the record
                body.get(2..6)
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
                    .is_some_and(|n| n % 16 == 0 && n + 6 == body.len())
            }
            // indexes, statistics, summary offsets, data end, footer: their length was
            // checked; the next header decides
            _ => true,
        };
        if !ok {
            return Ok(false);
        }
        // The next header must be plausible too (or the file ends right here).
        if !self.window.fill(need + HEADER_LEN)? {
            return Ok(self.window.available() == need);
        }
        let (next_op, next_len) = scan::header(&self.window.bytes(need + HEADER_LEN)[need..]);
        Ok(scan::known_opcode(next_op)
            && next_len >= scan::min_body(next_op)
            && next_len <= self.state.options.record_length_limit as u64)
    }
}
