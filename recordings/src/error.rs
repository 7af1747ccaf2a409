//! The crate's one error type for recordings (writing and reading MCAP files).

use crate::msgs::{DecodeError, EncodeError};

/// Boxed source error from a dependency (the mcap crate or I/O).
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What went wrong with a recording. Every variant names the file (or the label given for an
/// in-memory stream) and, where it applies, the topic and byte offset.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Opening, creating, reading or writing the file failed.
    #[error("{file}: {action}: {source}")]
    Io {
        file: String,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },

    /// The stream does not start with the MCAP magic bytes.
    #[error("{file}: not an MCAP file (bad magic at offset 0)")]
    NotMcap { file: String },

    /// A structural problem that stops reading (only returned in strict mode; in the default
    /// recovering mode it is reported through [`crate::reader::ReadStatus`] instead).
    #[error("{file}: {detail} (at byte offset {offset})")]
    Damaged {
        file: String,
        offset: u64,
        detail: String,
    },

    /// A message was decoded as a type its channel does not carry.
    #[error("{file}: channel {topic} has schema {found}, expected {expected}")]
    SchemaMismatch {
        file: String,
        topic: String,
        found: String,
        expected: &'static str,
    },

    /// The channel's recorded schema cannot be followed into our type (a field of another
    /// type, a missing field that has no NaN, an unresolvable nested type).
    #[error(
        "{file}: channel {topic}: the recorded schema of {type_name} cannot be decoded: {detail}"
    )]
    SchemaIncompatible {
        file: String,
        topic: String,
        type_name: &'static str,
        detail: String,
    },

    /// A message was decoded as CDR but its channel uses another encoding.
    #[error("{file}: channel {topic} has message encoding {found:?}, expected \"cdr\"")]
    EncodingMismatch {
        file: String,
        topic: String,
        found: String,
    },

    /// The payload of one message did not decode.
    #[error("{file}: message on {topic} at log time {log_time} ns: {source}")]
    Decode {
        file: String,
        topic: String,
        log_time: u64,
        #[source]
        source: DecodeError,
    },

    /// A message could not be encoded.
    #[error("{file}: topic {topic}: {source}")]
    Encode {
        file: String,
        topic: String,
        #[source]
        source: EncodeError,
    },

    /// A topic was first written with one type and then with another.
    #[error("{file}: topic {topic} carries {existing}, cannot also write {requested}")]
    TopicTypeConflict {
        file: String,
        topic: String,
        existing: String,
        requested: String,
    },

    /// The type has no embedded `.msg` definition (a bug in the caller's `RosMessage` impl).
    #[error("{file}: no ros2msg schema text for type {type_name}")]
    NoSchema { file: String, type_name: String },

    /// The underlying MCAP writer failed.
    #[error("{file}: MCAP writer: {context}: {source}")]
    Writer {
        file: String,
        context: String,
        #[source]
        source: BoxError,
    },

    /// The recorder's writer thread could not start, panicked or was finished twice.
    #[error("{file}: recorder thread: {detail}")]
    Thread { file: String, detail: String },

    /// An output path is the same file as an input (same device and inode: also through a
    /// hard link or a symlink); writing it would destroy the input.
    #[error("output {output} is the input {input}: choose another output path (the input is left untouched)")]
    OutputIsInput { output: String, input: String },

    /// The recorder was used after `finish()`.
    #[error("{file}: recorder already finished")]
    Finished { file: String },
}

/// Result alias for this crate's recording operations.
pub type Result<T> = std::result::Result<T, Error>;
