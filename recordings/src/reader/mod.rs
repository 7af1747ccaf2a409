//! Streaming MCAP reader that loses nothing it can keep: damaged chunks and records are
//! skipped and reading goes on; every damage is reported.
//!
//! # How it reads (module layout)
//! * `scan`: the byte level. A forward-only window over any [`Read`] source (a
//!   `BufReader<File>` for [`Reader::open`]), filled 64 KiB at a time, so a record length of
//!   2^60 in a 1 MB file costs at most the file; record headers checked (known opcode, length
//!   at least the type's minimum and at most [`ReadOptions::record_length_limit`]) before
//!   anything is allocated; chunk decompression (zstd, lz4, none) into a buffer reused between
//!   chunks and reserved only up to 16 times the compressed size, with the uncompressed size
//!   and the CRC checked before any message of the chunk is handed out.
//! * `records`: the record level (header, schemas, channels, messages, metadata,
//!   attachments), parsed with every string and array length checked against the bytes
//!   present, and the consistency checks (ids defined twice differently, unknown ids).
//! * `resync`: chunk recovery, the forward scan for the next valid record after damage.
//! * `schema_decode`: decoding by the recorded schema ([`RecordedMessage::decode`]).
//!
//! Memory stays bounded by the largest record actually present (one chunk, about 1 MiB for
//! files this crate writes) whatever the file size. Why not mmap: a recording being recovered
//! is often one a crashed or still-running process was writing, and a mapped file that shrinks
//! under the reader kills it with SIGBUS; plain reads also work on pipes. Why not the indexed
//! reader: it needs the summary section, which is what a truncated file lacks.
//!
//! # Damage
//! * A chunk whose CRC, size or decompression fails is skipped whole (its messages are
//!   counted as lost from the message index records after it) and reading goes on with the
//!   next record. A chunk without CRC (CRC 0) cannot be checked: its messages are handed out,
//!   and the plausibility limits of the consumers
//!   ([`RigSample::implausible`](crate::msgs::RigSample::implausible)) catch flipped bits.
//! * An attachment with a bad CRC, or any record that does not parse, is skipped (the
//!   attachment is lost, not the messages).
//! * A record header that cannot be right (unknown opcode, impossible length) starts a scan
//!   byte by byte for the next valid record: a chunk that decompresses with its CRC right, or
//!   another record that parses and is followed by a plausible header. In a chunked file the
//!   scan accepts only top-level record types, so it does not pick messages out of a damaged
//!   chunk.
//! * A record that runs past the end of the file is a truncation, unless a valid record is
//!   found after it (then its length was damaged).
//!
//! [`Reader::damages`] lists every damage (kind, byte offset, chunk, messages lost, a one-line
//! message); [`Reader::status`] is [`ReadStatus::Damaged`] with the first one, or
//! [`ReadStatus::Complete`] when the end magic was read and nothing was damaged. In
//! [`strict`](ReadOptions::strict) mode each damage is also returned as an [`Error::Damaged`]
//! item. The writer flushes at least once per second, so a crash loses at most about the last
//! second (see [`crate::writer`]).

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;
use std::sync::Arc;

use mcap::records::op;

use crate::error::{Error, Result};
use crate::msgs::{DecodeError, RosMessage};
use crate::schema::normalize_type_name;

mod records;
mod resync;
mod scan;
mod schema_decode;

pub use schema_decode::SchemaReport;
#[cfg(test)]
mod tests;

use records::{Handled, State};
use scan::{Inner, Window, HEADER_LEN, READ_SLICE};

const MAGIC: &[u8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];

/// What to read.
#[derive(Debug, Clone)]
pub struct ReadOptions {
    /// Only these topics (`None`: all).
    pub topics: Option<BTreeSet<String>>,
    /// Only messages with `log_time >= start_ns`.
    pub start_ns: Option<u64>,
    /// Only messages with `log_time <= end_ns` (inclusive).
    pub end_ns: Option<u64>,
    /// Return damage as an [`Error::Damaged`] item as well as in [`Reader::status`].
    pub strict: bool,
    /// Largest record (or uncompressed chunk) accepted, bytes (default 256 MiB).
    pub record_length_limit: usize,
    /// Keep attachment bytes (default true; false keeps only name, media type and size).
    pub keep_attachment_data: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            topics: None,
            start_ns: None,
            end_ns: None,
            strict: false,
            record_length_limit: 256 * 1024 * 1024,
            keep_attachment_data: true,
        }
    }
}

impl ReadOptions {
    /// Restricts reading to `topics`.
    pub fn topics<I, S>(mut self, topics: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        self.topics = Some(topics.into_iter().map(Into::into).collect());
        self
    }

    /// Restricts reading to `start_ns <= log_time <= end_ns`.
    pub fn time_range(mut self, start_ns: u64, end_ns: u64) -> Self {
        self.start_ns = Some(start_ns);
        self.end_ns = Some(end_ns);
        self
    }

    /// Sets [`strict`](Self::strict).
    pub fn strict(mut self, strict: bool) -> Self {
        self.strict = strict;
        self
    }

    fn accepts(&self, topic: &str, log_time: u64) -> bool {
        let after_start = match self.start_ns {
            Some(t0) => log_time >= t0,
            None => true,
        };
        let before_end = match self.end_ns {
            Some(t1) => log_time <= t1,
            None => true,
        };
        let topic_ok = match &self.topics {
            Some(set) => set.contains(topic),
            None => true,
        };
        after_start && before_end && topic_ok
    }
}

/// How a damaged file is damaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DamageKind {
    /// The file ends early (a crash or a copy cut short).
    Truncated,
    /// Bytes are wrong (bad CRC, inconsistent record, unknown channel...).
    Corrupt,
}

/// Where and why reading stopped early.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    pub kind: DamageKind,
    /// Byte offset of the damaged record (for a truncation: the end of the file).
    pub offset: u64,
    /// Number (0-based, in file order) of the damaged chunk, if the damage is in one.
    pub chunk: Option<u64>,
    /// One readable line: what is wrong and what the reader did about it.
    pub detail: String,
    /// Messages (of all topics, before filtering) read before the damage.
    pub messages_before: u64,
    /// Messages lost to this damage, when the file says (message index records after a lost
    /// chunk, a skipped message record); `None` when unknown (bytes skipped by a scan, the
    /// tail of a truncated file).
    pub messages_lost: Option<u64>,
    /// Bytes skipped by the forward scan to the next valid record.
    pub bytes_skipped: u64,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.kind {
            DamageKind::Truncated => "truncated",
            DamageKind::Corrupt => "corrupt",
        };
        write!(f, "{kind} at byte {}: {}", self.offset, self.detail)?;
        match self.messages_lost {
            Some(n) => write!(f, " ({n} messages lost)"),
            None => write!(f, " (messages lost: unknown)"),
        }
    }
}

/// A schema as the file declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaInfo {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// State of a reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReadStatus {
    /// Not at the end yet.
    Reading,
    /// The whole file was read, up to its end magic.
    Complete,
    /// Reading stopped at damage; every complete message before it was yielded.
    Damaged(Damage),
}

/// A channel as the file declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    pub id: u16,
    /// Schema id (0: schemaless).
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Schema name, e.g. `evdp_msgs/msg/RigSample` (empty for a schemaless channel).
    pub schema_name: String,
    /// Schema encoding, e.g. `ros2msg`.
    pub schema_encoding: String,
    /// Schema text (lossy UTF-8).
    pub schema_text: String,
    /// Channel metadata, e.g. `offered_qos_profiles`.
    pub metadata: BTreeMap<String, String>,
}

/// A metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataRecord {
    pub name: String,
    pub entries: BTreeMap<String, String>,
}

/// An attachment record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentRecord {
    pub name: String,
    pub media_type: String,
    pub log_time: u64,
    pub create_time: u64,
    /// Size in the file, bytes (also when the data were not kept).
    pub size: u64,
    /// The bytes (empty when [`ReadOptions::keep_attachment_data`] is false).
    pub data: Vec<u8>,
}

/// One message read from a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    pub topic: Arc<str>,
    /// Schema name of the channel, e.g. `evdp_msgs/msg/RigSample`.
    pub schema_name: Arc<str>,
    pub message_encoding: Arc<str>,
    pub channel_id: u16,
    pub sequence: u32,
    /// ns; receive time by this project's convention.
    pub log_time: u64,
    /// ns; source stamp by this project's convention.
    pub publish_time: u64,
    /// The payload (CDR with encapsulation header for `cdr` channels).
    pub data: Vec<u8>,
    /// The channel's schema text (decoding follows it, see [`RecordedMessage::decode`]).
    pub schema_text: Arc<str>,
    codec: Arc<schema_decode::Codec>,
    file: Arc<str>,
}

impl RecordedMessage {
    /// Whether the channel carries type `M` (schema name compared in `pkg/msg/Type` form).
    pub fn is<M: RosMessage>(&self) -> bool {
        same_type(&self.schema_name, M::TYPE_NAME)
    }

    /// Decodes the payload as `M`, checking the channel's schema name and encoding first.
    pub fn decode<M: RosMessage>(&self) -> Result<M> {
        if !self.is::<M>() {
            return Err(Error::SchemaMismatch {
                file: self.file.to_string(),
                topic: self.topic.to_string(),
                found: self.schema_name.to_string(),
                expected: M::TYPE_NAME,
            });
        }
        if &*self.message_encoding != "cdr" {
            return Err(Error::EncodingMismatch {
                file: self.file.to_string(),
                topic: self.topic.to_string(),
                found: self.message_encoding.to_string(),
            });
        }
        let decode_error = |source| Error::Decode {
            file: self.file.to_string(),
            topic: self.topic.to_string(),
            log_time: self.log_time,
            source,
        };
        let payload = self
            .codec
            .to_ours(M::TYPE_NAME, &self.schema_text, &self.data)
            .map_err(|e| match e {
                schema_decode::Transcode::Schema(detail) => Error::SchemaIncompatible {
                    file: self.file.to_string(),
                    topic: self.topic.to_string(),
                    type_name: M::TYPE_NAME,
                    detail,
                },
                schema_decode::Transcode::Payload(reason) => decode_error(DecodeError::Invalid {
                    type_name: M::TYPE_NAME,
                    reason,
                }),
            })?;
        M::decode(&payload).map_err(decode_error)
    }

    /// How the channel's recorded schema differs from ours for `M` (`Ok(None)`: the same
    /// layout, decoded on the fast path; `Err`: the schema cannot be followed).
    pub fn schema_report<M: RosMessage>(&self) -> Result<Option<SchemaReport>> {
        self.codec
            .report(M::TYPE_NAME, &self.schema_text)
            .map_err(|detail| Error::SchemaIncompatible {
                file: self.file.to_string(),
                topic: self.topic.to_string(),
                type_name: M::TYPE_NAME,
                detail,
            })
    }
}

fn same_type(a: &str, b: &str) -> bool {
    a == b
        || match (normalize_type_name(a, ""), normalize_type_name(b, "")) {
            (Some(a), Some(b)) => a == b,
            _ => false,
        }
}

/// Streams the messages of an MCAP file; see the [module docs](self).
///
/// ```no_run
/// use recordings::msgs::{RigSample, topics};
/// use recordings::reader::{ReadOptions, ReadStatus, Reader};
///
/// # fn main() -> recordings::Result<()> {
/// let mut reader = Reader::open("run.mcap", ReadOptions::default().topics([topics::RIG_SAMPLE]))?;
/// for message in &mut reader {
///     let sample: RigSample = message?.decode()?;
///     # let _ = sample;
/// }
/// if let ReadStatus::Damaged(damage) = reader.status() {
///     eprintln!("run.mcap is damaged after {} messages: {}", damage.messages_before, damage.detail);
/// }
/// # Ok(()) }
/// ```
pub struct Reader<R> {
    window: Window<R>,
    state: State,
    status: ReadStatus,
    damages: Vec<Damage>,
    done: bool,
    /// Emit chunks whole without decompressing them ([`inspect`]).
    skip_chunks: bool,
    /// The chunk whose records are being handed out.
    inner: Option<Inner>,
    /// Decompression buffer kept between chunks.
    spare: Vec<u8>,
    chunks: u64,
    /// Top-level (unchunked) message records seen so far.
    loose_messages: u64,
    /// Index in `damages` of a damaged chunk whose message index records may follow.
    lost_chunk: Option<usize>,
    /// Offset after which the last damage was recorded (to merge a scan with its cause).
    scanning_from: Option<u64>,
}

impl Reader<BufReader<File>> {
    /// Opens `path` for streaming.
    pub fn open(path: impl AsRef<Path>, options: ReadOptions) -> Result<Self> {
        let path = path.as_ref();
        let label = path.display().to_string();
        let file = File::open(path).map_err(|source| Error::Io {
            file: label.clone(),
            action: "cannot open file",
            source,
        })?;
        Reader::from_stream(BufReader::with_capacity(READ_SLICE, file), label, options)
    }
}

enum Step {
    /// Go on reading.
    Continue,
    Message(RecordedMessage),
    /// Stop (end of the file or final damage).
    Stop,
}

impl<R: Read> Reader<R> {
    /// Reads from any stream (pipe, `&[u8]`, ...); `label` names it in errors.
    pub fn from_stream(source: R, label: impl Into<String>, options: ReadOptions) -> Result<Self> {
        Self::with_mode(source, label.into(), options, false)
    }

    fn with_mode(
        source: R,
        label: String,
        options: ReadOptions,
        skip_chunks: bool,
    ) -> Result<Self> {
        let mut window = Window::new(source, 0);
        let io = |source| Error::Io {
            file: label.clone(),
            action: "cannot read",
            source,
        };
        // The start magic, checked here so that "not MCAP" is an error of its own and a file
        // cut inside the magic is an (empty) truncated recording.
        let full = window.fill(MAGIC.len()).map_err(io)?;
        let got = window.available().min(MAGIC.len());
        if window.bytes(got) != &MAGIC[..got] {
            return Err(Error::NotMcap { file: label });
        }
        window.advance(got);
        let mut reader = Reader {
            window,
            state: State::new(Arc::from(label.as_str()), options),
            status: ReadStatus::Reading,
            damages: Vec::new(),
            done: false,
            skip_chunks,
            inner: None,
            spare: Vec::new(),
            chunks: 0,
            loose_messages: 0,
            lost_chunk: None,
            scanning_from: None,
        };
        if !full {
            reader.damage(
                DamageKind::Truncated,
                0,
                None,
                format!("file ends inside the start magic ({got} of 8 bytes)"),
            );
            reader.finish();
        }
        Ok(reader)
    }

    /// Records one damage; returns it as an error (for strict mode).
    fn damage(
        &mut self,
        kind: DamageKind,
        offset: u64,
        chunk: Option<u64>,
        detail: String,
    ) -> Error {
        let messages_lost = if kind == DamageKind::Truncated {
            None
        } else {
            Some(0)
        };
        let damage = Damage {
            kind,
            offset,
            chunk,
            detail: detail.clone(),
            messages_before: self.state.messages_seen,
            messages_lost,
            bytes_skipped: 0,
        };
        if matches!(self.status, ReadStatus::Reading) {
            self.status = ReadStatus::Damaged(damage.clone());
        }
        self.damages.push(damage);
        Error::Damaged {
            file: self.state.file.to_string(),
            offset,
            detail,
        }
    }

    fn finish(&mut self) {
        self.done = true;
        self.inner = None;
        if matches!(self.status, ReadStatus::Reading) {
            self.status = ReadStatus::Complete;
        }
    }

    fn io_error(&mut self, source: std::io::Error) -> Error {
        self.done = true;
        Error::Io {
            file: self.state.file.to_string(),
            action: "cannot read",
            source,
        }
    }

    /// The next message that passes the filters, `None` at the end (see
    /// [`status`](Self::status) and [`damages`](Self::damages)). `Err` items are I/O errors of
    /// the source and, in strict mode, each damage.
    pub fn next_message(&mut self) -> Option<Result<RecordedMessage>> {
        loop {
            if let Some(inner) = self.inner.as_mut() {
                match scan::next_inner(&inner.data, &mut inner.pos) {
                    Ok(Some((opcode, a, b))) => {
                        let before = self.state.messages_seen;
                        let handled = self.state.handle(opcode, &inner.data[a..b]);
                        inner.messages += self.state.messages_seen - before;
                        match handled {
                            Handled::Nothing => continue,
                            Handled::Message(m) => return Some(Ok(m)),
                            Handled::Corrupt(detail) => {
                                let (offset, no) = (inner.chunk_offset, inner.chunk_no);
                                let detail =
                                    format!("chunk {no}: {detail}; the record was skipped");
                                let err =
                                    self.damage(DamageKind::Corrupt, offset, Some(no), detail);
                                if self.state.options.strict {
                                    return Some(Err(err));
                                }
                                continue;
                            }
                        }
                    }
                    Ok(None) => {
                        if let Some(inner) = self.inner.take() {
                            self.spare = inner.data;
                        }
                        continue;
                    }
                    Err(detail) => {
                        let (offset, no) = (inner.chunk_offset, inner.chunk_no);
                        let detail =
                            format!("chunk {no}: {detail}; the rest of the chunk was skipped");
                        if let Some(inner) = self.inner.take() {
                            self.spare = inner.data;
                        }
                        let err = self.damage(DamageKind::Corrupt, offset, Some(no), detail);
                        if self.state.options.strict {
                            return Some(Err(err));
                        }
                        continue;
                    }
                }
            }
            if self.done {
                return None;
            }
            let errors_before = self.damages.len();
            match self.step() {
                Err(e) => return Some(Err(e)),
                Ok(Step::Message(m)) => return Some(Ok(m)),
                Ok(Step::Stop) => self.finish(),
                Ok(Step::Continue) => {}
            }
            if self.state.options.strict && self.damages.len() > errors_before {
                let d = &self.damages[errors_before];
                return Some(Err(Error::Damaged {
                    file: self.state.file.to_string(),
                    offset: d.offset,
                    detail: d.detail.clone(),
                }));
            }
        }
    }

    /// Reads one top-level record.
    fn step(&mut self) -> Result<Step> {
        let at = self.window.offset();
        let have = match self.window.fill(HEADER_LEN) {
            Ok(h) => h,
            Err(e) => return Err(self.io_error(e)),
        };
        if !have {
            let detail = if self.window.available() == 0 {
                "file ends after the last complete record, without a footer (truncated)"
            } else {
                "file ends in the middle of a record (truncated)"
            };
            self.window.advance(self.window.available());
            let end = self.window.bytes_read();
            self.damage(DamageKind::Truncated, end, None, detail.to_string());
            return Ok(Step::Stop);
        }
        let (opcode, len) = scan::header(self.window.bytes(HEADER_LEN));
        let limit = self.state.options.record_length_limit as u64;
        if !scan::known_opcode(opcode) || len < scan::min_body(opcode) || len > limit {
            let detail = if scan::known_opcode(opcode) {
                format!("record (opcode {opcode:#04x}) with the impossible length {len} bytes")
            } else {
                format!("unknown record opcode {opcode:#04x}")
            };
            return self.resync(at, detail);
        }
        let need = HEADER_LEN + len as usize;
        match self.window.fill(need) {
            Ok(true) => {}
            Ok(false) => {
                // The record runs past the end: a truncated file, or a damaged length.
                return self.resync_or_truncated(at, opcode, len);
            }
            Err(e) => return Err(self.io_error(e)),
        }
        self.scanning_from = None;
        let step = self.record(at, opcode, need);
        self.window.advance(need);
        if opcode == op::FOOTER {
            return self.end_magic();
        }
        Ok(step)
    }

    /// Handles one complete top-level record of `need` bytes at the window position.
    fn record(&mut self, at: u64, opcode: u8, need: usize) -> Step {
        let body = &self.window.bytes(need)[HEADER_LEN..];
        match opcode {
            op::CHUNK => {
                let no = self.chunks;
                self.chunks += 1;
                self.lost_chunk = None;
                if self.skip_chunks {
                    return Step::Continue;
                }
                let limit = self.state.options.record_length_limit;
                let mut out = std::mem::take(&mut self.spare);
                let result =
                    scan::chunk_header(body).and_then(|c| scan::decompress(&c, limit, &mut out));
                match result {
                    Ok(()) => {
                        self.inner = Some(Inner {
                            data: out,
                            pos: 0,
                            chunk_offset: at,
                            chunk_no: no,
                            messages: 0,
                        });
                    }
                    Err(detail) => {
                        self.spare = out;
                        self.damage(
                            DamageKind::Corrupt,
                            at,
                            Some(no),
                            format!("chunk {no}: {detail}; the chunk was skipped"),
                        );
                        self.lost_chunk = Some(self.damages.len() - 1);
                    }
                }
                Step::Continue
            }
            op::MESSAGE_INDEX => {
                if let Some(k) = self.lost_chunk {
                    let n = scan::message_index_entries(body);
                    if let Some(d) = self.damages.get_mut(k) {
                        d.messages_lost = Some(d.messages_lost.unwrap_or(0) + n);
                    }
                }
                Step::Continue
            }
            _ => {
                self.lost_chunk = None;
                match self.state.handle(opcode, body) {
                    Handled::Nothing => Step::Continue,
                    Handled::Message(m) => {
                        self.loose_messages += 1;
                        Step::Message(m)
                    }
                    Handled::Corrupt(detail) => {
                        let lost = u64::from(opcode == op::MESSAGE);
                        self.damage(
                            DamageKind::Corrupt,
                            at,
                            None,
                            format!("{detail}; the record was skipped"),
                        );
                        if let Some(d) = self.damages.last_mut() {
                            d.messages_lost = Some(lost);
                        }
                        Step::Continue
                    }
                }
            }
        }
    }

    /// After the footer: the end magic.
    fn end_magic(&mut self) -> Result<Step> {
        let at = self.window.offset();
        match self.window.fill(MAGIC.len()) {
            Ok(true) if self.window.bytes(MAGIC.len()) == MAGIC => {
                self.window.advance(MAGIC.len());
                Ok(Step::Stop)
            }
            Ok(true) => {
                self.damage(
                    DamageKind::Corrupt,
                    at,
                    None,
                    "bad end magic after the footer".into(),
                );
                Ok(Step::Stop)
            }
            Ok(false) => {
                self.window.advance(self.window.available());
                let end = self.window.bytes_read();
                self.damage(
                    DamageKind::Truncated,
                    end,
                    None,
                    "file ends inside the end magic (truncated)".into(),
                );
                Ok(Step::Stop)
            }
            Err(e) => Err(self.io_error(e)),
        }
    }

    /// Reads (and discards) the remaining messages, so that metadata and attachments after them
    /// are known and the status is final. Returns the first error item.
    pub fn read_to_end(&mut self) -> Result<()> {
        while let Some(item) = self.next_message() {
            item?;
        }
        Ok(())
    }

    /// Where reading stands; final once `next_message` returned `None`. `Damaged` carries the
    /// first damage; [`damages`](Self::damages) lists all of them.
    pub fn status(&self) -> &ReadStatus {
        &self.status
    }

    /// Every damage found so far, in file order.
    pub fn damages(&self) -> &[Damage] {
        &self.damages
    }

    /// Whether any damage was found (a truncated or corrupt file).
    pub fn is_damaged(&self) -> bool {
        !self.damages.is_empty()
    }

    /// The label used in errors (the path for [`Reader::open`]).
    pub fn file(&self) -> &str {
        &self.state.file
    }

    /// Header profile (`ros2` for this crate's files), once read.
    pub fn profile(&self) -> Option<&str> {
        self.state.profile.as_deref()
    }

    /// Header library string, once read.
    pub fn library(&self) -> Option<&str> {
        self.state.library.as_deref()
    }

    /// Metadata records read so far, in file order.
    pub fn metadata(&self) -> &[MetadataRecord] {
        &self.state.metadata
    }

    /// The last metadata record named `name` read so far.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.state
            .metadata
            .iter()
            .rev()
            .find(|m| m.name == name)
            .map(|m| &m.entries)
    }

    /// Attachments read so far, in file order.
    pub fn attachments(&self) -> &[AttachmentRecord] {
        &self.state.attachments
    }

    /// The last attachment named `name` read so far.
    pub fn attachment(&self, name: &str) -> Option<&AttachmentRecord> {
        self.state.attachments.iter().rev().find(|a| a.name == name)
    }

    /// Channels seen so far, in file order.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        self.state
            .channel_order
            .iter()
            .filter_map(|id| self.state.channels.get(id))
            .map(|c| c.info.clone())
            .collect()
    }

    /// Schemas seen so far, in file order.
    pub fn schemas(&self) -> Vec<SchemaInfo> {
        self.state
            .schema_order
            .iter()
            .filter_map(|id| self.state.schemas.get(id))
            .cloned()
            .collect()
    }

    /// Messages read per channel id (all topics, before filtering).
    pub fn channel_counts(&self) -> BTreeMap<u16, u64> {
        self.state.counts.iter().map(|(k, v)| (*k, *v)).collect()
    }

    /// Smallest and largest log time of the messages read (all topics), ns.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        Some((self.state.first_log_time?, self.state.last_log_time?))
    }

    /// Chunk records seen so far.
    pub fn chunks(&self) -> u64 {
        self.chunks
    }

    /// Messages read (all topics, before filtering) and messages yielded so far.
    pub fn message_counts(&self) -> (u64, u64) {
        (self.state.messages_seen, self.state.messages_yielded)
    }

    /// Bytes consumed from the source so far.
    pub fn bytes_read(&self) -> u64 {
        self.window.offset()
    }
}

impl<R: Read> Iterator for Reader<R> {
    type Item = Result<RecordedMessage>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_message()
    }
}

/// A whole file read into memory (for tests, reports and small files).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recording {
    pub profile: Option<String>,
    pub library: Option<String>,
    pub channels: Vec<ChannelInfo>,
    pub messages: Vec<RecordedMessage>,
    pub metadata: Vec<MetadataRecord>,
    pub attachments: Vec<AttachmentRecord>,
    pub status: ReadStatus,
    /// Every damage found, in file order (`status` carries the first).
    pub damages: Vec<Damage>,
}

impl Recording {
    /// The last metadata record named `name`.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|m| m.name == name)
            .map(|m| &m.entries)
    }

    /// The last attachment named `name`.
    pub fn attachment(&self, name: &str) -> Option<&AttachmentRecord> {
        self.attachments.iter().rev().find(|a| a.name == name)
    }

    /// Decodes every message on `topic` as `M`.
    pub fn decode_topic<M: RosMessage>(&self, topic: &str) -> Result<Vec<M>> {
        self.messages
            .iter()
            .filter(|m| &*m.topic == topic)
            .map(|m| m.decode::<M>())
            .collect()
    }

    /// Message counts per topic.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let mut counts = BTreeMap::new();
        for m in &self.messages {
            *counts.entry(m.topic.to_string()).or_insert(0) += 1;
        }
        counts
    }
}

fn collect<R: Read>(mut reader: Reader<R>) -> Result<Recording> {
    let mut messages = Vec::new();
    while let Some(item) = reader.next_message() {
        messages.push(item?);
    }
    Ok(Recording {
        channels: reader.channels(),
        profile: reader.state.profile,
        library: reader.state.library,
        messages,
        metadata: reader.state.metadata,
        attachments: reader.state.attachments,
        status: reader.status,
        damages: reader.damages,
    })
}

/// Reads a whole file (messages, metadata, attachments); a damaged file gives what precedes the
/// damage, with [`Recording::status`] saying so.
pub fn read_all(path: impl AsRef<Path>, options: ReadOptions) -> Result<Recording> {
    collect(Reader::open(path, options)?)
}

/// Like [`read_all`] from bytes in memory.
pub fn read_all_from_bytes(bytes: &[u8], label: &str, options: ReadOptions) -> Result<Recording> {
    collect(Reader::from_stream(bytes, label, options)?)
}

/// What [`inspect`] finds without decompressing chunks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileInfo {
    pub profile: Option<String>,
    pub library: Option<String>,
    pub metadata: Vec<MetadataRecord>,
    pub attachments: Vec<AttachmentRecord>,
    pub chunks: u64,
    pub status: ReadStatus,
    pub damages: Vec<Damage>,
}

/// Scans the top-level records only (chunks are skipped, not decompressed): header, metadata,
/// attachments and whether the file is complete. Fast way to get `params.toml` before
/// replaying.
pub fn inspect(path: impl AsRef<Path>, options: ReadOptions) -> Result<FileInfo> {
    let path = path.as_ref();
    let label = path.display().to_string();
    let file = File::open(path).map_err(|source| Error::Io {
        file: label.clone(),
        action: "cannot open file",
        source,
    })?;
    inspect_stream(BufReader::with_capacity(READ_SLICE, file), label, options)
}

/// Like [`inspect`] on any stream.
pub fn inspect_stream<R: Read>(
    source: R,
    label: impl Into<String>,
    options: ReadOptions,
) -> Result<FileInfo> {
    let mut reader = Reader::with_mode(source, label.into(), options, true)?;
    reader.read_to_end()?;
    Ok(FileInfo {
        profile: reader.state.profile,
        library: reader.state.library,
        metadata: reader.state.metadata,
        attachments: reader.state.attachments,
        chunks: reader.chunks,
        status: reader.status,
        damages: reader.damages,
    })
}
