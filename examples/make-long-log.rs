//! Writes the input of the throughput figure (docs/performance.md): a 10-minute
//! bus log, EPB_Status every 10 ms through a release and apply every 30 s,
//! among 2000 unrelated frames per second (1.27 M lines, about 50 MB).
//!
//! `cargo run --release --example make-long-log -- long.log`, then
//! `hyperfine 'target/release/epb-estimator replay long.log -o out.log'`.
//! A second argument sets the length in seconds (the peak-RSS figure uses
//! `big.log 2000`: 4.2 M lines, 215 MB).

use epb_estimator::can::codec::Database;
use epb_estimator::config::{BUNDLED_DBC, BUNDLED_DBC_NAME};
use epb_estimator::model::profile::Profile;
use epb_estimator::synth::{SynthOptions, synth_log};

fn main() -> Result<(), String> {
    let path = std::env::args().nth(1).unwrap_or_else(|| "long.log".into());
    let seconds: u32 = match std::env::args().nth(2) {
        Some(s) => s.parse().map_err(|_| format!("{s}: not a whole number of seconds"))?,
        None => 600,
    };
    let db = Database::from_str(BUNDLED_DBC, BUNDLED_DBC_NAME).map_err(|e| e.to_string())?;
    let breakpoints = (0..seconds.div_ceil(30)).flat_map(|i| {
        let t = 30.0 * f64::from(i);
        [(t, 850.0), (t + 5.0, 50.0), (t + 20.0, 850.0)]
    });
    let profile = Profile { breakpoints: breakpoints.collect(), end_s: f64::from(seconds) };
    let log = synth_log(&db, &profile, &SynthOptions { other_fps: 2000, ..SynthOptions::default() })?;
    std::fs::write(&path, &log).map_err(|e| format!("{path}: {e}"))?;
    eprintln!("{path}: {} lines, {} bytes", log.lines().count(), log.len());
    Ok(())
}
