//! The realtime loop, its clocks and latency statistics.
//!
//! One dedicated thread steps every channel once per period. This module
//! owns everything about *when* a tick runs; what a tick does is the
//! caller's body (`service::engine`, fed from CAN in `run` and with
//! synthetic frames in `latency`):
//!
//! - [`clock`]: CLOCK_MONOTONIC in ns and `clock_nanosleep(TIMER_ABSTIME)`.
//!   Absolute deadlines, so neither the tick's run time nor a late wake
//!   shifts the grid.
//! - [`thread`]: SCHED_FIFO at `[rt] priority` (the RLIMIT_RTPRIO ceiling or
//!   the normal scheduler, with a warning, when that is refused),
//!   mlockall(MCL_CURRENT | MCL_FUTURE), optional pinning to `[rt] cpu`,
//!   1 ns timer slack, and 256 KiB of stack touched in advance; with a
//!   realtime priority, also a 0 µs PM QoS request on /dev/cpu_dma_latency
//!   for the loop's life, so idle CPUs poll rather than halt (as cyclictest
//!   does; on this project's VM it took the average wake latency of an
//!   idle machine from about 70 µs to about 40 µs).
//!   Refusals are [`RtWarning`]s for the caller to log before the loop
//!   starts.
//! - [`ticker`]: the tick grid. A wake more than a period late makes every
//!   tick whose deadline has passed due at once; the body runs all of them
//!   back to back (flagged `catch_up`), so model time `index·period` stays
//!   on the clock, and each is a counted deadline miss.
//! - [`stats`]: an HDR histogram of wake latency (now − deadline, one sample
//!   per wake, as cyclictest measures), preallocated and saturating, owned
//!   by the loop; once per second (the EPBE_Health period) the loop
//!   publishes a [`LatencySnapshot`] through a sequence lock of atomics that
//!   readers on other threads can never make it wait on.
//!
//! [`run_loop`] puts these together. Inside the loop there is no
//! allocation, no lock, no blocking call but `clock_nanosleep` and no
//! logging: only the sleep, the bookkeeping, the body, an atomic add to
//! [`LoopShared::progress`] per tick (the systemd watchdog pings only
//! while it advances, see `service::notify`) and an atomic load of
//! [`LoopShared::stop`] per wake, so a stop request ends the loop within
//! one period. tests/loop_allocates_nothing.rs holds the loop to zero
//! allocations with a counting global allocator; tests/rt_loop.rs pins the
//! catch-up, stop and progress behaviours.
//!
//! `replay` steps the same engine in virtual time, without this module's
//! clock; [`Ticker::woke_at`] is the grid arithmetic without the sleep.
//!
//! What the loop cannot fix is the kernel's preemption model: on a
//! PREEMPT_NONE kernel (such as this project's VM) a SCHED_FIFO thread
//! whose timer fires while another task is in a long system call waits
//! for that call to yield, often hundreds of microseconds; cyclictest
//! suffers the same. A gateway wants a PREEMPT (full) or PREEMPT_RT
//! kernel; `latency` tells whether it has one that is good enough.

pub mod clock;
pub mod stats;
pub mod thread;
pub mod ticker;

use std::marker::PhantomData;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

pub use stats::{LatencySnapshot, LatencyStats, SharedStats};
pub use thread::{CpuWakeLatencyRequest, RtWarning, Scheduling, ThreadSetup, setup_current_thread};
pub use ticker::{Ticker, Wake};

use crate::config::RtSection;

/// The statistics period: snapshots are published, and the per-period
/// maximum restarts, once per this much loop time.
pub const STATS_PERIOD_NS: u64 = 1_000_000_000;

/// One tick, as handed to the loop body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoopTick {
    /// Ticks since the loop started, from 0, without gaps: model time is
    /// `index · period`.
    pub index: u64,
    /// This tick's period had ended before it ran: the thread woke late and
    /// the loop is stepping through the missed ticks.
    pub catch_up: bool,
    /// Latency of the wake that runs this tick, ns (the same for all ticks
    /// of one wake). A body that reports a worst latency per period of its
    /// own (EPBE_MaxLatency) takes the maximum of this.
    pub wake_latency_ns: u64,
    /// Deadline misses since the start, this wake's included.
    pub missed_total: u64,
}

/// What the loop shares with the rest of the process; put it in an `Arc`.
#[derive(Debug, Default)]
pub struct LoopShared {
    /// Set to end the loop; it is checked after every wake.
    pub stop: AtomicBool,
    /// Ticks run so far; the systemd watchdog pings only while it advances.
    pub progress: AtomicU64,
    /// The newest latency statistics, published once per [`STATS_PERIOD_NS`].
    pub stats: SharedStats,
    /// Set once the loop thread is set up: the scheduling it got, which
    /// may be below `[rt] priority` (the RLIMIT_RTPRIO ceiling), memory
    /// and idle states.
    setup: std::sync::OnceLock<ThreadSetup>,
}

impl LoopShared {
    pub fn new() -> LoopShared {
        LoopShared::default()
    }

    /// Asks the loop to stop after the wake in progress.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Release);
    }

    /// The loop thread's setup, once it is done (waited for, polling
    /// every ms, up to `wait`); `None` when it was not done in time.
    pub fn loop_setup(&self, wait: std::time::Duration) -> Option<&ThreadSetup> {
        let until = std::time::Instant::now() + wait;
        loop {
            if let Some(setup) = self.setup.get() {
                return Some(setup);
            }
            if std::time::Instant::now() >= until {
                return None;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
}

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// [`LoopShared::stop`] was set.
    Requested,
    /// The body returned `ControlFlow::Break`.
    Body,
}

/// How a loop ran, returned when it ends.
#[derive(Debug)]
pub struct LoopReport {
    pub setup: ThreadSetup,
    /// Ticks run (body calls).
    pub ticks: u64,
    pub stopped_by: StopReason,
    /// The full statistics, histogram included.
    pub stats: LatencyStats,
}

impl LoopReport {
    pub fn snapshot(&self) -> LatencySnapshot {
        self.stats.snapshot()
    }
}

/// The current thread, set up for the loop. Not `Send`: scheduling,
/// pinning and the stack pre-fault belong to the thread that did them, so
/// the loop must run where [`LoopThread::setup`] was called.
#[derive(Debug)]
pub struct LoopThread {
    period_ns: u64,
    setup: ThreadSetup,
    /// Held until the loop ends.
    _cpu_wake_latency: Option<CpuWakeLatencyRequest>,
    _this_thread: PhantomData<*const ()>,
}

impl LoopThread {
    /// Sets up the calling thread ([`setup_current_thread`]) and, for a
    /// realtime loop (`priority > 0`), holds a 0 µs CPU wake-latency request
    /// ([`CpuWakeLatencyRequest`]) until the loop ends.
    pub fn setup(rt: &RtSection) -> LoopThread {
        let mut setup = setup_current_thread(rt);
        let cpu_wake_latency = if rt.priority > 0 {
            // Not a warning: a sandboxed service cannot open the device,
            // and tuned or the kernel command line may limit idle states
            // system-wide instead. The start's summary says which.
            CpuWakeLatencyRequest::hold(0).map_err(|w| setup.idle_not_limited = Some(w)).ok()
        } else {
            None
        };
        setup.cpu_wake_latency_us = cpu_wake_latency.as_ref().map(CpuWakeLatencyRequest::max_us);
        LoopThread {
            period_ns: u64::from(rt.period_us.max(1)) * 1000,
            setup,
            _cpu_wake_latency: cpu_wake_latency,
            _this_thread: PhantomData,
        }
    }

    /// What the setup achieved; log its warnings before [`LoopThread::run`].
    pub fn setup_report(&self) -> &ThreadSetup {
        &self.setup
    }

    /// Runs the loop until `shared.stop` is set or `body` breaks:
    /// wait for the deadline → record the wake → for each due tick: body,
    /// `progress += 1` → publish statistics once per second → check stop.
    pub fn run<F>(self, shared: &LoopShared, mut body: F) -> LoopReport
    where
        F: FnMut(LoopTick) -> ControlFlow<()>,
    {
        // Allocated and touched here, before the first deadline.
        let mut stats = LatencyStats::new();
        let ticks_per_stats = (STATS_PERIOD_NS / self.period_ns).max(1);
        let mut next_publish = ticks_per_stats;
        let mut ticks = 0u64;
        let mut ticker = Ticker::start(self.period_ns);

        let stopped_by = 'wakes: loop {
            let wake = ticker.wait();
            stats.record(&wake);
            for i in 0..wake.due {
                let tick = LoopTick {
                    index: wake.first_index + i,
                    catch_up: i + 1 < wake.due,
                    wake_latency_ns: wake.latency_ns,
                    missed_total: stats.missed(),
                };
                let flow = body(tick);
                ticks += 1;
                shared.progress.fetch_add(1, Ordering::Release);
                if flow.is_break() {
                    stats.not_run(wake.due - i - 1);
                    break 'wakes StopReason::Body;
                }
            }
            if ticker.next_index() >= next_publish {
                stats.end_period();
                shared.stats.publish(&stats.snapshot());
                while next_publish <= ticker.next_index() {
                    next_publish += ticks_per_stats;
                }
            }
            if shared.stop.load(Ordering::Acquire) {
                break StopReason::Requested;
            }
        };
        shared.stats.publish(&stats.snapshot());
        LoopReport { setup: self.setup, ticks, stopped_by, stats }
    }
}

/// Sets up the calling thread, logs the setup's warnings through tracing
/// (before the first deadline), and runs the loop: see [`LoopThread::run`].
/// Call it on a thread of its own, with the default (2 MiB) stack or more.
pub fn run_loop<F>(rt: &RtSection, shared: &LoopShared, body: F) -> LoopReport
where
    F: FnMut(LoopTick) -> ControlFlow<()>,
{
    let thread = LoopThread::setup(rt);
    thread.setup_report().log_warnings();
    let _ = shared.setup.set(thread.setup_report().clone());
    thread.run(shared, body)
}
