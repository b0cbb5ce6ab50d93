//! CAN: the DBC signal codec, candump `-L` logs and SocketCAN.

pub mod codec;
pub mod j1939;
pub mod log;
pub mod plan;
pub mod socket;
pub mod synth;
