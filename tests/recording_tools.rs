//! `evdp recording info|recover|filter`, `replay --start/--end`, schemas honoured and damage
//! reported end to end (issues 16 and 19), on the bundled `flow-angle.mcap` (21 chunks,
//! 21 000 RigSamples at 1 kHz) and the MCAP conformance suite.

mod common;

use common::{evdp, s};
use recordings::msgs::{topics, RigSample};
use recordings::reader::{read_all, ReadOptions, ReadStatus};
use recordings::writer::{Recorder, RecorderOptions};
use recordings::RosMessage;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("evdp-rtools-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn sample_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/samples/flow-angle.mcap")
}

fn code(o: &Output) -> Option<i32> {
    o.status.code()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("summary")).expect("json")
}

/// (opcode, offset) of every top-level record up to the footer.
fn records(b: &[u8]) -> Vec<(u8, usize)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= b.len() {
        let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((b[at], at));
        if b[at] == 0x02 {
            break;
        }
        at += 9 + len;
    }
    out
}

/// flow-angle.mcap with one bad byte in chunk 3.
fn damaged_copy(d: &Path) -> PathBuf {
    let mut b = std::fs::read(sample_path()).unwrap();
    let chunks: Vec<usize> = records(&b)
        .into_iter()
        .filter(|r| r.0 == 0x06)
        .map(|r| r.1)
        .collect();
    b[chunks[3] + 500] ^= 0x01;
    let p = d.join("damaged.mcap");
    std::fs::write(&p, b).unwrap();
    p
}

fn no_debug_format(text: &str) {
    assert!(
        !text.contains("Damage {") && !text.contains("Damaged(") && !text.contains("kind:"),
        "Rust debug format in: {text}"
    );
}

#[test]
fn recording_info_json_lists_the_records_of_every_conformance_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/mcap-conformance");
    if !root.is_dir() {
        assert!(
            std::env::var("EVDP_REQUIRE_PYTHON").as_deref() != Ok("1"),
            "conformance fixtures missing at {}",
            root.display()
        );
        eprintln!("skipped: no fixtures at {}", root.display());
        return;
    }
    let mut files = Vec::new();
    for d in std::fs::read_dir(&root).unwrap() {
        let d = d.unwrap().path();
        if d.is_dir() {
            for f in std::fs::read_dir(&d).unwrap() {
                let f = f.unwrap().path();
                if f.extension().is_some_and(|e| e == "mcap") {
                    files.push(f);
                }
            }
        }
    }
    files.sort();
    assert_eq!(files.len(), 416);
    for f in &files {
        let o = evdp(&["recording", "info", "--json", s(f)]);
        assert_eq!(code(&o), Some(0), "{}: {}", f.display(), stderr(&o));
        let got: Value = serde_json::from_slice(&o.stdout).unwrap();
        let want: Value =
            serde_json::from_str(&std::fs::read_to_string(f.with_extension("json")).unwrap())
                .unwrap();
        let field = |r: &Value, n: &str| -> Value {
            r["fields"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x[0] == n)
                .unwrap()[1]
                .clone()
        };
        let recs = want["records"].as_array().unwrap();
        let of = |t: &'static str| recs.iter().filter(move |r| r["type"] == t);
        let messages: Vec<&Value> = of("Message").collect();
        assert_eq!(got["messages"], messages.len(), "{}", f.display());
        let mut schemas = std::collections::BTreeMap::new();
        for r in of("Schema") {
            let id: u64 = field(r, "id").as_str().unwrap().parse().unwrap();
            schemas.insert(id, (field(r, "name"), field(r, "encoding")));
        }
        let got_schemas = got["schemas"].as_array().unwrap();
        assert_eq!(got_schemas.len(), schemas.len(), "{}", f.display());
        for sc in got_schemas {
            let (name, enc) = &schemas[&sc["id"].as_u64().unwrap()];
            assert_eq!(&sc["name"], name);
            assert_eq!(&sc["encoding"], enc);
        }
        let mut channels = std::collections::BTreeMap::new();
        for r in of("Channel") {
            let id: u64 = field(r, "id").as_str().unwrap().parse().unwrap();
            channels.insert(id, (field(r, "topic"), field(r, "message_encoding")));
        }
        let got_channels = got["channels"].as_array().unwrap();
        assert_eq!(got_channels.len(), channels.len(), "{}", f.display());
        for c in got_channels {
            let id = c["id"].as_u64().unwrap();
            let (topic, enc) = &channels[&id];
            assert_eq!(&c["topic"], topic);
            assert_eq!(&c["message_encoding"], enc);
            let n = messages
                .iter()
                .filter(|m| field(m, "channel_id").as_str().unwrap() == id.to_string())
                .count();
            assert_eq!(c["count"], n, "{}", f.display());
        }
        let atts: Vec<(Value, Value, usize)> = of("Attachment")
            .map(|r| {
                (
                    field(r, "name"),
                    field(r, "media_type"),
                    field(r, "data").as_array().unwrap().len(),
                )
            })
            .collect();
        let got_atts: Vec<(Value, Value, usize)> = got["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| {
                (
                    a["name"].clone(),
                    a["media_type"].clone(),
                    a["size"].as_u64().unwrap() as usize,
                )
            })
            .collect();
        assert_eq!(got_atts, atts, "{}", f.display());
        let meta: Vec<Value> = of("Metadata").map(|r| field(r, "name")).collect();
        let got_meta: Vec<Value> = got["metadata"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["name"].clone())
            .collect();
        assert_eq!(got_meta, meta, "{}", f.display());
        assert_eq!(got["damage"], serde_json::json!([]));
    }
}

#[test]
fn a_damaged_chunk_is_skipped_reported_and_exits_3_in_info_replay_and_recover() {
    let d = dir("chunk3");
    let p = damaged_copy(&d);
    // info: the damage, the counts of a full read
    let o = evdp(&["recording", "info", "--json", s(&p)]);
    assert_eq!(code(&o), Some(3), "{}", stderr(&o));
    let info: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["messages"], 20_000);
    assert_eq!(info["channels"][0]["count"], 20_000);
    assert_eq!(info["damage"][0]["chunk"], 3);
    assert_eq!(info["damage"][0]["messages_lost"], 1000);
    assert_eq!(info["damage"][0]["what"], "corrupt");
    no_debug_format(&stderr(&o));
    // replay: the 20 intact chunks, the damage in the summary, exit 3
    let sum = d.join("replay.json");
    let o = evdp(&["replay", s(&p), "--quiet", "--summary", s(&sum)]);
    assert_eq!(code(&o), Some(3), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("finished, but input data were damaged or lost"),
        "{e}"
    );
    assert!(e.contains("chunk 3"), "{e}");
    no_debug_format(&e);
    let j = json(&sum);
    assert_eq!(j["samples"], 20_000);
    assert_eq!(j["damage"][0]["chunk"], 3);
    assert_eq!(j["damage"][0]["messages_lost"], 1000);
    // recover: a complete, reindexed file with every surviving message and the attachments
    let out = d.join("recovered.mcap");
    let o = evdp(&["recording", "recover", s(&p), "--out", s(&out), "--quiet"]);
    assert_eq!(code(&o), Some(3), "{}", stderr(&o));
    let rec = read_all(&out, ReadOptions::default()).unwrap();
    assert_eq!(rec.status, ReadStatus::Complete);
    assert_eq!(rec.messages.len(), 20_000);
    assert!(rec.attachment("params.toml").is_some());
    assert_eq!(
        rec.metadata_named("evdp").unwrap()["recovered_from"],
        "damaged.mcap"
    );
    let o = evdp(&["recording", "info", s(&out)]);
    assert_eq!(code(&o), Some(0), "{}", stderr(&o));
    // recover never replaces its input
    let o = evdp(&["recording", "recover", s(&p), "--out", s(&p)]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn filter_and_replay_select_a_time_range() {
    let d = dir("range");
    let out = d.join("part.mcap");
    let o = evdp(&[
        "recording",
        "filter",
        s(&sample_path()),
        "--out",
        s(&out),
        "--start",
        "2",
        "--end",
        "4.9995",
        "--topics",
        topics::RIG_SAMPLE,
        "--quiet",
    ]);
    assert_eq!(code(&o), Some(0), "{}", stderr(&o));
    let rec = read_all(&out, ReadOptions::default()).unwrap();
    assert_eq!(rec.messages.len(), 3000);
    let all = read_all(sample_path(), ReadOptions::default()).unwrap();
    let t0 = all.messages[0].log_time;
    assert_eq!(rec.messages[0].log_time, t0 + 2_000_000_000);
    assert!(rec.attachment("params.toml").is_some());
    let sum = d.join("r.json");
    let o = evdp(&[
        "replay",
        s(&sample_path()),
        "--start",
        "2",
        "--end",
        "4.9995",
        "--quiet",
        "--summary",
        s(&sum),
    ]);
    assert_eq!(code(&o), Some(0), "{}", stderr(&o));
    assert_eq!(json(&sum)["samples"], 3000);
    assert_eq!(json(&sum)["damage"], serde_json::json!([]));
    let o = evdp(&["replay", s(&sample_path()), "--start", "5", "--end", "2"]);
    assert_eq!(code(&o), Some(2), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}

/// flow-angle.mcap rewritten with `pressure_b` listed before `pressure_a` in the schema (the
/// payload in that order too): the reproduction.
#[test]
fn a_schema_with_pressure_b_before_pressure_a_replays_with_the_pressures_right() {
    let d = dir("schema");
    let all = read_all(sample_path(), ReadOptions::default()).unwrap();
    let text = RigSample::schema_text().replacen(
        "float64 pressure_a              # Pa absolute, port A\nfloat64 pressure_b              # Pa absolute, port B",
        "float64 pressure_b  # Pa\nfloat64 pressure_a  # Pa",
        1,
    );
    assert_ne!(text, RigSample::schema_text());
    let p = d.join("swapped.mcap");
    let mut rec = Recorder::create(&p, &Default::default(), RecorderOptions::default()).unwrap();
    for a in &all.attachments {
        rec.attach(&a.name, &a.media_type, &a.data).unwrap();
    }
    for m in &all.messages {
        let sample: RigSample = m.decode().unwrap();
        let mut b = m.data.clone();
        // the 8-byte slots of pressure_a and pressure_b (5th and 6th float64 after the header)
        let body = (8 + 4 + sample.header.frame_id.len() + 1).div_ceil(8) * 8;
        let a = 4 + body + 4 * 8;
        let (x, y) = b.split_at_mut(a + 8);
        x[a..a + 8].swap_with_slice(&mut y[..8]);
        rec.write_serialized(
            m.topic.as_ref(),
            RigSample::TYPE_NAME,
            &text,
            m.log_time,
            m.publish_time,
            &b,
        )
        .unwrap();
    }
    rec.finish().unwrap();
    let (s1, s2) = (d.join("orig.json"), d.join("swapped.json"));
    for (input, sum) in [(sample_path(), &s1), (p.clone(), &s2)] {
        let o = evdp(&["replay", s(&input), "--quiet", "--summary", s(sum)]);
        assert_eq!(code(&o), Some(0), "{}", stderr(&o));
    }
    let (a, b) = (json(&s1), json(&s2));
    assert_eq!(a["rms"]["pressure_a_pa"], b["rms"]["pressure_a_pa"]);
    assert_eq!(a["rms"]["pressure_b_pa"], b["rms"]["pressure_b_pa"]);
    assert_eq!(a["samples"], b["samples"]);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_flipped_bit_without_chunk_crc_is_an_implausible_sample_not_data() {
    let d = dir("nocrc");
    let all = read_all(sample_path(), ReadOptions::default()).unwrap();
    let options = RecorderOptions {
        compression: None,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::new(
        std::io::Cursor::new(Vec::new()),
        "nocrc",
        &Default::default(),
        options,
    )
    .unwrap();
    for a in &all.attachments {
        rec.attach(&a.name, &a.media_type, &a.data).unwrap();
    }
    for m in all.messages.iter().take(3000) {
        rec.write_serialized(
            m.topic.as_ref(),
            &m.schema_name,
            &m.schema_text,
            m.log_time,
            m.publish_time,
            &m.data,
        )
        .unwrap();
    }
    let (_, cur) = rec.finish_into_inner().unwrap();
    let mut b = cur.into_inner();
    for (op, at) in records(&b) {
        if op == 0x06 {
            b[at + 9 + 24..at + 9 + 28].fill(0); // chunk CRC 0: nothing to check against
        }
    }
    // the exponent of pressure_a in message 1234: 28 MPa-ish becomes ~1e45 Pa
    let m = &all.messages[1234];
    let sample: RigSample = m.decode().unwrap();
    let needle = sample.pressure_a.to_le_bytes();
    let at = (0..b.len() - 8).find(|&i| b[i..i + 8] == needle).unwrap();
    b[at + 7] ^= 0x08;
    let p = d.join("nocrc.mcap");
    std::fs::write(&p, &b).unwrap();
    let sum = d.join("s.json");
    let o = evdp(&["replay", s(&p), "--quiet", "--summary", s(&sum)]);
    assert_eq!(code(&o), Some(3), "{}", stderr(&o));
    let j = json(&sum);
    assert_eq!(j["samples"], 2999);
    let dmg = j["damage"].as_array().unwrap();
    assert_eq!(dmg.len(), 1, "{dmg:?}");
    assert_eq!(dmg[0]["what"], "implausible");
    assert_eq!(dmg[0]["messages_lost"], 1);
    assert!(
        dmg[0]["message"]
            .as_str()
            .unwrap()
            .contains("pressure_a = "),
        "{dmg:?}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_truncated_recording_makes_calibrate_and_report_say_so() {
    let d = dir("cut");
    let b = std::fs::read(sample_path()).unwrap();
    let p = d.join("cut.mcap");
    std::fs::write(&p, &b[..b.len() * 5 / 21]).unwrap();
    let sum = d.join("cal.json");
    let o = evdp(&[
        "calibrate",
        s(&p),
        "--quiet",
        "--summary",
        s(&sum),
        "--out",
        s(&d.join("f.toml")),
    ]);
    // calibrate may not fit much from 5 s, but when it finishes it says what was lost
    if code(&o) != Some(2) {
        assert_eq!(code(&o), Some(3), "{}", stderr(&o));
        assert_eq!(json(&sum)["damage"][0]["what"], "truncated");
    }
    let out = d.join("report");
    let o = evdp(&["report", s(&p), "--no-refit", "--out", s(&out), "--quiet"]);
    assert_eq!(code(&o), Some(3), "{}", stderr(&o));
    let j = json(&out.join("summary.json"));
    assert_eq!(j["damage"][0]["what"], "truncated");
    let verdict = j["verdict"]["damage"].as_str().unwrap();
    assert!(
        verdict.starts_with("data lost in 1 of 1 inputs"),
        "{verdict}"
    );
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("Damaged input"));
    no_debug_format(&stderr(&o));
    let _ = std::fs::remove_dir_all(&d);
}
