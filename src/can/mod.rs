//! CAN: the DBC signal codec, candump `-L` logs and SocketCAN.

pub mod codec;
