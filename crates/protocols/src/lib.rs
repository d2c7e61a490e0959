//! Pure sensor-protocol decoders for kinefuse.
//!
//! Every decoder here works on bytes (or text lines) already received: nothing in this crate opens a
//! serial port or a socket, except the live SocketCAN reader [`can::socket`] (Linux only).
//!
//! - [`xbus`]: Xsens Xbus frames, MTData2 payloads, command builders and the configuration handshake.
//! - [`vectornav`]: VectorNav binary output frames (CRC-16/XMODEM).
//! - [`text`]: configurable text-line IMU output (default: the i2cdevlib MPU6050 raw format).
//! - [`can`]: candump logs, a DBC-driven signal decoder and the Xsens MTi CAN sample assembler.
//! - [`natnet`]: OptiTrack NatNet packets (server info, frames of data 2.x–4.1, model definitions).
//! - [`qtm`]: Qualisys QTM real-time protocol 1.25 packets (framing, 3D data, label XML).
//! - [`framer`]: the streaming framer shared by the binary protocols (resynchronisation, statistics).
//! - [`clock`]: device-counter unwrapping and the host/device clock fit.
//!
//! All decoders return [`ImuFrame`]s in SI units and count problems in [`DecodeStats`] instead of
//! failing the stream; none of them panics on any input.

pub mod can;
pub mod clock;
pub mod frame;
pub mod framer;
pub mod natnet;
pub mod qtm;
pub mod text;
pub mod vectornav;
pub mod xbus;

pub use frame::{DecodeStats, DeviceTime, ImuFrame};
