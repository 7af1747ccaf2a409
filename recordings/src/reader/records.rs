//! The record level of the reader: schemas, channels, messages, metadata and attachments as
//! they are read, with the consistency checks (ids defined twice differently, unknown ids).

use std::collections::HashMap;
use std::sync::Arc;

use mcap::records::{op, Record};

use super::schema_decode::Codec;

use super::{
    AttachmentRecord, ChannelInfo, MetadataRecord, ReadOptions, RecordedMessage, SchemaInfo,
};

pub(super) struct ChannelEntry {
    pub(super) info: ChannelInfo,
    topic: Arc<str>,
    schema_name: Arc<str>,
    message_encoding: Arc<str>,
    schema_text: Arc<str>,
    codec: Arc<Codec>,
}

/// Everything learnt from the records so far (kept apart from the byte window so that a
/// record borrowed from it can be handled while updating this).
pub(super) struct State {
    pub(super) file: Arc<str>,
    pub(super) options: ReadOptions,
    pub(super) profile: Option<String>,
    pub(super) library: Option<String>,
    pub(super) schemas: HashMap<u16, SchemaInfo>,
    pub(super) schema_order: Vec<u16>,
    pub(super) channels: HashMap<u16, ChannelEntry>,
    pub(super) channel_order: Vec<u16>,
    pub(super) metadata: Vec<MetadataRecord>,
    pub(super) attachments: Vec<AttachmentRecord>,
    pub(super) messages_seen: u64,
    pub(super) messages_yielded: u64,
    pub(super) counts: HashMap<u16, u64>,
    pub(super) first_log_time: Option<u64>,
    pub(super) last_log_time: Option<u64>,
}

pub(super) enum Handled {
    Nothing,
    Message(RecordedMessage),
    Corrupt(String),
}

impl State {
    pub(super) fn new(file: Arc<str>, options: ReadOptions) -> State {
        State {
            file,
            options,
            profile: None,
            library: None,
            schemas: HashMap::new(),
            schema_order: Vec::new(),
            channels: HashMap::new(),
            channel_order: Vec::new(),
            metadata: Vec::new(),
            attachments: Vec::new(),
            messages_seen: 0,
            messages_yielded: 0,
            counts: HashMap::new(),
            first_log_time: None,
            last_log_time: None,
        }
    }

    pub(super) fn handle(&mut self, opcode: u8, data: &[u8]) -> Handled {
        if opcode == op::ATTACHMENT {
            return match parse_attachment(data, self.options.keep_attachment_data) {
                Ok(a) => {
                    self.attachments.push(a);
                    Handled::Nothing
                }
                Err(detail) => Handled::Corrupt(detail),
            };
        }
        if !matches!(
            opcode,
            op::HEADER | op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA
        ) {
            return Handled::Nothing; // indexes, statistics, footer, data end, unknown
        }
        let record = match parse(opcode, data) {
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
                self.schema_order.push(header.id);
                self.schemas.insert(
                    header.id,
                    SchemaInfo {
                        id: header.id,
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
                    schema_id: c.schema_id,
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
                        schema_text: Arc::from(info.schema_text.as_str()),
                        codec: Arc::new(Codec::new()),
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
                *self.counts.entry(header.channel_id).or_insert(0) += 1;
                let t = header.log_time;
                self.first_log_time = Some(self.first_log_time.map_or(t, |f| f.min(t)));
                self.last_log_time = Some(self.last_log_time.map_or(t, |l| l.max(t)));
                if !self.options.accepts(&channel.topic, header.log_time) {
                    return Handled::Nothing;
                }
                self.messages_yielded += 1;
                Handled::Message(RecordedMessage {
                    topic: Arc::clone(&channel.topic),
                    schema_name: Arc::clone(&channel.schema_name),
                    message_encoding: Arc::clone(&channel.message_encoding),
                    schema_text: Arc::clone(&channel.schema_text),
                    codec: Arc::clone(&channel.codec),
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

/// Parses the records the reader uses (header, schema, channel, message, metadata) without
/// trusting any length in them: every string, byte array and map is checked against the bytes
/// that are there before anything is allocated (the mcap crate's parser allocates a string's
/// declared length first: a damaged length of 4 GB costs 4 GB). Bytes after the last field
/// (padding a later format version may add) are ignored.
pub(super) fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    use mcap::records as r;
    use std::borrow::Cow;
    let mut cur = Cursor::new(body);
    let short = |what: &str| format!("record ends inside its {what}");
    Ok(match opcode {
        op::HEADER => Record::Header(r::Header {
            profile: cur.string().ok_or_else(|| short("profile"))?,
            library: cur.string().ok_or_else(|| short("library"))?,
        }),
        op::SCHEMA => {
            let id = cur.u16().ok_or_else(|| short("id"))?;
            let name = cur.string().ok_or_else(|| short("name"))?;
            let encoding = cur.string().ok_or_else(|| short("encoding"))?;
            let len = cur.u32().ok_or_else(|| short("data length"))?;
            let data = cur.take(u64::from(len)).ok_or_else(|| short("data"))?;
            Record::Schema {
                header: r::SchemaHeader { id, name, encoding },
                data: Cow::Borrowed(data),
            }
        }
        op::CHANNEL => Record::Channel(r::Channel {
            id: cur.u16().ok_or_else(|| short("id"))?,
            schema_id: cur.u16().ok_or_else(|| short("schema id"))?,
            topic: cur.string().ok_or_else(|| short("topic"))?,
            message_encoding: cur.string().ok_or_else(|| short("message encoding"))?,
            metadata: cur.string_map().ok_or_else(|| short("metadata"))?,
        }),
        op::MESSAGE => {
            let header = r::MessageHeader {
                channel_id: cur.u16().ok_or_else(|| short("channel id"))?,
                sequence: cur.u32().ok_or_else(|| short("sequence"))?,
                log_time: cur.u64().ok_or_else(|| short("log time"))?,
                publish_time: cur.u64().ok_or_else(|| short("publish time"))?,
            };
            Record::Message {
                header,
                data: Cow::Borrowed(cur.rest()),
            }
        }
        op::METADATA => Record::Metadata(r::Metadata {
            name: cur.string().ok_or_else(|| short("name"))?,
            metadata: cur.string_map().ok_or_else(|| short("map"))?,
        }),
        other => return Err(format!("opcode {other:#04x} is not parsed here")),
    })
}

/// Parses an attachment record body without trusting any length in it.
pub(super) fn parse_attachment(
    body: &[u8],
    keep_data: bool,
) -> std::result::Result<AttachmentRecord, String> {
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

pub(super) struct Cursor<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    pub(super) fn new(buf: &'a [u8]) -> Self {
        Cursor { buf, at: 0 }
    }
    pub(super) fn take(&mut self, n: u64) -> Option<&'a [u8]> {
        let n = usize::try_from(n).ok()?;
        let end = self.at.checked_add(n)?;
        let out = self.buf.get(self.at..end)?;
        self.at = end;
        Some(out)
    }
    pub(super) fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take(2)?.try_into().ok()?))
    }
    pub(super) fn rest(&mut self) -> &'a [u8] {
        let out = self.buf.get(self.at..).unwrap_or(&[]);
        self.at = self.buf.len();
        out
    }
    /// A map of strings: its byte length, then (key, value) strings, all inside it.
    pub(super) fn string_map(&mut self) -> Option<std::collections::BTreeMap<String, String>> {
        let len = self.u32()?;
        let mut inner = Cursor::new(self.take(u64::from(len))?);
        let mut map = std::collections::BTreeMap::new();
        while inner.at < inner.buf.len() {
            let k = inner.string()?;
            let v = inner.string()?;
            map.insert(k, v);
        }
        Some(map)
    }
    pub(super) fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    pub(super) fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    pub(super) fn string(&mut self) -> Option<String> {
        let len = self.u32()?;
        String::from_utf8(self.take(u64::from(len))?.to_vec()).ok()
    }
}
