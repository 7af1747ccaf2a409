//! The MCAP format's own conformance suite (`../shared/fixtures/mcap-conformance/` from the
//! repository root): for every `NAME.mcap`, our reader yields the messages, schemas, channels,
//! attachments and metadata that `NAME.json` lists (schemaless channels, padded records,
//! files without summary or chunks included).
//!
//! Missing fixtures are a skip, or a failure under `EVDP_REQUIRE_PYTHON=1` (the test script).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use recordings::reader::{ReadOptions, ReadStatus, Reader};
use serde_json::Value;

fn fixtures_dir() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = manifest.join("../../shared/fixtures/mcap-conformance");
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("EVDP_REQUIRE_PYTHON").as_deref() == Ok("1") {
        panic!(
            "the MCAP conformance fixtures are missing at {} (required under EVDP_REQUIRE_PYTHON=1)",
            dir.display()
        );
    }
    eprintln!("skipped: no MCAP conformance fixtures at {}", dir.display());
    None
}

/// Every `.mcap` file of the suite, sorted.
pub fn fixture_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "mcap") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[derive(Debug, Default, PartialEq)]
struct Records {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, (u16, String, String, BTreeMap<String, String>)>,
    messages: Vec<(u16, u32, u64, u64, Vec<u8>)>,
    attachments: Vec<(String, String, u64, u64, Vec<u8>)>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
}

fn field<'a>(fields: &'a [Value], name: &str) -> &'a Value {
    fields
        .iter()
        .find(|f| f[0] == name)
        .map(|f| &f[1])
        .unwrap_or_else(|| panic!("no field {name} in {fields:?}"))
}

fn num<T: std::str::FromStr>(v: &Value) -> T
where
    T::Err: std::fmt::Debug,
{
    v.as_str().unwrap().parse().unwrap()
}

fn bytes(v: &Value) -> Vec<u8> {
    v.as_array().unwrap().iter().map(num::<u8>).collect()
}

fn str_map(v: &Value) -> BTreeMap<String, String> {
    v.as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect()
}

fn expected(json: &Path) -> Records {
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let mut r = Records::default();
    for rec in doc["records"].as_array().unwrap() {
        let f = rec["fields"].as_array().unwrap();
        let s = |n: &str| field(f, n).as_str().unwrap().to_string();
        match rec["type"].as_str().unwrap() {
            "Schema" => {
                r.schemas.insert(
                    num(field(f, "id")),
                    (s("name"), s("encoding"), bytes(field(f, "data"))),
                );
            }
            "Channel" => {
                r.channels.insert(
                    num(field(f, "id")),
                    (
                        num(field(f, "schema_id")),
                        s("topic"),
                        s("message_encoding"),
                        str_map(field(f, "metadata")),
                    ),
                );
            }
            "Message" => r.messages.push((
                num(field(f, "channel_id")),
                num(field(f, "sequence")),
                num(field(f, "log_time")),
                num(field(f, "publish_time")),
                bytes(field(f, "data")),
            )),
            "Attachment" => r.attachments.push((
                s("name"),
                s("media_type"),
                num(field(f, "log_time")),
                num(field(f, "create_time")),
                bytes(field(f, "data")),
            )),
            "Metadata" => r.metadata.push((s("name"), str_map(field(f, "metadata")))),
            _ => {}
        }
    }
    r
}

fn ours(mcap: &Path) -> (Records, ReadStatus) {
    let mut reader = Reader::open(mcap, ReadOptions::default()).unwrap();
    let mut r = Records::default();
    for m in &mut reader {
        let m = m.unwrap();
        r.messages
            .push((m.channel_id, m.sequence, m.log_time, m.publish_time, m.data));
    }
    for s in reader.schemas() {
        r.schemas.insert(s.id, (s.name, s.encoding, s.data));
    }
    for c in reader.channels() {
        r.channels
            .insert(c.id, (c.schema_id, c.topic, c.message_encoding, c.metadata));
    }
    for a in reader.attachments() {
        r.attachments.push((
            a.name.clone(),
            a.media_type.clone(),
            a.log_time,
            a.create_time,
            a.data.clone(),
        ));
    }
    for m in reader.metadata() {
        r.metadata.push((m.name.clone(), m.entries.clone()));
    }
    (r, reader.status().clone())
}

#[test]
fn our_reader_yields_every_record_of_the_mcap_conformance_suite() {
    let Some(dir) = fixtures_dir() else { return };
    let files = fixture_files(&dir);
    assert_eq!(files.len(), 416, "the suite has 416 files");
    let mut failures = Vec::new();
    let (mut messages, mut attachments, mut metadata) = (0, 0, 0);
    for mcap in &files {
        let want = expected(&mcap.with_extension("json"));
        messages += want.messages.len();
        attachments += want.attachments.len();
        metadata += want.metadata.len();
        let (got, status) = ours(mcap);
        if got != want || status != ReadStatus::Complete {
            failures.push(format!(
                "{}: status {status:?}\n  want {want:?}\n  got  {got:?}",
                mcap.display()
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} files differ:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
    // The comparison saw records of every kind (a suite read as empty would pass vacuously).
    assert!(
        messages > 1000 && attachments > 10 && metadata > 10,
        "{messages} {attachments} {metadata}"
    );
}
