//! The rig side: its signal set, the rig emulator (offline), and (later) SocketCAN and ROS 2 sources/sinks.
#![forbid(unsafe_code)]
pub mod can;
pub mod emulator;
pub mod ros2;
pub mod runner;
