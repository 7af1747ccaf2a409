//! [`Recorder`]: writes ROS 2-profile MCAP files that `ros2 bag`, Foxglove, the Python `mcap` /
//! `mcap-ros2-support` packages and `rosbags` open unchanged.
//!
//! What a file holds:
//! - header profile `ros2`; every channel has message encoding `cdr` and a schema with encoding
//!   `ros2msg` named `pkg/msg/Type` whose text is the `.msg` definition with its dependencies
//!   appended (see [`crate::schema`]);
//! - channel metadata `offered_qos_profiles` (the YAML text rosbag2 writes; reliable, volatile,
//!   keep-last 100 unless configured otherwise);
//! - a metadata record `evdp` (the caller's [`EvdpMetadata`]) and a metadata record `rosbag2`
//!   (see below), both written when the file is created so that a file cut short by a crash
//!   still carries them; `rosbag2` is written again, complete, by [`Recorder::finish`];
//! - attachments added with [`Recorder::attach`] (e.g. `params.toml`, the DBC);
//! - zstd-compressed chunks, closed (flushed) at least once per second of log time and, unless
//!   disabled, of wall time, so that a crash loses at most about the last second. Everything
//!   written before the last flush is readable from a truncated file (see
//!   [`crate::reader`], which recovers such files).
//!
//! # The `rosbag2` metadata record
//! rosbag2's MCAP storage plugin reads a metadata record named `rosbag2` holding the key
//! `serialized_metadata`: the YAML of its `BagMetadata` (version, storage identifier, duration,
//! start, counts, topics with their QoS, files, `custom_data`, `ros_distro`). Older plugins
//! (Humble) wrote only a key `ROS_DISTRO`, which newer ones still read as a fallback; this
//! writer writes both. The version in `serialized_metadata` also tells rosbag2 how to parse the
//! channels' `offered_qos_profiles` (version 9, Jazzy and later: named enums such as
//! `reliable`; version 8 and older: numbers). rosbag2 assumes version 8 when the record is
//! missing, which would make it misread version-9 QoS text: that is why the record goes at the
//! start of the file and not only at the end, where a crash would lose it. rosbag2 takes message
//! counts, topics and times from the summary section, not from this YAML.
//!
//! # Errors and `Drop`
//! [`Recorder::finish`] writes the summary and returns any error. Dropping a recorder without
//! calling it makes a best-effort finish and **ignores errors**: always call `finish`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::error::{Error, Result};
use crate::msgs::RosMessage;

/// Name of the metadata record with the twin's own run information.
pub const EVDP_METADATA_NAME: &str = "evdp";
/// Name of the metadata record rosbag2 reads.
pub const ROSBAG2_METADATA_NAME: &str = "rosbag2";
/// The MCAP profile written.
pub const PROFILE: &str = "ros2";
/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// The schema encoding of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";

/// QoS history policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    KeepLast(u32),
    KeepAll,
}

/// QoS reliability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable,
    BestEffort,
}

/// QoS durability policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    TransientLocal,
}

/// The offered QoS recorded for a channel (`offered_qos_profiles`). Deadline, lifespan and
/// liveliness lease are "infinite" and liveliness is automatic, as for a default ROS 2
/// publisher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub history: History,
    pub reliability: Reliability,
    pub durability: Durability,
}

impl Default for Qos {
    /// Reliable, volatile, keep-last 100 (CONTRACT.md section 2).
    fn default() -> Self {
        Qos {
            history: History::KeepLast(100),
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
        }
    }
}

/// Which generation of rosbag2 metadata to write (it decides how QoS enums are spelled).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rosbag2Dialect {
    /// Metadata version 9 (Jazzy and later): `history: keep_last`, `reliability: reliable`...
    #[default]
    V9,
    /// Metadata version 8 (what Humble/Iron readers parse): numeric enums.
    V8,
}

impl Rosbag2Dialect {
    /// The metadata version number.
    pub fn version(self) -> u32 {
        match self {
            Rosbag2Dialect::V9 => 9,
            Rosbag2Dialect::V8 => 8,
        }
    }
}

/// "Infinite" duration as rosbag2 writes it (RMW_DURATION_INFINITE).
const INFINITE_SEC: u64 = 9_223_372_036;
const INFINITE_NSEC: u64 = 854_775_807;

impl Qos {
    /// The `offered_qos_profiles` YAML text (a list of one profile) as rosbag2 writes it into
    /// channel metadata, in the given dialect.
    pub fn offered_qos_profiles_yaml(&self, dialect: Rosbag2Dialect) -> String {
        let mut out = String::new();
        self.write_yaml_item(&mut out, "", dialect);
        out.trim_end().to_string()
    }

    /// Writes `- history: ...` lines, each prefixed by `indent`.
    fn write_yaml_item(&self, out: &mut String, indent: &str, dialect: Rosbag2Dialect) {
        let v9 = dialect == Rosbag2Dialect::V9;
        let (history, depth) = match self.history {
            History::KeepLast(depth) => (if v9 { "keep_last" } else { "1" }, depth),
            History::KeepAll => (if v9 { "keep_all" } else { "2" }, 0),
        };
        let reliability = match (self.reliability, v9) {
            (Reliability::Reliable, true) => "reliable",
            (Reliability::BestEffort, true) => "best_effort",
            (Reliability::Reliable, false) => "1",
            (Reliability::BestEffort, false) => "2",
        };
        let durability = match (self.durability, v9) {
            (Durability::Volatile, true) => "volatile",
            (Durability::TransientLocal, true) => "transient_local",
            (Durability::Volatile, false) => "2",
            (Durability::TransientLocal, false) => "1",
        };
        let liveliness = if v9 { "automatic" } else { "1" };
        let time = |name: &str| {
            format!("{indent}  {name}:\n{indent}    sec: {INFINITE_SEC}\n{indent}    nsec: {INFINITE_NSEC}\n")
        };
        out.push_str(&format!("{indent}- history: {history}\n"));
        out.push_str(&format!("{indent}  depth: {depth}\n"));
        out.push_str(&format!("{indent}  reliability: {reliability}\n"));
        out.push_str(&format!("{indent}  durability: {durability}\n"));
        out.push_str(&time("deadline"));
        out.push_str(&time("lifespan"));
        out.push_str(&format!("{indent}  liveliness: {liveliness}\n"));
        out.push_str(&time("liveliness_lease_duration"));
        out.push_str(&format!(
            "{indent}  avoid_ros_namespace_conventions: false\n"
        ));
    }
}

/// The twin's run information, written as the metadata record `evdp` (all values are strings
/// in MCAP metadata; numbers are written in Rust's shortest round-trip form, SI units).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvdpMetadata {
    /// Key `program_version`: the evdp program version (and git revision if known).
    pub program_version: String,
    /// Key `parameter_hash`: hash of the full parameter set (the `params.toml` attachment).
    pub parameter_hash: String,
    /// Key `step_size_s`: the fixed integration step, s.
    pub step_size_s: f64,
    /// Key `integrator`: the integrator's name.
    pub integrator: String,
    /// Key `synthetic`: `true` for data made by the rig emulator, `false` for real rig data.
    pub synthetic: bool,
    /// Further keys (e.g. `model_variant`, `duty_cycle`, `bus`); they override nothing above.
    pub extra: BTreeMap<String, String>,
}

impl EvdpMetadata {
    /// The key/value map written to the file.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("program_version".into(), self.program_version.clone());
        map.insert("parameter_hash".into(), self.parameter_hash.clone());
        map.insert("step_size_s".into(), format!("{}", self.step_size_s));
        map.insert("integrator".into(), self.integrator.clone());
        map.insert("synthetic".into(), self.synthetic.to_string());
        map
    }
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    Zstd,
    Lz4,
}

/// Options for a [`Recorder`]. `Default` gives the project's conventions.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Chunk compression; default zstd. `None` writes uncompressed chunks.
    pub compression: Option<Compression>,
    /// Compression level; 0 = the compressor's default.
    pub compression_level: u32,
    /// zstd worker threads; 0 (default) compresses on the calling thread, which keeps the output
    /// byte-for-byte reproducible and suits a 2-core machine.
    pub compression_threads: u32,
    /// Upper bound on the uncompressed size of a chunk, bytes (default 1 MiB).
    pub chunk_size: u64,
    /// Close the current chunk when this much log time has passed since the last flush
    /// (default 1 s). `None` disables the log-time rule.
    pub flush_log_interval: Option<Duration>,
    /// Close the current chunk when this much wall time has passed since the last flush
    /// (default 1 s), checked on every write and by [`Recorder::tick`]. Set `None` for
    /// byte-identical output across runs (chunk boundaries then depend on log time only).
    pub flush_wall_interval: Option<Duration>,
    /// QoS recorded for topics without an entry in `topic_qos`.
    pub default_qos: Qos,
    /// Per-topic QoS.
    pub topic_qos: BTreeMap<String, Qos>,
    /// rosbag2 metadata generation.
    pub rosbag2_dialect: Rosbag2Dialect,
    /// Value of `ros_distro` / `ROS_DISTRO` in the `rosbag2` record (informational; default
    /// `jazzy`, the distribution whose metadata dialect is written by default).
    pub ros_distro: String,
    /// `custom_data` entries of the rosbag2 metadata.
    pub rosbag2_custom_data: BTreeMap<String, String>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        RecorderOptions {
            compression: Some(Compression::Zstd),
            compression_level: 0,
            compression_threads: 0,
            chunk_size: 1024 * 1024,
            flush_log_interval: Some(Duration::from_secs(1)),
            flush_wall_interval: Some(Duration::from_secs(1)),
            default_qos: Qos::default(),
            topic_qos: BTreeMap::new(),
            rosbag2_dialect: Rosbag2Dialect::V9,
            ros_distro: "jazzy".into(),
            rosbag2_custom_data: BTreeMap::new(),
        }
    }
}

impl RecorderOptions {
    /// The mcap crate's write options matching these options (profile `ros2`). Public so that
    /// benchmarks and tests can build a bare mcap writer with the same chunking and compression.
    pub fn mcap_write_options(&self) -> mcap::WriteOptions {
        let compression = self.compression.map(|c| match c {
            Compression::Zstd => mcap::Compression::Zstd,
            Compression::Lz4 => mcap::Compression::Lz4,
        });
        mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!(
                "evdp-recordings/",
                env!("CARGO_PKG_VERSION"),
                " (mcap-rust)"
            ))
            .compression(compression)
            .compression_level(self.compression_level)
            .compression_threads(self.compression_threads)
            .chunk_size(Some(self.chunk_size))
            .use_chunks(true)
    }
}

/// Counters of a [`Recorder`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Messages written so far.
    pub messages: u64,
    /// Flushes (chunk closes by the flush rules or by [`Recorder::flush`]).
    pub flushes: u64,
    /// Messages written before the last flush: a file cut anywhere after
    /// `bytes_flushed` still yields at least these.
    pub messages_flushed: u64,
    /// File length at the last flush, bytes.
    pub bytes_flushed: u64,
}

/// One channel in a finished recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSummary {
    pub topic: String,
    pub type_name: String,
    pub messages: u64,
}

/// What [`Recorder::finish`] returns.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordingSummary {
    pub messages: u64,
    pub channels: Vec<ChannelSummary>,
    /// log time of the first and last message, ns (0, 0 without messages).
    pub log_time_range: (u64, u64),
    pub bytes: u64,
    pub flushes: u64,
}

/// Position tracking shared between the recorder and the wrapped writer.
#[derive(Debug, Default)]
struct Position {
    now: AtomicU64,
    end: AtomicU64,
}

/// Wraps the output to know the file length at each flush (the mcap writer owns the stream).
struct Tracked<W> {
    inner: W,
    position: Arc<Position>,
}

impl<W: Write> Write for Tracked<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        let now = self.position.now.fetch_add(n as u64, Ordering::Relaxed) + n as u64;
        self.position.end.fetch_max(now, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Tracked<W> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let at = self.inner.seek(pos)?;
        self.position.now.store(at, Ordering::Relaxed);
        self.position.end.fetch_max(at, Ordering::Relaxed);
        Ok(at)
    }
}

struct ChannelEntry {
    topic: String,
    id: u16,
    type_name: String,
    sequence: u32,
    messages: u64,
}

/// Writes a ROS 2-profile MCAP recording. See the [module docs](self).
///
/// ```no_run
/// use recordings::msgs::{Header, RigSample, topics};
/// use recordings::writer::{EvdpMetadata, Recorder, RecorderOptions};
///
/// # fn main() -> recordings::Result<()> {
/// let evdp = EvdpMetadata { program_version: "0.1.0".into(), synthetic: true, ..Default::default() };
/// let mut rec = Recorder::create("run.mcap", &evdp, RecorderOptions::default())?;
/// rec.attach("params.toml", "application/toml", b"[pump]\n")?;
/// let t = 1_700_000_000_000_000_000;
/// let sample = RigSample { header: Header::new(t, "rig"), ..Default::default() };
/// rec.write(topics::RIG_SAMPLE, t, t, &sample)?;
/// let summary = rec.finish()?; // errors surface here; Drop would ignore them
/// # let _ = summary; Ok(()) }
/// ```
pub struct Recorder<W: Write + Seek> {
    writer: Option<mcap::Writer<Tracked<W>>>,
    file: String,
    file_name: Option<String>,
    options: RecorderOptions,
    position: Arc<Position>,
    schemas: HashMap<String, u16>,
    /// In registration order; a linear scan beats hashing for the handful of topics a run has.
    channels: Vec<ChannelEntry>,
    scratch: Vec<u8>,
    stats: RecorderStats,
    log_range: Option<(u64, u64)>,
    last_flush_log: Option<u64>,
    last_flush_wall: Instant,
    unflushed: bool,
    /// `(partial, destination)` of a file made by [`Recorder::create`]: the data go to
    /// `partial` and [`Recorder::finish`] renames it to `destination`.
    rename: Option<(PathBuf, PathBuf)>,
}

impl Recorder<BufWriter<File>> {
    /// Starts a recording for `path`. The data are written to `PATH.partial` (see
    /// [`partial_path`]) and renamed to `path` by [`finish`](Self::finish), so `path` appears
    /// only complete (indexed) and an existing file there is kept until then. After a crash
    /// `PATH.partial` holds every flushed chunk (readable and recoverable: the reader's
    /// truncation recovery); dropped without `finish` (an error), the recorder finishes it
    /// best-effort and leaves it as `PATH.partial`, or removes it when no message was
    /// written. The `evdp` and an initial `rosbag2` metadata record are written at once.
    pub fn create(
        path: impl AsRef<Path>,
        evdp: &EvdpMetadata,
        options: RecorderOptions,
    ) -> Result<Self> {
        let path = path.as_ref();
        let label = path.display().to_string();
        let partial = partial_path(path);
        let file = File::create(&partial).map_err(|source| Error::Io {
            file: label.clone(),
            action: "cannot create file",
            source,
        })?;
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        let mut rec = Self::start(
            BufWriter::with_capacity(256 * 1024, file),
            label,
            name,
            evdp,
            options,
        );
        match &mut rec {
            Ok(r) => r.rename = Some((partial, path.to_path_buf())),
            Err(_) => {
                let _ = std::fs::remove_file(&partial);
            }
        }
        rec
    }
}

/// Where [`Recorder::create`] writes a recording for `path` until it is finished:
/// `PATH.partial` beside it (same directory, so the final rename cannot cross file systems).
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(".partial");
    PathBuf::from(s)
}

impl<W: Write + Seek> Recorder<W> {
    /// Starts a recording on any seekable stream (e.g. `Cursor<Vec<u8>>`); `label` names it in
    /// errors.
    pub fn new(
        writer: W,
        label: impl Into<String>,
        evdp: &EvdpMetadata,
        options: RecorderOptions,
    ) -> Result<Self> {
        Self::start(writer, label.into(), None, evdp, options)
    }

    fn start(
        mut writer: W,
        file: String,
        file_name: Option<String>,
        evdp: &EvdpMetadata,
        options: RecorderOptions,
    ) -> Result<Self> {
        let start = writer.stream_position().map_err(|source| Error::Io {
            file: file.clone(),
            action: "cannot query stream position",
            source,
        })?;
        let position = Arc::new(Position {
            now: AtomicU64::new(start),
            end: AtomicU64::new(start),
        });
        let tracked = Tracked {
            inner: writer,
            position: Arc::clone(&position),
        };
        let mcap_writer = options
            .mcap_write_options()
            .create(tracked)
            .map_err(|e| writer_error(&file, "cannot start the file", e))?;
        let mut rec = Recorder {
            writer: Some(mcap_writer),
            file,
            file_name,
            options,
            position,
            schemas: HashMap::new(),
            channels: Vec::new(),
            scratch: Vec::with_capacity(512),
            stats: RecorderStats::default(),
            log_range: None,
            last_flush_log: None,
            last_flush_wall: Instant::now(),
            unflushed: false,
            rename: None,
        };
        rec.write_metadata(EVDP_METADATA_NAME, &evdp.to_map())?;
        let rosbag2 = rec.rosbag2_metadata();
        rec.write_metadata(ROSBAG2_METADATA_NAME, &rosbag2)?;
        rec.flush()?;
        Ok(rec)
    }

    /// The label used in errors (the path for [`Recorder::create`]).
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Counters so far.
    pub fn stats(&self) -> RecorderStats {
        self.stats
    }

    /// Writes one message on `topic` (registering the channel and schema on first use).
    /// `log_time_ns` is the receive time and `publish_time_ns` the source stamp, both ns since
    /// the Unix epoch (CONTRACT.md section 4).
    pub fn write<M: RosMessage>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        msg: &M,
    ) -> Result<()> {
        let mut buf = std::mem::take(&mut self.scratch);
        let result = match msg.encode_into(&mut buf) {
            Ok(()) => self.write_payload(
                topic,
                M::TYPE_NAME,
                M::schema_text,
                log_time_ns,
                publish_time_ns,
                &buf,
            ),
            Err(source) => Err(Error::Encode {
                file: self.file.clone(),
                topic: topic.to_string(),
                source,
            }),
        };
        self.scratch = buf;
        result
    }

    /// Writes an already encoded CDR payload (with encapsulation header) of any ROS 2 type,
    /// e.g. when copying a channel from another recording. `schema_text` is the full `ros2msg`
    /// text, used when the topic is first seen.
    pub fn write_serialized(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        payload: &[u8],
    ) -> Result<()> {
        self.write_payload(
            topic,
            type_name,
            || schema_text.to_string(),
            log_time_ns,
            publish_time_ns,
            payload,
        )
    }

    fn write_payload(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: impl FnOnce() -> String,
        log_time: u64,
        publish_time: u64,
        payload: &[u8],
    ) -> Result<()> {
        self.apply_log_flush_rule(log_time)?;
        let index = match self.channels.iter().position(|c| c.topic == topic) {
            Some(index) => index,
            None => self.register(topic, type_name, schema_text())?,
        };
        let entry = &self.channels[index];
        if entry.type_name != type_name {
            return Err(Error::TopicTypeConflict {
                file: self.file.clone(),
                topic: topic.to_string(),
                existing: entry.type_name.clone(),
                requested: type_name.to_string(),
            });
        }
        self.write_on(index, log_time, publish_time, payload)
    }

    /// The index of `topic`'s channel (for [`write_serialized_on`](Self::write_serialized_on)),
    /// None before its first message.
    pub fn channel_index(&self, topic: &str) -> Option<usize> {
        self.channels.iter().position(|c| c.topic == topic)
    }

    /// [`write_serialized`](Self::write_serialized) on a channel already written to, by its
    /// [`channel_index`](Self::channel_index): no lookup by name (the recorder thread's path).
    pub fn write_serialized_on(
        &mut self,
        channel: usize,
        log_time_ns: u64,
        publish_time_ns: u64,
        payload: &[u8],
    ) -> Result<()> {
        if channel >= self.channels.len() {
            return Err(Error::Thread {
                file: self.file.clone(),
                detail: format!("no channel with index {channel}"),
            });
        }
        self.apply_log_flush_rule(log_time_ns)?;
        self.write_on(channel, log_time_ns, publish_time_ns, payload)
    }

    /// Log-time rule: close the chunk before the first message a full interval after the last
    /// flush, so chunks end on interval boundaries of log time.
    fn apply_log_flush_rule(&mut self, log_time: u64) -> Result<()> {
        if let Some(interval) = self.options.flush_log_interval {
            match self.last_flush_log {
                Some(last) if log_time >= last.saturating_add(duration_ns(interval)) => {
                    if self.unflushed {
                        self.flush()?;
                    }
                    self.last_flush_log = Some(log_time);
                }
                None => self.last_flush_log = Some(log_time),
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// Writes a message on the channel at `index` (registered, type checked).
    fn write_on(
        &mut self,
        index: usize,
        log_time: u64,
        publish_time: u64,
        payload: &[u8],
    ) -> Result<()> {
        let entry = &mut self.channels[index];
        let header = mcap::records::MessageHeader {
            channel_id: entry.id,
            sequence: entry.sequence,
            log_time,
            publish_time,
        };
        entry.sequence = entry.sequence.wrapping_add(1);
        entry.messages += 1;
        let file = &self.file;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        if let Err(e) = writer.write_to_known_channel(&header, payload) {
            let topic = &self.channels[index].topic;
            return Err(writer_error(
                file,
                &format!("cannot write a message on {topic}"),
                e,
            ));
        }
        self.stats.messages += 1;
        self.unflushed = true;
        self.log_range = Some(match self.log_range {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
        self.tick()
    }

    /// Adds schema (once per type) and channel; returns the channel's index.
    fn register(&mut self, topic: &str, type_name: &str, schema_text: String) -> Result<usize> {
        if schema_text.is_empty() {
            return Err(Error::NoSchema {
                file: self.file.clone(),
                type_name: type_name.to_string(),
            });
        }
        let file = &self.file;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        let schema_id = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let id = writer
                    .add_schema(type_name, SCHEMA_ENCODING, schema_text.as_bytes())
                    .map_err(|e| {
                        writer_error(file, &format!("cannot add schema {type_name}"), e)
                    })?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        let qos = self
            .options
            .topic_qos
            .get(topic)
            .copied()
            .unwrap_or(self.options.default_qos);
        let mut metadata = BTreeMap::new();
        metadata.insert(
            "offered_qos_profiles".to_string(),
            qos.offered_qos_profiles_yaml(self.options.rosbag2_dialect),
        );
        let id = writer
            .add_channel(schema_id, topic, MESSAGE_ENCODING, &metadata)
            .map_err(|e| writer_error(file, &format!("cannot add channel {topic}"), e))?;
        self.channels.push(ChannelEntry {
            topic: topic.to_string(),
            id,
            type_name: type_name.to_string(),
            sequence: 0,
            messages: 0,
        });
        Ok(self.channels.len() - 1)
    }

    /// Applies the wall-time flush rule now. Call it periodically when messages may stop
    /// arriving for a while, so buffered messages still reach the file within the interval.
    pub fn tick(&mut self) -> Result<()> {
        if let Some(interval) = self.options.flush_wall_interval {
            if self.unflushed && self.last_flush_wall.elapsed() >= interval {
                self.flush()?;
            }
        }
        Ok(())
    }

    /// Closes the current chunk and flushes the stream: everything written so far is then
    /// readable even if the process dies right after.
    pub fn flush(&mut self) -> Result<()> {
        let file = &self.file;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        writer
            .flush()
            .map_err(|e| writer_error(file, "cannot flush", e))?;
        self.stats.flushes += 1;
        self.stats.messages_flushed = self.stats.messages;
        self.stats.bytes_flushed = self.position.end.load(Ordering::Relaxed);
        self.last_flush_wall = Instant::now();
        self.unflushed = false;
        Ok(())
    }

    /// Writes a metadata record (closes the current chunk first, as MCAP requires).
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        let file = &self.file;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: map.clone(),
            })
            .map_err(|e| writer_error(file, &format!("cannot write metadata {name}"), e))
    }

    /// Adds an attachment (e.g. `params.toml` as `application/toml`, the DBC as
    /// `text/plain`). Its log and create times are the latest log time written so far (0
    /// before any message), which keeps output reproducible.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<()> {
        let time = self.log_range.map(|(_, last)| last).unwrap_or(0);
        let file = &self.file;
        let writer = self
            .writer
            .as_mut()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        writer
            .attach(&mcap::Attachment {
                log_time: time,
                create_time: time,
                name: name.to_string(),
                media_type: media_type.to_string(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| writer_error(file, &format!("cannot write attachment {name}"), e))
    }

    /// The `rosbag2` metadata record for the current state.
    fn rosbag2_metadata(&self) -> BTreeMap<String, String> {
        let (start, end) = self.log_range.unwrap_or((0, 0));
        let topics: Vec<Rosbag2Topic<'_>> = self
            .channels
            .iter()
            .map(|entry| Rosbag2Topic {
                name: &entry.topic,
                type_name: &entry.type_name,
                qos: self
                    .options
                    .topic_qos
                    .get(entry.topic.as_str())
                    .copied()
                    .unwrap_or(self.options.default_qos),
                messages: entry.messages,
            })
            .collect();
        let yaml = rosbag2_serialized_metadata(&Rosbag2Info {
            dialect: self.options.rosbag2_dialect,
            start_ns: start,
            duration_ns: end - start,
            messages: self.stats.messages,
            topics: &topics,
            file_name: self.file_name.as_deref(),
            custom_data: &self.options.rosbag2_custom_data,
            ros_distro: &self.options.ros_distro,
        });
        let mut map = BTreeMap::new();
        map.insert("serialized_metadata".to_string(), yaml);
        map.insert("ROS_DISTRO".to_string(), self.options.ros_distro.clone());
        map
    }

    /// Writes the final `rosbag2` metadata record and the summary section (statistics, chunk,
    /// message, attachment and metadata indexes), then flushes the stream. Returns the first
    /// error; after an error the file is still readable up to the last flush.
    pub fn finish(self) -> Result<RecordingSummary> {
        self.finish_into_inner().map(|(summary, _)| summary)
    }

    /// Like [`finish`](Self::finish), also handing back the stream (e.g. the `Vec<u8>` of a
    /// `Cursor`).
    pub fn finish_into_inner(mut self) -> Result<(RecordingSummary, W)> {
        let rosbag2 = self.rosbag2_metadata();
        self.write_metadata(ROSBAG2_METADATA_NAME, &rosbag2)?;
        let file = self.file.clone();
        let mut writer = self
            .writer
            .take()
            .ok_or_else(|| Error::Finished { file: file.clone() })?;
        let summary = writer
            .finish()
            .map_err(|e| writer_error(&file, "cannot write the summary", e))?;
        let mut tracked = writer.into_inner();
        tracked.flush().map_err(|source| Error::Io {
            file: file.clone(),
            action: "cannot flush",
            source,
        })?;
        if let Some((partial, dest)) = self.rename.take() {
            std::fs::rename(&partial, &dest).map_err(|source| Error::Io {
                file: file.clone(),
                action: "cannot move the finished recording into place",
                source,
            })?;
        }
        let result = RecordingSummary {
            messages: summary
                .stats
                .as_ref()
                .map(|s| s.message_count)
                .unwrap_or(self.stats.messages),
            channels: self
                .channels
                .iter()
                .map(|entry| ChannelSummary {
                    topic: entry.topic.clone(),
                    type_name: entry.type_name.clone(),
                    messages: entry.messages,
                })
                .collect(),
            log_time_range: self.log_range.unwrap_or((0, 0)),
            bytes: self.position.end.load(Ordering::Relaxed),
            flushes: self.stats.flushes,
        };
        Ok((result, tracked.inner))
    }
}

impl<W: Write + Seek> Drop for Recorder<W> {
    /// Best-effort finish that **ignores errors**; call [`Recorder::finish`] instead.
    fn drop(&mut self) {
        if self.writer.is_some() {
            let rosbag2 = self.rosbag2_metadata();
            let _ = self.write_metadata(ROSBAG2_METADATA_NAME, &rosbag2);
            if let Some(mut writer) = self.writer.take() {
                let _ = writer.finish();
                let _ = writer.into_inner().flush();
            }
            // an unfinished recording stays `PATH.partial` (never renamed into place); one
            // without a single message is removed
            if let Some((partial, _)) = self.rename.take() {
                if self.stats.messages == 0 {
                    let _ = std::fs::remove_file(partial);
                }
            }
        }
    }
}

fn writer_error(file: &str, context: &str, e: mcap::McapError) -> Error {
    Error::Writer {
        file: file.to_string(),
        context: context.to_string(),
        source: Box::new(e),
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// One topic of the rosbag2 metadata.
struct Rosbag2Topic<'a> {
    name: &'a str,
    type_name: &'a str,
    qos: Qos,
    messages: u64,
}

struct Rosbag2Info<'a> {
    dialect: Rosbag2Dialect,
    start_ns: u64,
    duration_ns: u64,
    messages: u64,
    topics: &'a [Rosbag2Topic<'a>],
    file_name: Option<&'a str>,
    custom_data: &'a BTreeMap<String, String>,
    ros_distro: &'a str,
}

/// A YAML double-quoted scalar (JSON string escaping is valid YAML).
fn yaml_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\x{:02x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The `serialized_metadata` YAML: rosbag2's `BagMetadata` map (without the
/// `rosbag2_bagfile_information:` wrapper of `metadata.yaml`), as its MCAP plugin writes it.
fn rosbag2_serialized_metadata(info: &Rosbag2Info<'_>) -> String {
    let mut y = String::new();
    y.push_str(&format!("version: {}\n", info.dialect.version()));
    y.push_str("storage_identifier: mcap\n");
    y.push_str(&format!("duration:\n  nanoseconds: {}\n", info.duration_ns));
    y.push_str(&format!(
        "starting_time:\n  nanoseconds_since_epoch: {}\n",
        info.start_ns
    ));
    y.push_str(&format!("message_count: {}\n", info.messages));
    if info.topics.is_empty() {
        y.push_str("topics_with_message_count: []\n");
    } else {
        y.push_str("topics_with_message_count:\n");
        for topic in info.topics {
            y.push_str(&format!(
                "  - topic_metadata:\n      name: {}\n",
                yaml_str(topic.name)
            ));
            y.push_str(&format!("      type: {}\n", yaml_str(topic.type_name)));
            y.push_str("      serialization_format: cdr\n");
            match info.dialect {
                Rosbag2Dialect::V9 => {
                    y.push_str("      offered_qos_profiles:\n");
                    topic.qos.write_yaml_item(&mut y, "        ", info.dialect);
                }
                Rosbag2Dialect::V8 => {
                    y.push_str(&format!(
                        "      offered_qos_profiles: {}\n",
                        yaml_str(&topic.qos.offered_qos_profiles_yaml(info.dialect))
                    ));
                }
            }
            y.push_str("      type_description_hash: \"\"\n");
            y.push_str(&format!("    message_count: {}\n", topic.messages));
        }
    }
    y.push_str("compression_format: \"\"\n");
    y.push_str("compression_mode: \"\"\n");
    match info.file_name {
        Some(name) => {
            y.push_str(&format!("relative_file_paths:\n  - {}\n", yaml_str(name)));
            y.push_str(&format!("files:\n  - path: {}\n", yaml_str(name)));
            y.push_str(&format!(
                "    starting_time:\n      nanoseconds_since_epoch: {}\n",
                info.start_ns
            ));
            y.push_str(&format!(
                "    duration:\n      nanoseconds: {}\n",
                info.duration_ns
            ));
            y.push_str(&format!("    message_count: {}\n", info.messages));
        }
        None => {
            y.push_str("relative_file_paths: []\n");
            y.push_str("files: []\n");
        }
    }
    if info.custom_data.is_empty() {
        y.push_str("custom_data: ~\n");
    } else {
        y.push_str("custom_data:\n");
        for (k, v) in info.custom_data {
            y.push_str(&format!("  {}: {}\n", yaml_str(k), yaml_str(v)));
        }
    }
    y.push_str(&format!("ros_distro: {}", yaml_str(info.ros_distro)));
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_yaml_v9_matches_rosbag2() {
        let yaml = Qos::default().offered_qos_profiles_yaml(Rosbag2Dialect::V9);
        let expected = "- history: keep_last\n  depth: 100\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";
        assert_eq!(yaml, expected);
    }

    #[test]
    fn qos_yaml_v8_uses_numbers() {
        let yaml = Qos::default().offered_qos_profiles_yaml(Rosbag2Dialect::V8);
        assert!(yaml.starts_with("- history: 1\n  depth: 100\n  reliability: 1\n  durability: 2\n"));
        assert!(yaml.contains("liveliness: 1\n"));
    }

    #[test]
    fn yaml_strings_escape() {
        assert_eq!(yaml_str("a\"b\\c\n"), "\"a\\\"b\\\\c\\n\"");
    }

    #[test]
    fn evdp_metadata_keys() {
        let m = EvdpMetadata {
            program_version: "0.1.0".into(),
            parameter_hash: "abc".into(),
            step_size_s: 1e-4,
            integrator: "rosenbrock2".into(),
            synthetic: true,
            extra: [
                ("program_version".to_string(), "x".to_string()),
                ("bus".into(), "none".into()),
            ]
            .into(),
        }
        .to_map();
        assert_eq!(m["program_version"], "0.1.0");
        assert_eq!(m["step_size_s"], "0.0001");
        assert_eq!(m["synthetic"], "true");
        assert_eq!(m["bus"], "none");
    }
}
