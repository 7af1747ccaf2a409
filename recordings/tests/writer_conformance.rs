//! Our writer's files, read back by the Python `mcap` reader (an implementation we did not
//! write), give the records written, for each combination of the writer options we offer
//! (`RecorderOptions`: compression none/zstd/lz4, small and default chunk size, log-time and
//! wall-time flush rules, rosbag2 metadata dialects).
//!
//! Runs `$EVDP_PYTHON py/dump_mcap.py FILE...` (`EVDP_PYTHON` defaults to `python3`); when
//! Python or `mcap` is missing the test prints "skipped" and passes, unless
//! `EVDP_REQUIRE_PYTHON=1`, when it fails.

#[path = "suite/common.rs"]
mod common;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use common::*;
use recordings::reader::{read_all_from_bytes, ReadOptions, ReadStatus};
use recordings::writer::{Compression, RecorderOptions, Rosbag2Dialect};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn combinations() -> Vec<(String, RecorderOptions)> {
    let mut out = Vec::new();
    for compression in [None, Some(Compression::Zstd), Some(Compression::Lz4)] {
        for chunk_size in [4 * 1024, 1024 * 1024] {
            for (flush, log, wall) in [
                ("log", Some(Duration::from_secs(1)), None),
                ("none", None, None),
                ("wall", None, Some(Duration::from_secs(3600))),
            ] {
                for dialect in [Rosbag2Dialect::V9, Rosbag2Dialect::V8] {
                    let options = RecorderOptions {
                        compression,
                        chunk_size,
                        flush_log_interval: log,
                        flush_wall_interval: wall,
                        rosbag2_dialect: dialect,
                        compression_level: if compression.is_some() { 3 } else { 0 },
                        ..deterministic_options()
                    };
                    let name = format!("{compression:?}-{chunk_size}-{flush}-{dialect:?}");
                    out.push((name, options));
                }
            }
        }
    }
    out
}

#[test]
fn python_mcap_reads_back_every_record_for_every_writer_option_combination() {
    let require = std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let python = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/dump_mcap.py");
    let dir = std::env::temp_dir().join(format!("recordings-wconf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let combos = combinations();
    let mut files = Vec::new();
    let mut fixtures = Vec::new();
    for (name, options) in &combos {
        let fx = all_types(40, 50_000_000, options.clone());
        let path = dir.join(format!("{name}.mcap"));
        std::fs::write(&path, &fx.bytes).unwrap();
        files.push(path);
        fixtures.push(fx);
    }
    let output = match Command::new(&python).arg(script).args(&files).output() {
        Ok(o) => o,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&dir);
            assert!(
                !require,
                "EVDP_REQUIRE_PYTHON=1 but {python} cannot run: {e}"
            );
            println!("skipped: cannot run {python}: {e}");
            return;
        }
    };
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(3) {
        assert!(!require, "EVDP_REQUIRE_PYTHON=1 but: {stderr}");
        println!("skipped: {}", stderr.trim());
        return;
    }
    assert!(output.status.success(), "dump_mcap.py failed: {stderr}");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let dumps: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(dumps.len(), combos.len());
    for (((name, _), fx), dump) in combos.iter().zip(&fixtures).zip(&dumps) {
        // What we wrote, as (topic, log time, publish time, payload hex).
        let want: Vec<(String, u64, u64, String)> = fx
            .written
            .iter()
            .map(|w| (w.topic.clone(), w.log_time, w.publish_time, hex(&w.data)))
            .collect();
        let topic_of: BTreeMap<u64, String> = dump["channels"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(id, c)| (id.parse().unwrap(), c[1].as_str().unwrap().to_string()))
            .collect();
        let of = |list: &Value| -> Vec<(String, u64, u64, String)> {
            list.as_array()
                .unwrap()
                .iter()
                .map(|m| {
                    (
                        topic_of[&m[0].as_u64().unwrap()].clone(),
                        m[2].as_u64().unwrap(),
                        m[3].as_u64().unwrap(),
                        m[4].as_str().unwrap().to_string(),
                    )
                })
                .collect()
        };
        let streamed = of(&dump["messages"]);
        assert_eq!(streamed.len(), want.len(), "{name}: streamed message count");
        assert!(streamed == want, "{name}: streamed messages differ");
        let mut indexed = of(&dump["indexed_messages"]);
        let mut sorted_want = want.clone();
        indexed.sort();
        sorted_want.sort();
        assert!(indexed == sorted_want, "{name}: indexed messages differ");
        // Schemas, channels, attachments and metadata as our reader sees them.
        let ours = read_all_from_bytes(&fx.bytes, name, ReadOptions::default()).unwrap();
        assert_eq!(ours.status, ReadStatus::Complete, "{name}");
        assert_eq!(topic_of.len(), ours.channels.len(), "{name}: channels");
        for c in &ours.channels {
            let theirs = &dump["channels"][c.id.to_string()];
            assert_eq!(theirs[1], c.topic.as_str(), "{name}");
            assert_eq!(theirs[2], c.message_encoding.as_str(), "{name}");
            let schema = &dump["schemas"][theirs[0].as_u64().unwrap().to_string()];
            assert_eq!(schema[0], c.schema_name.as_str(), "{name}");
            assert_eq!(schema[2], hex(c.schema_text.as_bytes()).as_str(), "{name}");
            for (k, v) in &c.metadata {
                assert_eq!(theirs[3][k], v.as_str(), "{name}: channel metadata {k}");
            }
        }
        let atts: Vec<(String, String)> = dump["attachments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| (a[0].as_str().unwrap().into(), a[4].as_str().unwrap().into()))
            .collect();
        let want_atts: Vec<(String, String)> = ours
            .attachments
            .iter()
            .map(|a| (a.name.clone(), hex(&a.data)))
            .collect();
        assert_eq!(atts, want_atts, "{name}: attachments");
        assert!(atts
            .iter()
            .any(|(n, d)| n == "params.toml" && *d == hex(PARAMS_TOML)));
        let meta: Vec<(String, BTreeMap<String, String>)> = dump["metadata"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| {
                (
                    m[0].as_str().unwrap().into(),
                    serde_json::from_value(m[1].clone()).unwrap(),
                )
            })
            .collect();
        let want_meta: Vec<(String, BTreeMap<String, String>)> = ours
            .metadata
            .iter()
            .map(|m| (m.name.clone(), m.entries.clone()))
            .collect();
        assert_eq!(meta, want_meta, "{name}: metadata");
        assert!(meta.iter().any(|(n, _)| n == "rosbag2") && meta.iter().any(|(n, _)| n == "evdp"));
    }
}
