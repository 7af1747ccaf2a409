//! Decoding by the recorded schema (issue 19 item 2): field order, missing and extra fields
//! follow the schema text in the file; a type we cannot follow is refused.

use std::io::Cursor;

use recordings::msgs::{topics, RigSample};
use recordings::reader::{read_all_from_bytes, ReadOptions};
use recordings::writer::Recorder;
use recordings::{Error, RosMessage};

use crate::common::*;

/// A CDR body in the order of `fields` (names of RigSample's float64 fields), with the header.
fn payload(s: &RigSample, fields: &[&str]) -> Vec<u8> {
    let mut b = vec![0x00, 0x01, 0x00, 0x00];
    b.extend_from_slice(&s.header.stamp.sec.to_le_bytes());
    b.extend_from_slice(&s.header.stamp.nanosec.to_le_bytes());
    let id = s.header.frame_id.as_bytes();
    b.extend_from_slice(&(id.len() as u32 + 1).to_le_bytes());
    b.extend_from_slice(id);
    b.push(0);
    while (b.len() - 4) % 8 != 0 {
        b.push(0);
    }
    for f in fields {
        b.extend_from_slice(&value(s, f).to_le_bytes());
    }
    b
}

fn value(s: &RigSample, name: &str) -> f64 {
    match name {
        "swash_angle_cmd" => s.swash_angle_cmd,
        "swash_angle" => s.swash_angle,
        "shaft_speed" => s.shaft_speed,
        "shaft_torque" => s.shaft_torque,
        "pressure_a" => s.pressure_a,
        "pressure_b" => s.pressure_b,
        "flow_a" => s.flow_a,
        "flow_b" => s.flow_b,
        "servo_current" => s.servo_current,
        "servo_speed" => s.servo_speed,
        "case_temperature" => s.case_temperature,
        _ => 42.0, // an extra field
    }
}

const OURS: [&str; 11] = [
    "swash_angle_cmd",
    "swash_angle",
    "shaft_speed",
    "shaft_torque",
    "pressure_a",
    "pressure_b",
    "flow_a",
    "flow_b",
    "servo_current",
    "servo_speed",
    "case_temperature",
];

/// A recording of 20 RigSamples whose schema lists `fields` (float64 each) after the header.
fn recording(fields: &[&str], types: &[(&str, &str)]) -> (Vec<u8>, Vec<RigSample>) {
    let ours = RigSample::schema_text();
    let (root, deps) = ours.split_once("\n=").unwrap();
    let mut text = String::from("std_msgs/Header header\n");
    for f in fields {
        let ty = types
            .iter()
            .find(|(n, _)| n == f)
            .map_or("float64", |(_, t)| t);
        text.push_str(&format!("{ty} {f}  # reordered\n"));
    }
    assert!(root.starts_with("std_msgs/Header header"));
    text.push('=');
    text.push_str(deps);
    let mut rec = Recorder::new(
        Cursor::new(Vec::new()),
        "schema.mcap",
        &evdp_metadata(),
        deterministic_options(),
    )
    .unwrap();
    let mut samples = Vec::new();
    for i in 0..20 {
        let s = rig_sample(i);
        rec.write_serialized(
            topics::RIG_SAMPLE,
            RigSample::TYPE_NAME,
            &text,
            T0 + i * 1_000_000,
            T0,
            &payload(&s, fields),
        )
        .unwrap();
        samples.push(s);
    }
    let (_, cur) = rec.finish_into_inner().unwrap();
    (cur.into_inner(), samples)
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

#[test]
fn pressure_b_listed_before_pressure_a_decodes_with_the_pressures_right() {
    let mut order = OURS.to_vec();
    order.swap(4, 5); // pressure_b, then pressure_a (the reproduction)
    let (bytes, samples) = recording(&order, &[]);
    let rec = read_all_from_bytes(&bytes, "swapped.mcap", ReadOptions::default()).unwrap();
    let got: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).unwrap();
    assert_eq!(got.len(), samples.len());
    for (g, w) in got.iter().zip(&samples) {
        assert_eq!(g.pressure_a, w.pressure_a);
        assert_eq!(g.pressure_b, w.pressure_b);
        assert!(g.pressure_a != g.pressure_b);
        for f in OURS {
            assert!(same(value(g, f), value(w, f)), "{f}");
        }
        assert_eq!(g.header, w.header);
    }
    let report = rec.messages[0]
        .schema_report::<RigSample>()
        .unwrap()
        .unwrap();
    assert!(report.reordered && report.missing.is_empty() && report.extra.is_empty());
}

#[test]
fn a_missing_field_becomes_nan_and_an_extra_field_is_skipped_and_counted() {
    let mut order: Vec<&str> = OURS.iter().copied().filter(|f| *f != "flow_b").collect();
    order.insert(2, "extra_sensor");
    let (bytes, samples) = recording(&order, &[]);
    let rec = read_all_from_bytes(&bytes, "missing.mcap", ReadOptions::default()).unwrap();
    let got: Vec<RigSample> = rec.decode_topic(topics::RIG_SAMPLE).unwrap();
    for (g, w) in got.iter().zip(&samples) {
        assert!(g.flow_b.is_nan());
        for f in OURS.iter().filter(|f| **f != "flow_b") {
            assert!(same(value(g, f), value(w, f)), "{f}");
        }
    }
    let report = rec.messages[0]
        .schema_report::<RigSample>()
        .unwrap()
        .unwrap();
    assert_eq!(report.missing, ["flow_b"]);
    assert_eq!(report.extra, ["extra_sensor"]);
}

#[test]
fn a_field_of_another_type_is_refused_naming_topic_field_and_types() {
    let (bytes, _) = recording(&OURS, &[("pressure_a", "string")]);
    let rec = read_all_from_bytes(&bytes, "typed.mcap", ReadOptions::default()).unwrap();
    let err = rec.messages[0].decode::<RigSample>().unwrap_err();
    assert!(matches!(err, Error::SchemaIncompatible { .. }), "{err:?}");
    assert_eq!(
        err.to_string(),
        "typed.mcap: channel /evdp/rig/sample: the recorded schema of evdp_msgs/msg/RigSample \
         cannot be decoded: field pressure_a is string in the recorded schema, float64 in ours"
    );
}

#[test]
fn our_own_files_take_the_fast_path() {
    let fx = small_fixture();
    let rec = read_all_from_bytes(&fx.bytes, "own.mcap", ReadOptions::default()).unwrap();
    let m = rec.messages.iter().find(|m| m.is::<RigSample>()).unwrap();
    assert_eq!(m.schema_report::<RigSample>().unwrap(), None);
}
