//! Wake-latency statistics: what the loop records, and how another thread
//! reads it without ever making the loop wait.
//!
//! The loop thread owns a [`LatencyStats`]: an HDR histogram allocated
//! (and its pages touched) before the loop starts, with auto-resize off,
//! so that recording is an index computation and an add — no allocation
//! (hdrhistogram's `record_n_inner` only resizes when auto-resize is on;
//! tests/loop_allocates_nothing.rs checks it). Values beyond the range
//! saturate at [`HIGHEST_NS`] instead of failing or growing.
//!
//! Other threads (the health frame's sender, `latency`'s report, a future
//! status line) read a [`LatencySnapshot`] from [`SharedStats`], which the
//! loop publishes once per statistics period (1 s, the EPBE_Health
//! period). The hand-off is a sequence lock over atomics: the writer never
//! waits (two counter stores around plain atomic stores), and a reader
//! that raced with a publish simply reads again. A mutex would let a
//! reader preempted while holding it block the loop; an rtrb ring would
//! work too but needs a consumer that drains it, where a snapshot only
//! ever needs the newest value.
//!
//! The percentiles are computed in the loop at publish time, once a
//! second: a chunked scan of the populated part of the histogram, about
//! 15 µs with a tail to 2 ms (benches/rt_stats.rs; recording is ~10 ns),
//! after the tick and before the next sleep, so it delays no wake.

use std::sync::atomic::{AtomicU64, Ordering, fence};

use hdrhistogram::Histogram;

use super::ticker::Wake;

/// The largest latency the histogram tells apart: 1 s. Later wakes are
/// counted at 1 s (the loop is far out of its budget either way).
pub const HIGHEST_NS: u64 = 1_000_000_000;

/// Significant decimal digits of the histogram: 1 ns resolution to 2 µs,
/// 0.1 % relative above.
const SIGFIG: u8 = 3;

/// Statistics of the wakes so far, in nanoseconds; one sample per wake.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LatencySnapshot {
    /// Wakes recorded.
    pub samples: u64,
    /// Ticks run, catch-up ticks included.
    pub ticks: u64,
    /// Deadline misses since the start (ticks run as catch-up).
    pub missed: u64,
    pub min_ns: u64,
    pub avg_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// The latest wake's latency (cyclictest's "Act").
    pub last_ns: u64,
    /// The worst latency in the last complete statistics period
    /// (EPBE_MaxLatency).
    pub period_max_ns: u64,
}

/// The loop's own statistics. Not shared: see [`SharedStats`].
#[derive(Debug)]
pub struct LatencyStats {
    hist: Histogram<u64>,
    ticks: u64,
    missed: u64,
    min_ns: u64,
    max_ns: u64,
    sum_ns: u128,
    last_ns: u64,
    /// Worst latency in the statistics period in progress.
    running_max_ns: u64,
    /// Worst latency of the last complete period.
    period_max_ns: u64,
}

impl Default for LatencyStats {
    fn default() -> Self {
        LatencyStats::new()
    }
}

impl LatencyStats {
    /// Allocates the histogram and touches every page of it, so that
    /// neither the allocator nor a page fault is met inside the loop.
    pub fn new() -> LatencyStats {
        let mut hist =
            Histogram::new_with_bounds(1, HIGHEST_NS, SIGFIG).expect("constant histogram bounds are valid");
        hist.auto(false);
        // `reset` writes every counter: the zeroed allocation may be lazily
        // mapped, and the first record into each page would fault.
        hist.reset();
        LatencyStats {
            hist,
            ticks: 0,
            missed: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            sum_ns: 0,
            last_ns: 0,
            running_max_ns: 0,
            period_max_ns: 0,
        }
    }

    /// `n` ticks of the last wake recorded were not run after all: the
    /// body ended the loop before them.
    #[inline]
    pub fn not_run(&mut self, n: u64) {
        self.ticks = self.ticks.saturating_sub(n);
    }

    /// Records one wake. No allocation: the histogram never resizes, and
    /// out-of-range values saturate.
    #[inline]
    pub fn record(&mut self, wake: &Wake) {
        let ns = wake.latency_ns;
        self.hist.saturating_record(ns.max(1));
        self.ticks = self.ticks.saturating_add(wake.due);
        self.missed = self.missed.saturating_add(wake.missed());
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
        self.last_ns = ns;
        self.running_max_ns = self.running_max_ns.max(ns);
    }

    /// Closes a statistics period: its worst latency becomes
    /// [`LatencySnapshot::period_max_ns`] and a new period starts.
    #[inline]
    pub fn end_period(&mut self) {
        self.period_max_ns = self.running_max_ns;
        self.running_max_ns = 0;
    }

    /// Worst latency in the statistics period in progress.
    pub fn running_max_ns(&self) -> u64 {
        self.running_max_ns
    }

    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// The histogram of wake latencies in ns (for exact reports at the end).
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// The statistics so far. Scans the histogram: a few microseconds.
    pub fn snapshot(&self) -> LatencySnapshot {
        let samples = self.hist.len();
        let mut q = self.hist.value_at_quantiles([0.5, 0.99, 0.999]);
        let (p50_ns, p99_ns, p999_ns) = (q.next().unwrap_or(0), q.next().unwrap_or(0), q.next().unwrap_or(0));
        LatencySnapshot {
            samples,
            ticks: self.ticks,
            missed: self.missed,
            min_ns: if samples == 0 { 0 } else { self.min_ns },
            avg_ns: if samples == 0 { 0 } else { (self.sum_ns / u128::from(samples)) as u64 },
            // Percentiles are bucket upper bounds; never report one above
            // the largest value actually seen.
            p50_ns: p50_ns.min(self.max_ns),
            p99_ns: p99_ns.min(self.max_ns),
            p999_ns: p999_ns.min(self.max_ns),
            max_ns: self.max_ns,
            last_ns: self.last_ns,
            period_max_ns: self.period_max_ns,
        }
    }
}

/// Number of fields of a snapshot, in the order of [`to_array`].
const FIELDS: usize = 11;

fn to_array(s: &LatencySnapshot) -> [u64; FIELDS] {
    [
        s.samples,
        s.ticks,
        s.missed,
        s.min_ns,
        s.avg_ns,
        s.p50_ns,
        s.p99_ns,
        s.p999_ns,
        s.max_ns,
        s.last_ns,
        s.period_max_ns,
    ]
}

fn from_array(a: [u64; FIELDS]) -> LatencySnapshot {
    let [samples, ticks, missed, min_ns, avg_ns, p50_ns, p99_ns, p999_ns, max_ns, last_ns, period_max_ns] = a;
    LatencySnapshot {
        samples,
        ticks,
        missed,
        min_ns,
        avg_ns,
        p50_ns,
        p99_ns,
        p999_ns,
        max_ns,
        last_ns,
        period_max_ns,
    }
}

/// The newest [`LatencySnapshot`], written by the loop thread only and
/// read by any thread: a sequence lock built from atomics, so the writer
/// is wait-free and a reader retries on a torn read.
#[derive(Debug, Default)]
pub struct SharedStats {
    /// Even: stable; odd: a publish is in progress.
    seq: AtomicU64,
    fields: [AtomicU64; FIELDS],
}

impl SharedStats {
    pub fn new() -> SharedStats {
        SharedStats::default()
    }

    /// Publishes `s`. Call from one thread only (the loop's).
    #[inline]
    pub fn publish(&self, s: &LatencySnapshot) {
        let seq = self.seq.load(Ordering::Relaxed);
        self.seq.store(seq.wrapping_add(1), Ordering::Relaxed);
        // Orders the odd sequence before the field stores.
        fence(Ordering::Release);
        for (field, value) in self.fields.iter().zip(to_array(s)) {
            field.store(value, Ordering::Relaxed);
        }
        self.seq.store(seq.wrapping_add(2), Ordering::Release);
    }

    /// The newest published snapshot (all zero before the first publish).
    /// Never blocks the writer; retries while a publish is in progress.
    pub fn snapshot(&self) -> LatencySnapshot {
        loop {
            let before = self.seq.load(Ordering::Acquire);
            if before % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut a = [0u64; FIELDS];
            for (v, field) in a.iter_mut().zip(&self.fields) {
                *v = field.load(Ordering::Relaxed);
            }
            // Orders the field loads before the second sequence load.
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == before {
                return from_array(a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wake(latency_ns: u64, due: u64) -> Wake {
        Wake { first_index: 0, due, latency_ns }
    }

    #[test]
    fn percentiles_min_max_and_misses_follow_the_samples() {
        let mut s = LatencyStats::new();
        for i in 1..=1000u64 {
            s.record(&wake(i * 1000, 1));
        }
        s.record(&wake(3_500_000, 4));
        let snap = s.snapshot();
        assert_eq!(snap.samples, 1001);
        assert_eq!(snap.ticks, 1004);
        assert_eq!(snap.missed, 3);
        assert_eq!((snap.min_ns, snap.max_ns, snap.last_ns), (1000, 3_500_000, 3_500_000));
        // Within the histogram's 0.1 % resolution.
        let close = |a: u64, b: u64| (a as f64 - b as f64).abs() <= b as f64 * 1e-3;
        assert!(close(snap.p50_ns, 501_000), "{snap:?}");
        assert!(close(snap.p99_ns, 991_000), "{snap:?}");
        assert!(close(snap.p999_ns, 1_000_000), "{snap:?}");
    }

    #[test]
    fn out_of_range_latencies_saturate_instead_of_failing() {
        let mut s = LatencyStats::new();
        s.record(&wake(u64::MAX / 2, 1));
        s.record(&wake(0, 1));
        let snap = s.snapshot();
        assert_eq!(snap.samples, 2);
        assert_eq!(s.histogram().max(), s.histogram().highest_equivalent(HIGHEST_NS));
    }

    #[test]
    fn the_period_maximum_covers_the_last_complete_period() {
        let mut s = LatencyStats::new();
        s.record(&wake(50_000, 1));
        s.end_period();
        s.record(&wake(7_000, 1));
        assert_eq!(s.snapshot().period_max_ns, 50_000);
        assert_eq!(s.running_max_ns(), 7_000);
        s.end_period();
        assert_eq!(s.snapshot().period_max_ns, 7_000);
    }

    #[test]
    fn a_reader_never_sees_a_torn_snapshot() {
        let shared = std::sync::Arc::new(SharedStats::new());
        let writer = {
            let shared = shared.clone();
            std::thread::spawn(move || {
                for i in 1..=200_000u64 {
                    shared.publish(&from_array([i; FIELDS]));
                }
            })
        };
        let mut last = 0;
        while !writer.is_finished() || last < 200_000 {
            let a = to_array(&shared.snapshot());
            assert!(a.iter().all(|&v| v == a[0]), "torn: {a:?}");
            assert!(a[0] >= last);
            last = a[0];
        }
        writer.join().unwrap();
    }
}
