//! `evdp import IN --out OUT.mcap`: a CAN trace of another tool (candump `-l` log, Vector ASC
//! or BLF, PEAK TRC; readers in `rig_io::traces`) into a recording, as `evdp live --bus can:`
//! would have recorded the same frames:
//! - every frame on `/can/rx` (`can_msgs/msg/Frame`; data, remote and error frames, unknown
//!   and wrong-length ones included), `log_time` = `publish_time` = header stamp = the frame's
//!   time in the trace (absolute Unix ns, see `rig_io::traces` for the relative formats);
//! - `/evdp/rig/sample`: the RigSamples assembled by the same [`SampleAssembler`] the live
//!   loop uses (fed each frame the DBC knows, with the trace time as its receive time, exactly
//!   as `live` feeds kernel receive times), stamp = `publish_time` = the group's first frame,
//!   `log_time` = the time of the frame that completed it;
//! - metadata `evdp` (with the trace, its format, the DBC and its SHA-256, how times were
//!   made) and `evdp_import` (the counts), attachments `params.toml`, the DBC and the mapping.
//!
//! Exit codes: 0 ok; 2 bad usage, or a file that is not a trace (nothing written); 3 the trace
//! is damaged: an error names the line or byte offset, and everything decoded before it is in
//! the output; 1 runtime failure (e.g. the output cannot be written).

use crate::run_record::{params_hash, recorder_options, run_info};
use crate::{bad_input, CliResult, Failure, ModelSource};
use anyhow::anyhow;
use clap::{Args, ValueEnum};
use recordings::msgs::{topics, CanFrame, Header};
use recordings::output::{refuse_input, write_atomic, AtomicFile};
use recordings::writer::Recorder;
use recordings::ThreadedRecorder;
use rig_io::can::mapping::SignalMap;
use rig_io::can::{ErrorClass, FrameClass, RawFrame, RigCodec, Role, SampleAssembler};
use rig_io::traces::{self, FrameKind, TraceFormat, TraceRecord};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// From the file's first bytes, else its extension.
    Auto,
    /// candump `-l` log (`(SECONDS.MICROS) IFACE ID#DATA`).
    Candump,
    /// Vector ASC.
    Asc,
    /// Vector BLF.
    Blf,
    /// PEAK TRC (file versions 1.0, 1.1, 1.3, 2.0, 2.1).
    Trc,
}

#[derive(Args, Debug)]
#[command(
    about = "Import a CAN trace (candump -l, Vector ASC/BLF, PEAK TRC) as a recording",
    long_about = "Import a CAN trace of another tool into a recording that replay, calibrate and \
report read: every frame on /can/rx, and the RigSamples decoded through the DBC (ours by default, \
rig_io/dbc/evdp_rig.dbc; --dbc for the rig's own, with --map to name its signals) and assembled \
exactly as `evdp live --bus can:IFACE` assembles them.\n\n\
Times: candump logs are absolute; ASC times count from the `Begin Triggerblock` date, BLF times \
from the header's measurement start, TRC times from $STARTTIME (dates read as UTC; TRC 1.0 has \
none: give --time-origin). --time-origin replaces the header's start for ASC, BLF and TRC.\n\n\
Formats read: candump -l (classic, remote, error frames; FD frames counted, not kept), ASC \
(hex or dec base, absolute or relative timestamps), BLF (CAN_MESSAGE, CAN_MESSAGE2, CAN_ERROR_EXT, \
CAN_FD_MESSAGE(_64) with classic frames; zlib or stored containers), TRC 1.0, 1.1, 1.3, 2.0, 2.1.\n\n\
Exit codes: 0 ok; 2 bad usage, or the input is not a trace (nothing written); 3 the trace is \
damaged: the error names the line (text formats) or byte offset (BLF) and everything decoded \
before it is in the output; 1 runtime failure."
)]
pub struct ImportArgs {
    /// The trace file.
    pub input: PathBuf,
    /// The recording to write (MCAP).
    #[arg(long)]
    pub out: PathBuf,
    /// Trace format.
    #[arg(long, value_enum, default_value = "auto")]
    pub format: FormatArg,
    /// The rig's DBC (default: the built-in rig_io/dbc/evdp_rig.dbc). Without --map it must
    /// follow our naming (transmitter Rig, SampleCounter, the RigSample signal names).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
    /// TOML mapping of the --dbc's message/signal names (and a scale to SI) to RigSample
    /// fields (see README, "Importing CAN traces").
    #[arg(long, requires = "dbc")]
    pub map: Option<PathBuf>,
    /// Model for params.toml: --preset or --config (default preset evdp37kw).
    #[command(flatten)]
    pub model: ModelSource,
    /// Start of the trace, s since the Unix epoch: replaces the header's start time of ASC,
    /// BLF and TRC files (TRC 1.0 has none: its times count from 0 otherwise).
    #[arg(long, value_name = "UNIX_S")]
    pub time_origin: Option<f64>,
    /// Write the import's counts as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// No progress bar or summary on stderr.
    #[arg(long)]
    pub quiet: bool,
}

fn fail(e: impl Into<anyhow::Error>) -> Failure {
    Failure::from(e.into())
}

#[derive(Debug, Default)]
struct Counts {
    frames: u64,
    data: u64,
    remote: u64,
    error: u64,
    fd_not_kept: u64,
    unknown: u64,
    wrong_length: u64,
    twin_frames: u64,
    command_frames: u64,
    out_of_order: u64,
    first_ns: Option<u64>,
    last_ns: u64,
}

/// Fills `out` (frame_id `can`, kept: no allocation per frame) with the frame as live records it.
fn ros_frame(out: &mut CanFrame, f: &RawFrame, stamp_ns: u64, kind: FrameKind) {
    out.header.stamp = recordings::msgs::Time::from_nanos(stamp_ns);
    out.id = f.id;
    out.is_rtr = kind == FrameKind::Remote;
    out.is_extended = f.extended;
    out.is_error = kind == FrameKind::Error;
    out.dlc = f.len;
    out.data = f.data;
}

/// The codec: built-in, a --dbc, or a --dbc through a --map. Returns it with the DBC text and
/// its attachment name, and the mapping text.
fn load_codec(a: &ImportArgs) -> CliResult<(RigCodec, String, String, Option<String>)> {
    let Some(path) = &a.dbc else {
        let c = RigCodec::builtin().map_err(|e| fail(anyhow!("the built-in DBC: {e}")))?;
        return Ok((
            c,
            rig_io::can::DBC_TEXT.to_string(),
            rig_io::can::DBC_FILE_NAME.to_string(),
            None,
        ));
    };
    let label = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| bad_input(anyhow!("cannot read --dbc {label}: {e}")))?;
    let name = path
        .file_name()
        .map_or("rig.dbc".to_string(), |n| n.to_string_lossy().into_owned());
    let db = rig_io::can::dbc::Database::parse(&text, &label).map_err(bad_input)?;
    let (codec, map_text) = match &a.map {
        None => (RigCodec::new(db, &label).map_err(bad_input)?, None),
        Some(m) => {
            let mlabel = m.display().to_string();
            let mtext = std::fs::read_to_string(m)
                .map_err(|e| bad_input(anyhow!("cannot read --map {mlabel}: {e}")))?;
            let map = SignalMap::from_toml(&mtext, &mlabel).map_err(bad_input)?;
            let mapped = map.apply(db).map_err(bad_input)?;
            (
                RigCodec::new_partial(mapped, &label).map_err(bad_input)?,
                Some(mtext),
            )
        }
    };
    Ok((codec, text, name, map_text))
}

/// `evdp import`.
pub fn cmd_import(a: &ImportArgs) -> CliResult<()> {
    let mut inputs = vec![a.input.clone()];
    inputs.extend(a.dbc.iter().cloned());
    inputs.extend(a.map.iter().cloned());
    refuse_input(&a.out, &inputs).map_err(bad_input)?;
    if let Some(s) = &a.summary {
        refuse_input(s, &inputs).map_err(bad_input)?;
    }
    let origin_ns = match a.time_origin {
        None => None,
        Some(t) if (0.0..1.8e10).contains(&t) => Some((t * 1e9).round() as u64),
        Some(t) => {
            return Err(bad_input(anyhow!(
                "--time-origin {t} s: expected seconds since the Unix epoch (0 to 1.8e10)"
            )))
        }
    };
    let format = match a.format {
        FormatArg::Auto => traces::detect(&a.input).map_err(bad_input)?,
        FormatArg::Candump => TraceFormat::Candump,
        FormatArg::Asc => TraceFormat::Asc,
        FormatArg::Blf => TraceFormat::Blf,
        FormatArg::Trc => TraceFormat::Trc,
    };
    let (codec, dbc_text, dbc_name, map_text) = load_codec(a)?;
    let (cfg, mp) = a.model.params()?;
    // the header is read here: a file that is not a trace fails before any output exists
    let mut src = traces::open(&a.input, format, origin_ns).map_err(bad_input)?;
    let input_name = a
        .input
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let info = run_info(
        &cfg,
        &mp,
        false,
        &[
            (
                "source",
                format!("evdp import {input_name} ({} trace)", format.name()),
            ),
            ("trace", input_name.clone()),
            ("trace_format", format.name().to_string()),
            ("trace_times", src.time_origin()),
            ("dbc", dbc_name.clone()),
            ("dbc_sha256", params_hash(&dbc_text)),
            ("sample_assembly", "the live CAN loop's SampleAssembler: one sample per sample group (same SampleCounter), stamp = the trace time of the group's first frame, latest-value messages held".into()),
        ],
    )?;
    let label = a.out.display().to_string();
    let file = AtomicFile::create(&a.out).map_err(bad_input)?;
    let mut rec =
        Recorder::new(file, label.clone(), &info.metadata, recorder_options(true)).map_err(fail)?;
    rec.attach(
        "params.toml",
        "application/toml",
        info.params_toml.as_bytes(),
    )
    .map_err(fail)?;
    rec.attach(&dbc_name, "text/plain", dbc_text.as_bytes())
        .map_err(fail)?;
    if let Some(m) = &map_text {
        rec.attach("dbc_map.toml", "application/toml", m.as_bytes())
            .map_err(fail)?;
    }
    let mut rec = ThreadedRecorder::start(rec, 512, 64).map_err(fail)?;
    let size = std::fs::metadata(&a.input).map_or(1, |m| m.len().max(1));
    let pb = if a.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(size)
    };
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "import [{bar:40}] {percent:>3}% {bytes}/{total_bytes}, eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let mut asm = SampleAssembler::new(&codec);
    let mut c = Counts::default();
    let mut damage: Option<traces::TraceError> = None;
    let mut write_error: Option<recordings::Error> = None;
    let mut last_ns = 0u64;
    let mut can_msg = CanFrame {
        header: Header::new(0, "can"),
        ..CanFrame::default()
    };
    loop {
        let r: TraceRecord = match src.next_record() {
            Ok(Some(r)) => r,
            Ok(None) => break,
            Err(e) => {
                damage = Some(e);
                break;
            }
        };
        c.frames += 1;
        if c.frames % 65_536 == 0 {
            pb.set_position(src.bytes_read());
        }
        let t = r.time_ns;
        c.first_ns.get_or_insert(t);
        if t < last_ns {
            c.out_of_order += 1;
        }
        last_ns = last_ns.max(t);
        c.last_ns = last_ns;
        match r.kind {
            FrameKind::Fd => {
                c.fd_not_kept += 1;
                continue;
            }
            FrameKind::Remote => c.remote += 1,
            FrameKind::Error => {
                c.error += 1;
                if format == TraceFormat::Candump && (ErrorClass { bits: r.frame.id }).bus_off() {
                    asm.mark_boundary(t); // as live does on a bus-off error frame
                }
            }
            FrameKind::Data => c.data += 1,
        }
        ros_frame(&mut can_msg, &r.frame, t, r.kind);
        if let Err(e) = rec.push_wait(topics::CAN_RX, t, t, &can_msg) {
            write_error = Some(e);
            break;
        }
        if r.kind != FrameKind::Data {
            continue;
        }
        match codec.classify(&r.frame) {
            FrameClass::Unknown => c.unknown += 1,
            FrameClass::WrongLength { .. } => c.wrong_length += 1,
            FrameClass::Known { message, role } => match role {
                Role::RigGroup(_) | Role::RigLatest(_) => {
                    if let Some(s) = asm.feed(&codec, message, &r.frame, t) {
                        let stamp = s.sample.header.stamp.to_nanos();
                        if let Err(e) =
                            rec.push_wait(topics::RIG_SAMPLE, s.completed_rx_ns, stamp, &s.sample)
                        {
                            write_error = Some(e);
                            break;
                        }
                    }
                }
                Role::Command => c.command_frames += 1,
                Role::TwinSample | Role::TwinSlow | Role::TwinStatus => c.twin_frames += 1,
                Role::Other => {}
            },
        }
    }
    pb.finish_and_clear();
    let st = asm.stats();
    let counts: BTreeMap<String, String> = [
        ("frames", c.frames),
        ("data_frames", c.data),
        ("remote_frames", c.remote),
        ("error_frames", c.error),
        ("fd_frames_not_kept", c.fd_not_kept),
        ("unknown_frames", c.unknown),
        ("wrong_length_frames", c.wrong_length),
        ("twin_frames", c.twin_frames),
        ("command_frames", c.command_frames),
        ("frames_out_of_order", c.out_of_order),
        ("other_records_skipped", src.other_records()),
        ("samples", st.samples),
        ("samples_missing", st.missing),
        ("incomplete_groups", st.incomplete_groups),
        ("duplicate_frames", st.duplicates),
        ("samples_waiting_for_slow_frames", st.waiting),
        ("samples_late", st.late),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .chain([(
        "damage".to_string(),
        damage.as_ref().map_or(String::new(), |e| e.to_string()),
    )])
    .collect();
    let (mut inner, dropped) = rec.finish().map_err(fail)?;
    if dropped > 0 {
        return Err(fail(anyhow!(
            "{label}: {dropped} messages could not be encoded (a bug): not written"
        )));
    }
    if let Some(e) = write_error {
        return Err(fail(e));
    }
    inner.write_metadata("evdp_import", &counts).map_err(fail)?;
    let (summary, file) = inner.finish_into_inner().map_err(fail)?;
    file.commit().map_err(fail)?;
    let json = json!({
        "input": a.input.display().to_string(),
        "format": format.name(),
        "output": label,
        "messages_written": summary.messages,
        "trace_times": src.time_origin(),
        "time_range_ns": c.first_ns.map(|f| [f, c.last_ns]),
        "frames": c.frames,
        "data_frames": c.data,
        "remote_frames": c.remote,
        "error_frames": c.error,
        "fd_frames_not_kept": c.fd_not_kept,
        "unknown_frames": c.unknown,
        "wrong_length_frames": c.wrong_length,
        "twin_frames": c.twin_frames,
        "command_frames": c.command_frames,
        "frames_out_of_order": c.out_of_order,
        "other_records_skipped": src.other_records(),
        "samples": st.samples,
        "samples_missing": st.missing,
        "incomplete_groups": st.incomplete_groups,
        "duplicate_frames": st.duplicates,
        "samples_waiting_for_slow_frames": st.waiting,
        "samples_late": st.late,
        "damage": damage.as_ref().map(|e| e.to_string()),
    });
    if let Some(p) = &a.summary {
        let text = serde_json::to_string_pretty(&json).unwrap_or_default() + "\n";
        write_atomic(p, text).map_err(fail)?;
    }
    if !a.quiet {
        eprintln!(
            "import: {} ({}): {} frames, {} samples ({} missing), {} unknown, {} FD not kept -> {} ({} messages)",
            a.input.display(),
            format.name(),
            c.frames,
            st.samples,
            st.missing,
            c.unknown,
            c.fd_not_kept,
            a.out.display(),
            summary.messages
        );
    }
    match damage {
        Some(e) => Err(Failure {
            code: 3,
            err: anyhow!(e).context(format!(
                "the trace is damaged; the {} frames and {} samples before the damage are in {}",
                c.frames,
                st.samples,
                a.out.display()
            )),
        }),
        None => Ok(()),
    }
}
