//! CAN: candump logs, DBC-driven signal decoding, the Xsens MTi CAN sample assembler and frame sources (a
//! candump log or stream; a live SocketCAN interface on Linux).

pub mod candump;
pub mod dbc;
#[cfg(target_os = "linux")]
pub mod socket;
pub mod source;
pub mod xsens;

/// One CAN or CAN FD frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier (11 or 29 bits), without flags.
    pub id: u32,
    /// 29-bit (extended) identifier.
    pub extended: bool,
    /// Remote transmission request (no data; `data` is empty and `rtr_len` gives the requested DLC).
    pub rtr: bool,
    /// Requested length of an RTR frame.
    pub rtr_len: u8,
    /// CAN FD frame (`##` in candump logs).
    pub fd: bool,
    /// CAN FD flags nibble (bit 0 BRS, bit 1 ESI).
    pub fd_flags: u8,
    /// Data bytes (≤ 8, or ≤ 64 for FD).
    pub data: Vec<u8>,
}

/// A frame with its receive time and interface, as logged by `candump -l`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanRecord {
    /// Host receive time, µs since the Unix epoch (or whatever clock the log used).
    pub time_us: u64,
    /// Interface name, e.g. `can0`.
    pub interface: String,
    /// The frame.
    pub frame: CanFrame,
}
