//! Errors of the calibration crate. Every message says what is missing or wrong and, where
//! data would fix it, which data.

/// Errors of calibration and reporting.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// A recording cannot be read.
    #[error("{file}: {message}")]
    Read { file: String, message: String },
    /// A recording has no rig samples.
    #[error("{file}: no RigSample messages on {topic}{}", if channels.is_empty() { String::new() } else { format!(" (channels: {channels})") })]
    NoSamples {
        file: String,
        topic: String,
        channels: String,
    },
    /// The twin failed on the data.
    #[error("twin ({what}): {message}")]
    Twin { what: String, message: String },
    /// The inputs lack the data a fit needs.
    #[error("cannot fit {fit}: {missing}; {fix}")]
    MissingData {
        fit: String,
        missing: String,
        fix: String,
    },
    /// A least-squares fit did not converge or is not determined by the data.
    #[error("fit of {fit} failed: {reason}; {fix}")]
    NotConverged {
        fit: String,
        reason: String,
        fix: String,
    },
    /// Bad input file or option.
    #[error("{what}: {message}")]
    BadInput { what: String, message: String },
    /// Output could not be written.
    #[error("{what}: {message}")]
    Io { what: String, message: String },
}

impl CalibError {
    /// Exit code for the CLI: 1 for output failures, 2 for bad or insufficient input.
    pub fn exit_code(&self) -> u8 {
        match self {
            CalibError::Io { .. } => 1,
            _ => 2,
        }
    }
}
