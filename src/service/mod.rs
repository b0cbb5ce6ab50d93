//! The service: wires configuration, CAN and the loop into the commands.
