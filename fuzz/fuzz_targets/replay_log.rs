//! Bytes as a candump `-L` log through `service::replay::replay_log` with the
//! bundled plan: no input may panic. See src/lib.rs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    epb_estimator_fuzz::replay_log_bytes(data);
});
