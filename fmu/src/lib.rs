//! The evdp twin as a co-simulation FMU (FMI 2.0).
//!
//! * [`vars`]: the FMU's variables (value references, names, SI units) and how the twin's
//!   [`twin::model::Outputs`] become the TwinPrediction fields.
//! * [`instance`]: one FMU instance in safe Rust (parameters, inputs, the twin's model and
//!   state, `doStep`, snapshots), with typed errors.
//! * [`fmi2`]: the FMI 2.0 C API over [`instance`] (`extern "C"`, null checks, the FMI logger,
//!   `catch_unwind` at every entry point so that no panic crosses into the importer).
//! * [`package`]: `modelDescription.xml` and the `.fmu` zip (`evdp fmu export`).
//!
//! The FMU's resources hold the configuration TOML it was exported from
//! (`resources/config.toml`, the text that `--config` accepts, or `preset = "NAME"`); the
//! instance builds the same [`twin::params::ModelParams`] from it as `evdp simulate` does, so the
//! numbers are the same.

pub mod fmi2;
pub mod instance;
pub mod package;
pub mod vars;

/// The FMU's model identifier: the shared library is `binaries/linux64/evdp_fmu.so`.
pub const MODEL_IDENTIFIER: &str = "evdp_fmu";
/// The configuration file inside the FMU's `resources/` folder.
pub const CONFIG_RESOURCE: &str = "config.toml";

/// The FMU's GUID: a digest of the configuration text and of this crate's version, so that a
/// library and a model description from different exports do not pair up silently.
pub fn guid_of(config_text: &str) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(b"evdp_fmu ");
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(b"\n");
    h.update(config_text.as_bytes());
    let d = h.finalize();
    let x: String = d.iter().take(16).map(|b| format!("{b:02x}")).collect();
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[0..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}
