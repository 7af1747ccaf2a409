//! Write -> read round trips of every message type, with metadata and attachments, checked with
//! this crate's reader and with the mcap crate's own readers.

use std::collections::BTreeMap;
use std::io::Cursor;

use recordings::msgs::{
    topics, CanFrame, Diagnostics, Header, Residual, RigSample, TwinPrediction,
};
use recordings::reader::{self, ReadOptions, ReadStatus, Reader};
use recordings::writer::{Compression, Qos, Recorder, RecorderOptions, Rosbag2Dialect};
use recordings::{Error, RosMessage};

use crate::common::*;

fn read(bytes: &[u8], options: ReadOptions) -> reader::Recording {
    reader::read_all_from_bytes(bytes, "fixture.mcap", options).unwrap()
}

#[test]
fn every_type_round_trips_with_metadata_and_attachments() {
    let fx = small_fixture();
    let rec = read(&fx.bytes, ReadOptions::default());
    assert_eq!(rec.status, ReadStatus::Complete);
    assert_eq!(rec.profile.as_deref(), Some("ros2"));
    assert_eq!(rec.messages.len(), fx.written.len());
    for (got, want) in rec.messages.iter().zip(&fx.written) {
        assert_eq!(&*got.topic, want.topic);
        assert_eq!(&*got.schema_name, want.schema);
        assert_eq!(&*got.message_encoding, "cdr");
        assert_eq!(got.log_time, want.log_time);
        assert_eq!(got.publish_time, want.publish_time);
        assert_eq!(got.data, want.data);
    }

    // Typed decoding of every type gives back what was written.
    let samples: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).unwrap();
    assert_eq!(samples.len(), 70);
    for (i, s) in samples.iter().enumerate() {
        assert_eq!(s.encode().unwrap(), rig_sample(i as u64).encode().unwrap());
        // NaN-safe
    }
    let preds: Vec<TwinPrediction> = rec.decode_topic(topics::TWIN_PREDICTION).unwrap();
    assert_eq!(preds[5], prediction(5));
    let res: Vec<Residual> = rec.decode_topic(topics::TWIN_RESIDUAL).unwrap();
    assert_eq!(res[9], residual(9));
    let diags: Vec<Diagnostics> = rec.decode_topic(topics::TWIN_DIAGNOSTICS).unwrap();
    assert_eq!(diags.len(), 7);
    assert_eq!(diags[3], diagnostics(30));
    let rx: Vec<CanFrame> = rec.decode_topic(topics::CAN_RX).unwrap();
    let tx: Vec<CanFrame> = rec.decode_topic(topics::CAN_TX).unwrap();
    assert_eq!(rx[17], can_frame(17));
    assert_eq!(tx[17], can_frame(1017));

    // Metadata: evdp (caller's keys) and rosbag2 (written at the start and again at the end).
    let evdp = rec.metadata_named("evdp").unwrap();
    assert_eq!(evdp, &evdp_metadata().to_map());
    assert_eq!(evdp["synthetic"], "true");
    assert_eq!(evdp["step_size_s"], "0.0001");
    let rosbag2: Vec<_> = rec
        .metadata
        .iter()
        .filter(|m| m.name == "rosbag2")
        .collect();
    assert_eq!(rosbag2.len(), 2);
    let last = rec.metadata_named("rosbag2").unwrap();
    assert_eq!(last["ROS_DISTRO"], "jazzy");
    let yaml = &last["serialized_metadata"];
    assert!(
        yaml.starts_with("version: 9\nstorage_identifier: mcap\n"),
        "{yaml}"
    );
    assert!(yaml.contains(&format!("message_count: {}\n", fx.written.len())));
    assert!(yaml
        .contains("      name: \"/evdp/rig/sample\"\n      type: \"evdp_msgs/msg/RigSample\"\n"));
    assert!(yaml.contains(
        "        - history: keep_last\n          depth: 100\n          reliability: reliable\n"
    ));
    assert!(yaml.ends_with("ros_distro: \"jazzy\""));

    // Attachments.
    assert_eq!(rec.attachment("params.toml").unwrap().data, PARAMS_TOML);
    assert_eq!(
        rec.attachment("params.toml").unwrap().media_type,
        "application/toml"
    );
    assert_eq!(rec.attachment("evdp_rig.dbc").unwrap().data, DBC);

    // Channels: cdr, ros2msg schemas with dependencies, QoS metadata.
    assert_eq!(rec.channels.len(), 6);
    for ch in &rec.channels {
        assert_eq!(ch.message_encoding, "cdr");
        assert_eq!(ch.schema_encoding, "ros2msg");
        assert!(
            ch.schema_text.contains("MSG: std_msgs/msg/Header\n"),
            "{}",
            ch.topic
        );
        assert!(ch
            .schema_text
            .contains("MSG: builtin_interfaces/msg/Time\n"));
        assert_eq!(
            ch.metadata["offered_qos_profiles"],
            Qos::default().offered_qos_profiles_yaml(Rosbag2Dialect::V9)
        );
    }
    assert_eq!(rec.counts()[topics::RIG_SAMPLE], 70);
}

#[test]
fn the_mcap_crate_reads_our_files_and_finds_a_complete_summary() {
    let fx = small_fixture();
    // Independent reader: the mcap crate's MessageStream over the whole file.
    let messages: Vec<_> = mcap::MessageStream::new(&fx.bytes)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    assert_eq!(messages.len(), fx.written.len());
    for (got, want) in messages.iter().zip(&fx.written) {
        assert_eq!(got.channel.topic, want.topic);
        assert_eq!(got.channel.schema.as_ref().unwrap().name, want.schema);
        assert_eq!(&got.data[..], &want.data[..]);
    }
    // Summary: statistics, chunk indexes with message indexes, attachment and metadata indexes.
    let summary = mcap::Summary::read(&fx.bytes).unwrap().unwrap();
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, fx.written.len() as u64);
    assert_eq!(stats.channel_count, 6);
    assert_eq!(stats.attachment_count, 2);
    assert_eq!(stats.metadata_count, 3);
    assert!(!summary.chunk_indexes.is_empty());
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.message_index_length > 0 && c.compression == "zstd"));
    assert_eq!(summary.attachment_indexes.len(), 2);
    assert_eq!(
        summary
            .metadata_indexes
            .iter()
            .filter(|m| m.name == "rosbag2")
            .count(),
        2
    );
    let header = mcap::read::LinearReader::new(&fx.bytes)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    match header {
        mcap::records::Record::Header(h) => assert_eq!(h.profile, "ros2"),
        other => panic!("first record is {other:?}"),
    }
}

#[test]
fn output_is_reproducible_without_wall_time_flushes() {
    assert_eq!(small_fixture().bytes, small_fixture().bytes);
}

#[test]
fn uncompressed_and_lz4_files_read_back() {
    for compression in [None, Some(Compression::Lz4)] {
        let options = RecorderOptions {
            compression,
            ..deterministic_options()
        };
        let fx = all_types(30, 50_000_000, options);
        let rec = read(&fx.bytes, ReadOptions::default());
        assert_eq!(rec.status, ReadStatus::Complete, "{compression:?}");
        assert_eq!(rec.messages.len(), fx.written.len());
        let messages = mcap::MessageStream::new(&fx.bytes).unwrap().count();
        assert_eq!(messages, fx.written.len());
    }
}

#[test]
fn topic_and_time_filters() {
    let fx = small_fixture();
    let t0 = T0 + 10 * 50_000_000;
    let t1 = T0 + 20 * 50_000_000;
    let rec = read(
        &fx.bytes,
        ReadOptions::default()
            .topics([topics::RIG_SAMPLE, topics::CAN_TX])
            .time_range(t0, t1 + 4),
    );
    let expected: Vec<&Written> = fx
        .written
        .iter()
        .filter(|w| w.topic == topics::RIG_SAMPLE || w.topic == topics::CAN_TX)
        .filter(|w| w.log_time >= t0 && w.log_time <= t1 + 4)
        .collect();
    assert_eq!(expected.len(), 22); // 11 steps (10..=20), two topics, inclusive bounds
    assert_eq!(rec.messages.len(), expected.len());
    for (got, want) in rec.messages.iter().zip(expected) {
        assert_eq!(
            (&*got.topic, got.log_time),
            (want.topic.as_str(), want.log_time)
        );
    }
    assert_eq!(rec.status, ReadStatus::Complete);
    // Metadata and attachments are read whatever the filters.
    assert!(rec.metadata_named("evdp").is_some());
    assert!(rec.attachment("params.toml").is_some());
}

#[test]
fn reader_streams_from_a_file_and_counts() {
    let fx = small_fixture();
    let dir = std::env::temp_dir().join(format!("recordings-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("stream.mcap");
    std::fs::write(&path, &fx.bytes).unwrap();
    let mut reader = Reader::open(
        &path,
        ReadOptions::default().topics([topics::TWIN_RESIDUAL]),
    )
    .unwrap();
    let mut n = 0;
    for m in &mut reader {
        let r: Residual = m.unwrap().decode().unwrap();
        assert_eq!(r, residual(n));
        n += 1;
    }
    assert_eq!(n, 70);
    assert_eq!(reader.status(), &ReadStatus::Complete);
    assert_eq!(reader.message_counts(), (fx.written.len() as u64, 70));
    assert_eq!(reader.bytes_read(), fx.bytes.len() as u64);
    assert_eq!(reader.channels().len(), 6);

    let info = reader::inspect(&path, ReadOptions::default()).unwrap();
    assert_eq!(info.status, ReadStatus::Complete);
    assert_eq!(info.profile.as_deref(), Some("ros2"));
    assert_eq!(info.attachments.len(), 2);
    assert_eq!(info.metadata.len(), 3);
    assert!(info.chunks >= 4);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn decode_as_the_wrong_type_names_file_topic_and_schemas() {
    let fx = small_fixture();
    let rec = read(
        &fx.bytes,
        ReadOptions::default().topics([topics::RIG_SAMPLE]),
    );
    let err = rec.messages[0].decode::<Residual>().unwrap_err();
    assert_eq!(
        err.to_string(),
        "fixture.mcap: channel /evdp/rig/sample has schema evdp_msgs/msg/RigSample, expected evdp_msgs/msg/Residual"
    );
    let mut broken = rec.messages[0].clone();
    broken.data.truncate(10);
    let err = broken.decode::<RigSample>().unwrap_err();
    assert!(matches!(err, Error::Decode { .. }), "{err}");
    assert!(
        err.to_string()
            .starts_with("fixture.mcap: message on /evdp/rig/sample at log time"),
        "{err}"
    );
}

#[test]
fn a_topic_keeps_its_type() {
    let mut rec = Recorder::new(
        Cursor::new(Vec::new()),
        "mem",
        &evdp_metadata(),
        deterministic_options(),
    )
    .unwrap();
    rec.write("/x", 1, 1, &rig_sample(0)).unwrap();
    let err = rec.write("/x", 2, 2, &residual(0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "mem: topic /x carries evdp_msgs/msg/RigSample, cannot also write evdp_msgs/msg/Residual"
    );
    rec.write("/x", 3, 3, &rig_sample(1)).unwrap();
    let (summary, cursor) = rec.finish_into_inner().unwrap();
    assert_eq!(summary.messages, 2);
    assert_eq!(summary.channels.len(), 1);
    assert_eq!(
        read(&cursor.into_inner(), ReadOptions::default())
            .messages
            .len(),
        2
    );
}

#[test]
fn foreign_types_can_be_written_serialized() {
    let schema = "string data\n";
    let mut payload = recordings::msgs::CDR_LE_HEADER.to_vec();
    payload.extend_from_slice(&6u32.to_le_bytes());
    payload.extend_from_slice(b"hello\0");
    let mut rec = Recorder::new(
        Cursor::new(Vec::new()),
        "mem",
        &evdp_metadata(),
        deterministic_options(),
    )
    .unwrap();
    rec.write_serialized("/chatter", "std_msgs/msg/String", schema, 5, 5, &payload)
        .unwrap();
    let (_, cursor) = rec.finish_into_inner().unwrap();
    let got = read(&cursor.into_inner(), ReadOptions::default());
    assert_eq!(&*got.messages[0].schema_name, "std_msgs/msg/String");
    assert_eq!(got.messages[0].data, payload);
    assert_eq!(got.channels[0].schema_text, schema);
}

#[test]
fn per_topic_qos_and_v8_dialect() {
    let mut options = deterministic_options();
    options.rosbag2_dialect = Rosbag2Dialect::V8;
    options.ros_distro = "humble".into();
    let best_effort = Qos {
        reliability: recordings::writer::Reliability::BestEffort,
        ..Qos::default()
    };
    options.topic_qos.insert(topics::CAN_RX.into(), best_effort);
    let fx = all_types(3, 1_000_000, options);
    let rec = read(&fx.bytes, ReadOptions::default());
    let can = rec
        .channels
        .iter()
        .find(|c| c.topic == topics::CAN_RX)
        .unwrap();
    assert!(can.metadata["offered_qos_profiles"].contains("reliability: 2\n"));
    let rig = rec
        .channels
        .iter()
        .find(|c| c.topic == topics::RIG_SAMPLE)
        .unwrap();
    assert!(rig.metadata["offered_qos_profiles"]
        .starts_with("- history: 1\n  depth: 100\n  reliability: 1\n"));
    let meta = rec.metadata_named("rosbag2").unwrap();
    assert_eq!(meta["ROS_DISTRO"], "humble");
    assert!(meta["serialized_metadata"].starts_with("version: 8\n"));
    assert!(meta["serialized_metadata"]
        .contains("offered_qos_profiles: \"- history: 1\\n  depth: 100\\n"));
}

#[test]
fn create_names_the_path_in_errors_and_writes_a_file() {
    let err = Recorder::create(
        "/nonexistent-dir/x.mcap",
        &evdp_metadata(),
        RecorderOptions::default(),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string()
            .starts_with("/nonexistent-dir/x.mcap: cannot create file"),
        "{err}"
    );
    let err = Reader::open("/nonexistent-dir/x.mcap", ReadOptions::default())
        .err()
        .unwrap();
    assert!(
        err.to_string()
            .starts_with("/nonexistent-dir/x.mcap: cannot open file"),
        "{err}"
    );

    let dir = std::env::temp_dir().join(format!("recordings-create-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.mcap");
    let mut rec = Recorder::create(&path, &evdp_metadata(), RecorderOptions::default()).unwrap();
    for i in 0..100 {
        rec.write(topics::RIG_SAMPLE, T0 + i, T0 + i, &rig_sample(i))
            .unwrap();
    }
    let summary = rec.finish().unwrap();
    assert_eq!(summary.messages, 100);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
    let rec = reader::read_all(&path, ReadOptions::default()).unwrap();
    assert_eq!(rec.messages.len(), 100);
    // The rosbag2 record names the file, as rosbag2 does.
    assert!(
        rec.metadata_named("rosbag2").unwrap()["serialized_metadata"]
            .contains("  - path: \"run.mcap\"\n")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn drop_without_finish_still_closes_the_file() {
    let mut buf = Vec::new();
    {
        let mut rec = Recorder::new(
            Cursor::new(&mut buf),
            "mem",
            &evdp_metadata(),
            deterministic_options(),
        )
        .unwrap();
        rec.write(topics::RIG_SAMPLE, T0, T0, &rig_sample(0))
            .unwrap();
    }
    let rec = read(&buf, ReadOptions::default());
    assert_eq!(rec.status, ReadStatus::Complete);
    assert_eq!(rec.messages.len(), 1);
}

#[test]
fn header_helpers() {
    let h = Header::new(T0 + 5, "f");
    assert_eq!(h.stamp.to_nanos(), T0 + 5);
    let _: BTreeMap<String, String> = evdp_metadata().to_map();
}

#[test]
fn recorder_and_reader_can_move_to_another_thread() {
    fn is_send<T: Send>() {}
    is_send::<Recorder<std::io::BufWriter<std::fs::File>>>();
    is_send::<Reader<std::io::BufReader<std::fs::File>>>();
    is_send::<recordings::RecordedMessage>();
    is_send::<Error>();
}
