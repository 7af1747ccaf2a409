//! Helpers shared by the end-to-end tests (each test file includes this module; not every file
//! uses every helper).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Run the `evdp` binary under test with `args`.
pub fn evdp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_evdp"))
        .args(args)
        .output()
        .expect("run evdp")
}

/// A path as `&str` for an argument list.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `evdp rig emulate --preset prototype --bus none --protocol PROTOCOL --record OUT --quiet`
/// plus `extra`; panics with the program's message when it fails.
pub fn emulate_to(out: &Path, protocol: &str, extra: &[&str]) {
    let mut args = vec![
        "rig",
        "emulate",
        "--preset",
        "prototype",
        "--bus",
        "none",
        "--protocol",
        protocol,
        "--record",
        s(out),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = evdp(&args);
    assert!(
        o.status.success(),
        "emulate {protocol} (exit {:?}): {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// [`emulate_to`] into `DIR/PROTOCOL.mcap`; returns that path.
pub fn emulate(dir: &Path, protocol: &str, extra: &[&str]) -> PathBuf {
    let f = dir.join(format!("{protocol}.mcap"));
    emulate_to(&f, protocol, extra);
    f
}
