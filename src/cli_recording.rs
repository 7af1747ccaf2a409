//! `evdp recording info|recover|filter`: what a recording holds (from a full read, damage
//! included), salvage of a damaged file, and a time range / topic selection.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::anyhow;
use clap::{Args, Subcommand};
use recordings::output::{refuse_input, AtomicFile};
use recordings::reader::{ReadOptions, Reader};
use recordings::writer::{EvdpMetadata, Recorder, EVDP_METADATA_NAME, ROSBAG2_METADATA_NAME};
use recordings::{DamageEntry, DamageLog};

use crate::{bad_input, data_lost, CliResult, Failure};

#[derive(Subcommand, Debug)]
pub enum RecordingCmd {
    /// Channels, message counts, time range, metadata, attachments and damage of a recording,
    /// from a full read (the file's own statistics are not trusted). Exit 3 when the file is
    /// damaged (everything readable is still listed).
    Info(InfoArgs),
    /// Every complete message of a damaged recording (damaged chunks and records are skipped,
    /// reading goes on after them) written to a new, complete, indexed file with the schemas,
    /// channels, metadata and attachments that survive. Exit 0 when the input was intact,
    /// 3 when damage was found (the output then holds everything that survived).
    Recover(RecoverArgs),
    /// A time range and/or some topics of a recording, as a new file (metadata and
    /// attachments copied). Exit 3 when the input is damaged.
    Filter(FilterArgs),
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// The MCAP file.
    pub input: PathBuf,
    /// Print JSON (keys: file, messages, channels [{id, topic, message_encoding, schema_name,
    /// count}], schemas [{id, name, encoding}], attachments [{name, media_type, size}],
    /// metadata [{name}], time_range_ns [first, last], chunks, complete, damage [...]).
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct RecoverArgs {
    /// The damaged MCAP file (left untouched).
    pub input: PathBuf,
    /// The recovered file (must not be the input).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Args, Debug)]
pub struct FilterArgs {
    /// The MCAP file (left untouched).
    pub input: PathBuf,
    /// The selected part (must not be the input).
    #[arg(long)]
    pub out: PathBuf,
    /// Start of the range, s after the recording's first message (log time, any topic).
    #[arg(long)]
    pub start: Option<f64>,
    /// End of the range (inclusive), s after the recording's first message.
    #[arg(long)]
    pub end: Option<f64>,
    /// Topics to keep (repeatable or comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    #[arg(long)]
    pub quiet: bool,
}

pub fn cmd_recording(cmd: &RecordingCmd) -> CliResult<()> {
    match cmd {
        RecordingCmd::Info(a) => cmd_info(a),
        RecordingCmd::Recover(a) => copy(&a.input, &a.out, None, &[], a.quiet, "recovered_from"),
        RecordingCmd::Filter(a) => {
            let range = match (a.start, a.end) {
                (None, None) => None,
                (s, e) => Some(seconds_range(s, e)?),
            };
            copy(&a.input, &a.out, range, &a.topics, a.quiet, "filtered_from")
        }
    }
}

/// Checks `--start`/`--end` (s, finite, start <= end, not negative).
pub fn seconds_range(start: Option<f64>, end: Option<f64>) -> CliResult<(f64, f64)> {
    let s = start.unwrap_or(0.0);
    let e = end.unwrap_or(f64::INFINITY);
    for (name, v) in [("--start", s), ("--end", e)] {
        if v.is_nan() || v < 0.0 || (name == "--start" && v.is_infinite()) {
            return Err(bad_input(anyhow!(
                "{name} {v}: expected seconds after the recording's first message (>= 0)"
            )));
        }
    }
    if s > e {
        return Err(bad_input(anyhow!(
            "--start {s} s is after --end {e} s: expected start <= end"
        )));
    }
    Ok((s, e))
}

/// The log time of the first message of `path` (any topic, or `topic`), ns.
pub fn first_log_time(path: &Path, topic: Option<&str>) -> CliResult<Option<u64>> {
    let options = match topic {
        Some(t) => ReadOptions::default().topics([t.to_string()]),
        None => ReadOptions::default(),
    };
    let mut reader = Reader::open(path, options).map_err(bad_input)?;
    match reader.next_message() {
        Some(Ok(m)) => Ok(Some(m.log_time)),
        Some(Err(e)) => Err(Failure::from(anyhow::Error::from(e))),
        None => Ok(None),
    }
}

/// `[start, end]` s after `t0_ns` as absolute ns (saturating; `end = inf` is the end).
pub fn absolute_range_ns(t0_ns: u64, (s, e): (f64, f64)) -> (u64, u64) {
    let at = |x: f64| -> u64 {
        let ns = x * 1e9;
        if ns >= (u64::MAX - t0_ns) as f64 {
            u64::MAX
        } else {
            t0_ns + ns.round() as u64
        }
    };
    (at(s), at(e))
}

#[derive(serde::Serialize)]
struct ChannelOut {
    id: u16,
    topic: String,
    message_encoding: String,
    schema_name: String,
    schema_id: u16,
    count: u64,
}

#[derive(serde::Serialize)]
struct SchemaOut {
    id: u16,
    name: String,
    encoding: String,
}

#[derive(serde::Serialize)]
struct AttachmentOut {
    name: String,
    media_type: String,
    size: u64,
}

#[derive(serde::Serialize)]
struct MetadataOut {
    name: String,
    entries: BTreeMap<String, String>,
}

#[derive(serde::Serialize)]
struct InfoOut {
    file: String,
    profile: Option<String>,
    library: Option<String>,
    messages: u64,
    channels: Vec<ChannelOut>,
    schemas: Vec<SchemaOut>,
    attachments: Vec<AttachmentOut>,
    metadata: Vec<MetadataOut>,
    time_range_ns: Option<[u64; 2]>,
    chunks: u64,
    complete: bool,
    damage: Vec<DamageEntry>,
}

fn cmd_info(a: &InfoArgs) -> CliResult<()> {
    let file = a.input.display().to_string();
    let options = ReadOptions {
        keep_attachment_data: false,
        ..ReadOptions::default()
    };
    let mut reader = Reader::open(&a.input, options).map_err(bad_input)?;
    reader
        .read_to_end()
        .map_err(|e| Failure::from(anyhow::Error::from(e)))?;
    let counts = reader.channel_counts();
    let mut log = DamageLog::new(&file);
    log.reader_damages(reader.damages());
    let out = InfoOut {
        file: file.clone(),
        profile: reader.profile().map(str::to_string),
        library: reader.library().map(str::to_string),
        messages: reader.message_counts().0,
        channels: reader
            .channels()
            .into_iter()
            .map(|c| ChannelOut {
                count: counts.get(&c.id).copied().unwrap_or(0),
                id: c.id,
                topic: c.topic,
                message_encoding: c.message_encoding,
                schema_name: c.schema_name,
                schema_id: c.schema_id,
            })
            .collect(),
        schemas: reader
            .schemas()
            .into_iter()
            .map(|s| SchemaOut {
                id: s.id,
                name: s.name,
                encoding: s.encoding,
            })
            .collect(),
        attachments: reader
            .attachments()
            .iter()
            .map(|x| AttachmentOut {
                name: x.name.clone(),
                media_type: x.media_type.clone(),
                size: x.size,
            })
            .collect(),
        metadata: reader
            .metadata()
            .iter()
            .map(|m| MetadataOut {
                name: m.name.clone(),
                entries: m.entries.clone(),
            })
            .collect(),
        time_range_ns: reader.time_range().map(|(a, b)| [a, b]),
        chunks: reader.chunks(),
        complete: !reader.is_damaged(),
        damage: log.entries(),
    };
    let mut w = String::new();
    if a.json {
        let text = serde_json::to_string_pretty(&out).map_err(|e| Failure::from(anyhow!(e)))?;
        let _ = writeln!(w, "{text}");
    } else {
        let _ = writeln!(w, "file: {file}");
        let _ = writeln!(
            w,
            "profile: {}  library: {}",
            out.profile.as_deref().unwrap_or("?"),
            out.library.as_deref().unwrap_or("?")
        );
        let _ = match out.time_range_ns {
            Some([t0, t1]) => writeln!(
                w,
                "messages: {} over {:.3} s (log time {t0} .. {t1} ns), {} chunks",
                out.messages,
                (t1 - t0) as f64 * 1e-9,
                out.chunks
            ),
            None => writeln!(w, "messages: 0, {} chunks", out.chunks),
        };
        let _ = writeln!(w, "channels:");
        for c in &out.channels {
            let _ = writeln!(
                w,
                "  {:>4}  {:<28} {:>9} msgs  {} ({})",
                c.id, c.topic, c.count, c.schema_name, c.message_encoding
            );
        }
        let _ = writeln!(w, "attachments:");
        for x in &out.attachments {
            let _ = writeln!(w, "  {} ({}, {} bytes)", x.name, x.media_type, x.size);
        }
        let _ = writeln!(
            w,
            "metadata: {}",
            out.metadata
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        if out.damage.is_empty() {
            let _ = writeln!(w, "damage: none (read to the end magic)");
        } else {
            let _ = writeln!(w, "damage:");
            for d in &out.damage {
                let _ = writeln!(w, "  {}", d.message);
            }
        }
    }
    // a closed pipe (`| head`) is not an error worth a panic
    let _ = std::io::Write::write_all(&mut std::io::stdout(), w.as_bytes());
    if log.any() {
        return Err(data_lost(&log.entries()));
    }
    Ok(())
}

/// The `evdp` metadata of the input as the writer's type (unknown keys kept in `extra`).
fn evdp_metadata_of(map: Option<&BTreeMap<String, String>>, note: (&str, String)) -> EvdpMetadata {
    let mut m = EvdpMetadata::default();
    if let Some(map) = map {
        for (k, v) in map {
            match k.as_str() {
                "program_version" => m.program_version = v.clone(),
                "parameter_hash" => m.parameter_hash = v.clone(),
                "step_size_s" => m.step_size_s = v.parse().unwrap_or(f64::NAN),
                "integrator" => m.integrator = v.clone(),
                "synthetic" => m.synthetic = v == "true",
                _ => {
                    m.extra.insert(k.clone(), v.clone());
                }
            }
        }
    }
    m.extra.insert(note.0.into(), note.1);
    m
}

/// Reads `input` (recovering) and writes the selected messages, metadata and attachments to
/// `out`, reindexed.
fn copy(
    input: &Path,
    out: &Path,
    range_s: Option<(f64, f64)>,
    topics: &[String],
    quiet: bool,
    note: &str,
) -> CliResult<()> {
    refuse_input(out, &[input]).map_err(bad_input)?;
    let mut options = ReadOptions::default();
    if !topics.is_empty() {
        options = options.topics(topics.iter().cloned());
    }
    if let Some(r) = range_s {
        let Some(t0) = first_log_time(input, None)? else {
            return Err(bad_input(anyhow!("{}: no messages", input.display())));
        };
        let (a, b) = absolute_range_ns(t0, r);
        options = options.time_range(a, b);
    }
    // Metadata and attachments may follow the messages: a first pass collects them (chunks
    // are not decompressed), the second copies the messages.
    let info = recordings::reader::inspect(input, ReadOptions::default()).map_err(bad_input)?;
    let input_name = input
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let evdp = evdp_metadata_of(
        info.metadata
            .iter()
            .rev()
            .find(|m| m.name == EVDP_METADATA_NAME)
            .map(|m| &m.entries),
        (note, input_name),
    );
    let file = AtomicFile::create(out).map_err(bad_input)?;
    let mut options_w = crate::run_record::recorder_options(true);
    options_w.flush_log_interval = None;
    let fail = |e: recordings::Error| Failure::from(anyhow::Error::from(e));
    let mut rec = Recorder::new(
        std::io::BufWriter::new(file),
        out.display().to_string(),
        &evdp,
        options_w,
    )
    .map_err(fail)?;
    for m in &info.metadata {
        if m.name != EVDP_METADATA_NAME && m.name != ROSBAG2_METADATA_NAME {
            rec.write_metadata(&m.name, &m.entries).map_err(fail)?;
        }
    }
    for x in &info.attachments {
        rec.attach(&x.name, &x.media_type, &x.data).map_err(fail)?;
    }
    let mut reader = Reader::open(input, options).map_err(bad_input)?;
    let mut n = 0u64;
    while let Some(item) = reader.next_message() {
        let m = item.map_err(fail)?;
        if &*m.message_encoding != "cdr" {
            return Err(bad_input(anyhow!(
                "{}: channel {} has message encoding {:?}: recover/filter write the ROS 2 profile (cdr) only",
                input.display(),
                m.topic,
                m.message_encoding
            )));
        }
        rec.write_serialized(
            &m.topic,
            &m.schema_name,
            &m.schema_text,
            m.log_time,
            m.publish_time,
            &m.data,
        )
        .map_err(fail)?;
        n += 1;
    }
    let mut log = DamageLog::new(input.display().to_string());
    let mut damages: Vec<_> = info.damages.clone();
    damages.extend(reader.damages().iter().cloned());
    damages.sort_by_key(|d| d.offset);
    damages.dedup_by(|a, b| a.offset == b.offset && a.detail == b.detail);
    log.reader_damages(&damages);
    let (summary, writer) = rec.finish_into_inner().map_err(fail)?;
    let file = writer
        .into_inner()
        .map_err(|e| Failure::from(anyhow!("{}: cannot write: {}", out.display(), e.error())))?;
    file.commit().map_err(fail)?;
    if !quiet {
        eprintln!(
            "{}: {n} messages on {} channels written",
            out.display(),
            summary.channels.len()
        );
    }
    if log.any() {
        return Err(data_lost(&log.entries()));
    }
    Ok(())
}
