//! The files we write open in the Python tools ROS 2 users have: `mcap` + `mcap_ros2.decoder`
//! (package mcap-ros2-support) and `rosbags.highlevel.AnyReader`, via `py/check_mcap.py`.
//!
//! Runs `$EVDP_PYTHON py/check_mcap.py FILE...` (`EVDP_PYTHON` defaults to `python3`). When
//! Python or its modules are missing the test prints "skipped" and passes, unless
//! `EVDP_REQUIRE_PYTHON=1`, when it fails. Set up the modules with
//! `python3 -m venv VENV && VENV/bin/pip install mcap mcap-ros2-support rosbags` and
//! `EVDP_PYTHON=VENV/bin/python`.

#[path = "suite/common.rs"]
mod common;

use std::collections::BTreeMap;
use std::process::Command;

use serde_json::Value;

use common::*;
use recordings::msgs::topics;
use recordings::writer::{Compression, RecorderOptions, Rosbag2Dialect};

fn require_python() -> bool {
    std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1")
}

fn skip(reason: &str) {
    if require_python() {
        panic!("EVDP_REQUIRE_PYTHON=1 but the Python check cannot run: {reason}");
    }
    println!(
        "skipped: {reason} (set EVDP_PYTHON to a python with mcap, mcap-ros2-support and rosbags)"
    );
}

/// Runs the checker; `None` when it cannot run here (already reported by `skip`).
fn run_checker(args: &[std::path::PathBuf]) -> Option<Vec<Value>> {
    let python = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/py/check_mcap.py");
    let output = match Command::new(&python).arg(script).args(args).output() {
        Ok(output) => output,
        Err(e) => {
            skip(&format!("cannot run {python}: {e}"));
            return None;
        }
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(3) {
        skip(stderr.trim());
        return None;
    }
    let reports: Vec<Value> = stdout
        .lines()
        .map(|l| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("bad JSON from checker ({e}): {l}\n{stderr}"))
        })
        .collect();
    assert!(
        output.status.success(),
        "check_mcap.py failed ({}):\n{stdout}\n{stderr}",
        output.status
    );
    Some(reports)
}

fn expected_counts(fx: &Fixture) -> BTreeMap<String, u64> {
    let mut counts = BTreeMap::new();
    for w in &fx.written {
        *counts.entry(w.topic.clone()).or_insert(0) += 1;
    }
    counts
}

fn counts_of(v: &Value) -> BTreeMap<String, u64> {
    v.as_object()
        .unwrap_or_else(|| panic!("no counts: {v}"))
        .iter()
        .map(|(k, n)| (k.clone(), n.as_u64().unwrap()))
        .collect()
}

#[test]
fn python_mcap_ros2_and_rosbags_decode_every_message() {
    let dir = std::env::temp_dir().join(format!("recordings-ext-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    // File 1: the defaults (zstd, rosbag2 metadata version 9).
    let zstd = small_fixture();
    let zstd_path = dir.join("all_types_zstd.mcap");
    std::fs::write(&zstd_path, &zstd.bytes).unwrap();
    // File 2: lz4 chunks and the version-8 (numeric QoS) dialect.
    let options = RecorderOptions {
        compression: Some(Compression::Lz4),
        rosbag2_dialect: Rosbag2Dialect::V8,
        ..deterministic_options()
    };
    let lz4 = all_types(25, 50_000_000, options);
    let lz4_path = dir.join("all_types_lz4_v8.mcap");
    std::fs::write(&lz4_path, &lz4.bytes).unwrap();

    let Some(reports) = run_checker(&[zstd_path, lz4_path]) else {
        std::fs::remove_dir_all(&dir).ok();
        return;
    };
    assert_eq!(reports.len(), 2);
    for (report, fx) in reports.iter().zip([&zstd, &lz4]) {
        assert_eq!(report["problems"], Value::Array(vec![]), "{report}");
        let expected = expected_counts(fx);
        assert_eq!(expected.len(), 6, "every message type is in the file");
        assert_eq!(
            counts_of(&report["mcap"]["counts"]),
            expected,
            "mcap_ros2 counts"
        );
        assert_eq!(
            counts_of(&report["rosbags"]["counts"]),
            expected,
            "rosbags counts"
        );
        assert_eq!(report["mcap"]["profile"], "ros2");
        assert_eq!(
            report["mcap"]["message_encodings"],
            serde_json::json!(["cdr"])
        );
        assert_eq!(
            report["mcap"]["schema_encodings"],
            serde_json::json!(["ros2msg"])
        );
        assert_eq!(
            report["mcap"]["metadata"],
            serde_json::json!(["evdp", "rosbag2", "rosbag2"])
        );
        assert_eq!(
            report["mcap"]["attachments"],
            serde_json::json!(["params.toml", "evdp_rig.dbc"])
        );
        assert_eq!(
            report["rosbags"]["types"][topics::RIG_SAMPLE],
            "evdp_msgs/msg/RigSample"
        );
        assert_eq!(
            report["rosbags"]["types"][topics::CAN_RX],
            "can_msgs/msg/Frame"
        );
        assert_eq!(
            report["rosbag2"]["message_count"].as_u64(),
            Some(fx.written.len() as u64)
        );

        // The first message of each topic, as both Python libraries decoded it from the schema
        // text alone, equals what was written (field names, order-independent values, NaN=null).
        let firsts = [
            (
                topics::RIG_SAMPLE,
                serde_json::to_value(rig_sample(0)).unwrap(),
            ),
            (
                topics::TWIN_PREDICTION,
                serde_json::to_value(prediction(0)).unwrap(),
            ),
            (
                topics::TWIN_RESIDUAL,
                serde_json::to_value(residual(0)).unwrap(),
            ),
            (
                topics::TWIN_DIAGNOSTICS,
                serde_json::to_value(diagnostics(0)).unwrap(),
            ),
            (topics::CAN_RX, serde_json::to_value(can_frame(0)).unwrap()),
            (
                topics::CAN_TX,
                serde_json::to_value(can_frame(1000)).unwrap(),
            ),
        ];
        for (topic, want) in firsts {
            assert_eq!(report["mcap"]["first"][topic], want, "mcap_ros2, {topic}");
            assert_eq!(report["rosbags"]["first"][topic], want, "rosbags, {topic}");
        }
    }
    assert_eq!(reports[0]["rosbag2"]["version"], 9);
    assert_eq!(reports[1]["rosbag2"]["version"], 8);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn files_written_by_mcap_ros2_and_rosbags_read_back_with_our_reader() {
    use recordings::msgs::{CanFrame, Diagnostics, Residual, RigSample, TwinPrediction};
    use recordings::reader::{read_all, ReadOptions, ReadStatus};
    use recordings::RosMessage;

    let dir = std::env::temp_dir().join(format!("recordings-ext-rw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fx = small_fixture();
    let source = dir.join("source.mcap");
    std::fs::write(&source, &fx.bytes).unwrap();
    let Some(reports) = run_checker(&["--rewrite".into(), dir.join("rewritten"), source]) else {
        std::fs::remove_dir_all(&dir).ok();
        return;
    };
    let rewritten: Vec<String> = reports[0]["rewritten"]
        .as_array()
        .unwrap_or_else(|| panic!("nothing rewritten: {}", reports[0]))
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    assert_eq!(rewritten.len(), 2, "{rewritten:?}");

    // Re-encoding what we decode must give back the payload we originally wrote.
    fn reencode<M: RosMessage>(m: &recordings::RecordedMessage) -> Vec<u8> {
        m.decode::<M>()
            .unwrap_or_else(|e| panic!("{e}"))
            .encode()
            .unwrap()
    }
    for file in rewritten {
        let rec = read_all(&file, ReadOptions::default()).unwrap();
        assert_eq!(rec.status, ReadStatus::Complete, "{file}");
        assert_eq!(rec.messages.len(), fx.written.len(), "{file}");
        for (got, want) in rec.messages.iter().zip(&fx.written) {
            assert_eq!(&*got.topic, want.topic, "{file}");
            assert_eq!(&*got.schema_name, want.schema, "{file}");
            assert_eq!(got.log_time, want.log_time, "{file}");
            let bytes = match want.schema {
                RigSample::TYPE_NAME => reencode::<RigSample>(got),
                TwinPrediction::TYPE_NAME => reencode::<TwinPrediction>(got),
                Residual::TYPE_NAME => reencode::<Residual>(got),
                Diagnostics::TYPE_NAME => reencode::<Diagnostics>(got),
                CanFrame::TYPE_NAME => reencode::<CanFrame>(got),
                other => panic!("unexpected schema {other}"),
            };
            assert_eq!(bytes, want.data, "{file}: {}", want.topic);
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
