//! Streaming MCAP reader with recovery of truncated files.
//!
//! # How it reads
//! [`Reader`] drives the mcap crate's sans-io `LinearReader`
//! over any [`Read`] source (a `BufReader<File>` for [`Reader::open`]). Memory stays bounded
//! by the largest record, in practice one chunk (about 1 MiB uncompressed for files this crate
//! writes; [`ReadOptions::record_length_limit`] caps it for files from elsewhere), whatever the
//! file size: the reader holds one chunk, and a message's payload is copied out only if it
//! passes the topic and time filters. Bytes are fed in slices of at most 64 KiB as they arrive,
//! so a corrupt length field cannot make it allocate more than the file really holds.
//!
//! Why not mmap: a recording being recovered is often one a crashed or still-running process
//! was writing, and a mapped file that shrinks or changes under the reader kills it with
//! SIGBUS; plain reads report such problems as errors, and also work on pipes and stdin. Why
//! not the indexed reader: it needs the summary section, which is exactly what a truncated
//! file lacks; a linear pass in file order works for both.
//!
//! # Recovery
//! The reader checks the start magic itself (a stream that is not MCAP is
//! [`Error::NotMcap`]), then reads records in order. Chunk CRCs are checked before any message
//! of a chunk is handed out (`prevalidate_chunk_crcs`), so a damaged or half-written chunk
//! yields nothing rather than garbage. The first problem that stops reading (end of file in the
//! middle of a record, a chunk the writer never finished, a bad CRC, an inconsistent record)
//! ends the stream: every complete message before it has been yielded, and
//! [`Reader::status`] becomes [`ReadStatus::Damaged`] with the kind, the byte offset reached
//! and the number of messages before it. A complete file ends with [`ReadStatus::Complete`]
//! (the end magic after the footer was read). In [`strict`](ReadOptions::strict) mode the
//! damage is also returned as an [`Error::Damaged`] item. The writer flushes at least once per
//! second, so a crash loses at most about the last second (see [`crate::writer`]).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{BufReader, ErrorKind, Read};
use std::path::Path;
use std::sync::Arc;

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result};
use crate::msgs::RosMessage;
use crate::schema::normalize_type_name;

const MAGIC: &[u8] = &[0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
/// Largest slice handed to the sans-io reader per read call.
const READ_SLICE: usize = 64 * 1024;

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
    /// Bytes of the file consumed when the problem was found; the damaged record starts at or
    /// before this offset, after the last message yielded.
    pub offset: u64,
    pub detail: String,
    /// Messages (of all topics, before filtering) read before the damage.
    pub messages_before: u64,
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
        M::decode(&self.data).map_err(|source| Error::Decode {
            file: self.file.to_string(),
            topic: self.topic.to_string(),
            log_time: self.log_time,
            source,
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

struct SchemaEntry {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct ChannelEntry {
    info: ChannelInfo,
    topic: Arc<str>,
    schema_name: Arc<str>,
    message_encoding: Arc<str>,
}

/// Everything learnt from the records so far (kept apart from the sans-io reader so that a
/// record borrowed from it can be handled while updating this).
struct State {
    file: Arc<str>,
    options: ReadOptions,
    profile: Option<String>,
    library: Option<String>,
    schemas: HashMap<u16, SchemaEntry>,
    channels: HashMap<u16, ChannelEntry>,
    channel_order: Vec<u16>,
    metadata: Vec<MetadataRecord>,
    attachments: Vec<AttachmentRecord>,
    messages_seen: u64,
    messages_yielded: u64,
    chunks: u64,
}

enum Handled {
    Nothing,
    Message(RecordedMessage),
    Corrupt(String),
}

impl State {
    fn handle(&mut self, opcode: u8, data: &[u8]) -> Handled {
        if opcode == op::ATTACHMENT {
            return match parse_attachment(data, self.options.keep_attachment_data) {
                Ok(a) => {
                    self.attachments.push(a);
                    Handled::Nothing
                }
                Err(detail) => Handled::Corrupt(detail),
            };
        }
        if opcode == op::CHUNK {
            self.chunks += 1; // only seen when chunks are emitted whole (inspect)
            return Handled::Nothing;
        }
        if !matches!(
            opcode,
            op::HEADER | op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA
        ) {
            return Handled::Nothing; // indexes, statistics, footer, data end, unknown
        }
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => return Handled::Corrupt(format!("bad record (opcode {opcode:#04x}): {e}")),
        };
        match record {
            Record::Header(h) => {
                self.profile = Some(h.profile);
                self.library = Some(h.library);
                Handled::Nothing
            }
            Record::Schema { header, data } => {
                if header.id == 0 {
                    return Handled::Corrupt(format!(
                        "schema {} has the invalid id 0",
                        header.name
                    ));
                }
                if let Some(old) = self.schemas.get(&header.id) {
                    if old.name != header.name
                        || old.encoding != header.encoding
                        || old.data != *data
                    {
                        return Handled::Corrupt(format!(
                            "schema id {} is defined twice differently ({} and {})",
                            header.id, old.name, header.name
                        ));
                    }
                    return Handled::Nothing;
                }
                self.schemas.insert(
                    header.id,
                    SchemaEntry {
                        name: header.name,
                        encoding: header.encoding,
                        data: data.into_owned(),
                    },
                );
                Handled::Nothing
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding, schema_text) = if c.schema_id == 0 {
                    (String::new(), String::new(), String::new())
                } else {
                    match self.schemas.get(&c.schema_id) {
                        Some(s) => (
                            s.name.clone(),
                            s.encoding.clone(),
                            String::from_utf8_lossy(&s.data).into_owned(),
                        ),
                        None => {
                            return Handled::Corrupt(format!(
                                "channel {} refers to unknown schema id {}",
                                c.topic, c.schema_id
                            ))
                        }
                    }
                };
                let info = ChannelInfo {
                    id: c.id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema_name,
                    schema_encoding,
                    schema_text,
                    metadata: c.metadata,
                };
                if let Some(old) = self.channels.get(&c.id) {
                    if old.info != info {
                        return Handled::Corrupt(format!(
                            "channel id {} is defined twice differently ({} and {})",
                            c.id, old.info.topic, info.topic
                        ));
                    }
                    return Handled::Nothing;
                }
                self.channel_order.push(c.id);
                self.channels.insert(
                    c.id,
                    ChannelEntry {
                        topic: Arc::from(info.topic.as_str()),
                        schema_name: Arc::from(info.schema_name.as_str()),
                        message_encoding: Arc::from(info.message_encoding.as_str()),
                        info,
                    },
                );
                Handled::Nothing
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    return Handled::Corrupt(format!(
                        "message {} refers to unknown channel id {}",
                        header.sequence, header.channel_id
                    ));
                };
                self.messages_seen += 1;
                if !self.options.accepts(&channel.topic, header.log_time) {
                    return Handled::Nothing;
                }
                self.messages_yielded += 1;
                Handled::Message(RecordedMessage {
                    topic: Arc::clone(&channel.topic),
                    schema_name: Arc::clone(&channel.schema_name),
                    message_encoding: Arc::clone(&channel.message_encoding),
                    channel_id: header.channel_id,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                    file: Arc::clone(&self.file),
                })
            }
            Record::Metadata(m) => {
                self.metadata.push(MetadataRecord {
                    name: m.name,
                    entries: m.metadata,
                });
                Handled::Nothing
            }
            _ => Handled::Nothing,
        }
    }
}

/// Parses an attachment record body without trusting any length in it.
fn parse_attachment(body: &[u8], keep_data: bool) -> std::result::Result<AttachmentRecord, String> {
    let mut cur = Cursor { buf: body, at: 0 };
    let bad = |what: &str| format!("bad attachment record: {what}");
    let log_time = cur.u64().ok_or_else(|| bad("no log time"))?;
    let create_time = cur.u64().ok_or_else(|| bad("no create time"))?;
    let name = cur.string().ok_or_else(|| bad("bad name"))?;
    let media_type = cur.string().ok_or_else(|| bad("bad media type"))?;
    let len = cur.u64().ok_or_else(|| bad("no data length"))?;
    let data = cur
        .take(len)
        .ok_or_else(|| bad("data longer than the record"))?;
    let crc_end = cur.at;
    let crc = cur.u32().ok_or_else(|| bad("no CRC"))?;
    if crc != 0 {
        let calculated = crc32fast::hash(body.get(..crc_end).unwrap_or(&[]));
        if calculated != crc {
            return Err(format!(
                "attachment {name}: CRC mismatch (saved {crc:08X}, calculated {calculated:08X})"
            ));
        }
    }
    Ok(AttachmentRecord {
        name,
        media_type,
        log_time,
        create_time,
        size: len,
        data: if keep_data { data.to_vec() } else { Vec::new() },
    })
}

struct Cursor<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64) -> Option<&'a [u8]> {
        let n = usize::try_from(n).ok()?;
        let end = self.at.checked_add(n)?;
        let out = self.buf.get(self.at..end)?;
        self.at = end;
        Some(out)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn string(&mut self) -> Option<String> {
        let len = self.u32()?;
        String::from_utf8(self.take(u64::from(len))?.to_vec()).ok()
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
    source: R,
    linear: LinearReader,
    state: State,
    status: ReadStatus,
    bytes_read: u64,
    done: bool,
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

impl<R: Read> Reader<R> {
    /// Reads from any stream (pipe, `&[u8]`, ...); `label` names it in errors.
    pub fn from_stream(source: R, label: impl Into<String>, options: ReadOptions) -> Result<Self> {
        Self::with_linear_options(source, label.into(), options, false)
    }

    fn with_linear_options(
        mut source: R,
        label: String,
        options: ReadOptions,
        emit_chunks: bool,
    ) -> Result<Self> {
        let linear = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_prevalidate_chunk_crcs(!emit_chunks)
                .with_validate_chunk_crcs(!emit_chunks)
                .with_emit_chunks(emit_chunks)
                .with_record_length_limit(options.record_length_limit),
        );
        // The start magic, checked here so that "not MCAP" is an error of its own and a file
        // cut inside the magic is an (empty) truncated recording.
        let mut magic = [0u8; 8];
        let mut got = 0;
        while got < magic.len() {
            match source.read(&mut magic[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(Error::Io {
                        file: label,
                        action: "cannot read",
                        source,
                    })
                }
            }
        }
        if magic[..got] != MAGIC[..got] {
            return Err(Error::NotMcap { file: label });
        }
        let mut reader = Reader {
            source,
            linear,
            state: State {
                file: Arc::from(label.as_str()),
                options,
                profile: None,
                library: None,
                schemas: HashMap::new(),
                channels: HashMap::new(),
                channel_order: Vec::new(),
                metadata: Vec::new(),
                attachments: Vec::new(),
                messages_seen: 0,
                messages_yielded: 0,
                chunks: 0,
            },
            status: ReadStatus::Reading,
            bytes_read: got as u64,
            done: false,
        };
        if got < magic.len() {
            reader.damage(
                DamageKind::Truncated,
                format!("file ends inside the start magic ({got} of 8 bytes)"),
            );
        }
        Ok(reader)
    }

    fn damage(&mut self, kind: DamageKind, detail: String) -> Error {
        let damage = Damage {
            kind,
            offset: self.bytes_read,
            detail: detail.clone(),
            messages_before: self.state.messages_seen,
        };
        self.status = ReadStatus::Damaged(damage);
        self.done = true;
        Error::Damaged {
            file: self.state.file.to_string(),
            offset: self.bytes_read,
            detail,
        }
    }

    /// The next message that passes the filters, `None` at the end or at damage (see
    /// [`status`](Self::status)). `Err` items are I/O errors of the source and, in strict
    /// mode, damage.
    pub fn next_message(&mut self) -> Option<Result<RecordedMessage>> {
        if self.done {
            return None;
        }
        loop {
            let event = match self.linear.next_event() {
                None => {
                    self.status = ReadStatus::Complete;
                    self.done = true;
                    return None;
                }
                Some(Err(e)) => {
                    let (kind, detail) = classify(&e);
                    let err = self.damage(kind, detail);
                    return self.state.options.strict.then_some(Err(err));
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let want = need.clamp(1, READ_SLICE);
                    let buf = self.linear.insert(want);
                    let n = loop {
                        match self.source.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(source) => {
                                self.done = true;
                                return Some(Err(Error::Io {
                                    file: self.state.file.to_string(),
                                    action: "cannot read",
                                    source,
                                }));
                            }
                        }
                    };
                    self.linear.notify_read(n);
                    self.bytes_read += n as u64;
                }
                LinearReadEvent::Record { opcode, data } => match self.state.handle(opcode, data) {
                    Handled::Nothing => {}
                    Handled::Message(m) => return Some(Ok(m)),
                    Handled::Corrupt(detail) => {
                        let err = self.damage(DamageKind::Corrupt, detail);
                        return self.state.options.strict.then_some(Err(err));
                    }
                },
            }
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

    /// Where reading stands; final once `next_message` returned `None`.
    pub fn status(&self) -> &ReadStatus {
        &self.status
    }

    /// Whether reading stopped at damage (a truncated or corrupt file).
    pub fn is_damaged(&self) -> bool {
        matches!(self.status, ReadStatus::Damaged(_))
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

    /// Messages read (all topics, before filtering) and messages yielded so far.
    pub fn message_counts(&self) -> (u64, u64) {
        (self.state.messages_seen, self.state.messages_yielded)
    }

    /// Bytes consumed from the source so far.
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }
}

impl<R: Read> Iterator for Reader<R> {
    type Item = Result<RecordedMessage>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_message()
    }
}

fn classify(e: &mcap::McapError) -> (DamageKind, String) {
    use mcap::McapError as E;
    match e {
        E::UnexpectedEof => (
            DamageKind::Truncated,
            "file ends in the middle of a record (truncated)".to_string(),
        ),
        E::UnexpectedEoc => (
            DamageKind::Truncated,
            "chunk is inconsistent: a chunk the writer never finished (truncated), or corruption"
                .to_string(),
        ),
        other => (DamageKind::Corrupt, other.to_string()),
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
    let mut reader = Reader::with_linear_options(source, label.into(), options, true)?;
    reader.read_to_end()?;
    Ok(FileInfo {
        profile: reader.state.profile,
        library: reader.state.library,
        metadata: reader.state.metadata,
        attachments: reader.state.attachments,
        chunks: reader.state.chunks,
        status: reader.status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn not_mcap_is_an_error_naming_the_file() {
        let err = Reader::from_stream(&b"hello, world"[..], "run.mcap", ReadOptions::default())
            .err()
            .unwrap();
        assert_eq!(
            err.to_string(),
            "run.mcap: not an MCAP file (bad magic at offset 0)"
        );
    }

    #[test]
    fn empty_and_magic_prefix_are_truncated_recordings() {
        for n in 0..8 {
            let rec = read_all_from_bytes(&MAGIC[..n], "x.mcap", ReadOptions::default()).unwrap();
            assert!(rec.messages.is_empty());
            assert!(
                matches!(
                    rec.status,
                    ReadStatus::Damaged(Damage {
                        kind: DamageKind::Truncated,
                        ..
                    })
                ),
                "{n}"
            );
        }
    }

    /// The body of the first attachment record of an MCAP file (top-level records after the
    /// magic: opcode u8, length u64 LE, body).
    fn first_attachment_body(file: &[u8]) -> Vec<u8> {
        let mut at = MAGIC.len();
        while at + 9 <= file.len() {
            let len = u64::from_le_bytes(file[at + 1..at + 9].try_into().unwrap()) as usize;
            if file[at] == op::ATTACHMENT {
                return file[at + 9..at + 9 + len].to_vec();
            }
            at += 9 + len;
        }
        panic!("no attachment record in the file");
    }

    /// `parse_attachment`, failing the test with `case` if it panics.
    fn parse_no_panic(body: &[u8], case: &str) -> std::result::Result<AttachmentRecord, String> {
        std::panic::catch_unwind(|| parse_attachment(body, true))
            .unwrap_or_else(|_| panic!("parse_attachment panicked on {case}"))
    }

    #[test]
    fn attachment_parser_rejects_short_records() {
        use crate::msgs::{topics, Header, RigSample};
        use crate::writer::{EvdpMetadata, Recorder, RecorderOptions};
        const NAME: &str = "truth.toml";
        const MEDIA: &str = "application/toml";
        const DATA: &[u8] = b"[sensors]\nrate_hz = 1000.0\n";
        // a real attachment record, written by the crate's writer after one message (so its
        // log and create times are not 0)
        let t = 1_767_225_600_000_000_000u64;
        let mut rec = Recorder::new(
            std::io::Cursor::new(Vec::new()),
            "mem.mcap",
            &EvdpMetadata::default(),
            RecorderOptions::default(),
        )
        .unwrap();
        let sample = RigSample {
            header: Header::new(t, "rig"),
            ..Default::default()
        };
        rec.write(topics::RIG_SAMPLE, t, t, &sample).unwrap();
        rec.attach(NAME, MEDIA, DATA).unwrap();
        let file = rec.finish_into_inner().unwrap().1.into_inner();
        let body = first_attachment_body(&file);

        // layout: log time u64, create time u64, name, media type (u32 length + bytes each),
        // data length u64, data, CRC u32 of everything before it
        let media_at = 16 + 4 + NAME.len();
        let len_at = media_at + 4 + MEDIA.len();
        let data_at = len_at + 8;
        let crc_at = data_at + DATA.len();
        assert_eq!(body.len(), crc_at + 4, "writer's record layout");
        let crc = u32::from_le_bytes(body[crc_at..].try_into().unwrap());
        assert_eq!(crc, crc32fast::hash(&body[..crc_at]), "writer's CRC");
        assert_ne!(crc, 0, "the CRC check is exercised");

        // untouched: parses, with and without the data
        let expected = AttachmentRecord {
            name: NAME.into(),
            media_type: MEDIA.into(),
            log_time: t,
            create_time: t,
            size: DATA.len() as u64,
            data: DATA.to_vec(),
        };
        assert_eq!(
            parse_no_panic(&body, "the writer's record"),
            Ok(expected.clone())
        );
        assert_eq!(
            parse_attachment(&body, false),
            Ok(AttachmentRecord {
                data: Vec::new(),
                ..expected
            })
        );

        // truncated at every length: the first incomplete field is named
        let fields = [
            (8, "no log time"),
            (16, "no create time"),
            (media_at, "bad name"),
            (len_at, "bad media type"),
            (data_at, "no data length"),
            (crc_at, "data longer than the record"),
            (body.len(), "no CRC"),
        ];
        for n in 0..body.len() {
            let what = fields.iter().find(|(end, _)| n < *end).unwrap().1;
            let case = format!("the record truncated to {n} of {} bytes", body.len());
            let e = parse_no_panic(&body[..n], &case).expect_err(&case);
            assert_eq!(e, format!("bad attachment record: {what}"), "{case}");
        }

        let with = |at: usize, bytes: &[u8]| {
            let mut b = body.clone();
            b[at..at + bytes.len()].copy_from_slice(bytes);
            b
        };
        let rejected = |b: &[u8], case: &str, error: &str| {
            let e = parse_no_panic(b, case).expect_err(case);
            assert!(e.contains(error), "{case}: `{e}`, expected `{error}`");
        };
        let mismatch = format!("attachment {NAME}: CRC mismatch");

        // media type length past the end of the record, huge, or shorter (the data length is
        // then read from the media type's last byte); media type not UTF-8
        let past_end = (body.len() - media_at - 4 + 1) as u32;
        for l in [past_end, u32::MAX] {
            let case = format!("media type length {l}");
            rejected(&with(media_at, &l.to_le_bytes()), &case, "bad media type");
        }
        let shorter = (MEDIA.len() as u32 - 1).to_le_bytes();
        rejected(
            &with(media_at, &shorter),
            "media type length - 1",
            "data longer than the record",
        );
        rejected(
            &with(media_at + 4, &[0xFF]),
            "media type not UTF-8",
            "bad media type",
        );

        // data length: into the CRC, past the end, overflowing, or shorter (the CRC is then
        // read from the data's last byte)
        let n = DATA.len() as u64;
        for (l, error) in [
            (n + 1, "no CRC"),
            (n + 4, "no CRC"),
            (n + 5, "data longer than the record"),
            (u64::MAX, "data longer than the record"),
            (n - 1, mismatch.as_str()),
        ] {
            rejected(
                &with(len_at, &l.to_le_bytes()),
                &format!("data length {l}"),
                error,
            );
        }

        // CRC: a wrong CRC, or a changed byte under it (times, name, media type, data)
        let wrong = crc ^ 1;
        let e = parse_no_panic(&with(crc_at, &wrong.to_le_bytes()), "wrong CRC").unwrap_err();
        assert_eq!(
            e,
            format!("{mismatch} (saved {wrong:08X}, calculated {crc:08X})")
        );
        for at in [0, 8, 20, media_at + 4, data_at, crc_at - 1] {
            let b = with(at, &[body[at] ^ 0x20]);
            rejected(&b, &format!("byte {at} changed"), ": CRC mismatch");
        }
        // a zero CRC means "not computed" (MCAP) and is not checked
        let no_crc = with(crc_at, &[0; 4]);
        let mut b = no_crc.clone();
        b[data_at] ^= 0x20;
        assert_eq!(parse_no_panic(&no_crc, "CRC 0").unwrap().data, DATA);
        assert!(parse_no_panic(&b, "CRC 0, data changed").is_ok());

        // any single changed byte is rejected (structure or CRC), never a panic
        for at in 0..body.len() {
            for v in [0x00, 0xFF, body[at] ^ 0x80] {
                if v != body[at] {
                    let case = format!("byte {at} = {v:#04X}");
                    parse_no_panic(&with(at, &[v]), &case).expect_err(&case);
                }
            }
        }
    }
}
