//! Bytes split at the first NUL into a configuration TOML and a DBC text,
//! loaded with `Config` and compiled with `Plan::compile`: no input may
//! panic. See src/lib.rs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    epb_estimator_fuzz::config_dbc_bytes(data);
});
