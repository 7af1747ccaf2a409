//! The `.msg` files, the Rust structs' `FIELDS` and their serde serialization must agree.
//!
//! For each type: `FIELDS` equals the fields parsed from the `.msg` file; the serde field order
//! equals it too; and a value built from the `.msg` file (as JSON, one distinct value per field,
//! deserialized into the Rust struct) encodes to exactly the CDR bytes that a reference encoder
//! driven by the `.msg` file produces. Order, names and widths of fields therefore cannot drift.

#![allow(unknown_lints, clippy::manual_is_multiple_of)] // is_multiple_of is newer than the MSRV

use std::fmt;

use serde::de::{Deserializer, IgnoredAny, MapAccess, Visitor};
use serde_json::{json, Value};

use recordings::msgs::{
    CanFrame, Diagnostics, FaultEvent, Header, Residual, RigSample, Time, TwinPrediction,
};
use recordings::schema::{self, MsgField};
use recordings::RosMessage;

/// The keys of a JSON object in the order they appear in the text.
fn ordered_keys(json: &str) -> Vec<String> {
    struct Keys;
    impl<'de> Visitor<'de> for Keys {
        type Value = Vec<String>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("an object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Vec<String>, A::Error> {
            let mut keys = Vec::new();
            while let Some(key) = map.next_key::<String>()? {
                map.next_value::<IgnoredAny>()?;
                keys.push(key);
            }
            Ok(keys)
        }
    }
    let mut de = serde_json::Deserializer::from_str(json);
    de.deserialize_map(Keys).unwrap()
}

fn fields_of(type_name: &str) -> Vec<MsgField> {
    let text = schema::definition(type_name).unwrap_or_else(|| panic!("no .msg for {type_name}"));
    schema::parse_fields(text)
}

fn package_of(type_name: &str) -> &str {
    type_name.split('/').next().unwrap()
}

/// A JSON value for every field of `type_name`, distinct per field (counter).
fn sample_json(type_name: &str, counter: &mut u64) -> Value {
    let mut obj = serde_json::Map::new();
    for field in fields_of(type_name) {
        let value = sample_value(&field, package_of(type_name), counter);
        obj.insert(field.name.clone(), value);
    }
    Value::Object(obj)
}

fn sample_scalar(base: &str, package: &str, counter: &mut u64) -> Value {
    *counter += 1;
    let c = *counter;
    match base {
        "bool" => json!(c % 2 == 1),
        "float64" | "float32" => json!(c as f64 + 0.25),
        "int8" | "uint8" | "byte" | "char" => json!(c % 100),
        "int16" | "uint16" | "int32" => json!(c * 3),
        "uint32" | "int64" | "uint64" => json!(c * 1_000_003),
        "string" => json!(format!("s{c}")),
        other => {
            let nested = schema::normalize_type_name(other, package).unwrap();
            sample_json(&nested, counter)
        }
    }
}

fn sample_value(field: &MsgField, package: &str, counter: &mut u64) -> Value {
    let base = field.base_type();
    match field.fixed_array_len() {
        Some(n) => Value::Array(
            (0..n)
                .map(|_| sample_scalar(base, package, counter))
                .collect(),
        ),
        None => sample_scalar(base, package, counter),
    }
}

/// Reference CDR (little endian) encoder driven by the `.msg` definition.
struct RefEncoder {
    out: Vec<u8>,
}

impl RefEncoder {
    fn align(&mut self, n: usize) {
        while self.out.len() % n != 0 {
            self.out.push(0);
        }
    }
    fn encode(&mut self, type_name: &str, value: &Value) {
        for field in fields_of(type_name) {
            let v = &value[&field.name];
            assert!(!v.is_null(), "{type_name}.{}: no value", field.name);
            match field.fixed_array_len() {
                Some(n) => {
                    let items = v.as_array().unwrap();
                    assert_eq!(items.len(), n);
                    for item in items {
                        self.scalar(field.base_type(), package_of(type_name), item);
                    }
                }
                None => {
                    assert!(!field.ty.contains('['), "sequences not used by these types");
                    self.scalar(field.base_type(), package_of(type_name), v);
                }
            }
        }
    }
    fn scalar(&mut self, base: &str, package: &str, v: &Value) {
        macro_rules! put {
            ($t:ty, $val:expr) => {{
                self.align(std::mem::size_of::<$t>());
                self.out
                    .extend_from_slice(&(<$t>::try_from($val).unwrap()).to_le_bytes());
            }};
        }
        match base {
            "bool" => self.out.push(v.as_bool().unwrap() as u8),
            "uint8" | "byte" | "char" => put!(u8, v.as_u64().unwrap()),
            "int8" => put!(i8, v.as_i64().unwrap()),
            "uint16" => put!(u16, v.as_u64().unwrap()),
            "int16" => put!(i16, v.as_i64().unwrap()),
            "uint32" => put!(u32, v.as_u64().unwrap()),
            "int32" => put!(i32, v.as_i64().unwrap()),
            "uint64" => put!(u64, v.as_u64().unwrap()),
            "int64" => put!(i64, v.as_i64().unwrap()),
            "float64" => {
                self.align(8);
                self.out
                    .extend_from_slice(&v.as_f64().unwrap().to_le_bytes());
            }
            "float32" => {
                self.align(4);
                self.out
                    .extend_from_slice(&(v.as_f64().unwrap() as f32).to_le_bytes());
            }
            "string" => {
                let s = v.as_str().unwrap();
                self.align(4);
                self.out
                    .extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
                self.out.extend_from_slice(s.as_bytes());
                self.out.push(0);
            }
            other => {
                let nested = schema::normalize_type_name(other, package).unwrap();
                self.encode(&nested, v);
            }
        }
    }
}

fn check<M: RosMessage>() {
    let name = M::TYPE_NAME;
    // 1. FIELDS == the .msg file.
    let parsed: Vec<(String, String)> = fields_of(name)
        .into_iter()
        .map(|f| (f.ty, f.name))
        .collect();
    let declared: Vec<(String, String)> = M::FIELDS
        .iter()
        .map(|(t, n)| (t.to_string(), n.to_string()))
        .collect();
    assert_eq!(
        declared, parsed,
        "{name}: FIELDS differs from the .msg file"
    );

    // 2. A value made from the .msg file deserializes into the struct (names match) ...
    let json = sample_json(name, &mut 0);
    let value: M = serde_json::from_value(json.clone())
        .unwrap_or_else(|e| panic!("{name}: .msg-shaped JSON does not fit the struct: {e}"));
    // ... and serializes back with the same keys in .msg order, and the same values.
    let text = serde_json::to_string(&value).unwrap();
    let names: Vec<&str> = M::FIELDS.iter().map(|(_, n)| *n).collect();
    assert_eq!(
        ordered_keys(&text),
        names,
        "{name}: serde field order differs from the .msg file"
    );
    assert_eq!(
        serde_json::from_str::<Value>(&text).unwrap(),
        json,
        "{name}: values changed"
    );

    // 3. The struct's CDR equals the .msg-driven reference encoding of the same values.
    let mut reference = RefEncoder { out: Vec::new() };
    reference.encode(name, &json);
    let mut expected = recordings::msgs::CDR_LE_HEADER.to_vec();
    expected.extend_from_slice(&reference.out);
    assert_eq!(
        value.encode().unwrap(),
        expected,
        "{name}: CDR layout differs from the .msg file"
    );

    // 4. And it decodes back.
    let back = M::decode(&expected).unwrap();
    assert_eq!(serde_json::to_value(&back).unwrap(), json);

    // 5. Schema text starts with the .msg text and names its dependencies once.
    let schema_text = M::schema_text();
    assert!(
        schema_text.starts_with(M::definition().trim_end()),
        "{name}"
    );
    for dep in ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"] {
        let count = schema_text.matches(&format!("MSG: {dep}\n")).count();
        assert!(count <= 1, "{name}: {dep} appended {count} times");
    }
}

#[test]
fn rig_sample_matches_its_msg_file() {
    check::<RigSample>();
}

#[test]
fn twin_prediction_matches_its_msg_file() {
    check::<TwinPrediction>();
}

#[test]
fn residual_matches_its_msg_file() {
    check::<Residual>();
}

#[test]
fn diagnostics_matches_its_msg_file() {
    check::<Diagnostics>();
}

#[test]
fn fault_event_matches_its_msg_file() {
    check::<FaultEvent>();
}

#[test]
fn can_frame_matches_its_msg_file() {
    check::<CanFrame>();
}

#[test]
fn header_and_time_match_their_msg_files() {
    check::<Header>();
    check::<Time>();
}

#[test]
fn rig_sample_msg_is_exactly_the_contract() {
    // CONTRACT.md section 2, field for field (types, names, order, unit comments).
    let expected = [
        (
            "std_msgs/Header",
            "header",
            "# stamp = measurement time at the source",
        ),
        (
            "float64",
            "swash_angle_cmd",
            "# rad, commanded swashplate angle",
        ),
        ("float64", "swash_angle", "# rad, measured swashplate angle"),
        ("float64", "shaft_speed", "# rad/s, pump drive shaft"),
        (
            "float64",
            "shaft_torque",
            "# N m, pump drive shaft torque (NaN where the rig has no torque meter)",
        ),
        ("float64", "pressure_a", "# Pa absolute, port A"),
        ("float64", "pressure_b", "# Pa absolute, port B"),
        (
            "float64",
            "flow_a",
            "# m^3/s, out of the pump at port A (negative = into the pump)",
        ),
        (
            "float64",
            "flow_b",
            "# m^3/s, out of the pump at port B (negative = into the pump)",
        ),
        (
            "float64",
            "servo_current",
            "# A, servo motor q-axis / DC-equivalent current",
        ),
        ("float64", "servo_speed", "# rad/s, servo motor"),
        (
            "float64",
            "case_temperature",
            "# K, drain/case oil temperature",
        ),
    ];
    let lines: Vec<&str> = RigSample::definition().lines().collect();
    assert_eq!(lines.len(), expected.len());
    for (line, (ty, name, comment)) in lines.iter().zip(expected) {
        let mut tokens = line.split_whitespace();
        assert_eq!(tokens.next(), Some(ty));
        assert_eq!(tokens.next(), Some(name));
        assert!(line.ends_with(comment), "{line}");
    }
}

#[test]
fn every_evdp_field_line_has_a_unit_comment() {
    for name in [
        RigSample::TYPE_NAME,
        TwinPrediction::TYPE_NAME,
        Residual::TYPE_NAME,
        Diagnostics::TYPE_NAME,
        FaultEvent::TYPE_NAME,
    ] {
        let text = schema::definition(name).unwrap();
        for line in text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        {
            let comment = line.split_once('#').map(|(_, c)| c.trim()).unwrap_or("");
            assert!(!comment.is_empty(), "{name}: no unit comment on `{line}`");
        }
    }
}

#[test]
fn msg_package_files_exist_and_list_every_message() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/msg/evdp_msgs");
    let cmake = std::fs::read_to_string(format!("{root}/CMakeLists.txt")).unwrap();
    let package = std::fs::read_to_string(format!("{root}/package.xml")).unwrap();
    assert!(cmake.contains("rosidl_generate_interfaces"));
    assert!(package.contains("<name>evdp_msgs</name>"));
    assert!(package.contains("rosidl_interface_packages"));
    let mut on_disk: Vec<String> = std::fs::read_dir(format!("{root}/msg"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    for file in &on_disk {
        assert!(
            cmake.contains(&format!("\"msg/{file}\"")),
            "{file} missing from CMakeLists.txt"
        );
        let type_name = format!("evdp_msgs/msg/{}", file.trim_end_matches(".msg"));
        assert!(
            schema::definition(&type_name).is_some(),
            "{type_name} is not embedded"
        );
    }
    assert_eq!(on_disk.len(), 5);
}
