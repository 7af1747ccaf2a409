//! Recordings for evdp-twin: the `evdp_msgs` ROS 2 message types with their `.msg` schema text
//! and CDR encoding ([`msgs`], [`schema`]), an MCAP writer in the ROS 2 profile with periodic
//! flushes, metadata and attachments ([`writer`]), and a streaming MCAP reader that recovers
//! truncated files ([`reader`]).
//!
//! The files are what `ros2 bag`, Foxglove, the Python `mcap` / `mcap-ros2-support` packages
//! and `rosbags` open unchanged (CONTRACT.md section 4): profile `ros2`, message encoding `cdr`,
//! schema encoding `ros2msg`, `offered_qos_profiles` on every channel, a `rosbag2` metadata
//! record. Units are SI everywhere.

pub mod damage;
pub mod error;
pub mod msgs;
pub mod output;
pub mod reader;
pub mod schema;
pub mod threaded;
pub mod writer;

pub use damage::{DamageEntry, DamageLog};
pub use error::{Error, Result};
pub use msgs::{
    CanFrame, DecodeError, Diagnostics, EncodeError, FaultEvent, Header, Residual, RigSample,
    RosMessage, Time, TwinPrediction,
};
pub use reader::{read_all, ReadOptions, ReadStatus, Reader, RecordedMessage, Recording};
pub use threaded::ThreadedRecorder;
pub use writer::{EvdpMetadata, Qos, Recorder, RecorderOptions};
