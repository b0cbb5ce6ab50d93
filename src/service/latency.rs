//! `latency`: the real 1 ms loop — the same thread
//! setup, deadlines and statistics ([`crate::rt`]) as `run` —
//! on synthetic input and without CAN, reported the way cyclictest
//! reports, so that an integrator can qualify a gateway before the truck:
//!
//! ```text
//! T: 0 (  4242) P:80 I:1000 C:  10000 Min:      3 Act:    5 Avg:    4 Max:      25
//! ```
//!
//! What is measured is the wake latency (now − deadline, once per wake),
//! exactly as cyclictest measures it, while the loop does the estimator's
//! whole work: `run`'s engine ([`crate::service::engine`]) checks an input
//! frame per channel every 10 ms, steps every configured channel's model
//! and encodes the output frames, which are counted instead of sent. The
//! synthetic EPB pressure steps 850 ↔ 50 kPa every 2 s, so the model goes
//! through all its regimes (choked and laminar flow, every piston phase).
//! The work of one tick is one small function, [`SyntheticLoad::tick`];
//! its execution time (from the wake to the frames encoded) is reported
//! beside the wake latency: p50, p99 and max.

use std::ops::ControlFlow;
use std::path::PathBuf;

use hdrhistogram::Histogram;

use crate::config::Config;
use crate::error::CliError;
use crate::plan::Plan;
use crate::rt::{LatencySnapshot, LoopShared, LoopThread, LoopTick, Scheduling, ThreadSetup};
use crate::service::config_error;
use crate::service::engine::{Engine, LoopHealth, Status, TICK_LOOKAHEAD_STEPS};

/// Arguments of `latency`.
#[derive(Clone, Debug)]
pub struct LatencyArgs {
    pub config: Option<PathBuf>,
    /// How long to run, seconds of loop time (default 10).
    pub seconds: f64,
    /// Write the JSON report here.
    pub json: Option<PathBuf>,
}

impl Default for LatencyArgs {
    fn default() -> Self {
        LatencyArgs { config: None, seconds: DEFAULT_SECONDS, json: None }
    }
}

/// `--seconds` when not given.
pub const DEFAULT_SECONDS: f64 = 10.0;

/// The synthetic EPB input: 850 kPa (spring brake released) and 50 kPa
/// (applied), alternating every this many seconds.
const HALF_CYCLE_S: f64 = 2.0;
const P_HIGH_KPA: f64 = 850.0;
const P_LOW_KPA: f64 = 50.0;

/// The result of one measurement.
#[derive(Clone, Debug)]
pub struct LatencyRun {
    pub setup: ThreadSetup,
    /// Thread id of the loop thread (cyclictest's pid column).
    pub tid: i32,
    pub period_us: u32,
    pub channels: usize,
    /// Frames the engine produced (and a daemon would have sent).
    pub frames_out: u64,
    pub stats: LatencySnapshot,
    /// The wake latencies as cyclictest's histogram has them: (µs,
    /// truncated; wakes), the buckets with any wakes, ascending.
    pub histogram_us: Vec<(u64, u64)>,
    /// How long the work of a tick took (ns): p50, p99, max, beside the
    /// wake latency.
    pub exec_p50_ns: u64,
    pub exec_p99_ns: u64,
    pub exec_max_ns: u64,
    /// The same in the loop thread's CPU time (CLOCK_THREAD_CPUTIME_ID):
    /// the work itself, without the time the thread was preempted.
    pub cpu_p50_ns: u64,
    pub cpu_p99_ns: u64,
    /// The most look-ahead steps (predictions and commands) of any tick,
    /// of at most [`TICK_LOOKAHEAD_STEPS`], and the look-aheads put off to
    /// a later tick for want of budget.
    pub lookahead_steps_max: u32,
    pub lookahead_deferred: u64,
    pub cpu_max_ns: u64,
}

/// `latency`: loads the configuration, runs the loop for `args.seconds`,
/// prints the summary and writes the JSON report if asked.
pub fn run(args: &LatencyArgs) -> Result<(), CliError> {
    let cfg = Config::load(args.config.as_deref()).map_err(config_error)?;
    let result = measure(&cfg, args.seconds)?;
    crate::error::print(&summary(&result))?;
    if let Some(path) = &args.json {
        let text = format!("{}\n", json(&result));
        crate::error::create_parent(path)?;
        std::fs::write(path, text).map_err(|e| CliError::write(path, &e))?;
    }
    Ok(())
}

/// Runs the loop on a thread of its own for `seconds` of loop time and
/// returns its statistics. Setup warnings (no SCHED_FIFO, memory not
/// locked) are printed on stderr before the loop starts: a measurement
/// without them qualifies nothing.
pub fn measure(cfg: &Config, seconds: f64) -> Result<LatencyRun, CliError> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 1e7) {
        return Err(CliError::usage(format!("--seconds {seconds}: expected a duration in (0, 1e7] seconds")));
    }
    let period_us = cfg.rt.period_us;
    let ticks = ((seconds * 1e6 / f64::from(period_us)).round() as u64).max(1);
    let mut load = SyntheticLoad::new(cfg, ticks)?;
    let shared = LoopShared::new();
    let rt = cfg.rt.clone();
    let (report, tid) = std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("epb-loop".into())
            .stack_size(crate::rt::thread::LOOP_STACK_BYTES)
            .spawn_scoped(s, || {
                let thread = LoopThread::setup(&rt);
                for w in &thread.setup_report().warnings {
                    eprintln!("epb-estimator: warning: {w}");
                }
                let tid = nix::unistd::gettid().as_raw();
                (thread.run(&shared, |tick| load.tick(tick)), tid)
            })
            .map_err(|e| CliError::new(crate::error::exit::SOFTWARE, format!("cannot start the loop: {e}")))?
            .join()
            .map_err(|_| CliError::new(crate::error::exit::SOFTWARE, "the loop thread panicked"))
    })?;
    if let Some(ch) = (0..load.channels()).find(|&ch| load.engine().view(ch).status != Status::Valid) {
        // The synthetic input is valid by construction: otherwise the run
        // measured something else than the estimator at work.
        return Err(CliError::config(format!(
            "{}: channel {}: the engine did not accept the synthetic input ({:?})",
            cfg.origin,
            cfg.channels[ch].section.name,
            load.engine().view(ch).status
        )));
    }
    Ok(LatencyRun {
        stats: report.snapshot(),
        setup: report.setup,
        tid,
        period_us,
        channels: load.channels(),
        frames_out: load.frames_out(),
        histogram_us: histogram_us(report.stats.histogram()),
        exec_p50_ns: load.exec.value_at_quantile(0.5),
        exec_p99_ns: load.exec.value_at_quantile(0.99),
        exec_max_ns: load.exec.max(),
        cpu_p50_ns: load.cpu.value_at_quantile(0.5),
        cpu_p99_ns: load.cpu.value_at_quantile(0.99),
        cpu_max_ns: load.cpu.max(),
        lookahead_steps_max: load.engine().lookahead_steps_max(),
        lookahead_deferred: load.engine().lookahead_deferred(),
    })
}

/// The work of one tick in `latency`: `run`'s engine — input checks, every
/// channel's model, the output frames with counter and CRC — fed with
/// synthetic EPB frames every [`INPUT_PERIOD_MS`]. The frames it would send
/// are counted, not sent. Nothing here allocates.
pub struct SyntheticLoad {
    engine: Engine,
    /// Channels fed with synthetic input.
    inputs: usize,
    ticks_per_half_cycle: u64,
    ticks_per_input: u64,
    ticks: u64,
    frames_out: u64,
    /// The execution time of each tick's work (ns), from the wake to the
    /// frames encoded: allocated here, recorded without allocating.
    exec: Histogram<u64>,
    /// The same in thread CPU time.
    cpu: Histogram<u64>,
}

/// How often the synthetic EPB module sends its pressure.
pub const INPUT_PERIOD_MS: u64 = 10;

impl SyntheticLoad {
    /// The engine of the configuration's CAN plan; the loop is to run
    /// `ticks` ticks.
    pub fn new(cfg: &Config, ticks: u64) -> Result<SyntheticLoad, CliError> {
        let plan = Plan::compile(cfg).map_err(config_error)?;
        let inputs = plan.channels.len();
        let period_us = u64::from(plan.period_us.max(1));
        Ok(SyntheticLoad {
            engine: Engine::new(plan),
            inputs,
            ticks_per_half_cycle: ((HALF_CYCLE_S * 1e6) as u64 / period_us).max(1),
            ticks_per_input: (INPUT_PERIOD_MS * 1000 / period_us).max(1),
            ticks,
            frames_out: 0,
            exec: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .map_err(|e| CliError::new(crate::error::exit::SOFTWARE, format!("histogram: {e}")))?,
            cpu: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .map_err(|e| CliError::new(crate::error::exit::SOFTWARE, format!("histogram: {e}")))?,
        })
    }

    pub fn channels(&self) -> usize {
        self.inputs
    }

    /// The EPB pressure at tick `index`: 850 kPa for 2 s, 50 kPa for 2 s, ….
    pub fn p_epb_kpa(&self, index: u64) -> f64 {
        if self.high_at(index) { P_HIGH_KPA } else { P_LOW_KPA }
    }

    fn high_at(&self, index: u64) -> bool {
        (index / self.ticks_per_half_cycle).is_multiple_of(2)
    }

    /// One tick of the engine; breaks after the last tick.
    #[inline]
    pub fn tick(&mut self, tick: LoopTick) -> ControlFlow<()> {
        let started = crate::rt::clock::now_ns();
        let started_cpu = thread_cpu_ns();
        if tick.index.is_multiple_of(self.ticks_per_input) {
            let p_kpa = self.p_epb_kpa(tick.index);
            let counter = tick.index / self.ticks_per_input;
            for ch in 0..self.inputs {
                // A well-formed frame (counter, CRC), as a healthy EPB sends.
                let mut frame = [0u8; crate::can::codec::MAX_PAYLOAD];
                let len = self.engine.plan().channels[ch].input_frame(p_kpa, counter, &mut frame);
                let _ = self.engine.offer(ch, &frame[..len]);
                // A brake controller asking for a graduated force, where
                // the channel reads one: 1000 N and 3000 N in turn, every 1 s.
                if let Some(r) = &self.engine.plan().channels[ch].request {
                    let force = if (tick.index / (1000 * self.ticks_per_input / 10).max(1)).is_multiple_of(2)
                    {
                        1000.0
                    } else {
                        3000.0
                    };
                    let mut f = [0u8; crate::can::codec::MAX_PAYLOAD];
                    let n = r.frame(Some(force), counter, &mut f);
                    let _ = self.engine.offer_request(ch, &f[..n]);
                }
            }
        }
        // The same health bookkeeping as `run`: the engine keeps the worst
        // wake per health frame.
        let health = LoopHealth {
            deadline_misses: tick.missed_total,
            wake_latency_ns: tick.wake_latency_ns,
            catching_up: tick.catch_up,
            ..LoopHealth::default()
        };
        let frames_out = &mut self.frames_out;
        self.engine.step(health, &mut |_, f| {
            std::hint::black_box(f);
            *frames_out += 1;
        });
        self.exec.saturating_record(crate::rt::clock::now_ns().saturating_sub(started).max(1));
        self.cpu.saturating_record(thread_cpu_ns().saturating_sub(started_cpu).max(1));
        if tick.index + 1 >= self.ticks { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    }

    /// Output frames the engine produced.
    pub fn frames_out(&self) -> u64 {
        self.frames_out
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }
}

/// The calling thread's CPU time (ns).
fn thread_cpu_ns() -> u64 {
    use nix::time::{ClockId, clock_gettime};
    let ts = clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).unwrap_or(nix::sys::time::TimeSpec::new(0, 0));
    ts.tv_sec() as u64 * crate::rt::clock::NS_PER_S + ts.tv_nsec() as u64
}

/// 1 µs buckets of a histogram in ns; bucket k holds [k, k+1) µs.
fn histogram_us(h: &Histogram<u64>) -> Vec<(u64, u64)> {
    h.iter_linear(1000)
        .filter(|v| v.count_since_last_iteration() > 0)
        .map(|v| (v.value_iterated_to() / 1000, v.count_since_last_iteration()))
        .collect()
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// The cyclictest-style report: its line (integer µs, its column widths),
/// then the percentiles and how the thread was set up.
pub fn summary(r: &LatencyRun) -> String {
    let s = &r.stats;
    let priority = match r.setup.scheduling {
        Scheduling::Fifo(p) => p,
        Scheduling::Normal => 0,
    };
    let int_us = |ns: u64| ns.div_ceil(1000).min(i64::MAX as u64);
    format!(
        "T: 0 ({:5}) P:{:2} I:{} C:{:7} Min:{:7} Act:{:5} Avg:{:5} Max:{:8}\n\
         Percentiles (us): p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}\n\
         Tick execution (us): p50 {:.1}  p99 {:.1}  max {:.1} ({:.1} % of the period)\n\
         Tick CPU time (us):  p50 {:.1}  p99 {:.1}  max {:.1} ({:.1} % of the period)\n\
         Look-ahead: at most {} of {} steps in a tick, {} put off to a later tick\n\
         Missed deadlines: {} of {} ticks\n\
         Loop: {}, memory {}, cpu {}, idle CPUs {}, {} channel(s), {} frames encoded\n",
        r.tid,
        priority,
        r.period_us,
        s.samples,
        int_us(s.min_ns),
        int_us(s.last_ns),
        int_us(s.avg_ns),
        int_us(s.max_ns),
        us(s.p50_ns),
        us(s.p99_ns),
        us(s.p999_ns),
        us(s.max_ns),
        us(r.exec_p50_ns),
        us(r.exec_p99_ns),
        us(r.exec_max_ns),
        r.exec_max_ns as f64 / (f64::from(r.period_us) * 10.0),
        us(r.cpu_p50_ns),
        us(r.cpu_p99_ns),
        us(r.cpu_max_ns),
        r.cpu_max_ns as f64 / (f64::from(r.period_us) * 10.0),
        r.lookahead_steps_max,
        TICK_LOOKAHEAD_STEPS,
        r.lookahead_deferred,
        s.missed,
        s.ticks,
        match r.setup.scheduling {
            Scheduling::Fifo(p) => format!("SCHED_FIFO {p}"),
            Scheduling::Normal => "SCHED_OTHER".to_string(),
        },
        if r.setup.memory_locked { "locked" } else { "not locked" },
        r.setup.cpu.map_or("any".to_string(), |c| c.to_string()),
        r.setup.cpu_wake_latency_us.map_or("unrestricted".to_string(), |us| format!("wake within {us} us")),
        r.channels,
        r.frames_out,
    )
}

/// The JSON report: the keys `samples`, `p50_us`, `p99_us`,
/// `p999_us`, `max_us`, `missed`; how the run was set up; and
/// `histogram_us`, `[[µs, wakes], …]` as cyclictest's `-h` histogram, so
/// runs can be pooled (scripts/latency-vs-cyclictest).
pub fn json(r: &LatencyRun) -> serde_json::Value {
    let s = &r.stats;
    serde_json::json!({
        "samples": s.samples,
        "p50_us": us(s.p50_ns),
        "p99_us": us(s.p99_ns),
        "p999_us": us(s.p999_ns),
        "max_us": us(s.max_ns),
        "missed": s.missed,
        "min_us": us(s.min_ns),
        "avg_us": us(s.avg_ns),
        "ticks": s.ticks,
        "period_us": r.period_us,
        "priority": match r.setup.scheduling { Scheduling::Fifo(p) => p, Scheduling::Normal => 0 },
        "memory_locked": r.setup.memory_locked,
        "cpu_wake_latency_us": r.setup.cpu_wake_latency_us,
        "channels": r.channels,
        "histogram_us": r.histogram_us,
        "exec_p50_us": us(r.exec_p50_ns),
        "exec_p99_us": us(r.exec_p99_ns),
        "exec_max_us": us(r.exec_max_ns),
        "cpu_p50_us": us(r.cpu_p50_ns),
        "cpu_p99_us": us(r.cpu_p99_ns),
        "cpu_max_us": us(r.cpu_max_ns),
        "lookahead_steps_max": r.lookahead_steps_max,
        "lookahead_deferred": r.lookahead_deferred,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet_config() -> Config {
        let mut cfg = Config::load_with_env(None, std::iter::empty()).unwrap();
        // No SCHED_FIFO or mlockall inside the unit-test process.
        cfg.rt.priority = 0;
        cfg.rt.lock_memory = false;
        cfg
    }

    #[test]
    fn the_synthetic_input_alternates_every_two_seconds() {
        let load = SyntheticLoad::new(&quiet_config(), 10).unwrap();
        assert_eq!(load.p_epb_kpa(0), 850.0);
        assert_eq!(load.p_epb_kpa(1999), 850.0);
        assert_eq!(load.p_epb_kpa(2000), 50.0);
        assert_eq!(load.p_epb_kpa(4000), 850.0);
    }

    #[test]
    fn a_short_run_reports_every_tick_and_spec_keys() {
        let r = measure(&quiet_config(), 0.05).unwrap();
        assert_eq!(r.stats.ticks, 50);
        // EPBE_Pressure, EPBE_Mechanics and EPBE_Prediction every 10 ms,
        // EPBE_Health and EPBE_LinkHealth at tick 0.
        assert_eq!(r.frames_out, 5 * 3 + 2);
        assert!(r.stats.samples >= 1 && r.stats.samples <= 50);
        let j = json(&r);
        for key in ["samples", "p50_us", "p99_us", "p999_us", "max_us", "missed"] {
            assert!(j[key].is_number(), "{key}: {j}");
        }
        let in_histogram: u64 = r.histogram_us.iter().map(|&(_, n)| n).sum();
        assert_eq!(in_histogram, r.stats.samples);
        assert!(r.histogram_us.windows(2).all(|w| w[0].0 < w[1].0));
        // The top bucket holds the maximum, to the histogram's 0.1 %.
        let (top_us, max_us) = (r.histogram_us.last().unwrap().0 as f64, r.stats.max_ns as f64 / 1e3);
        assert!((top_us - max_us).abs() <= 1.0 + max_us * 1e-3, "{top_us} vs {max_us}");
        let text = summary(&r);
        assert!(text.starts_with("T: 0 (") && text.contains(" P: 0 I:1000 C:"), "{text}");
    }

    #[test]
    fn a_bad_duration_is_a_usage_error() {
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(measure(&quiet_config(), s).unwrap_err().status, crate::error::exit::USAGE);
        }
    }
}
