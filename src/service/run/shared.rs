//! What the daemon's threads share: the counters they log, the frame of
//! the output ring, the backoff for reopening an interface, and where the
//! receive and transmit threads sit relative to the loop's priority. A
//! leaf: it uses no other file of `run`.

use std::sync::atomic::{AtomicI32, AtomicU8, AtomicU64, Ordering};
use std::time::Duration;

use crate::service::engine::OutFrame;

/// Initial and largest wait before reopening the interface. An attempt on
/// a missing interface costs only a failed bind, so four a second are
/// cheap, and the cap keeps the promise that frames are back within 1 s
/// of the link coming up: at most 250 ms to notice it, the 250 ms J1939
/// claim, and room for a busy or slow CPU, which a longer cap does not
/// leave.
pub(super) const BACKOFF_MIN: Duration = Duration::from_millis(50);
pub(super) const BACKOFF_MAX: Duration = Duration::from_millis(250);

/// Counters the tasks and the loop share, for logs at a bounded rate.
#[derive(Default, Debug)]
pub struct Counters {
    pub(super) out_ring_full: AtomicU64,
    pub(super) record_ring_full: AtomicU64,
    pub(super) tx_dropped: AtomicU64,
    pub(super) tx_sent: AtomicU64,
    pub(super) bus_errors: AtomicU64,
    pub(super) rx_frames: AtomicU64,
    /// Input frames rejected by the engine (length, checksum, counter,
    /// value), and those its counter check says were lost on the bus.
    pub(super) inputs_rejected: AtomicU64,
    pub(super) inputs_lost: AtomicU64,
    /// Output frames dropped as stale: not sent within one period of
    /// their message after the tick they were computed for.
    pub(super) tx_stale: AtomicU64,
    /// Input frames received but pushed out of the handover window before
    /// the loop took them.
    pub(super) inputs_dropped: AtomicU64,
    /// Output frames held back by the J1939 address claim: the 250 ms
    /// after a claim, or an address lost (not dropped by a fault).
    pub(super) tx_held: AtomicU64,
    /// Since start, for EPBE_LinkHealth (the fields above are reset when
    /// logged): every output frame not sent, every input frame dropped.
    pub(super) dropped_frames_total: AtomicU64,
    pub dropped_inputs_total: AtomicU64,
    /// 1 + the tick of the newest EPBE_Pressure frame the transmitter has
    /// sent (0 before its first): the loop keeps a stall's Overrun until
    /// one computed after the stall is out (see `LoopBody::health`).
    pub tx_pressure_tick: AtomicU64,
    /// The scheduling the receive thread and the transmitter got.
    pub(super) placement: Placement,
}

impl Counters {
    /// `n` output frames not sent, for `what` reason.
    pub(super) fn drop_frames(&self, what: &AtomicU64, n: u64) {
        what.fetch_add(n, Ordering::Relaxed);
        self.dropped_frames_total.fetch_add(n, Ordering::Relaxed);
    }
}

/// Logged every 10 s at most, and at exit: the counters that grew.
pub(super) fn report_counters(c: &Counters) {
    let ring = c.out_ring_full.swap(0, Ordering::Relaxed);
    let tx = c.tx_dropped.swap(0, Ordering::Relaxed);
    let bus = c.bus_errors.swap(0, Ordering::Relaxed);
    let rec = c.record_ring_full.swap(0, Ordering::Relaxed);
    let stale = c.tx_stale.swap(0, Ordering::Relaxed);
    let held = c.tx_held.swap(0, Ordering::Relaxed);
    if held > 0 {
        tracing::info!(
            held_frames = held,
            "output frames held back by the J1939 address claim in the last period"
        );
    }
    let lost_in = c.inputs_dropped.swap(0, Ordering::Relaxed);
    if stale + lost_in > 0 {
        tracing::warn!(
            stale_frames_dropped = stale,
            input_frames_dropped = lost_in,
            "stale output frames dropped (the process or transmitter stalled) or input frames lost in the \
             handover to the loop in the last period"
        );
    }
    let rejected = c.inputs_rejected.swap(0, Ordering::Relaxed);
    let lost = c.inputs_lost.swap(0, Ordering::Relaxed);
    if rejected + lost > 0 {
        tracing::warn!(
            input_rejected = rejected,
            input_lost = lost,
            "input frames rejected (length, checksum, counter or value) or lost on the bus (counter gaps) \
             in the last period"
        );
    }
    if ring + tx + bus + rec > 0 {
        tracing::warn!(
            output_ring_full = ring,
            transmit_dropped = tx,
            bus_errors = bus,
            record_dropped = rec,
            "frames dropped or bus errors in the last period"
        );
    }
}

/// An output frame on its way to the bus, with the CLOCK_MONOTONIC time
/// after which it is stale: one period of its message after the tick it
/// was computed for.
#[derive(Clone, Copy, Debug)]
pub struct TxFrame {
    pub frame: OutFrame,
    pub expires_ns: u64,
    /// A channel's EPBE_Pressure (the message whose status says Overrun).
    pub pressure: bool,
}

/// Where the receive thread and the transmitter were placed, each once at
/// start, so that the one that reports second logs, once and at info, how
/// every realtime thread is scheduled and whether idle states are limited.
#[derive(Default, Debug)]
pub(super) struct Placement {
    /// SCHED_FIFO priority + 1 (1: the normal scheduler, 0: not yet).
    rx: AtomicI32,
    tx: AtomicI32,
    reported: AtomicU8,
}

/// Which of the two [`Placement`] records.
#[derive(Clone, Copy, Debug)]
pub(super) enum Placed {
    Receiver,
    Transmitter,
}

impl Placement {
    /// Records that `who` runs at `fifo` (None: the normal scheduler);
    /// the second of the two logs the line, with the loop's `setup` (None:
    /// the loop was not set up in time).
    pub(super) fn record(&self, who: Placed, fifo: Option<i32>, setup: Option<&crate::rt::ThreadSetup>) {
        let slot = match who {
            Placed::Receiver => &self.rx,
            Placed::Transmitter => &self.tx,
        };
        slot.store(fifo.map_or(1, |p| p + 1), Ordering::Release);
        if self.reported.fetch_add(1, Ordering::AcqRel) == 1 {
            tracing::info!("{}", self.line(setup));
        }
    }

    /// The start's line: e.g. `realtime threads: loop SCHED_FIFO 80
    /// (memory locked), receiver SCHED_FIFO 81, transmitter SCHED_FIFO 79;
    /// idle states held at 0 µs`.
    fn line(&self, setup: Option<&crate::rt::ThreadSetup>) -> String {
        let sched = |v: i32| match v {
            0 => "unknown".to_string(),
            1 => "SCHED_OTHER".to_string(),
            p => format!("SCHED_FIFO {}", p - 1),
        };
        let (rx, tx) = (sched(self.rx.load(Ordering::Acquire)), sched(self.tx.load(Ordering::Acquire)));
        let Some(setup) = setup else {
            return format!("realtime threads: loop not set up yet, receiver {rx}, transmitter {tx}");
        };
        let lp = match setup.scheduling {
            crate::rt::Scheduling::Fifo(p) => format!("SCHED_FIFO {p}"),
            crate::rt::Scheduling::Normal => "SCHED_OTHER".to_string(),
        };
        let memory = if setup.memory_locked { "memory locked" } else { "memory not locked" };
        let idle = match (setup.cpu_wake_latency_us, &setup.idle_not_limited) {
            (Some(us), _) => format!("idle states held at {us} µs"),
            (None, Some(why)) => format!("idle states not limited ({why})"),
            (None, None) => "idle states not limited (a loop under the normal scheduler)".to_string(),
        };
        format!("realtime threads: loop {lp} ({memory}), receiver {rx}, transmitter {tx}; {idle}")
    }
}

/// The receive thread's SCHED_FIFO priority for the loop's (the one it
/// got): one step above it, capped at 99.
pub(super) fn rx_priority(loop_priority: i32) -> i32 {
    (loop_priority + 1).min(99)
}

/// The transmitter's SCHED_FIFO priority for the loop's (the one it got):
/// one step below, so that the loop is never kept waiting by it; none
/// when the loop runs at priority 1 (there is no step below).
pub(super) fn tx_priority(loop_priority: i32) -> Option<i32> {
    (loop_priority > 1).then(|| loop_priority - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_start_line_names_every_thread_and_the_idle_states() {
        let setup = crate::rt::ThreadSetup {
            scheduling: crate::rt::Scheduling::Fifo(80),
            memory_locked: true,
            cpu: None,
            cpu_wake_latency_us: None,
            idle_not_limited: Some(crate::rt::RtWarning::CpuIdleNotLimited { errno: libc::ENOENT }),
            warnings: Vec::new(),
        };
        let p = Placement::default();
        p.record(Placed::Receiver, Some(81), Some(&setup));
        assert_eq!(p.reported.load(Ordering::Relaxed), 1, "the first of the two logs nothing");
        p.record(Placed::Transmitter, None, Some(&setup));
        let line = p.line(Some(&setup));
        assert!(
            line.starts_with(
                "realtime threads: loop SCHED_FIFO 80 (memory locked), receiver SCHED_FIFO 81, \
                 transmitter SCHED_OTHER; idle states not limited (/dev/cpu_dma_latency: No such file"
            ),
            "{line}"
        );
        let held = crate::rt::ThreadSetup { cpu_wake_latency_us: Some(0), idle_not_limited: None, ..setup };
        assert!(p.line(Some(&held)).ends_with("; idle states held at 0 µs"));
    }

    #[test]
    fn the_receiver_sits_one_step_above_the_loop_and_the_transmitter_one_below() {
        assert_eq!((rx_priority(80), tx_priority(80)), (81, Some(79)));
        assert_eq!((rx_priority(99), tx_priority(99)), (99, Some(98)));
        // Priority 1 has no step below: the transmitter stays normal.
        assert_eq!((rx_priority(1), tx_priority(1)), (2, None));
    }
}
