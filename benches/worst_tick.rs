//! The worst tick's work, without this machine's interference
//! (`cargo bench --bench worst_tick`; docs/performance.md): `latency`'s
//! synthetic load (config/sixteen-channels.toml: 16 channels, predictions
//! and clamp force commands on, the input stepping 850 <-> 50 kPa, the
//! requests 1000 <-> 3000 N) driven tick by tick in a tight loop, without
//! the 1 ms sleep, for 20 s of model time, five times over. The engine is
//! deterministic, so tick k does the same work in every repetition; its
//! cost is the least thread CPU time it took in any of them, which leaves
//! out preemption, interrupts and a neighbour's cache traffic that a
//! single measurement carries. Printed: the worst tick's cost so measured,
//! as a share of the 1 ms period, beside p50 and p99, with and without the
//! look-ahead, and the look-ahead steps of the worst tick.

use std::path::Path;

use epb_estimator::config::Config;
use epb_estimator::rt::LoopTick;
use epb_estimator::service::latency::SyntheticLoad;

const TICKS: u64 = 20_000;
const REPEATS: usize = 5;

fn thread_cpu_ns() -> u64 {
    use nix::time::{ClockId, clock_gettime};
    let ts = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).expect("CLOCK_THREAD_CPUTIME_ID");
    ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64
}

/// Per tick, the least CPU time over the repetitions (ns).
fn least_per_tick(cfg: &Config) -> Vec<u64> {
    let mut least = vec![u64::MAX; TICKS as usize];
    for _ in 0..REPEATS {
        let mut load = SyntheticLoad::new(cfg, TICKS).expect("the synthetic load");
        for k in 0..TICKS {
            let tick = LoopTick { index: k, catch_up: false, wake_latency_ns: 20_000, missed_total: 0 };
            let t0 = thread_cpu_ns();
            let _ = load.tick(tick);
            let dt = thread_cpu_ns() - t0;
            least[k as usize] = least[k as usize].min(dt);
        }
    }
    least
}

fn report(what: &str, cfg: &Config) {
    let mut least = least_per_tick(cfg);
    let worst_tick = least.iter().enumerate().max_by_key(|(_, v)| **v).map_or(0, |(k, _)| k);
    let worst = least[worst_tick];
    least.sort_unstable();
    let q = |f: f64| least[((least.len() - 1) as f64 * f) as usize];
    println!(
        "{what}: worst tick {:.1} us ({:.1} % of the 1 ms period, tick {worst_tick}), p99 {:.1} us, p50 {:.1} us \
         (least of {REPEATS} runs per tick, {TICKS} ticks)",
        worst as f64 / 1e3,
        worst as f64 / 1e4,
        q(0.99) as f64 / 1e3,
        q(0.5) as f64 / 1e3,
    );
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` runs it once too.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sixteen-channels.toml");
    let cfg = Config::load_with_env(Some(&path), std::iter::empty()).expect("config/sixteen-channels.toml");
    report("16 channels, predictions and commands", &cfg);
    let mut only_predictions = cfg.clone();
    for c in &mut only_predictions.channels {
        c.section.request_message = None;
    }
    report("16 channels, predictions only", &only_predictions);
    let mut neither = only_predictions.clone();
    for c in &mut neither.channels {
        c.section.prediction_message = Some(String::new());
    }
    report("16 channels, no look-ahead", &neither);
}
