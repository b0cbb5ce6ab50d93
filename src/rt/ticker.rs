//! Periodic wake-ups on absolute deadlines, with catch-up after a late wake.
//!
//! Tick n is due at `start + (n + 1)·period`. [`Ticker::wait`] sleeps until
//! the next tick's deadline and reports how many ticks are due when the
//! thread actually woke: normally one, but k > 1 when it woke more than a
//! period late (a higher-priority task, an SMI, a stalled VM). The caller
//! then runs all k ticks back to back, so model time `n·period` never
//! falls behind the clock; the deadline after them is again on the
//! original grid, never shifted by the delay.

use super::clock::{now_ns, sleep_until_ns};

/// What one wake-up found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wake {
    /// Index of the first due tick (0 for the first wake).
    pub first_index: u64,
    /// Ticks due now: 1, or more after a late wake.
    pub due: u64,
    /// How late the thread woke: now − the deadline it slept for, in ns.
    pub latency_ns: u64,
}

impl Wake {
    /// Deadlines missed in this wake: ticks whose period had ended before
    /// they could start (`due − 1`).
    pub fn missed(&self) -> u64 {
        self.due - 1
    }
}

/// The tick grid and where the loop is on it.
#[derive(Debug)]
pub struct Ticker {
    period_ns: u64,
    /// Deadline of tick `next_index`.
    next_deadline_ns: u64,
    next_index: u64,
    missed: u64,
}

impl Ticker {
    /// A grid starting now: tick 0 is due one period from now.
    pub fn start(period_ns: u64) -> Ticker {
        Ticker::start_at(now_ns(), period_ns)
    }

    /// A grid starting at `start_ns` (CLOCK_MONOTONIC).
    pub fn start_at(start_ns: u64, period_ns: u64) -> Ticker {
        let period_ns = period_ns.max(1);
        Ticker { period_ns, next_deadline_ns: start_ns + period_ns, next_index: 0, missed: 0 }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Deadline misses since the start (saturating).
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// Index of the next tick to run.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// Sleeps until the next deadline, then says which ticks are due.
    #[inline]
    pub fn wait(&mut self) -> Wake {
        sleep_until_ns(self.next_deadline_ns);
        self.woke_at(now_ns())
    }

    /// The bookkeeping of [`Ticker::wait`] for a wake at `now_ns`; public for
    /// virtual clocks and tests. A wake before the deadline (impossible with
    /// clock_nanosleep) counts as on time.
    #[inline]
    pub fn woke_at(&mut self, now_ns: u64) -> Wake {
        let latency_ns = now_ns.saturating_sub(self.next_deadline_ns);
        // Every further deadline passed during the latency is due as well.
        let due = 1 + latency_ns / self.period_ns;
        let wake = Wake { first_index: self.next_index, due, latency_ns };
        self.next_index += due;
        self.next_deadline_ns += due * self.period_ns;
        self.missed = self.missed.saturating_add(due - 1);
        wake
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    #[test]
    fn an_on_time_wake_runs_one_tick() {
        let mut t = Ticker::start_at(0, P);
        assert_eq!(t.woke_at(P + 20_000), Wake { first_index: 0, due: 1, latency_ns: 20_000 });
        assert_eq!(t.woke_at(2 * P + 5_000), Wake { first_index: 1, due: 1, latency_ns: 5_000 });
        assert_eq!(t.missed(), 0);
        assert_eq!(t.next_index(), 2);
    }

    #[test]
    fn a_late_wake_makes_the_missed_ticks_due_and_keeps_the_grid() {
        let mut t = Ticker::start_at(0, P);
        t.woke_at(P);
        // Tick 1 was due at 2P; the thread wakes at 5.5P: ticks 1..=4 are due.
        let w = t.woke_at(5 * P + P / 2);
        assert_eq!(w, Wake { first_index: 1, due: 4, latency_ns: 3 * P + P / 2 });
        assert_eq!(w.missed(), 3);
        assert_eq!(t.missed(), 3);
        // The next deadline is still on the grid: tick 5 at 6P.
        assert_eq!(t.woke_at(6 * P), Wake { first_index: 5, due: 1, latency_ns: 0 });
    }

    #[test]
    fn a_wake_exactly_one_period_late_is_a_miss() {
        let mut t = Ticker::start_at(0, P);
        assert_eq!(t.woke_at(2 * P).due, 2);
        assert_eq!(t.woke_at(2 * P + P - 1).due, 1);
    }
}
