//! All integration tests but the external-reader one, in one binary (one link).
mod common;
mod msg_definitions;
mod recovery;
mod roundtrip;
mod schemas;
