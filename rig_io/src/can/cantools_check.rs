//! cantools (Python, an independent DBC implementation) loads `rig_io/dbc/evdp_rig.dbc` and
//! agrees with our codec, both ways:
//! - decode: pseudo-random payloads of every message, decoded by both; raw values must be
//!   identical, scaled values equal to 1e-9 relative, and our NaN exactly where cantools names
//!   the raw value `NotAvailable`;
//! - encode: cantools encodes pseudo-random physical values inside each signal's range; our
//!   encoder must produce the same bytes from the same values.
//!
//! Runs `$EVDP_PYTHON` (default `python3`) with `cantools` installed; skipped with a message
//! when it is missing unless `EVDP_REQUIRE_PYTHON=1`, when it fails.

use super::dbc::Database;
use super::{DBC_FILE_NAME, DBC_TEXT};
use std::process::Command;

const DBC_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/evdp_rig.dbc");

const SCRIPT: &str = r#"
import json, random, sys
try:
    import cantools
except ImportError as e:
    print("cantools missing: %s" % e, file=sys.stderr); sys.exit(3)
db = cantools.database.load_file(sys.argv[1])   # strict: overlapping or out-of-frame signals fail
payloads = json.loads(sys.stdin.read())
out = {"messages": [], "decoded": [], "encoded": []}
for m in db.messages:
    out["messages"].append({"name": m.name, "id": m.frame_id, "length": m.length,
        "signals": [[s.name, s.start, s.length, s.byte_order, s.is_signed, float(s.scale), float(s.offset)] for s in m.signals]})
for p in payloads:
    m = db.get_message_by_frame_id(p["id"])
    data = bytes.fromhex(p["data"])
    raw = m.decode(data, decode_choices=False, scaling=False)
    scaled = m.decode(data, decode_choices=False, scaling=True)
    named = m.decode(data, decode_choices=True, scaling=True)
    out["decoded"].append({"id": p["id"], "data": p["data"],
        "raw": {k: int(v) for k, v in raw.items()},
        "scaled": {k: float(v) for k, v in scaled.items()},
        "na": [k for k, v in named.items() if str(v) in ("NotAvailable", "SNA", "NA", "Invalid", "Error")]})
rng = random.Random(20221105)
for m in db.messages:
    for _ in range(100):
        vals = {}
        for s in m.signals:
            lo, hi = s.minimum, s.maximum
            if s.choices and rng.random() < 0.2:
                vals[s.name] = rng.choice([v for v in s.choices.keys()]) * s.scale + s.offset
                # a choice value may lie outside [min, max]: encode it raw
            else:
                vals[s.name] = rng.uniform(lo, hi)
        try:
            data = m.encode(vals, scaling=True, strict=False)
        except Exception as e:
            print("encode %s: %s" % (m.name, e), file=sys.stderr); sys.exit(1)
        out["encoded"].append({"id": m.frame_id, "values": vals, "data": data.hex()})
print(json.dumps(out))
"#;

fn require() -> bool {
    std::env::var("EVDP_REQUIRE_PYTHON").is_ok_and(|v| v == "1")
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("hex"))
        .collect()
}

#[test]
fn cantools_loads_the_dbc_and_agrees_with_our_codec() {
    assert_eq!(
        std::fs::read_to_string(DBC_PATH).expect("dbc file"),
        DBC_TEXT,
        "embedded text = repository file"
    );
    check(DBC_TEXT, std::path::Path::new(DBC_PATH), DBC_FILE_NAME);
}

/// Motorola (big-endian) signals, offsets and a signed Intel signal that straddles bytes: not
/// in the rig's DBC, but the codec supports them, so cantools checks them too.
#[test]
fn cantools_agrees_on_motorola_and_offset_signals() {
    const MIXED: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A B\n\n\
BO_ 100 Mixed: 8 A\n\
 SG_ Intel12 : 0|12@1- (0.5,-10) [-1034|1013.5] \"m\" B\n\
 SG_ Moto10 : 23|10@0+ (1,0) [0|1022] \"\" B\n\
 SG_ Moto16s : 39|16@0- (0.01,0) [-327.67|327.67] \"\" B\n\
 SG_ Moto7 : 55|7@0- (3,100) [-92|289] \"\" B\n\
 SG_ Bit : 63|1@1+ (1,0) [0|1] \"\" B\n\n\
BO_ 2364540158 Ext: 3 A\n\
 SG_ M13 : 4|13@0+ (0.1,1) [1|820] \"\" B\n\n\
VAL_ 100 Moto10 1023 \"SNA\" ;\n";
    let dir = std::env::temp_dir().join(format!("evdp-cantools-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let path = dir.join("mixed.dbc");
    std::fs::write(&path, MIXED).expect("write");
    check(MIXED, &path, "mixed.dbc");
    let _ = std::fs::remove_dir_all(&dir);
}

fn check(text: &str, dbc_path: &std::path::Path, origin: &str) {
    let db = Database::parse(text, origin).expect("our parse");
    // payloads: pseudo-random bytes, plus the all-zero and all-ones patterns
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut payloads = Vec::new();
    for m in &db.messages {
        for k in 0..120 {
            let mut d = [0u8; 8];
            match k {
                0 => {}
                1 => d = [0xff; 8],
                _ => d = next().to_le_bytes(),
            }
            payloads.push(serde_json::json!({"id": m.id, "data": hex(&d[..m.size])}));
        }
    }
    let python = std::env::var("EVDP_PYTHON").unwrap_or_else(|_| "python3".into());
    let child = Command::new(&python)
        .arg("-c")
        .arg(SCRIPT)
        .arg(dbc_path)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let mut child = match child {
        Ok(c) => c,
        Err(e) => {
            assert!(
                !require(),
                "EVDP_REQUIRE_PYTHON=1 but {python} cannot run: {e}"
            );
            println!(
                "skipped: cannot run {python}: {e} (set EVDP_PYTHON to a python with cantools)"
            );
            return;
        }
    };
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().expect("stdin");
        stdin
            .write_all(serde_json::to_string(&payloads).expect("json").as_bytes())
            .expect("write");
    }
    let out = child.wait_with_output().expect("python");
    let stderr = String::from_utf8_lossy(&out.stderr);
    if out.status.code() == Some(3) {
        assert!(!require(), "EVDP_REQUIRE_PYTHON=1 but {stderr}");
        println!("skipped: {stderr}");
        return;
    }
    assert!(out.status.success(), "cantools failed: {stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json from python");

    // the same messages and signal layouts
    let msgs = v["messages"].as_array().expect("messages");
    assert_eq!(msgs.len(), db.messages.len());
    for pm in msgs {
        let m = find(&db, pm["id"].as_u64().expect("id"));
        assert_eq!(pm["name"], m.name.as_str());
        assert_eq!(pm["length"].as_u64(), Some(m.size as u64), "{}", m.name);
        for (ps, s) in pm["signals"]
            .as_array()
            .expect("signals")
            .iter()
            .zip(&m.signals)
        {
            assert_eq!(ps[0], s.name.as_str());
            assert_eq!(ps[2].as_u64(), Some(u64::from(s.size)), "{}", s.name);
            assert_eq!(ps[4].as_bool(), Some(s.signed), "{}", s.name);
            assert_eq!(ps[5].as_f64(), Some(s.factor), "{}", s.name);
        }
    }

    // decode agreement
    let decoded = v["decoded"].as_array().expect("decoded");
    assert_eq!(decoded.len(), payloads.len());
    let mut checked = 0;
    for d in decoded {
        let m = find(&db, d["id"].as_u64().expect("id"));
        let data = unhex(d["data"].as_str().expect("data"));
        let na: Vec<&str> = d["na"]
            .as_array()
            .expect("na")
            .iter()
            .filter_map(|x| x.as_str())
            .collect();
        for s in &m.signals {
            let raw = d["raw"][&s.name].as_i64().expect("raw");
            assert_eq!(
                s.raw(&data),
                raw,
                "{}.{} raw of {}",
                m.name,
                s.name,
                hex(&data)
            );
            let ours = s.decode(&data);
            if na.contains(&s.name.as_str()) {
                assert!(
                    ours.is_nan(),
                    "{}.{}: cantools says NotAvailable, we say {ours}",
                    m.name,
                    s.name
                );
            } else {
                let theirs = d["scaled"][&s.name].as_f64().expect("scaled");
                assert!(
                    (ours - theirs).abs() <= 1e-9 * theirs.abs().max(1.0),
                    "{}.{}: {ours} vs cantools {theirs}",
                    m.name,
                    s.name
                );
            }
            checked += 1;
        }
    }
    assert!(checked > 500, "{checked} signal decodes compared");

    // encode agreement
    let encoded = v["encoded"].as_array().expect("encoded");
    assert!(encoded.len() >= 100 * db.messages.len());
    for e in encoded {
        let m = find(&db, e["id"].as_u64().expect("id"));
        let theirs = unhex(e["data"].as_str().expect("data"));
        let mut ours = vec![0u8; m.size];
        for s in &m.signals {
            let x = e["values"][&s.name].as_f64().expect("value");
            // a NotAvailable choice is written raw (our encoder takes NaN for it)
            let raw_choice = ((x - s.offset) / s.factor).round() as i64;
            if s.not_available == Some(raw_choice) {
                s.put_raw(&mut ours, raw_choice);
            } else {
                s.encode(&mut ours, x);
            }
        }
        assert_eq!(
            hex(&ours),
            hex(&theirs),
            "{}: values {}",
            m.name,
            e["values"]
        );
    }
}

/// The message for a cantools frame id (cantools gives extended ids without the flag bit).
fn find(db: &Database, id: u64) -> &super::dbc::MessageDef {
    db.message(id as u32, false)
        .or_else(|| db.message(id as u32, true))
        .unwrap_or_else(|| panic!("id {id:#x} unknown to our codec"))
}
